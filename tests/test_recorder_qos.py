"""Tier 3 (one node, its own domain): the recorder's readers follow its writers' QoS.

On the wall clock the per-tick writers keep only the newest sample, so the recorder's
readers of them are best effort (a reliable one repaired nothing and held later
samples back: docs/reference/clocks.md, "The recorder"); in lockstep, and for latched
and other topics, they stay reliable."""
from __future__ import annotations

import pytest
import rclpy
from rclpy.qos import ReliabilityPolicy

from rehab_recording.taker import subscribe_all
from rehab_recording.topic_table import TOPIC_TABLE


@pytest.mark.parametrize('clock', ['sim', 'wall'])
def test_per_tick_readers_are_best_effort_only_on_the_wall_clock(clock, domain_id):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = rclpy.create_node('qos_check', context=context, start_parameter_services=False)
        subs = subscribe_all(node, clock)
        for spec in TOPIC_TABLE:
            best_effort = clock == 'wall' and bool(spec.per_tick) and not spec.latched
            expected = (ReliabilityPolicy.BEST_EFFORT if best_effort
                        else ReliabilityPolicy.RELIABLE)
            assert subs[spec.name].qos_profile.reliability == expected, spec.name
        assert any(spec.per_tick for spec in TOPIC_TABLE)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)

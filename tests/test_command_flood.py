"""Tier 3: the wall-clock plant's command reader under a burst of bad commands.

The wall-clock plant takes its commands in its own loop thread, at each tick, from a
reader no executor sees (rehab_node_base.polled.PolledSubscription), with a queue of
topics.QOS_COMMAND_READER.depth.  A second publisher's burst of bad commands must not
push a good command out of that queue before it is taken, and every bad one must be
counted (issue 10).  Correctness only; the timing is bench/flood_benchmark.py.
"""
from __future__ import annotations

import json
import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from graphutil import RosTester, diagnostics_of, interrupt, start_node
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph

BAD = [Float64MultiArray(data=[math.nan, 0.0]), Float64MultiArray(data=[]),
       Float64MultiArray(data=[1.0] * 64)]


def _publisher(t: RosTester, name: str):
    """A writer whose own history never drops a sample of a burst before it is sent."""
    qos = QoSProfile(depth=1000, reliability=topics.QOS_COMMAND_READER.reliability)
    return t.node.create_publisher(Float64MultiArray, topics.COMMANDS, qos)


def test_polled_subscription_is_taken_only_by_its_caller_in_order(domain_id):
    """Messages wait for take(), also while an executor spins the node: no executor
    sees the reader.  Oldest first, with the middleware's reception time."""
    from rehab_node_base.polled import PolledSubscription
    t = RosTester(domain_id)
    reader = PolledSubscription(t.node, Float64MultiArray, topics.COMMANDS,
                                topics.QOS_COMMAND_READER)
    try:
        pub = _publisher(t, 'writer')
        assert t.wait_for_subscribers(pub)
        before = time.time_ns()
        for i in range(5):
            pub.publish(Float64MultiArray(data=[float(i), 0.0]))
        assert t.spin_until(lambda: pub.wait_for_all_acked(), 10.0)
        t.spin_for(0.1)                       # an executor spinning takes none of them
        taken = []
        while (m := reader.take()) is not None:
            taken.append(m)
        values = [topics.RawDecoder().command(buf)[0][0] for buf, _ in taken]
        assert values == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert all(before <= received <= time.time_ns() for _, received in taken)
        assert reader.take() is None
    finally:
        reader.destroy()
        t.close()


def test_a_burst_behind_a_good_command_loses_nothing(domain_id, tmp_path):
    """Rounds of one good command, then depth - 1 bad ones from a second publisher sent
    back to back: whatever the plant's loop is doing, the queue never holds more than
    its depth, so the good command is taken and every bad one counted by its reason."""
    depth = topics.QOS_COMMAND_READER.depth
    rounds, burst = 3, depth - 1
    proc = start_node('rehab_robot.node', domain_id, {
        'runtime.clock': 'wall', 'runtime.log_dir': str(tmp_path), 'run.duration_s': '120.0',
        'run.mode': 'state_feedback', 'safety.second_publisher_response': 'warn',
        'safety.plant_position_lower_rad': '[-9.0, -9.0]',
        'safety.plant_position_upper_rad': '[9.0, 9.0]'})
    t = RosTester(domain_id)
    try:
        samples = t.collect(JointState, topics.JOINT_STATES, topics.QOS_DATA_REALTIME)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        good, bad = _publisher(t, 'good'), _publisher(t, 'bad')
        assert t.wait_for_subscribers(good) and t.wait_for_subscribers(bad)
        assert t.spin_until(lambda: samples, 60.0), 'the plant never started'
        raw_bad = [serialize_message(m) for m in BAD]
        for r in range(1, rounds + 1):
            stamp = topics.stamp_to_ns(samples[-1].header.stamp)
            good.publish(topics.command_msg([7.0, 1.2], stamp))
            for i in range(burst):
                bad.publish(raw_bad[i % 3])

            def counted(r=r) -> bool:
                values = diagnostics_of(diag, 'plant')
                return values.get('rejected_total') == str(burst * r) and \
                    int(values.get('commands_received', -1)) >= r
            assert t.spin_until(counted, 30.0), (r, diagnostics_of(diag, 'plant'))
    finally:
        t.close()
        out = interrupt(proc)
    assert 'Traceback' not in out, out
    stats = json.loads((tmp_path / 'plant.json').read_text())
    assert stats['commands_received'] == rounds, stats['commands_received']
    assert stats['rejected'] == {topics.COMMANDS: rounds * burst}
    assert stats['received'][topics.COMMANDS] == rounds * (burst + 1)
    reasons = {k: v for k, v in stats['counters'].items() if k.startswith('rejected.')}
    nan = len(range(0, burst, 3))            # BAD[0] of every three
    assert reasons == {'rejected.NonFiniteError': rounds * nan,
                       'rejected.ShapeError': rounds * (burst - nan)}, reasons

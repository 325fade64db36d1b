"""Tier 3: robot PC and control PC as two network namespaces joined by a veth pair.

The simulated plant runs as the "robot PC" in one namespace and
``bringup.py --plant external --open-discovery`` as the "control PC" in the other;
DDS discovery goes over the veth /24 (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET), never
over loopback.  Checked: the control PC tracks the robot, the plant answered most
samples, and both namespaces are gone afterwards, also after a failure.  Needs root
(skips with the reason otherwise).  Latencies are printed, not asserted; the delay
sweep is bench/split_latency.py.
"""
from __future__ import annotations

import pytest

from rehab_bringup.netns import TwoHosts, netns_unavailable, run_split

pytestmark = pytest.mark.graph
WHY_NOT = netns_unavailable()


@pytest.mark.skipif(WHY_NOT is not None, reason=f'network namespaces: {WHY_NOT}')
def test_namespaces_are_removed_even_when_the_test_fails():
    hosts = TwoHosts('rehab-safety-')
    with pytest.raises(RuntimeError, match='on purpose'):
        with hosts:
            assert len(hosts.exist()) == 2
            raise RuntimeError('on purpose')
    assert hosts.exist() == []


@pytest.mark.skipif(WHY_NOT is not None, reason=f'network namespaces: {WHY_NOT}')
def test_control_pc_tracks_the_robot_pc_across_the_link(tmp_path, domain_id):
    hosts = TwoHosts('rehab-safety-')
    with hosts:
        result = run_split(hosts, tmp_path, domain_id=domain_id, duration_s=5.0)
    assert hosts.exist() == []
    summary, plant = result['summary'], result['plant']
    assert summary is not None, result['control_log'][-3000:]
    assert plant is not None, result['robot_log'][-3000:]
    print(f"split: exit {result['returncode']}, rms {summary['rms_error_rad']}, max "
          f"{summary['max_abs_error_rad']}; plant: sample->command latency "
          f"{plant['latency_ms']}, commands {plant['commands_received']} of "
          f"{plant['ticks_completed']} ticks, watchdog trips {plant['command_watchdog_trips']}")
    # exit 3 = a safety event; on this shared machine only a watchdog trip may cause it
    assert result['returncode'] in (0, 3), result['control_log'][-3000:]
    if result['returncode'] == 3:
        assert not summary['safety']['safe_stops'], summary['safety']
    assert summary['plant'] == 'external'
    assert summary['stable'], summary
    assert plant['commands_received'] > 1000          # the link carried the loop
    assert plant['latency_ms']['count'] > 1000

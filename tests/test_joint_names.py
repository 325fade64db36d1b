"""The joints a real robot has: configured names, picked out of any larger JointState.

Tier 1: the decoders against hand-made messages, and the config key.  Tier 3: our
nodes against an external driver that publishes like joint_state_broadcaster, three
joints in another order with NaN velocities and filled efforts, with the joint names
configured (own ROS_DOMAIN_ID, discovery on localhost).
"""
from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graphutil import (
    PYTHON,
    ROOT,
    assert_run_ok,
    graph_env,
    load_json,
    run_script,
    wait_no_processes,
)
from rehab_config.errors import ConfigError
from rehab_config.schema import load_config
from rehab_msgs_py import topics
from rehab_msgs_py.errors import RehabError

NAN = float('nan')


def broadcaster_msg(names, positions, velocities=None, efforts=None) -> JointState:
    msg = JointState()
    msg.header.stamp = topics.ns_to_stamp(7_000_000)
    msg.name = list(names)
    msg.position = list(positions)
    msg.velocity = list(velocities if velocities is not None else [NAN] * len(names))
    msg.effort = list(efforts if efforts is not None else [])
    return msg


def test_the_two_joints_are_picked_by_name_out_of_three_in_another_order():
    msg = broadcaster_msg(['joint2', 'gripper', 'joint1'], [0.2, 5.0, 0.1],
                          efforts=[1.0, 2.0, 3.0])
    sample = topics.decode_joint_state(msg, '/joint_states')
    np.testing.assert_array_equal(sample.position_rad, [0.1, 0.2])
    assert sample.velocity_radps is None                  # NaN: no velocity sensor
    assert sample.stamp_ns == 7_000_000


def test_velocity_is_picked_the_same_way_and_other_joints_may_be_nan():
    msg = broadcaster_msg(['joint2', 'gripper', 'joint1'], [0.2, NAN, 0.1],
                          velocities=[-2.0, NAN, 1.0])
    sample = topics.decode_joint_state(msg, '/joint_states', need_velocity=True)
    np.testing.assert_array_equal(sample.velocity_radps, [1.0, -2.0])


def test_configured_names_are_used():
    names = ('shoulder_joint', 'elbow_joint')
    msg = broadcaster_msg(['elbow_joint', 'shoulder_joint'], [0.4, 0.3])
    sample = topics.decode_joint_state(msg, '/joint_states', names=names)
    np.testing.assert_array_equal(sample.position_rad, [0.3, 0.4])
    out = topics.joint_state_msg(1, [0.3, 0.4], names=names)
    assert list(out.name) == list(names)
    ref = topics.reference_horizon_msg(0, 0, 1e-3, [[1.0, 2.0]], [[0.0, 0.0]], [[0.0, 0.0]],
                                       names)
    assert list(ref.joint_names) == list(names)
    ref.joint_names = ['elbow_joint', 'shoulder_joint']      # another order
    np.testing.assert_array_equal(
        topics.decode_reference_horizon(ref, 1_000_000, names=names).position_rad, [[2.0, 1.0]])


@pytest.mark.parametrize('names, positions, match', [
    ([], [0.1, 0.2], 'got an empty list'),
    (['joint1', 'gripper'], [0.1, 0.2], "including \\['joint1', 'joint2'\\]"),
    (['joint2', 'gripper', 'joint1'], [0.1, 0.2], 'expected 3 values'),
    (['joint2', 'joint1'], [0.1, NAN], 'position'),
])
def test_a_message_without_our_joints_or_with_an_empty_name_is_rejected(names, positions,
                                                                          match):
    with pytest.raises(RehabError, match=match):   # ShapeError or NonFiniteError
        topics.decode_joint_state(broadcaster_msg(names, positions), '/joint_states')


def test_joint_names_in_config_default_and_validation():
    assert load_config().robot.joint_names == ('joint1', 'joint2')
    cfg = load_config(overrides={'/**': {'robot': {'joint_names': ['shoulder', 'elbow']}}})
    assert cfg.robot.joint_names == ('shoulder', 'elbow')
    for bad in (['a'], ['a', 'a'], ['a', ''], ['a', 3]):
        with pytest.raises(ConfigError, match='robot.joint_names'):
            load_config(overrides={'/**': {'robot': {'joint_names': bad}}})


@pytest.mark.graph
def test_a_broadcaster_style_driver_with_configured_names_is_tracked(tmp_path, domain_id):
    """Three joints in another order, NaN velocities, efforts filled; names configured.
    Its own test domain: a fixed one (96) collided with another suite's run of it.

    A second attempt is allowed when the first did not run: in CI with two CPU hogs the
    observer once got 10 of the driver's first 678 samples, the controller stopped on its
    watchdog, and the driver ended its session after 0.5 s without commands."""
    import subprocess
    config = tmp_path / 'robot.yaml'
    config.write_text('/**:\n  ros__parameters:\n    robot:\n'
                      '      joint_names: [shoulder_joint, elbow_joint]\n')
    for attempt in range(2):
        where = tmp_path / f'attempt{attempt}'
        where.mkdir()
        driver = subprocess.Popen(
            [PYTHON, str(ROOT / 'examples' / 'minimal_driver.py'), '--duration', '30',
             '--joints', 'shoulder_joint,elbow_joint',
             '--names', 'elbow_joint,gripper,shoulder_joint', '--stats', str(where / 'd.json')],
            env=graph_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        try:
            result = run_script('bringup.py', [
                '--plant', 'external', '--composed', '--clock', 'wall', '--duration', '3',
                '--settle', '1', '--quiet', '--config', config, '--domain-id', domain_id,
                '--run-dir', where / 'run', '--summary-json', where / 's.json'], domain_id)
            out, _ = driver.communicate(timeout=60)
        finally:
            if driver.poll() is None:
                driver.kill()
        # names are the subject here, not tracking: a safety stop of a starved wall-clock
        # loop (exit 3, seen at load >= 4.5) is accepted, its summary is still checked
        assert_run_ok(result, where / 's.json', allow_stops=True)
        assert driver.returncode == 0, out
        summary = load_json(where / 's.json')
        assert summary['timing']['messages_rejected'] == 0, \
            summary['safety']['rejected']                    # every sample was taken
        stats = load_json(where / 'd.json')
        assert wait_no_processes(str(where / 'run')) == []
        print(f'attempt {attempt}: the driver got {stats["commands_received"]} commands')
        if stats['commands_received'] > 100:
            break
    assert stats['commands_received'] > 100                  # the loop ran (272 at load 16)
    # Tracking itself is not asserted: on this shared 2-core machine a wall-clock loop
    # against a 1 kHz Python driver can stall under load (the external-driver test of
    # tests/test_graph.py fails there too); what is asserted is that every broadcaster
    # message was taken by name and the loop answered.


def test_status_is_self_describing_named_signals_stamped_with_the_sample():
    from rehab_msgs_py.contract import MESSAGE_TYPES, STATUS_FIELDS
    values = {name: float(i) for i, name in enumerate(STATUS_FIELDS)}
    msg = topics.status_msg(values, 42_000_000)
    assert MESSAGE_TYPES[topics.CONTROLLER_STATUS] == 'sensor_msgs/msg/JointState'
    assert isinstance(msg, JointState)
    assert list(msg.name) == list(STATUS_FIELDS) and msg.position[3] == 3.0
    assert topics.stamp_to_ns(msg.header.stamp) == 42_000_000
    msg.name = list(reversed(msg.name))          # read by name, not by position
    msg.position = list(reversed(msg.position))
    assert topics.decode_status(msg) == values


def test_status_missing_a_signal_or_with_too_few_values_is_rejected():
    from rehab_msgs_py.contract import STATUS_FIELDS
    msg = topics.status_msg(dict.fromkeys(STATUS_FIELDS, 1.0), 0)
    short = JointState(name=list(STATUS_FIELDS[1:]), position=list(msg.position[1:]))
    with pytest.raises(RehabError, match='t_s'):
        topics.decode_status(short)
    msg.position = list(msg.position[:-1])
    with pytest.raises(RehabError, match='one per name'):
        topics.decode_status(msg)


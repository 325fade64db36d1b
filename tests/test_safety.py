"""Tier 3: bad input, watchdogs, e-stop and refused parameter changes on real nodes.

Each test starts one node as its own process and talks to it from an rclpy node in
the test process, over DDS, in its own domain.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from graphutil import RosTester, diagnostics_of, interrupt, start_node, wait_until_connected
from rehab_analysis.graph_log import load_tick_log
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph
NAN = float('nan')


@pytest.fixture
def tester(request):
    testers = []

    def make(domain_id: int) -> RosTester:
        t = RosTester(domain_id)
        testers.append(t)
        return t
    yield make
    for t in testers:
        t.close()


def _stamp_ns(msg) -> int:
    return topics.stamp_to_ns(msg.header.stamp)


def _command_stamp(msg: Float64MultiArray) -> int | None:
    return topics.decode_command(msg)[1]


def _wrong_length_state(stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp = topics.ns_to_stamp(stamp_ns)
    msg.name = list(topics.JOINT_NAMES)
    msg.position = [0.1, 0.2, 0.3]
    return msg


# ------------------------------------------------------------------ bad input
def test_observer_drops_and_counts_nonfinite_and_wrong_length_states(tester, domain_id):
    proc = start_node('rehab_observer.node', domain_id)
    t = tester(domain_id)
    try:
        out = t.collect(JointState, topics.OBSERVER_STATES)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        pub = t.publisher(JointState, topics.JOINT_STATES)
        assert t.wait_for_subscribers(pub)
        assert t.spin_until(lambda: t.node.count_publishers(topics.OBSERVER_STATES) >= 1)
        wait_until_connected(proc)
        pub.publish(topics.joint_state_msg(0, [NAN, 0.0]))
        pub.publish(_wrong_length_state(1_000_000))
        pub.publish(topics.joint_state_msg(2_000_000, [0.01, 0.02]))
        assert t.spin_until(lambda: len(out) >= 1)
        assert t.spin_until(
            lambda: diagnostics_of(diag, 'observer').get('rejected_total') == '2', 5.0)
        assert [_stamp_ns(m) for m in out] == [2_000_000]
        assert proc.poll() is None, 'the observer must survive bad input'
    finally:
        interrupt(proc)


def test_wall_clock_observer_takes_a_best_effort_drivers_samples(tester, domain_id):
    """A driver publishing /joint_states best effort (SensorDataQoS, as many do) is
    matched: with the wall clock the observer's reader is best effort (a reliable
    reader would not match that writer and would get nothing)."""
    from rclpy.qos import qos_profile_sensor_data
    proc = start_node('rehab_observer.node', domain_id, {'runtime.clock': 'wall'})
    t = tester(domain_id)
    try:
        out = t.collect(JointState, topics.OBSERVER_STATES, topics.QOS_DATA_REALTIME)
        pub = t.publisher(JointState, topics.JOINT_STATES, qos_profile_sensor_data)
        assert t.wait_for_subscribers(pub), 'the observer does not match a best-effort writer'
        assert t.spin_until(lambda: t.node.count_publishers(topics.OBSERVER_STATES) >= 1)
        wait_until_connected(proc)

        def sent_and_estimated() -> bool:
            pub.publish(topics.joint_state_msg(time.time_ns(), [0.01, 0.02]))
            t.spin_for(0.005)
            return len(out) >= 5
        assert t.spin_until(sent_and_estimated, 20.0), f'{len(out)} estimates'
        infos = t.node.get_subscriptions_info_by_topic(topics.JOINT_STATES)
        assert [i.qos_profile.reliability.name for i in infos
                if i.node_name == 'observer'] == ['BEST_EFFORT']
    finally:
        interrupt(proc)


def test_controller_drops_nonfinite_states_and_sends_no_command_for_them(tester, domain_id):
    proc = start_node('rehab_controller.node', domain_id, {'run.mode': 'state_feedback'})
    t = tester(domain_id)
    try:
        commands = t.collect(Float64MultiArray, topics.COMMANDS)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        state = t.publisher(JointState, topics.JOINT_STATES)
        ref = t.publisher(topics.JointTrajectory, topics.REFERENCE)
        assert t.wait_for_subscribers(state) and t.wait_for_subscribers(ref)
        assert t.spin_until(lambda: t.node.count_publishers(topics.COMMANDS) >= 1)
        wait_until_connected(proc)
        zero = np.zeros(2)
        for k in range(3):
            ref.publish(topics.reference_horizon_msg(0, k, 1e-3, [zero], [zero], [zero]))
        state.publish(topics.joint_state_msg(0, [0.0, NAN], [0.0, 0.0]))   # NaN position
        state.publish(topics.joint_state_msg(1_000_000, [0.0, 0.0]))       # no velocity
        state.publish(topics.joint_state_msg(2_000_000, [0.0, 0.0], [0.0, 0.0]))
        assert t.spin_until(lambda: len(commands) >= 1)
        assert t.spin_until(
            lambda: diagnostics_of(diag, 'controller').get('rejected_total') == '2', 5.0)
        t.spin_for(0.2)
        assert [_command_stamp(m) for m in commands] == [2_000_000]
        assert all(math.isfinite(v) for v in commands[0].data)
        assert proc.poll() is None
    finally:
        interrupt(proc)


def test_plant_drops_nonfinite_wrong_length_and_stale_commands_in_lockstep(tester, tmp_path,
                                                                         domain_id):
    proc = start_node('rehab_robot.node', domain_id, {'runtime.log_dir': str(tmp_path)})
    t = tester(domain_id)
    try:
        samples = t.collect(JointState, topics.JOINT_STATES)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        cmd = t.publisher(Float64MultiArray, topics.COMMANDS)
        assert t.spin_until(lambda: len(samples) >= 1)          # sample 0, then it waits
        assert t.wait_for_subscribers(cmd)
        cmd.publish(Float64MultiArray(data=[NAN, 0.0]))
        cmd.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))
        cmd.publish(topics.command_msg([1.0, 1.0], 5_000_000))   # answers no sample of ours
        t.spin_for(0.5)
        assert len(samples) == 1, 'no bad or stale command may move time on'
        cmd.publish(topics.command_msg([1.0, 1.0], 0))
        assert t.spin_until(lambda: len(samples) >= 2)
        assert _stamp_ns(samples[1]) == 1_000_000
        assert t.spin_until(
            lambda: diagnostics_of(diag, 'plant').get('rejected_total') == '2', 5.0)
        assert proc.poll() is None
    finally:
        interrupt(proc)
    stats = json.loads((tmp_path / 'plant.json').read_text())
    assert stats['rejected'] == {topics.COMMANDS: 2}
    assert stats['stale_commands'] == 1


# ------------------------------------------------------------------ watchdogs
def test_controller_commands_zero_torque_when_measurements_stop(tester, domain_id):
    proc = start_node('rehab_controller.node', domain_id, {'run.mode': 'state_feedback',
                                                    'runtime.clock': 'wall',
                                                    'safety.stop.category': 0})
    t = tester(domain_id)
    try:
        commands = t.collect(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)
        state = t.publisher(JointState, topics.JOINT_STATES, topics.QOS_DATA_REALTIME)
        ref = t.publisher(topics.JointTrajectory, topics.REFERENCE, topics.QOS_DATA_REALTIME)
        assert t.wait_for_subscribers(state) and t.wait_for_subscribers(ref)
        assert t.spin_until(lambda: t.node.count_publishers(topics.COMMANDS) >= 1)
        wait_until_connected(proc)
        origin = time.time_ns()
        q = np.array([0.0, 0.14])
        for _ in range(50):      # 50 fresh samples, stamped when sent: a sample older
            # than its tick would be a late step, which holds (rehab_controller.reentry)
            k = (time.time_ns() - origin) // 1_000_000
            stamp = origin + k * 1_000_000
            ref.publish(topics.reference_horizon_msg(origin, k, 1e-3, [q], [np.zeros(2)],
                                                      [np.zeros(2)]))
            state.publish(topics.joint_state_msg(stamp, [0.0, 0.0], [0.0, 0.0]))  # z1 != 0
            t.spin_for(0.002)
        last_sent = time.monotonic()
        assert t.spin_until(lambda: any(_command_stamp(m) is None for m in commands), 5.0)
        reaction_ms = (time.monotonic() - last_sent) * 1e3
        computed = [m for m in commands if _command_stamp(m) is not None]
        watchdog = [m for m in commands if _command_stamp(m) is None]
        assert computed and any(abs(v) > 0 for v in computed[-1].data)
        assert list(watchdog[0].data) == [0.0, 0.0]
        print(f'controller measurement watchdog: zero torque {reaction_ms:.1f} ms after the '
              f'last sample (timeout 20 ticks)')
    finally:
        interrupt(proc)


def _start_wall_plant(t: RosTester, tmp_path, domain_id: int, **overrides):
    """A wall-clock plant, once it runs and hears us: (process, samples, command publisher)."""
    # category 0 (0 N m) and wide plant limits: these tests see the watchdog and the
    # e-stop alone (the plant's own stop and limits: test_controlled_stop*.py)
    proc = start_node('rehab_robot.node', domain_id, {
        'runtime.clock': 'wall', 'runtime.log_dir': str(tmp_path), 'run.duration_s': 60.0,
        'run.settle_s': 1.0, 'run.mode': 'state_feedback', 'safety.stop.category': 0,
        'safety.plant_position_lower_rad': [-9.0, -9.0],
        'safety.plant_position_upper_rad': [9.0, 9.0],
        'safety.plant_velocity_limit_radps': [99.0, 99.0], **overrides})
    try:
        samples = t.collect(JointState, topics.JOINT_STATES, topics.QOS_DATA_REALTIME)
        cmd = t.publisher(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)
        assert t.spin_until(lambda: len(samples) >= 10)
        assert t.wait_for_subscribers(cmd)
    except BaseException:
        interrupt(proc)
        raise
    return proc, samples, cmd


def _runs_of(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of each run of True in a 1-D bool array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_runs_of_hand_example():
    assert _runs_of(np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)) == [(1, 2), (4, 1), (7, 1)]
    assert _runs_of(np.zeros(3, dtype=bool)) == []


def test_plant_applies_zero_torque_when_commands_stop(tester, tmp_path, domain_id):
    t = tester(domain_id)
    proc, samples, cmd = _start_wall_plant(t, tmp_path, domain_id)
    try:
        cmd.publish(topics.command_msg([5.0, 5.0]))         # one command, then silence
        n = len(samples)
        assert t.spin_until(lambda: len(samples) >= n + 200)   # 200 ticks on, not a sleep
    finally:
        interrupt(proc)
    log = load_tick_log(tmp_path, 'plant')
    stats = json.loads((tmp_path / 'plant.json').read_text())
    applied = log['applied_torque_nm']
    held = np.flatnonzero(np.all(applied == 5.0, axis=1))
    assert held.size > 0, 'the command was never applied'
    after = applied[held[-1] + 1:]
    after = after[np.all(np.isfinite(after), axis=1)]
    assert after.size and np.all(after == 0.0)
    assert held.size == pytest.approx(21, abs=3)             # timeout 20 ticks (+ jitter)
    assert stats['command_watchdog_trips'] >= 1


def _reset_estop(t: RosTester, node: str, timeout: float = 20.0):
    """Call /<node>/reset_estop (std_srvs/Trigger) once: its response."""
    from std_srvs.srv import Trigger
    client = t.node.create_client(Trigger, f'/{node}/reset_estop')
    try:
        assert t.spin_until(client.service_is_ready, timeout), f'no /{node}/reset_estop'
        future = client.call_async(Trigger.Request())
        assert t.spin_until(future.done, timeout)
        return future.result()
    finally:
        t.node.destroy_client(client)


def _toggler(t: RosTester):
    """A second node (its own publisher of /rehab/estop) in the tester's executor."""
    rogue = t.rclpy.create_node('rogue_estop', context=t.context)
    t.executor.add_node(rogue)
    return rogue, rogue.create_publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)


def test_plant_estop_is_not_released_by_a_second_publisher_toggling_false_at_500_hz(
        tester, tmp_path, domain_id):
    """The operator engages; a second publisher toggles true/false every ~1 ms (the
    issue's 500 Hz case) while 3 N m commands keep coming: the plant never applies them
    again, counts every refused false and says so on /diagnostics; only the reset
    service, at rest, releases (default category-1 stop: the arm is braked and held)."""
    t = tester(domain_id)
    proc, samples, cmd = _start_wall_plant(t, tmp_path, domain_id, **{
        'safety.stop.category': 1})
    try:
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        operator = t.publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
        rogue, toggle = _toggler(t)
        assert t.wait_for_subscribers(operator) and t.wait_for_subscribers(toggle)

        def drive(ticks: int, each=lambda i: None) -> None:
            """3 N m commands until the plant has published ``ticks`` more samples."""
            end, i = len(samples) + ticks, 0
            while len(samples) < end:
                cmd.publish(topics.command_msg([3.0, 3.0]))
                each(i)
                i += 1
                t.spin_for(0.001)
        drive(200)
        operator.publish(Bool(data=True))
        drive(600, lambda i: toggle.publish(Bool(data=i % 2 == 1)))   # false, true, ...
        toggle.publish(Bool(data=False))
        assert t.spin_until(lambda: 'refused' in _plant_message(diag), 10.0), \
            _plant_message(diag)
        # at rest within the stop time; the service refuses until then (a condition)
        deadline = time.monotonic() + 30.0
        while not (reply := _reset_estop(t, 'plant')).success:
            assert 'not at rest' in reply.message, reply.message
            assert time.monotonic() < deadline, reply.message
            drive(20)
        assert reply.message == 'released: the arm was at rest'
        reset_after_s = len(samples) * 1e-3     # the plant's time then, at least [s]
        drive(200)
    finally:
        interrupt(proc)
    applied = load_tick_log(tmp_path, 'plant')['applied_torque_nm']
    applied = applied[np.all(np.isfinite(applied), axis=1)]
    stats = json.loads((tmp_path / 'plant.json').read_text())
    driven = np.all(applied == 3.0, axis=1)
    runs = _runs_of(~driven)
    # the e-stop: one run of ticks not at 3 N m (commands arrived all along), from the
    # operator's true to the service's reset; the toggling false released none of it
    first = np.flatnonzero(driven)[0]
    start, length = max((r for r in runs if r[0] > first), key=lambda r: r[1])
    print(f'plant: e-stop held {length} ticks; refused false: '
          f'{stats["counters"].get("estop_topic_resets_refused")}')
    assert length >= 600            # 600 samples published while toggling, all stopped
    assert stats['estop_ticks'] >= 600
    assert not np.any(driven[start:start + length])
    assert np.count_nonzero(driven[start + length:]) >= 20, 'no torque after the reset'
    assert stats['counters']['estop_topic_resets_refused'] >= 10
    stop = stats['stop']            # the newest stop only
    if stop['rest_reached_s'] is None:
        # on a loaded machine our last command can be > 20 ticks before the SIGTERM:
        # the plant's watchdog then starts a stop of its own, after the reset
        assert stats['command_watchdog_trips'] >= 1 and stop['started_s'] > reset_after_s, \
            stop


def _plant_message(diag: list) -> str:
    for msg in reversed(diag):
        for status in msg.status:
            if status.name == 'rehab/plant':
                return status.message
    return ''


def test_controller_estop_is_released_only_by_the_service_at_rest(tester, domain_id):
    proc = start_node('rehab_controller.node', domain_id, {'run.mode': 'state_feedback',
                                                    'safety.stop.category': 0})
    t = tester(domain_id)
    try:
        commands = t.collect(Float64MultiArray, topics.COMMANDS)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        state = t.publisher(JointState, topics.JOINT_STATES)
        ref = t.publisher(topics.JointTrajectory, topics.REFERENCE)
        estop = t.publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
        rogue, toggle = _toggler(t)
        assert t.wait_for_subscribers(state) and t.wait_for_subscribers(estop)
        assert t.wait_for_subscribers(toggle)
        assert t.spin_until(lambda: t.node.count_publishers(topics.COMMANDS) >= 1)
        wait_until_connected(proc)
        q = np.array([0.0, 0.14])

        def tick(k: int, velocity=(0.0, 0.0)) -> Float64MultiArray:
            n = len(commands)
            ref.publish(topics.reference_horizon_msg(0, k, 1e-3, [q], [np.zeros(2)],
                                                      [np.zeros(2)]))
            state.publish(topics.joint_state_msg(k * 1_000_000, [0.0, 0.0], velocity))
            assert t.spin_until(lambda: any(_command_stamp(m) == k * 1_000_000
                                            for m in commands[n:]), 5.0)
            return [m for m in commands[n:] if _command_stamp(m) == k * 1_000_000][0]
        assert any(v != 0.0 for v in tick(0).data)
        estop.publish(Bool(data=True))
        t.spin_for(0.3)
        assert list(tick(1).data) == [0.0, 0.0]
        for i in range(200):                          # the rogue toggles, false last
            toggle.publish(Bool(data=i % 2 == 1))
            t.spin_for(0.001)
        toggle.publish(Bool(data=False))
        estop.publish(Bool(data=False))               # the operator's own false: refused too
        t.spin_for(0.3)
        assert list(tick(2).data) == [0.0, 0.0], 'a false on the topic released the e-stop'
        assert t.spin_until(lambda: int(diagnostics_of(diag, 'controller').get(
            'estop_topic_resets_refused', 0)) >= 50, 10.0), diagnostics_of(diag, 'controller')
        tick(3, velocity=(0.4, 0.0))                  # moving: the service refuses
        reply = _reset_estop(t, 'controller')
        assert not reply.success and 'not at rest' in reply.message, reply.message
        assert list(tick(4, velocity=(0.0, 0.01)).data) == [0.0, 0.0]
        reply = _reset_estop(t, 'controller')
        assert reply.success, reply.message
        # the law takes the arm back from the stop's hold, its torque ramped up over
        # safety.resume.torque_ramp_s (rehab_controller.reentry)
        resumed = [tick(k) for k in range(5, 65)]
        assert any(v != 0.0 for v in resumed[-1].data), [list(m.data) for m in resumed]
        levels = [s.message for m in diag for s in m.status if s.name == 'rehab/controller'
                  and s.level == DiagnosticStatus.ERROR]
        assert any('refused' in m and 'emergency stop' in m for m in levels), levels
    finally:
        interrupt(proc)


# ------------------------------------------------------------ runtime changes
@pytest.mark.parametrize('node', ['rehab_controller.node', 'rehab_robot.node'])
def test_a_node_refuses_stop_category_2_at_start_up_naming_the_key(node, domain_id):
    """Category 2 would run as 1 (there is no other law): refused, exit 2 (config)."""
    from graphutil import run_node_to_exit
    code, out = run_node_to_exit(node, domain_id, {'safety.stop.category': 2})
    assert code == 2, out
    assert 'safety.stop.category: expected 0 (cut the torque) or 1' in out, out


def test_runtime_change_of_a_safety_limit_is_refused_with_a_reason(tester, domain_id):
    proc = start_node('rehab_controller.node', domain_id)
    t = tester(domain_id)
    try:
        client = t.node.create_client(SetParameters, '/controller/set_parameters')
        assert t.spin_until(lambda: client.service_is_ready(), 20.0)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               double_array_value=[500.0, 500.0])
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name='safety.torque_limit_nm', value=value)]))
        assert t.spin_until(future.done, 10.0)
        result = future.result().results[0]
        assert not result.successful
        assert 'safety.torque_limit_nm is a safety limit' in result.reason
    finally:
        interrupt(proc)


def test_every_parameter_request_is_answered_even_malformed_and_use_sim_time_is_refused(
        tester, domain_id):
    from rcl_interfaces.srv import SetParametersAtomically
    proc = start_node('rehab_controller.node', domain_id)
    t = tester(domain_id)
    try:
        set_client = t.node.create_client(SetParameters, '/controller/set_parameters')
        atomic = t.node.create_client(SetParametersAtomically,
                                      '/controller/set_parameters_atomically')
        assert t.spin_until(lambda: set_client.service_is_ready() and atomic.service_is_ready(),
                            20.0)

        def ask(client, request):
            future = client.call_async(request)
            assert t.spin_until(future.done, 10.0), 'no answer'
            return future.result()
        bogus = Parameter(name='safety.torque_limit_nm', value=ParameterValue(type=200))
        answer = ask(set_client, SetParameters.Request(parameters=[bogus]))
        assert not answer.results[0].successful
        assert 'malformed' in answer.results[0].reason
        answer = ask(atomic, SetParametersAtomically.Request(parameters=[bogus]))
        assert not answer.result.successful and 'malformed' in answer.result.reason
        sim_time = Parameter(name='use_sim_time', value=ParameterValue(
            type=ParameterType.PARAMETER_BOOL, bool_value=True))
        answer = ask(set_client, SetParameters.Request(parameters=[sim_time]))
        assert not answer.results[0].successful
        assert 'use_sim_time is fixed' in answer.results[0].reason
        assert proc.poll() is None, 'the controller must survive malformed requests'
    finally:
        out = interrupt(proc)
    assert 'Traceback' not in out, out


def test_a_second_publisher_on_the_state_topic_stops_the_controller(tester, domain_id):
    proc = start_node('rehab_controller.node', domain_id, {'run.mode': 'state_feedback',
                                                           'runtime.clock': 'wall'})
    t = tester(domain_id)
    rogue = RosTester(domain_id, name='rogue_driver')
    try:
        commands = t.collect(Float64MultiArray, topics.COMMANDS, topics.QOS_DATA_REALTIME)
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        state = t.publisher(JointState, topics.JOINT_STATES, topics.QOS_DATA_REALTIME)
        ref = t.publisher(topics.JointTrajectory, topics.REFERENCE, topics.QOS_DATA_REALTIME)
        assert t.wait_for_subscribers(state) and t.wait_for_subscribers(ref)
        rogue.publisher(JointState, topics.JOINT_STATES, topics.QOS_DATA_REALTIME)
        assert t.spin_until(lambda: 'second publisher' in diagnostics_message(diag), 20.0)
        origin, q = time.time_ns(), np.array([0.0, 0.14])
        for k in range(5):
            stamp = origin + k * 1_000_000
            ref.publish(topics.reference_horizon_msg(origin, k, 1e-3, [q], [np.zeros(2)],
                                                     [np.zeros(2)]))
            state.publish(topics.joint_state_msg(stamp, [0.0, 0.0], [0.0, 0.0]))
            t.spin_for(0.002)
        # the measurement is in doubt: the controller hands the arm to the driver's
        # own stop, so it sends nothing at all (no stop torque computed from a
        # measurement a rogue may be writing)
        def stepped() -> bool:       # it did compute: the samples reached it
            values = diagnostics_of(diag, 'controller')
            return int(values.get('steps', 0)) >= 1 and values.get('handed_over') == 'True'
        assert t.spin_until(stepped, 10.0), diagnostics_of(diag, 'controller')
        print(f'controller diagnostics: {diagnostics_message(diag)!r}; '
              f'{len(commands)} commands')
        assert commands == []
        assert 'second publisher on /joint_states' in diagnostics_message(diag)
        assert diagnostics_level(diag) == DiagnosticStatus.ERROR
    finally:
        rogue.close()
        interrupt(proc)


def diagnostics_message(msgs: list, node: str = 'controller') -> str:
    for msg in reversed(msgs):
        for status in msg.status:
            if status.name == f'rehab/{node}':
                return status.message
    return ''


def diagnostics_level(msgs: list, node: str = 'controller'):
    for msg in reversed(msgs):
        for status in msg.status:
            if status.name == f'rehab/{node}':
                return status.level
    return None


def test_an_estop_message_with_an_invalid_bool_byte_is_counted_and_engages(tester, domain_id):
    """/rehab/estop CDR whose bool byte is 5 (rclpy reads it as true): counted as
    malformed (``estop_malformed``, ``rejected/rehab/estop``) and it engages: nothing
    on the topic can release, so an unreadable message can only have meant stop."""
    from rclpy.qos import QoSProfile
    proc = start_node('rehab_controller.node', domain_id, {'runtime.clock': 'wall'})
    t = tester(domain_id)
    try:
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        raw = t.node.create_publisher(Bool, topics.ESTOP, QoSProfile(
            depth=10, reliability=topics.QOS_LATCHED.reliability,
            durability=topics.QOS_LATCHED.durability))
        assert t.wait_for_subscribers(raw)
        raw.publish(b'\x00\x01\x00\x00\x05\x00\x00\x00')
        assert t.spin_until(lambda: diagnostics_of(diag, 'controller').get(
            'estop_malformed') == '1', 20.0), diagnostics_of(diag, 'controller')
        values = diagnostics_of(diag, 'controller')
        print(f'controller: {diagnostics_message(diag)!r}, estop {values["estop"]}')
        assert values['rejected/rehab/estop'] == '1' and values['estop'] == 'True'
        assert 'emergency stop' in diagnostics_message(diag)
    finally:
        interrupt(proc)

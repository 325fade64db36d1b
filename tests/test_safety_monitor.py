"""Tier 1: the controller's safety monitor (limits, e-stop, measurement watchdog), no ROS."""
from __future__ import annotations

import numpy as np

from rehab_config.schema import load_config
from rehab_controller.safety import SafetyMonitor

CFG = load_config()
DT = 1_000_000
TIMEOUT = CFG.safety.measurement_timeout_ticks


def test_watchdog_is_not_armed_before_the_first_measurement():
    s = SafetyMonitor(CFG.safety)
    assert s.check_measurement(10**12, DT) is None
    assert s.watchdog_trips == 0 and s.watchdog_commands == 0


def test_watchdog_trips_once_after_the_timeout_and_counts_every_zero_command():
    s = SafetyMonitor(CFG.safety)
    s.measurement_received(0)
    assert s.check_measurement(TIMEOUT * DT, DT) is None          # exactly the timeout: fresh
    assert s.check_measurement((TIMEOUT + 1) * DT, DT) == (TIMEOUT + 1, True)
    assert s.check_measurement((TIMEOUT + 5) * DT, DT) == (TIMEOUT + 5, False)
    assert (s.watchdog_trips, s.watchdog_commands) == (1, 2)
    assert s.measurement_received((TIMEOUT + 6) * DT) is True      # control resumes
    assert s.measurement_received((TIMEOUT + 7) * DT) is False
    assert s.check_measurement((2 * TIMEOUT + 9) * DT, DT)[1] is True
    assert s.watchdog_trips == 2


def test_limits_latch_a_safe_stop_with_a_reason():
    s = SafetyMonitor(CFG.safety)
    limit = CFG.safety.position_limit_rad[1]
    assert s.check_state(np.zeros(2), np.zeros(2)) is None
    reason = s.check_state(np.array([0.0, limit + 0.1]), np.zeros(2))
    assert reason is not None and 'joint2 position' in reason
    assert s.check_state(np.zeros(2), np.zeros(2)) == reason          # latched
    assert s.limit_trips == 1 and s.stopped_ticks == 2


def test_the_controller_side_reports_stops_and_watchdog_trips_for_diagnostics():
    s = SafetyMonitor(CFG.safety)
    assert s.stop_status() is None and s.watchdog_status() is None
    s.check_state(np.zeros(2), np.array([0.0, -0.25]), 1.0)
    assert s.speed_radps == 0.25
    s.engage_estop()
    assert s.stop_status() == 'stopped (next tick): emergency stop'
    s.stop_torque(1.001, np.zeros(2), np.array([0.0, 1.0]))     # still moving
    assert s.stop_status().startswith('stopped (decelerate')
    s.measurement_received(0)
    s.check_measurement((TIMEOUT + 1) * DT, DT)
    assert s.watchdog_status() == 'measurement watchdog: no fresh measurement'
    s.measurement_received((TIMEOUT + 2) * DT)
    assert s.watchdog_status() == 'measurement watchdog tripped 1 times'
    report = s.report()
    assert report['estop_count'] == 1 and report['watchdog_trips'] == 1
    assert [e['kind'] for e in report['safety_events']] == ['estop', 'measurement_watchdog']


def test_a_second_publisher_is_a_safe_stop_or_only_an_event():
    warned, stopped = SafetyMonitor(CFG.safety), SafetyMonitor(CFG.safety)
    warned.second_publisher('second publisher on /joint_states: [a, b]', stop=False)
    assert warned.active_stop is None and warned.events[-1]['kind'] == 'second_publisher'
    stopped.second_publisher('second publisher on /joint_states: [a, b]', stop=True)
    assert stopped.active_stop == 'second publisher on /joint_states: [a, b]'
    assert stopped.events[-1]['kind'] == 'safe_stop'


def test_a_late_watchdog_check_dates_the_trip_to_when_the_silence_passed_the_timeout():
    """A starved controller may run its 5 ms watchdog check 335 ms after the last
    measurement (seen in CI, next to CPU hogs), even after the run's end: the event is
    dated to the onset, last state + timeout + 1 ticks, and the reason says how old
    the measurement was when seen."""
    s = SafetyMonitor(CFG.safety)
    s.check_state(np.zeros(2), np.zeros(2), 1.864)             # the last state, at 1.864 s
    s.measurement_received(0)
    assert s.check_measurement(335 * DT, DT) == (335, True)
    (event,) = s.events
    assert event['kind'] == 'measurement_watchdog'
    assert abs(event['t_s'] - (1.864 + (TIMEOUT + 1) * 1e-3)) < 1e-12
    assert event['reason'] == (f'no fresh measurement for 335 ticks '
                               f'(stale from {1.864 + (TIMEOUT + 1) * 1e-3:.3f} s)')


def test_a_stopping_second_publisher_puts_the_measurement_in_doubt():
    monitor = SafetyMonitor(load_config().safety)
    monitor.check_state(np.zeros(2), np.zeros(2), 1.5)
    monitor.second_publisher('second publisher on /joint_states: [a, b]', stop=True)
    assert monitor.measurement_doubt == 'second publisher on /joint_states: [a, b]'
    assert monitor.events[-1]['t_s'] == 1.5
    warned = SafetyMonitor(load_config().safety)
    warned.second_publisher('second publisher on /joint_states: [a, b]', stop=False)
    assert warned.measurement_doubt is None


def test_an_estop_is_dated_by_the_tick_it_takes_effect_never_null():
    monitor = SafetyMonitor(load_config().safety)
    monitor.check_state(np.zeros(2), np.zeros(2), 2.0)
    monitor.latch_safe_stop('joint1 position beyond', 2.0)    # a stop already running
    monitor.engage_estop()
    monitor.check_state(np.zeros(2), np.zeros(2), 2.001)
    assert monitor.events[-1] == {'t_s': 2.001, 'kind': 'estop', 'reason': 'emergency stop'}
    late = SafetyMonitor(load_config().safety)
    late.check_state(np.zeros(2), np.zeros(2), 9.999)
    late.engage_estop()                         # after the last tick
    assert late.report()['safety_events'][-1]['t_s'] == 9.999

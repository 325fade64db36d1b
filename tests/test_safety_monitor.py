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

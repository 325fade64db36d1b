"""Tier 1: the plant's wall-clock schedule against a fake clock (no ROS)."""
from __future__ import annotations

import math

import pytest

from rehab_robot.wall_schedule import WallSchedule

DT = 1_000_000   # 1 ms in ns


class FakeClock:
    """Monotonic ns that only moves when the schedule sleeps or the test says so."""

    def __init__(self, start: int = 5_000_000_000):
        self.t = start
        self.sleeps: list[float] = []
        self.oversleep_ns = 0          # added to every sleep (a slow wake-up)

    def now(self) -> int:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += int(round(seconds * 1e9)) + self.oversleep_ns


def schedule(clock: FakeClock, last_tick: int = 100) -> WallSchedule:
    s = WallSchedule(DT, last_tick, now_ns=clock.now, sleep_s=clock.sleep)
    s.start()
    return s


def test_sleeps_to_absolute_deadlines_so_work_time_does_not_accumulate():
    clock = FakeClock()
    s = schedule(clock)
    origin = clock.t
    for tick in range(1, 4):
        clock.t += 300_000                   # 0.3 ms of work after each wake-up
        wake = s.wait_for(tick)
        assert clock.t == origin + tick * DT  # woke exactly at origin + k dt
        assert wake.slot == tick and wake.late_ns == 0
    # each sleep is the period minus the work: 1 - 0.3 = 0.7 ms
    assert clock.sleeps == pytest.approx([0.0007] * 3)
    assert s.period.summary()['p50'] == pytest.approx(1.0, abs=0.01)
    assert s.deadline_misses == 0


def test_a_late_wake_up_is_a_miss_and_later_ticks_keep_their_deadlines():
    clock = FakeClock()
    s = schedule(clock)
    origin = clock.t
    clock.t += 3_200_000                      # stalled 3.2 ms before waiting for tick 1
    wake = s.wait_for(1)
    assert clock.sleeps == []                 # already late: no sleep
    assert wake.slot == 3                     # ticks 1 and 2 passed: slot 3 is current
    assert wake.late_ns == 2_200_000
    assert s.deadline_misses == 1 and s.ticks_skipped == 2
    wake = s.wait_for(4)                      # the next deadline is still origin + 4 dt
    assert clock.t == origin + 4 * DT and wake.slot == 4 and wake.late_ns == 0
    assert s.deadline_misses == 1


def test_less_than_half_a_period_late_is_not_a_miss():
    clock = FakeClock()
    clock.oversleep_ns = 400_000
    s = schedule(clock)
    wake = s.wait_for(1)
    assert wake.late_ns == 400_000 and wake.slot == 1
    assert s.deadline_misses == 0
    clock.oversleep_ns = 600_000
    s.wait_for(2)
    assert s.deadline_misses == 1


def test_slot_never_passes_the_last_tick():
    clock = FakeClock()
    s = schedule(clock, last_tick=5)
    clock.t += 50 * DT
    assert s.wait_for(1).slot == 5


def test_period_of_the_first_wake_is_measured_from_start():
    clock = FakeClock()
    s = schedule(clock)
    wake = s.wait_for(1)
    assert wake.period_ms == pytest.approx(1.0)
    assert not math.isnan(wake.period_ms)
    assert s.period.fraction_within(0.5, 1.5) == 1.0


def test_spin_mode_sleeps_short_of_the_deadline_then_waits_it_out():
    clock = FakeClock()
    s = WallSchedule(DT, 100, now_ns=clock.now, sleep_s=clock.sleep, spin_ns=200_000)
    s.start()
    calls = []

    def ticking_now():                        # each busy-wait poll advances 50 us
        calls.append(clock.t)
        clock.t += 50_000 if len(clock.sleeps) else 0
        return clock.t
    s._now = ticking_now
    wake = s.wait_for(1)
    assert clock.sleeps == pytest.approx([0.0008])    # 1 ms - 0.2 ms spin
    assert wake.late_ns >= 0 and wake.slot == 1


def test_wait_before_start_and_bad_period_are_named_errors():
    with pytest.raises(ValueError, match='dt_ns'):
        WallSchedule(0, 10)
    with pytest.raises(RuntimeError, match='start'):
        WallSchedule(DT, 10).wait_for(1)


def test_the_schedule_floor_script_reports_consistent_figures():
    """bench/schedule_floor.py (the schedule alone, the MuJoCo record's floor) runs and
    its figures hang together; how late they are is the benchmark's, not asserted."""
    import json
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / 'bench' / 'schedule_floor.py'
    out = subprocess.run([sys.executable, str(script), '--duration', '0.2', '--json'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures['ticks'] == 200
    assert 0 <= figures['deadline_misses'] <= figures['ticks']
    assert (0 <= figures['late_p50_us'] <= figures['late_p99_us'] <= figures['late_p999_us']
            <= figures['late_max_us'])
    assert figures['kernel_preemption']

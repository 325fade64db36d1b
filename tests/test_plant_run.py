"""Tier 1: the wall-clock command hold of the plant/driver (rehab_plant.plant_run).

A command is as old as the sample it answers, and once the command watchdog stopped
the arm only a command answering a sample taken after the stop began releases it:
a dead controller's last commands, however late delivered, never resume its torque
(the kill -9 test under CPU hogs showed such a resume before: issue 10).
"""
from __future__ import annotations

import numpy as np

from rehab_config.schema import load_config
from rehab_plant.plant_run import PlantRun

TIMEOUT = 20      # safety.command_timeout_ticks in config/rehab.yaml


def wall_run() -> PlantRun:
    cfg = load_config(overrides={'/**': {'run': {'duration_s': 2.0, 'settle_s': 0.5}}})
    assert cfg.safety.command_timeout_ticks == TIMEOUT
    return PlantRun(cfg)


def tick(run: PlantRun, n: int = 1) -> None:
    for _ in range(n):
        run.sample()
        run.apply_held()


def applied(run: PlantRun, k: int) -> np.ndarray:
    return run.log['applied_torque_nm'][k]


def test_a_command_is_applied_until_its_sample_is_older_than_the_timeout():
    run = wall_run()
    run.hold_command(np.array([2.0, 1.0]), None, 0)      # answers sample 0, at tick 0
    tick(run, TIMEOUT + 5)
    k = np.arange(TIMEOUT + 5)
    driven = np.all(run.log['applied_torque_nm'][k] == [2.0, 1.0], axis=1)
    # ages 0..20 applied, 21 on: the plant's own stop
    assert np.array_equal(driven, k <= TIMEOUT)
    assert np.array_equal(run.log['plant_stop'][k], k > TIMEOUT)
    assert run.guard.watchdog_trips == 1


def test_a_late_command_answering_a_sample_from_before_the_stop_never_resumes_it():
    run = wall_run()
    run.hold_command(np.array([2.0, 1.0]), None, 0)
    tick(run, 30)                                         # stopped since tick 21
    run.hold_command(np.array([9.0, 9.0]), None, 15)      # delivered late: sample 15
    run.hold_command(np.array([9.0, 9.0]), None, 20)      # fresh by age (10) but older
    tick(run, 5)                                          # than the stop: refused
    assert np.all(run.log['plant_stop'][21:35])
    assert not np.any(np.all(run.log['applied_torque_nm'][21:35] == 9.0, axis=1))
    assert run.late_commands == 2
    run.hold_command(np.array([3.0, 3.0]), None, 35)      # answers a sample in the stop
    tick(run)
    assert list(applied(run, 35)) == [3.0, 3.0] and not run.log['plant_stop'][35]


def test_a_command_stamped_in_the_future_is_no_younger_than_its_arrival():
    run = wall_run()
    run.hold_command(np.array([2.0, 1.0]), None, 10_000)   # a bogus label
    tick(run, TIMEOUT + 2)
    assert run.log['plant_stop'][TIMEOUT + 1] and run.guard.watchdog_trips == 1


def test_an_older_command_never_replaces_the_held_newer_one():
    run = wall_run()
    run.hold_command(np.array([2.0, 1.0]), None, 0)
    tick(run, 5)
    run.hold_command(np.array([4.0, 4.0]), None, 4)
    run.hold_command(np.array([7.0, 7.0]), None, 3)       # reordered: older
    tick(run)
    assert list(applied(run, 5)) == [4.0, 4.0] and run.late_commands == 1


def test_a_command_without_a_stamp_counts_from_its_arrival():
    run = wall_run()
    tick(run, 10)
    run.hold_command(np.array([1.0, 1.0]), None, None)     # e.g. a ros2_control client
    tick(run, TIMEOUT + 2)
    assert list(applied(run, 10 + TIMEOUT)) == [1.0, 1.0]
    assert run.log['plant_stop'][11 + TIMEOUT]


# ------------------------------------------------------- the start-up hold
def test_a_late_first_command_is_held_as_a_brake_not_a_fault():
    # issue 16: the first command answered sample 5 and arrived at tick 96 (warm-up of
    # the first messages); that used to be a watchdog trip ("no fresh command for 91")
    run = wall_run()
    tick(run, 96)
    run.hold_command(np.array([9.0, 9.0]), None, 5)        # late: 91 ticks old
    tick(run)
    run.hold_command(np.array([2.0, 1.0]), None, 96)       # the first fresh one
    tick(run, 3)
    assert run.guard.watchdog_trips == 0 and run.guard.events == []
    assert np.all(run.log['plant_stop'][:97])              # held by the plant
    assert not np.any(np.all(run.log['applied_torque_nm'][:100] == 9.0, axis=1))
    assert list(applied(run, 97)) == [2.0, 1.0] and not run.log['plant_stop'][97]
    assert run.stats()['startup_hold_ticks'] == 97
    assert run.stats()['first_command_tick'] == 96
    assert run.guard.stopped_ticks == 0                    # the hold is not a stop


def test_a_first_command_just_inside_the_timeout_does_not_end_the_hold():
    # a first answer (sample 6) at tick 26, 20 ticks old: ending the hold on it would
    # trip the watchdog at tick 27 (21 ticks), before the controller's next, caught-up
    # answer (tick 28, 1 tick old; docs/guides/wall-clock-stalls.md)
    run = wall_run()
    tick(run, 26)
    run.hold_command(np.array([9.0, 9.0]), None, 6)
    tick(run, 2)
    assert run.log['plant_stop'][26] and run.log['plant_stop'][27]   # still the hold
    run.hold_command(np.array([2.0, 1.0]), None, 27)
    tick(run, 3)
    assert run.guard.watchdog_trips == 0 and run.guard.events == []
    assert list(applied(run, 28)) == [2.0, 1.0] and not run.log['plant_stop'][28]
    assert run.stats()['startup_hold_ticks'] == 28


def test_no_fresh_command_within_the_timeout_of_the_first_is_a_failed_start():
    run = wall_run()
    tick(run, 30)
    run.hold_command(np.array([9.0, 9.0]), None, 2)        # the first: stale
    tick(run, TIMEOUT + 5)                                  # and nothing fresh follows
    assert run.guard.watchdog_trips == 1
    (event,) = run.guard.events
    assert event['kind'] == 'command_watchdog'
    assert event['reason'] == f'no fresh command for {TIMEOUT + 1} ticks'
    assert event['t_s'] == (30 + TIMEOUT + 1) * 0.001
    run.hold_command(np.array([2.0, 1.0]), None, run.tick)   # the controller is back
    tick(run)
    assert list(applied(run, run.tick - 1)) == [2.0, 1.0]


def test_no_command_at_all_is_a_failed_start_after_the_startup_timeout():
    run = wall_run()
    limit = run.startup.startup_timeout_ticks
    assert limit < run.ticks - 10
    tick(run, limit + 1)
    assert run.guard.watchdog_trips == 0                    # the hold may last this long
    tick(run)
    assert run.guard.watchdog_trips == 1
    assert run.guard.events[0]['reason'] == f'no fresh command for {limit + 1} ticks'
    assert run.stats()['first_command_tick'] is None


# ------------------------------------------------------- the wall-clock loop
class FakeClock:
    """A monotonic clock that a sleep advances exactly, plus an optional extra delay."""

    def __init__(self):
        self.ns = 0
        self.late_ns = 0        # added once to the next sleep (a late wake-up)

    def now(self) -> int:
        return self.ns

    def sleep(self, seconds: float) -> None:
        self.ns += int(round(seconds * 1e9)) + self.late_ns
        self.late_ns = 0


def test_run_wall_publishes_every_tick_and_logs_the_ticks_a_late_wake_up_passed_over():
    from rehab_plant.wall_schedule import WallSchedule
    run = wall_run()
    clock = FakeClock()
    run.schedule = WallSchedule(run.schedule.dt_ns, run.ticks - 1, clock.now, clock.sleep)
    published = []

    def publish():                              # the node's publish_sample, minus ROS
        stamp_ns = run.next_sample()[0]
        assert stamp_ns == run.wall_origin_ns + run.tick * 1_000_000
        published.append(run.tick)
        if run.tick == 100:
            clock.late_ns = 3_500_000          # the wake-up for tick 101 is 3.5 ms late
        run.hold_command(np.array([1.0, 0.5]), None, run.tick)   # a prompt controller
    run.run_wall(publish, stopped=lambda: False)
    # ticks 101..103 passed over: integrated with the held command, not published
    assert published == [k for k in range(run.ticks) if k not in (101, 102, 103)]
    assert run.samples_skipped == 3 and run.schedule.deadline_misses == 1
    assert run.samples_published == len(published) and run.wall_origin_ns > 0
    assert run.tick == run.ticks and run.done
    assert not np.any(np.isnan(run.log['applied_torque_nm']))
    # the held command drives every tick, skipped ones too (until 1 N m lets the arm
    # fall past the plant's own limit, ~0.3 s in: its stop then takes over)
    assert np.all(run.log['applied_torque_nm'][1:300] == [1.0, 0.5])


def test_run_wall_stops_when_asked():
    from rehab_plant.wall_schedule import WallSchedule
    run = wall_run()
    clock = FakeClock()
    run.schedule = WallSchedule(run.schedule.dt_ns, run.ticks - 1, clock.now, clock.sleep)
    run.run_wall(run.sample, stopped=lambda: run.tick >= 50)
    assert run.tick == 51 and not run.done       # tick 50 applied once more at the end


# ------------------------------------------------------ the safety side
def test_the_plant_side_estop_stops_until_reset_and_reports_it():
    run = wall_run()
    assert run.stop_status() is None and run.engage_estop() and not run.engage_estop()
    assert run.stop_status().startswith('emergency stop: stopping')
    assert run.reset_estop() and not run.reset_estop() and run.stop_status() is None
    assert [e['kind'] for e in run.guard.events] == ['estop']


def test_a_second_publisher_latches_the_plant_stop_or_is_only_recorded():
    warned, stopped = wall_run(), wall_run()
    warned.second_publisher('second publisher on /x: [a, b]', stop=False)
    assert warned.stop_status() is None
    assert warned.guard.events[-1]['kind'] == 'second_publisher'
    stopped.second_publisher('second publisher on /x: [a, b]', stop=True)
    assert stopped.stop_status() == \
        'safe stop (next tick): plant: second publisher on /x: [a, b]'


def test_the_plant_watchdog_status_counts_trips():
    run = wall_run()
    assert run.watchdog_status() is None
    run.hold_command(np.array([2.0, 1.0]), None, 0)
    tick(run, TIMEOUT + 2)
    assert run.watchdog_status() == 'command watchdog tripped 1 times (own stop each time)'

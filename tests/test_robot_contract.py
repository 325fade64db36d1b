"""Tier 1: the driver contract of the robot side, once, against every shipped backend.

The robot side (rehab_robot.robot_run) owns every duty; each backend only reads and
writes.  So each test here runs on every backend: the simulated plant, the MuJoCo arm,
and the guide's 40-line serial example (examples/serial_backend.py) against a made-up
serial device on a pty (tests/serial_device.py).  The CANopen drives run the same
suite in tests/test_canopen.py's emulated bus when that backend is installed.

A command is as old as the sample it answers, and once the command watchdog stopped
the arm only a command answering a sample taken after the stop began releases it: a
dead controller's last commands, however late delivered, never resume its torque.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from graphutil import ROOT
from rehab_config.errors import ConfigError
from rehab_config.schema import load_config
from rehab_hardware.interface import HardwareFault, HardwareInterface, Reading, load_backend
from rehab_plant.dynamics import TwoLinkArm
from rehab_robot.robot_run import RobotRun
from rehab_robot.wall_schedule import WallSchedule
from serial_device import FakeSerialArm

TIMEOUT = 20      # safety.command_timeout_ticks in config/rehab.yaml
DT_NS = 1_000_000
BACKENDS = ['sim', 'mujoco', 'serial_example']


def serial_example(cfg, monkeypatch, opened):
    sys.path.insert(0, str(ROOT / 'examples'))
    try:
        from serial_backend import SerialArm
    finally:
        sys.path.pop(0)
    device = FakeSerialArm(cfg)
    monkeypatch.setenv('ARM_PORT', device.port)
    backend = SerialArm()
    opened.append((backend, device))
    return backend


@pytest.fixture(params=BACKENDS)
def robot(request, monkeypatch):
    """robot(clock='wall', plant=..., safety=...) -> a RobotRun on this backend."""
    opened = []

    def make(clock='wall', duration_s=2.0, plant=None, safety=None):
        tree = {'/**': {'run': {'duration_s': duration_s, 'settle_s': duration_s / 4},
                        'safety': safety or {}}}
        if plant:
            tree['plant'] = plant
        cfg = load_config(overrides=tree)
        assert cfg.safety.command_timeout_ticks == TIMEOUT
        if request.param == 'serial_example':
            if clock == 'sim':
                pytest.skip('a serial device does not wait: no lockstep (tested below)')
            backend = serial_example(cfg, monkeypatch, opened)
        else:
            backend = load_backend(request.param)
        return RobotRun(cfg, clock, backend)
    make.backend = request.param
    yield make
    for backend, device in opened:
        if hasattr(backend, 'device'):      # configured: the backend's end first
            backend.device.close()
        device.close()


def tick(run: RobotRun, n: int = 1) -> None:
    for _ in range(n):
        run.sample()
        run.apply_held()


def applied(run: RobotRun, k: int) -> np.ndarray:
    return run.log['applied_torque_nm'][k]


# ------------------------------------------------------------ the watchdog
def test_a_command_is_applied_until_its_sample_is_older_than_the_timeout(robot):
    run = robot()
    run.hold_command(np.array([2.0, 1.0]), None, 0)      # answers sample 0, at tick 0
    tick(run, TIMEOUT + 5)
    k = np.arange(TIMEOUT + 5)
    driven = np.all(run.log['applied_torque_nm'][k] == [2.0, 1.0], axis=1)
    # ages 0..20 applied, 21 on: the robot's own stop
    assert np.array_equal(driven, k <= TIMEOUT)
    assert np.array_equal(run.log['plant_stop'][k], k > TIMEOUT)
    assert run.guard.watchdog_trips == 1
    assert run.watchdog_status() == 'command watchdog tripped 1 times (own stop each time)'


def test_a_late_command_answering_a_sample_from_before_the_stop_never_resumes_it(robot):
    run = robot()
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


def test_an_outage_hold_is_ended_only_by_a_resume_at_rest(robot):
    """A node died (bringup's ``/plant/hold``): the watchdog stop that the silence
    caused is held whatever fresh commands come, until a resume, refused while the
    arm moves; the outage reports where the stop began and the ticks held."""
    run = robot()
    run.hold_command(np.array([2.0, 1.0]), None, 0)
    tick(run, 30)                                         # the watchdog stop since 21
    assert run.hold_outage('controller died') and not run.hold_outage('again')
    for k in range(30, 60):                               # the new controller: fresh
        run.hold_command(np.array([9.0, 9.0]), None, k)
        tick(run)
    assert np.all(run.log['plant_stop'][21:60])
    assert not np.any(np.all(run.log['applied_torque_nm'][21:60] == 9.0, axis=1))
    assert 'held after an outage' in run.stop_status()
    run._sensed = (run._sensed[0], np.array([0.5, 0.0]))   # the arm still moving
    released, message = run.resume()
    assert not released and 'not at rest' in message and run.guard.outage
    run._sensed = (run._sensed[0], np.zeros(2))
    assert run.resume() == (True, 'resumed after: controller died')
    run.hold_command(np.array([3.0, 3.0]), None, 60)      # answers a sample after it
    tick(run)
    assert list(applied(run, 60)) == [3.0, 3.0] and not run.log['plant_stop'][60]
    [outage] = run.stats()['outages']
    assert (outage['tick_start'], outage['tick_hold'], outage['tick_end']) == (21, 30, 60)
    assert outage['ticks_held'] == 39 and outage['max_move_rad'] >= 0.0
    assert [e['kind'] for e in run.guard.events][-2:] == ['outage_hold', 'outage_resume']


def test_an_outages_move_counts_from_where_its_stop_began_through_a_second_trip(robot):
    """In the hold the new controller commands, then falls silent again: the watchdog
    trips a second time and re-anchors its own stop, but the outage's move still counts
    from where the outage's stop began (the graph's console-resume test saw 14.0 mrad
    reported against 12.1 mrad moved)."""
    run = robot()
    run.hold_command(np.array([0.0, 0.0]), None, 0)
    tick(run, 30)                                         # the watchdog stop since 21
    assert run.hold_outage('controller died')
    anchor = np.array(run.stats()['outages'][0]['anchor_rad'])

    def tick_at(offset_rad: float) -> None:               # the arm displaced by hand
        run.sample()
        run._sensed = (anchor + [offset_rad, 0.0], run._sensed[1])
        run.apply_held()
    for k in range(30, 40):                               # the new controller, then silence
        run.hold_command(np.array([0.0, 0.0]), None, k)
        tick_at(0.0)
    for k in range(40, 100):
        tick_at(0.010 if k < 80 else 0.012)
    assert run.guard.watchdog_trips == 2                  # the second trip, at tick 60
    [outage] = run.stats()['outages']
    assert outage['max_move_rad'] == pytest.approx(0.012, abs=1e-12)


def test_a_command_stamped_in_the_future_is_no_younger_than_its_arrival(robot):
    run = robot()
    run.hold_command(np.array([2.0, 1.0]), None, 10_000)   # a bogus label
    tick(run, TIMEOUT + 2)
    assert run.log['plant_stop'][TIMEOUT + 1] and run.guard.watchdog_trips == 1


def test_an_older_command_never_replaces_the_held_newer_one(robot):
    run = robot()
    run.hold_command(np.array([2.0, 1.0]), None, 0)
    tick(run, 5)
    run.hold_command(np.array([4.0, 4.0]), None, 4)
    run.hold_command(np.array([7.0, 7.0]), None, 3)       # reordered: older
    tick(run)
    assert list(applied(run, 5)) == [4.0, 4.0] and run.late_commands == 1


def test_a_command_without_a_stamp_counts_from_its_arrival(robot):
    run = robot()
    tick(run, 10)
    run.hold_command(np.array([1.0, 1.0]), None, None)     # e.g. a ros2_control client
    tick(run, TIMEOUT + 2)
    assert list(applied(run, 10 + TIMEOUT)) == [1.0, 1.0]
    assert run.log['plant_stop'][11 + TIMEOUT]


# ------------------------------------------------------- the start-up hold
def test_a_late_first_command_is_held_as_a_brake_not_a_fault(robot):
    # the first command answered sample 5 and arrived at tick 96 (the warm-up of a new
    # graph's first messages): a hold, not a watchdog trip
    run = robot()
    tick(run, 96)
    run.hold_command(np.array([9.0, 9.0]), None, 5)        # late: 91 ticks old
    tick(run)
    run.hold_command(np.array([2.0, 1.0]), None, 96)       # the first fresh one
    tick(run, 3)
    assert run.guard.watchdog_trips == 0 and run.guard.events == []
    assert np.all(run.log['plant_stop'][:97])              # held by the robot
    assert not np.any(np.all(run.log['applied_torque_nm'][:100] == 9.0, axis=1))
    assert list(applied(run, 97)) == [2.0, 1.0] and not run.log['plant_stop'][97]
    assert run.stats()['startup_hold_ticks'] == 97
    assert run.stats()['first_command_tick'] == 96
    assert run.guard.stopped_ticks == 0                    # the hold is not a stop


def test_a_first_command_just_inside_the_timeout_does_not_end_the_hold(robot):
    # the first answer (sample 6) came at tick 26, 20 ticks old; ending the hold on it
    # would trip the watchdog at tick 27, before the next, caught-up answer
    run = robot()
    tick(run, 26)
    run.hold_command(np.array([9.0, 9.0]), None, 6)
    tick(run, 2)
    assert run.log['plant_stop'][26] and run.log['plant_stop'][27]   # still the hold
    run.hold_command(np.array([2.0, 1.0]), None, 27)
    tick(run, 3)
    assert run.guard.watchdog_trips == 0 and run.guard.events == []
    assert list(applied(run, 28)) == [2.0, 1.0] and not run.log['plant_stop'][28]
    assert run.stats()['startup_hold_ticks'] == 28


def test_no_fresh_command_within_the_timeout_of_the_first_is_a_failed_start(robot):
    run = robot()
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


def test_no_command_at_all_is_a_failed_start_after_the_startup_timeout(robot):
    run = robot(safety={'startup_timeout_ticks': 200})
    limit = run.startup.startup_timeout_ticks
    tick(run, limit + 1)
    assert run.guard.watchdog_trips == 0                    # the hold may last this long
    tick(run)
    assert run.guard.watchdog_trips == 1
    assert run.guard.events[0]['reason'] == f'no fresh command for {limit + 1} ticks'
    assert run.stats()['first_command_tick'] is None


def test_before_the_first_command_the_robot_holds_the_arm_against_gravity(robot):
    run = robot(plant={'initial_position_rad': [0.3, 0.2]})
    tick(run, 300)
    q = run.log['position_rad'][:300]
    assert np.all(run.log['plant_stop'][:300])
    assert np.max(np.abs(q - [0.3, 0.2])) < 0.05            # held, not fallen


# ------------------------------------------------------------- the lockstep
def test_lockstep_applies_only_the_answer_to_the_awaited_sample_and_clamps(robot):
    run = robot('sim')
    stamp, _ = run.next_sample()
    assert not run.take_command(np.array([1.0, 1.0]), stamp + DT_NS, 0)   # another stamp
    assert run.stale_commands == 1 and run.tick == 0
    assert run.take_command(np.array([80.0, -70.0]), stamp, 0)            # the answer
    assert run.tick == 1
    assert run.guard.clamped_commands == 1
    assert run.log['applied_torque_nm'][0].tolist() == [50.0, -50.0]


def test_a_backend_that_cannot_wait_is_refused_in_lockstep():
    class Hardware(HardwareInterface):
        def read(self, t_s):
            return Reading(np.zeros(2))

        def write(self, torque_nm):
            pass
    with pytest.raises(ConfigError, match='cannot run in lockstep'):
        RobotRun(load_config(), 'sim', Hardware())


# --------------------------------------------------------- the wall-clock loop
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


def test_run_wall_publishes_every_tick_and_logs_the_ticks_a_late_wake_up_passed_over(robot):
    run = robot(duration_s=0.5)
    clock = FakeClock()
    run.schedule = WallSchedule(run.schedule.dt_ns, run.ticks - 1, clock.now, clock.sleep)
    published = []
    hold = TwoLinkArm(load_config().robot).gravity(np.zeros(2))

    def publish():                              # the node's publish_sample, minus ROS
        stamp_ns = run.next_sample()[0]
        assert stamp_ns == run.wall_origin_ns + run.tick * DT_NS
        published.append(run.tick)
        if run.tick == 100:
            clock.late_ns = 3_500_000          # the wake-up for tick 101 is 3.5 ms late
        run.hold_command(hold, None, run.tick)   # a prompt controller
    run.run_wall(publish, stopped=lambda: False)
    # ticks 101..103 passed over: written with the held command, not published
    assert published == [k for k in range(run.ticks) if k not in (101, 102, 103)]
    assert run.samples_skipped == 3 and run.schedule.deadline_misses == 1
    assert run.samples_published == len(published) and run.wall_origin_ns > 0
    assert run.tick == run.ticks and run.done
    # until the patient's force pushes the arm past the own limit (~0.4 s in)
    assert np.all(run.log['applied_torque_nm'][1:300] == hold)


def test_run_wall_stops_when_asked(robot):
    run = robot()
    clock = FakeClock()
    run.schedule = WallSchedule(run.schedule.dt_ns, run.ticks - 1, clock.now, clock.sleep)
    run.run_wall(run.sample, stopped=lambda: run.tick >= 50)
    assert run.tick == 51 and not run.done       # tick 50 applied once more at the end


# ------------------------------------------------------ e-stop, limits, faults
def test_the_estop_replaces_the_command_by_the_own_stop_until_reset(robot):
    run = robot()
    assert run.stop_status() is None and run.engage_estop() and not run.engage_estop()
    run.hold_command(np.array([30.0, 10.0]), None, 0)
    tick(run, 3)
    assert run.guard.stopping and run.guard.estop_ticks == 3
    assert not np.any(np.all(run.log['applied_torque_nm'][:3] == [30.0, 10.0], axis=1))
    assert run.stop_status().startswith('emergency stop: stopping')
    assert run.reset_estop() and not run.reset_estop() and run.stop_status() is None
    tick(run)
    assert list(applied(run, 3)) == [30.0, 10.0]
    assert [e['kind'] for e in run.guard.events] == ['estop']


def test_a_second_publisher_latches_the_robot_stop_or_is_only_recorded(robot):
    warned, stopped = robot(), robot()
    warned.second_publisher('second publisher on /x: [a, b]', stop=False)
    assert warned.stop_status() is None
    assert warned.guard.events[-1]['kind'] == 'second_publisher'
    stopped.second_publisher('second publisher on /x: [a, b]', stop=True)
    assert stopped.stop_status() == \
        'safe stop (next tick): plant: second publisher on /x: [a, b]'


@pytest.mark.parametrize('q0, inside', [([-0.45, 0.0], True), ([-0.55, 0.0], False),
                                        ([1.15, 0.0], True), ([1.25, 0.0], False)])
def test_the_own_position_range_is_a_lower_and_an_upper_limit(robot, q0, inside):
    run = robot(plant={'initial_position_rad': q0},
                safety={'plant_position_lower_rad': [-0.5, -1.2]})
    run.hold_command(np.zeros(2), None, 0)
    tick(run)
    reason = run.guard.limit_stop_reason
    assert (reason is None) == inside, reason
    if not inside:
        assert reason.startswith(f'plant: joint1 position {q0[0]:.3f} rad beyond [-0.5, 1.2]')
        tick(run)
        assert run.guard.stopping                        # latched
        assert [e['kind'] for e in run.stats()['safety_events']] == ['plant_limit_stop']


def test_the_own_velocity_limit_latches_a_stop(robot):
    run = robot(plant={'initial_velocity_radps': [0.0, 26.0]})
    run.hold_command(np.zeros(2), None, 0)
    tick(run, 2)     # a backend without a velocity sensor sees it one tick later
    assert 'joint2 velocity' in run.guard.limit_stop_reason


def test_the_stop_compensates_gravity_never_with_zeros(robot):
    run = robot()
    nominal = TwoLinkArm(load_config().robot).gravity
    q = np.array([0.4, -0.3])
    g = run.guard.stop._gravity(q)
    assert np.all(np.abs(g) > 0.1)
    assert g == pytest.approx(nominal(q), rel=0.05)    # MuJoCo's true arm: within 5 %


class FaultyHardware(HardwareInterface):
    lockstep_capable = True
    name = 'faulty'

    def __init__(self):
        self.stops = []

    def on_configure(self, cfg):
        self.inner = load_backend('sim')
        self.inner.on_configure(cfg)
        self.gravity = self.inner.gravity
        self.reads = 0

    def read(self, t_s):
        self.reads += 1
        reading = self.inner.read(t_s)
        if self.reads == 5:      # the drive answers, with its fault bit set
            raise HardwareFault('drive 2: overcurrent')
        return reading

    def write(self, torque_nm):
        self.inner.write(torque_nm)

    def stop_engaged(self, reason):
        self.stops.append(reason)


def test_a_hardware_fault_is_a_latched_named_stop_and_the_hardware_is_told():
    hardware = FaultyHardware()
    run = RobotRun(load_config(), 'wall', hardware)
    run.hold_command(np.array([1.0, 1.0]), None, 0)
    tick(run, 8)
    assert run.guard.limit_stop_reason == 'faulty: drive 2: overcurrent'
    assert run.stats()['hardware_faults'] == 1
    assert [e['kind'] for e in run.guard.events] == ['hardware_fault']
    assert np.all(run.log['plant_stop'][4:8]) and not np.any(run.log['plant_stop'][:4])
    assert hardware.stops == ['faulty: drive 2: overcurrent']      # told once


def test_a_backend_is_named_by_a_shipped_name_or_a_class_path():
    assert type(load_backend('sim')).__name__ == 'SimulatedArm'
    assert type(load_backend('rehab_mujoco.backend:MujocoArm')).__name__ == 'MujocoArm'
    with pytest.raises(ValueError, match="backend 'nope'"):
        load_backend('nope')
    with pytest.raises(ValueError, match='cannot load'):
        load_backend('no_such_module:Arm')

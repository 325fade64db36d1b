"""The canopen backend against the emulated CiA 402 drives (rehab_canopen).

Each test starts its own emulator process on its own multicast group and UDP port, so
parallel runs do not hear each other, and ends it.  No timing is asserted (a loaded
2-core machine): the waits are generous, and rates belong to bench/benchmark_canopen.py.
"""
from __future__ import annotations

import functools
import inspect
import itertools
import os
import re
import select
import signal
import subprocess
import sys

import can
import canopen
import numpy as np
import pytest
from canopen.objectdictionary import export_od

from rehab_canopen.backend import CanopenArm
from rehab_canopen.emulator import DriveEmulator
from rehab_canopen.od import (
    CW,
    RPDO1,
    RPDO1_STRUCT,
    SYNC_ID,
    JointUnits,
    drive_object_dictionary,
    state_of,
)
from rehab_config.errors import ConfigError
from rehab_config.schema import (
    DEFAULT_CONFIG_FILES,
    build_config,
    dump_tree,
    load_config,
    load_tree,
    merge_trees,
)
from rehab_hardware.interface import HardwareFault
from rehab_plant.actuation import ActuationDelay
from rehab_plant.backend import SimulatedArm
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import SimulatedPlant, apply
from rehab_robot.robot_run import RobotRun

_BUSES = itertools.count()
READY_TIMEOUT_S = 90.0          # an emulator's start on a loaded machine


def bus_address() -> tuple[str, int]:
    """A multicast group and UDP port of this process alone (by pid and a counter)."""
    n = next(_BUSES)
    port = 40000 + (os.getpid() % 2000) * 10 + n % 10
    return f'239.74.{170 + n // 250 % 50}.{1 + n % 250}', port


def config(channel: str, port: int, **canopen_changes):
    safety = canopen_changes.pop('safety', {})
    return load_config(overrides={'plant': {'canopen': {'channel': channel, 'port': port,
                                                        **canopen_changes}},
                                  '/**': {'safety': safety}})


class Emulators:
    """Starts emulator processes and ends every one it started."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, channel: str, port: int, *inject: str, config=None) -> subprocess.Popen:
        cmd = [sys.executable, '-m', 'rehab_canopen.emulator', '--channel', channel,
               '--port', str(port), *(f'--inject={i}' for i in inject),
               *(['--config', str(config)] if config else [])]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT_S)
        line = proc.stdout.readline() if ready else ''
        assert line.startswith('canopen emulator ready'), (line, proc.poll())
        return proc

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


@pytest.fixture
def emulators():
    started = Emulators()
    yield started
    started.stop_all()


@pytest.fixture
def arms():
    """CanopenArm instances that are deactivated (bus closed) at the end."""
    made: list[CanopenArm] = []

    def make(lockstep: bool = True) -> CanopenArm:
        arm = CanopenArm()
        arm.lockstep = lockstep
        made.append(arm)
        return arm
    yield make
    for arm in made:
        if getattr(arm, 'bus', None) is not None:
            arm.on_deactivate()


def started_arm(emulators, arms, *inject, **canopen_changes):
    channel, port = bus_address()
    cfg = config(channel, port, **canopen_changes)
    emulators.start(channel, port, *inject)
    arm = arms()
    arm.on_configure(cfg)
    arm.on_activate()
    return arm, cfg


def hold_torque(cfg):
    """Gravity compensation plus a PD pull to (0.1, 0.1) rad: keeps the arm near there."""
    gravity = TwoLinkArm(cfg.robot).gravity

    def torque(reading):
        q, v = reading.position_rad, reading.velocity_radps
        return gravity(q) + 20.0 * (0.1 - q) - 2.0 * v
    return torque


# ----------------------------------------------------------------- in process
def test_units_per_mille_of_rated_torque_and_counts_at_the_motor():
    u = JointUnits([0.2, 0.5], [100.0, 50.0], [4096, 1000])
    assert u.torque_to_mille([1.0, -2.5]) == [50, -100]       # 1 N m / (0.2 * 100 / 1000)
    assert np.allclose(u.quantised_torque([1.011, 0.0]), [1.02, 0.0])
    assert u.position_to_counts([2 * np.pi, -np.pi]) == [409600, -25000]
    with pytest.raises(ValueError, match='0x6071'):
        u.torque_to_mille([1e4, 0.0])                          # beyond an i16 per mille


def virtual_drives():
    """The emulated drives on python-can's in-process virtual bus, and a master's end."""
    channel = f'test-canopen-{os.getpid()}-{next(_BUSES)}'
    emulator = DriveEmulator(load_config(), bus=can.Bus(interface='virtual', channel=channel))
    return emulator, can.Bus(interface='virtual', channel=channel)


def test_an_emulated_drive_refuses_torque_before_operation_enabled():
    emulator, master = virtual_drives()
    try:
        drive = emulator.drives[0]
        drive.node.nmt.state = 'OPERATIONAL'
        drive.mode = 10
        q, v = np.zeros(2), np.zeros(2)
        drive.target_mille = 500
        torques = []
        for word, state in ((CW['shutdown'], 'READY TO SWITCH ON'),
                            (CW['switch_on'], 'SWITCHED ON'),
                            (CW['enable_operation'], 'OPERATION ENABLED')):
            torques.append(drive.torque_nm(emulator.units, q, v))
            drive.controlword(word)
            assert drive.state == state
            assert state_of(drive.statusword) == state
        assert torques == [0.0, 0.0, 0.0]                 # no torque on the way up
        assert drive.torque_nm(emulator.units, q, v) == pytest.approx(500 * 0.02)
        drive.mode = 4                                   # not cyclic synchronous torque
        assert drive.torque_nm(emulator.units, q, v) == 0.0
    finally:
        emulator.close()
        master.shutdown()


def test_an_emulated_drive_ignores_rpdos_before_nmt_start():
    emulator, master = virtual_drives()
    try:
        drive = emulator.drives[0]
        for word in (CW['shutdown'], CW['switch_on'], CW['enable_operation']):
            drive.on_rpdo(RPDO1_STRUCT.pack(word, 100))
        assert drive.state == 'SWITCH ON DISABLED'          # pre-operational: no PDOs
        assert drive.target_mille == 0
        master.send(can.Message(arbitration_id=SYNC_ID, data=b'', is_extended_id=False))
        emulator.handle(emulator.bus.recv(1.0))
        assert emulator.syncs == 0                          # and no SYNC
        assert RPDO1.cob_id(drive.id) in emulator.by_rpdo
    finally:
        emulator.close()
        master.shutdown()


def operational_drives():
    """The emulated drives on a virtual bus, NMT operational, enabled in mode 10."""
    emulator, master = virtual_drives()
    for drive in emulator.drives:
        drive.node.nmt.state = 'OPERATIONAL'
        drive.mode = 10
        for word in (CW['shutdown'], CW['switch_on'], CW['enable_operation']):
            drive.controlword(word)
    return emulator, master


def test_the_drives_sync_monitor_faults_on_a_late_sync_on_the_wall_clock():
    emulator, master = operational_drives()
    try:
        drive = emulator.drives[1]
        drive.node.sdo[0x1006].raw = 1000           # the backend's 1 ms cycle period [us]
        emulator.on_sync()
        emulator.last_sync_s -= 0.5                 # the next SYNC comes 0.5 s later
        emulator.on_sync()
        assert drive.state == 'FAULT' and drive.error_code == 0x8700
        assert emulator.drives[0].state == 'OPERATION ENABLED'   # no period: no monitor
    finally:
        emulator.close()
        master.shutdown()


def test_a_fault_injected_over_sdo_acts_at_the_next_sync():
    emulator, master = operational_drives()
    try:
        drive = emulator.drives[0]
        drive.node.sdo[0x2000].raw = 1              # drive_fault (od.INJECTIONS)
        assert drive.state == 'OPERATION ENABLED'
        emulator.on_sync()
        assert drive.state == 'FAULT' and drive.error_code == 0x2310
        emcy = [m for m in iter(lambda: master.recv(0.0), None)
                if m.arbitration_id == 0x80 + drive.id]
        assert [bytes(m.data[:2]) for m in emcy] == [b'\x10\x23']   # EMCY 0x2310
    finally:
        emulator.close()
        master.shutdown()


def test_a_too_short_period_is_refused_at_configure_on_the_wall_clock():
    cfg = config(*bus_address(), min_period_s=0.002)      # loop.rate_hz is 1000
    arm = CanopenArm()
    with pytest.raises(ConfigError, match=r'plant\.canopen\.min_period_s: .* keep a control '
                                          r'period of 2 ms .* asks for 1 ms'):
        arm.on_configure(cfg)
    assert getattr(arm, 'bus', None) is None                # refused before the bus opened


def test_no_drive_on_the_bus_is_a_named_fault(arms):
    # lockstep ignores min_period_s (time is the SYNC count), so this reaches the bus
    cfg = config(*bus_address(), min_period_s=0.002, sdo_wait_s=0.3)
    arm = arms(lockstep=True)
    with pytest.raises(HardwareFault, match=r'drive 1 \(node 1, joint1\): no answer to SDO '
                                            r'upload 0x1000'):
        arm.on_configure(cfg)


# ------------------------------------------------------ against the emulator
def test_start_up_reaches_operation_enabled_in_torque_mode(emulators, arms):
    arm, _ = started_arm(emulators, arms)
    assert [state_of(s) for s in arm.status] == ['OPERATION ENABLED'] * 2
    reading = arm.read(0.0)
    assert reading.position_rad.tolist() == [0.0, 0.0]     # the config's initial state
    arm.write(np.zeros(2))
    report = arm.report()['canopen']
    assert report['faults'] == [] and report['syncs'] == 1


def test_start_up_with_the_drives_object_dictionary_from_an_eds_file(emulators, arms,
                                                                      tmp_path):
    eds = tmp_path / 'drive.eds'
    export_od(drive_object_dictionary(1), str(eds), doc_type='eds')
    channel, port = bus_address()
    tree = merge_trees(load_tree(DEFAULT_CONFIG_FILES), {'plant': {'canopen': {
        'channel': channel, 'port': port, 'eds_file': str(eds)}}})
    emulators.start(channel, port, config=dump_tree(tree, tmp_path / 'params.yaml'))
    arm = arms()
    arm.on_configure(build_config(tree))
    arm.on_activate()
    assert [state_of(s) for s in arm.status] == ['OPERATION ENABLED'] * 2
    assert arm.nodes[1].object_dictionary[0x6071].name == 'Target torque'   # from the file
    arm.read(0.0)
    arm.write(np.zeros(2))
    assert arm.report()['canopen']['faults'] == []


def test_a_lockstep_run_follows_the_simulated_plant_within_the_quantisation(emulators, arms):
    arm, cfg = started_arm(emulators, arms, reply_wait_s=10.0)
    torque_of = hold_torque(cfg)
    plant, delay = SimulatedPlant.from_config(cfg), ActuationDelay.from_config(cfg)
    units = arm.units
    q_err, v_err, ticks = [], [], 300
    for k in range(ticks):
        r = arm.read(k * cfg.dt_s)
        plant.sample()
        q_err.append(np.abs(r.position_rad - plant.position_rad))
        v_err.append(np.abs(r.velocity_radps - plant.velocity_radps))
        tau = torque_of(r)
        arm.write(tau)
        apply(plant, delay, units.quantised_torque(tau))   # what the drives apply
    assert arm.report()['canopen']['tpdo_missing_ticks'] == [0, 0]
    assert plant.position_rad[0] > 0.01                     # it moved towards 0.1 rad
    # position: half an encoder count; velocity: half a count per second
    assert np.max(q_err) <= 0.5 * units.rad_per_count.max() * (1 + 1e-9)
    assert np.max(v_err) <= 0.5 * units.rad_per_count.max() * (1 + 1e-9)


def run_until_fault(arm, cfg, ticks: int = 400) -> HardwareFault:
    torque_of = hold_torque(cfg)
    for k in range(ticks):
        try:
            r = arm.read(k * cfg.dt_s)
            arm.write(torque_of(r))
        except HardwareFault as err:
            return err
    raise AssertionError(f'no HardwareFault in {ticks} ticks: {arm.report()}')


@pytest.mark.parametrize('inject, named', [
    ('drive_fault:2:40', r'drive 2 \(node 2, joint2\): EMCY 0x2310 \(continuous over-current\)'),
    ('late_sync:1:40', r'drive 1 \(node 1, joint1\): EMCY 0x8700 \(sync controller: SYNC '
                       r'late\)'),
    ('lost_tpdo:2:40', r'drive 2 \(node 2, joint2\): lost TPDO1, none for 5 ticks'),
    ('bus_off:1:40', r'bus-off \(CAN error frame\)'),
])
def test_each_injected_fault_is_a_named_hardware_fault(emulators, arms, inject, named):
    arm, cfg = started_arm(emulators, arms, inject, reply_wait_s=0.5, lost_tpdo_ticks=5)
    err = run_until_fault(arm, cfg)
    # the first reason raised is the injected one (others, such as the fault bit of the
    # same drive, may come with it or after)
    assert re.match(named, str(err)), str(err)
    assert arm.report()['canopen']['faults'], 'the fault is in the report too'


def test_a_drive_fault_also_sets_the_statusword_fault_bit(emulators, arms):
    arm, cfg = started_arm(emulators, arms, 'drive_fault:1:10')
    run_until_fault(arm, cfg)
    for k in range(5):                      # the TPDO2 may come a moment after the EMCY
        try:
            arm.read(k * cfg.dt_s)
            arm.write(np.zeros(2))
        except HardwareFault:
            pass
    faults = arm.report()['canopen']['faults']
    assert any('fault bit in the statusword' in f and 'drive 1' in f for f in faults), faults
    assert state_of(arm.status[0]) == 'FAULT'


def test_a_drive_that_leaves_operation_enabled_is_a_named_fault(emulators, arms):
    arm, cfg = started_arm(emulators, arms)
    run_ok = hold_torque(cfg)
    for k in range(10):
        r = arm.read(k * cfg.dt_s)
        arm.write(run_ok(r))
    # a second master on the bus shuts drive 2 down (CiA 402 transition 8)
    other = canopen.Network(can.Bus(interface='udp_multicast', channel=cfg.plant.canopen.channel,
                                    port=cfg.plant.canopen.port, fd=False))
    other.notifier = can.Notifier(other.bus, other.listeners, 0.05)
    try:
        node = other.add_node(2, canopen.ObjectDictionary())
        node.sdo.RESPONSE_TIMEOUT = 10.0
        node.sdo.download(0x6040, 0, RPDO1_STRUCT.pack(CW['shutdown'], 0)[:2])
    finally:
        other.disconnect()
    err = run_until_fault(arm, cfg)
    assert 'drive 2 (node 2, joint2): left OPERATION ENABLED, now READY TO SWITCH ON' \
        in str(err)


def test_stop_engaged_commands_the_quick_stop_and_stop_released_enables_again(emulators,
                                                                               arms):
    arm, cfg = started_arm(emulators, arms)
    torque_of = hold_torque(cfg)
    ticks = itertools.count()
    for _ in range(30):
        r = arm.read(next(ticks) * cfg.dt_s)
        arm.write(torque_of(r))
    arm.stop_engaged('emergency stop')
    push = np.array([3.0, 1.0])             # ignored by a drive in quick stop
    for _ in range(400):
        r = arm.read(next(ticks) * cfg.dt_s)
        arm.write(push)
    assert [state_of(s) for s in arm.status] == ['QUICK STOP ACTIVE'] * 2
    assert np.max(np.abs(r.velocity_radps)) < 0.05          # the drives hold the arm
    assert arm.report()['canopen']['quick_stops'] == ['emergency stop']
    arm.stop_released()
    for _ in range(10):
        r = arm.read(next(ticks) * cfg.dt_s)
        arm.write(torque_of(r))
    assert [state_of(s) for s in arm.status] == ['OPERATION ENABLED'] * 2
    assert arm.report()['canopen']['faults'] == []


def test_the_emulator_ends_cleanly_on_sigint_and_sigterm(emulators):
    for sig in (signal.SIGINT, signal.SIGTERM):
        proc = emulators.start(*bus_address())
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()


class WaitingArm(CanopenArm):
    """The contract suite ticks the robot side by hand, on either clock: the emulated
    drives' time is the SYNC count, so this backend always waits for their answers (as
    in lockstep), whatever clock the robot side tells it."""

    @property
    def lockstep(self) -> bool:
        return True

    @lockstep.setter
    def lockstep(self, _clock_is_sim: bool) -> None:
        pass


class RecordingArm(SimulatedArm):
    def __init__(self):
        self.calls = []

    def stop_engaged(self, reason):
        self.calls.append(('engaged', reason))

    def stop_released(self):
        self.calls.append(('released',))


@pytest.mark.parametrize('clock', ['sim', 'wall'])
def test_the_robot_side_tells_a_backend_its_clock_before_configure(clock):
    backend = RecordingArm()
    RobotRun(load_config(), clock, backend)
    assert backend.lockstep is (clock == 'sim')


def test_the_robot_side_releases_the_hardware_stop_when_its_own_ends():
    backend = RecordingArm()
    run = RobotRun(load_config(), 'wall', backend)
    run.hold_command(np.zeros(2), None, 0)
    run.engage_estop()
    for _ in range(3):
        run.sample()
        run.apply_held()
    run.reset_estop()
    run.hold_command(np.zeros(2), None, run.tick)
    run.sample()
    run.apply_held()
    assert backend.calls == [('engaged', 'robot stop'), ('released',)]


# ------------------------------------------- the robot side's contract suite
# tests/test_robot_contract.py, every test that takes its ``robot`` fixture, run here on
# the canopen backend against emulated drives (the ``robot`` fixture below wins: pytest
# resolves a fixture from the module a test is collected in).
import test_robot_contract as contract  # noqa: E402


@pytest.fixture
def robot(emulators, tmp_path):
    """robot(clock='wall', plant=..., safety=...) -> a RobotRun on the canopen backend."""
    made: list[CanopenArm] = []

    def make(clock='wall', duration_s=2.0, plant=None, safety=None):
        channel, port = bus_address()
        tree = merge_trees(load_tree(DEFAULT_CONFIG_FILES), {
            '/**': {'run': {'duration_s': duration_s, 'settle_s': duration_s / 4},
                    'safety': safety or {}},
            'plant': {**(plant or {}), 'canopen': {'channel': channel, 'port': port,
                                                   'reply_wait_s': 10.0}}})
        cfg = build_config(tree)
        emulators.start(channel, port, config=dump_tree(tree, tmp_path / f'{port}.yaml'))
        backend = WaitingArm()
        made.append(backend)
        run = RobotRun(cfg, clock, backend)
        backend.on_activate()
        return run
    make.backend = 'canopen'
    yield make
    for backend in made:
        backend.on_deactivate()


def _on_canopen(test):
    """The contract test, marked slow here (an emulator process each: ~5 s on a loaded
    machine), the original untouched."""
    @functools.wraps(test)
    def run(*args, **kwargs):
        return test(*args, **kwargs)
    return pytest.mark.slow(run)


for _name, _test in vars(contract).copy().items():
    if _name.startswith('test_') and 'robot' in inspect.signature(_test).parameters:
        globals()[f'{_name}__on_canopen'] = _on_canopen(_test)


# ------------------------------------- faults through the robot side, end to end
# Each injected fault and the e-stop, with the robot side over the canopen backend in
# lockstep (the emulated drives follow the SYNC): the robot side names the fault as a
# safety event, tells the drives (quick stop), and the arm comes to rest (the drive's
# quick stop, or for a faulted drive its holding brake).
FAULTS = [('drive_fault:2:200', r'EMCY 0x2310'), ('late_sync:1:200', r'EMCY 0x8700'),
          ('lost_tpdo:2:200', r'lost TPDO1'), ('bus_off:1:200', r'bus-off')]


def robot_on_emulated_drives(emulators, tmp_path, *inject):
    channel, port = bus_address()
    tree = merge_trees(load_tree(DEFAULT_CONFIG_FILES), {
        '/**': {'run': {'duration_s': 2.0, 'settle_s': 0.5}},
        'plant': {'canopen': {'channel': channel, 'port': port, 'reply_wait_s': 2.0,
                              'lost_tpdo_ticks': 5}}})
    cfg = build_config(tree)
    emulators.start(channel, port, *inject, config=dump_tree(tree, tmp_path / 'c.yaml'))
    backend = CanopenArm()
    run = RobotRun(cfg, 'sim', backend)
    run.mark_start()                           # on_activate: operation enabled
    return run, cfg


def drive_in_lockstep(run, cfg, ticks: int) -> None:
    hold = hold_torque(cfg)
    for _ in range(ticks):
        stamp, reading = run.next_sample()
        run.take_command(hold(reading), stamp, 0)


@pytest.mark.parametrize('inject, named', FAULTS, ids=[f[0].split(':')[0] for f in FAULTS])
def test_each_injected_fault_ends_in_a_stopped_arm_and_a_named_safety_event(
        emulators, tmp_path, inject, named):
    run, cfg = robot_on_emulated_drives(emulators, tmp_path, inject)
    try:
        drive_in_lockstep(run, cfg, 700)
    finally:
        run.mark_end()
    faults = [e for e in run.guard.events if e['kind'] == 'hardware_fault']
    assert faults and re.search(named, faults[0]['reason']), run.guard.events
    assert run.guard.stopping and run.stats()['hardware_faults'] >= 1
    log = run.log
    k = int(faults[0]['t_s'] / cfg.dt_s)
    assert not log['plant_stop'][k - 50:k - 1].any()     # tracking until the fault
    moved = float(np.abs(log['position_rad'][k:run.tick] - log['position_rad'][k]).max())
    print(f'{inject}: {faults[0]["reason"]}; moved {moved:.4f} rad after it')
    assert moved < 0.05          # held where the fault found it (stop, quick stop, brake)


def test_the_estop_ends_in_a_stopped_arm_and_the_drives_quick_stop(emulators, tmp_path):
    run, cfg = robot_on_emulated_drives(emulators, tmp_path)
    try:
        drive_in_lockstep(run, cfg, 200)
        assert run.engage_estop()
        drive_in_lockstep(run, cfg, 500)
        report = run.backend.report()['canopen']
    finally:
        run.mark_end()
    assert [e['kind'] for e in run.guard.events] == ['estop']
    assert run.guard.stopping and run.guard.estop_ticks == 500
    q = run.log['position_rad']
    moved = float(np.abs(q[200:run.tick] - q[200]).max())
    print(f'e-stop: moved {moved:.4f} rad after it; backend report {report}')
    assert moved < 0.05

"""Two emulated CiA 402 drives whose motors are the simulated arm (no rclpy).

Each drive is a ``canopen.LocalNode`` (SDO server, NMT slave, EMCY producer) over the
object dictionary of :mod:`rehab_canopen.od`, with the 402 state machine: it takes a
target torque only in *operation enabled* and modes of operation 10 (cyclic synchronous
torque); anywhere else its motor is unpowered.  Their motors are the project's
simulated arm (rehab_plant.plant.SimulatedPlant: dynamics (10), user force, end stops,
``run.latency_ms``), advanced one tick per SYNC: at SYNC k the torque received after
SYNC k-1 has acted over [t_k-1, t_k) (a synchronous RPDO acts at the next SYNC), then the
sensors at t_k go out in TPDO1.  Torque is quantised to per mille of the rated torque,
position to encoder counts.

Run it (one process, both drives; a ready line on stdout; SIGTERM/SIGINT end it)::

    python -m rehab_canopen.emulator --ros-args --params-file config/rehab.yaml
    python -m rehab_canopen.emulator --config config/rehab.yaml --port 43200 \\
        --inject drive_fault:2:150

Fault injection, for tests: ``--inject KIND[:NODE[:TICK]]`` (KIND one of
drive_fault, lost_tpdo, late_sync, bus_off; NODE a node id, default the first; TICK the
SYNC count it happens at, default 1), or an SDO write of 1..4 to 0x2000 of a drive (at
its next SYNC):

* ``drive_fault``: the drive faults (EMCY 0x2310, statusword fault bit, motor off, its
  holding brake on);
* ``lost_tpdo``: the drive stops sending TPDO1 (it keeps its state otherwise);
* ``late_sync``: the drive's sync monitor sees the SYNC late (EMCY 0x8700, fault);
* ``bus_off``: the drive's CAN controller goes bus-off: an error frame, then silence
  (it neither sends nor receives; its motor is off).

On the wall clock the drive's sync monitor is armed by the backend (0x1006, the
communication cycle period): a SYNC later than ``SYNC_LATE_PERIODS`` periods faults the
drive, as ``late_sync`` does.  In lockstep 0x1006 is 0 and time is the SYNC count.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from dataclasses import dataclass

import can
import canopen
import numpy as np

from rehab_canopen.bus import open_bus
from rehab_canopen.od import (
    CST_MODE,
    CW,
    FAULT_INJECTION_INDEX,
    INJECTIONS,
    RPDO1,
    RPDO1_STRUCT,
    STATE_WORDS,
    SYNC_ID,
    TPDO1,
    TPDO1_STRUCT,
    TPDO2,
    TPDO2_STRUCT,
    JointUnits,
    load_object_dictionary,
)
from rehab_config.schema import DEFAULT_CONFIG_FILES, load_config
from rehab_plant.actuation import ActuationDelay
from rehab_plant.plant import SimulatedPlant, apply

__all__ = ['DriveEmulator', 'EmulatedDrive', 'Injection', 'main']

SYNC_LATE_PERIODS = 20            # the drive's sync monitor: a SYNC this many periods late
# The drive's own quick stop (option code 6: quick stop ramp, stay in quick stop
# active): its velocity loop brakes the motor to rest and holds there.  Modelled at the
# joint as a damper plus a spring to the position where the stop began [N m s/rad, N m/rad].
# A drive's position hold is stiff: about 70 rad/s and a damping ratio of 0.7 on the
# arm's inertia (M11 ~ 0.2, M22 ~ 0.04 kg m^2), so gravity sags it by under 8 mrad.
QUICK_STOP_DAMPING_NMS_PER_RAD = np.array([20.0, 4.0])
QUICK_STOP_STIFFNESS_NM_PER_RAD = np.array([1000.0, 200.0])
# The holding brake's torque [N m]: it holds the arm against gravity (7.6 / 1.3 N m at
# q = 0) and a patient's push, with margin
HOLDING_BRAKE_NM = np.array([30.0, 10.0])
CAN_ERR_BUSOFF = 0x040            # socketcan's error class bit in an error frame's id


@dataclass(frozen=True)
class Injection:
    kind: str                     # one of od.INJECTIONS' values
    node_id: int
    tick: int                     # the SYNC count it happens at

    @classmethod
    def parse(cls, text: str, node_ids) -> Injection:
        kind, *rest = text.split(':')
        if kind not in INJECTIONS.values():
            raise SystemExit(f'--inject {text!r}: expected one of {sorted(INJECTIONS.values())}')
        try:
            node_id = int(rest[0]) if rest else node_ids[0]
            tick = int(rest[1]) if len(rest) > 1 else 1
        except ValueError:
            raise SystemExit(f'--inject {text!r}: expected KIND[:NODE[:TICK]]') from None
        if node_id not in node_ids:
            raise SystemExit(f'--inject {text!r}: node {node_id} is not one of {node_ids}')
        return cls(kind, node_id, tick)


class EmulatedDrive:
    """One CiA 402 servo drive: the state machine, its objects, its PDOs."""

    def __init__(self, node_id: int, joint: int, od, network: canopen.Network):
        self.id, self.joint, self.network = node_id, joint, network
        self.node = canopen.LocalNode(node_id, od)
        network.add_node(self.node)
        self.state = 'SWITCH ON DISABLED'
        self.last_controlword = 0
        self.mode = 0
        self.target_mille = 0
        self.error_code = 0
        self.bus_off = False
        self.send_tpdo1 = True
        self.pending_injection: str | None = None
        self.position_counts = 0
        self.velocity_counts_ps = 0
        self.torque_mille = 0
        self.hold_rad: np.ndarray | None = None      # the quick stop's rest position
        # objects the cycle reads, kept here (an SDO upload per tick is too slow)
        self.max_torque_mille = od[0x6072].default
        self.quick_stop_option = od[0x605A].default
        self.cycle_period_s = od[0x1006].default * 1e-6
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        # boot: INITIALISING -> PRE-OPERATIONAL, with its boot-up message
        self.node.nmt.send_command(0x80)
        network.send_message(0x700 + node_id, bytes([0]))

    # ------------------------------------------------------------ objects
    def _on_read(self, index, subindex, od):
        return {0x6041: self.statusword, 0x6061: self.mode, 0x6064: self.position_counts,
                0x606C: self.velocity_counts_ps, 0x6077: self.torque_mille,
                0x603F: self.error_code, 0x1001: 1 if self.error_code else 0,
                0x6060: self.mode}.get(index)

    def _on_write(self, index, subindex, od, data):
        value = od.decode_raw(data)
        if index == 0x6040:
            self.controlword(value)
        elif index == 0x6060:
            self.mode = value
        elif index == 0x6071:
            self.target_mille = value
        elif index == 0x6072:
            self.max_torque_mille = value
        elif index == 0x605A:
            self.quick_stop_option = value
        elif index == 0x1006:
            self.cycle_period_s = value * 1e-6
        elif index == FAULT_INJECTION_INDEX and value:
            self.pending_injection = INJECTIONS.get(value)

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == 'OPERATIONAL' and not self.bus_off

    @property
    def statusword(self) -> int:
        word = STATE_WORDS[self.state] | 0x0200                 # bit 9: remote
        if self.state in ('SWITCHED ON', 'OPERATION ENABLED', 'QUICK STOP ACTIVE'):
            word |= 0x0010                                      # voltage enabled
        return word

    # ------------------------------------------------------ state machine
    def controlword(self, cw: int) -> None:
        """The device control commands of CiA 402 (transitions 2-12, 15, 16)."""
        rising_reset = cw & 0x80 and not self.last_controlword & 0x80
        self.last_controlword = cw
        before, s = self.state, self.state
        if s in ('FAULT', 'FAULT REACTION ACTIVE'):
            if rising_reset and s == 'FAULT':
                s, self.error_code = 'SWITCH ON DISABLED', 0
                self._send_emcy(0x0000)                          # error reset
        elif not cw & 0x02:                                      # disable voltage
            s = 'SWITCH ON DISABLED'
        elif not cw & 0x04:                                      # quick stop
            s = {'OPERATION ENABLED': 'QUICK STOP ACTIVE',
                 'QUICK STOP ACTIVE': 'QUICK STOP ACTIVE'}.get(s, 'SWITCH ON DISABLED')
        elif cw & 0x87 == CW['shutdown']:
            if s in ('SWITCH ON DISABLED', 'SWITCHED ON', 'OPERATION ENABLED'):
                s = 'READY TO SWITCH ON'
        elif cw & 0x8F == CW['switch_on']:
            if s in ('READY TO SWITCH ON', 'OPERATION ENABLED'):
                s = 'SWITCHED ON'
        elif cw & 0x8F == CW['enable_operation']:
            # 16: quick stop active -> enabled, with quick stop option codes 5..8
            if s == 'SWITCHED ON' or (s == 'QUICK STOP ACTIVE'
                                      and 5 <= self.quick_stop_option <= 8):
                s = 'OPERATION ENABLED'
        if s != before:
            self.state = s
            if s in ('QUICK STOP ACTIVE', 'OPERATION ENABLED'):
                self.hold_rad = None      # a new hold is captured at its first tick
            self.send_status()

    def fault(self, code: int) -> None:
        """A drive fault: the motor is off, the statusword says FAULT, an EMCY tells."""
        self.error_code = code
        self.state = 'FAULT'
        self.target_mille = 0
        self.hold_rad = None              # the brake holds from here
        self._send_emcy(code)
        self.send_status()

    def _send_emcy(self, code: int) -> None:
        if not self.bus_off:
            self.node.emcy.send(code, 1 if code else 0)

    def send_status(self) -> None:
        """TPDO2 (event-driven): the statusword changed."""
        if self.operational:
            self.network.send_message(TPDO2.cob_id(self.id),
                                      TPDO2_STRUCT.pack(self.statusword, self.mode))

    # ------------------------------------------------------------- cycle
    def on_rpdo(self, data: bytes) -> None:
        if not self.operational or len(data) != RPDO1_STRUCT.size:
            return
        cw, self.target_mille = RPDO1_STRUCT.unpack(data)
        self.controlword(cw)

    def torque_nm(self, units: JointUnits, q_rad: np.ndarray, dq_radps: np.ndarray) -> float:
        """The torque this drive's motor puts on its joint over the coming tick [N m]."""
        j = self.joint
        if self.state == 'OPERATION ENABLED' and self.mode == CST_MODE:
            limit = self.max_torque_mille
            mille = max(-limit, min(limit, self.target_mille))
        elif self.state == 'QUICK STOP ACTIVE':
            limit = self.max_torque_mille
            mille = max(-limit, min(limit, round(self._hold_nm(q_rad, dq_radps)
                                                 / units.nm_per_mille[j])))
        else:
            # not enabled (start-up, a fault, bus-off): it refuses torque, the motor is
            # off, and the holding brake holds the joint, as the brake of an arm with a
            # patient attached does whenever its drive is not enabled
            self.torque_mille = 0
            brake = float(HOLDING_BRAKE_NM[j])
            return max(-brake, min(brake, self._hold_nm(q_rad, dq_radps)))
        self.torque_mille = int(mille)
        return float(mille * units.nm_per_mille[j])

    def _hold_nm(self, q_rad: np.ndarray, dq_radps: np.ndarray) -> float:
        """Damper plus spring to where this hold began [N m] (quick stop or brake)."""
        j = self.joint
        if self.hold_rad is None:
            self.hold_rad = q_rad.copy()
        return float(-QUICK_STOP_DAMPING_NMS_PER_RAD[j] * dq_radps[j]
                     - QUICK_STOP_STIFFNESS_NM_PER_RAD[j] * (q_rad[j] - self.hold_rad[j]))

    def go_bus_off(self) -> None:
        """The bus goes bus-off at this drive (a short, a broken terminator): the error
        frame every controller on it reports, then this drive is silent."""
        self.network.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                                          is_extended_id=False, data=bytes(8)))
        self.bus_off = True
        self.state = 'FAULT'
        self.hold_rad = None              # the brake holds from here


class DriveEmulator:
    """The two drives on one bus and the arm their motors move."""

    def __init__(self, cfg, injections=(), bus: can.BusABC | None = None):
        p = cfg.plant.canopen
        self.units = JointUnits.from_params(p)
        self.plant = SimulatedPlant.from_config(cfg)
        self.delay = ActuationDelay.from_config(cfg)
        self.bus = bus if bus is not None else open_bus(p)
        self.network = canopen.Network(self.bus)
        self.drives = [EmulatedDrive(nid, j, load_object_dictionary(p.eds_file, nid),
                                     self.network) for j, nid in enumerate(p.node_ids)]
        self.by_rpdo = {RPDO1.cob_id(d.id): d for d in self.drives}
        self.injections = list(injections)
        self.syncs = 0                  # SYNCs taken while operational
        self.last_sync_s: float | None = None
        self.sampled = False            # the plant's sensors were read at the last SYNC
        self.running = True

    def drive(self, node_id: int) -> EmulatedDrive:
        return next(d for d in self.drives if d.id == node_id)

    def handle(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        cid = msg.arbitration_id
        if cid == SYNC_ID:
            self.on_sync()
            return
        drive = self.by_rpdo.get(cid)
        if drive is not None:
            drive.on_rpdo(bytes(msg.data))
            return
        for d in self.drives:
            if d.bus_off and cid in (0x600 + d.id, 0):
                return                  # a bus-off drive hears nothing
        self.network.notify(cid, msg.data, msg.timestamp)

    def on_sync(self) -> None:
        live = [d for d in self.drives if d.operational]
        if not live:
            return
        now = time.perf_counter()
        self.syncs += 1
        for inj in [i for i in self.injections if i.tick <= self.syncs]:
            self.injections.remove(inj)
            self.drive(inj.node_id).pending_injection = inj.kind
        for d in self.drives:
            period = d.cycle_period_s
            late = (period > 0 and self.last_sync_s is not None
                    and now - self.last_sync_s > SYNC_LATE_PERIODS * period)
            kind, d.pending_injection = d.pending_injection, None
            if kind == 'late_sync' or (late and d.state == 'OPERATION ENABLED'):
                d.fault(0x8700)
            elif kind == 'drive_fault':
                d.fault(0x2310)
            elif kind == 'lost_tpdo':
                d.send_tpdo1 = False
            elif kind == 'bus_off':
                d.go_bus_off()
        self.last_sync_s = now
        p = self.plant
        if self.sampled:
            q, dq = p.position_rad, p.velocity_radps
            tau = [d.torque_nm(self.units, q, dq) for d in self.drives]
            apply(p, self.delay, np.array(tau))
        q1, q2, _, _ = p.sample_values()           # also draws the force of this tick
        self.sampled = True
        counts = self.units.position_to_counts((q1, q2))
        speed = np.asarray(p.state_values[2:]) / self.units.rad_per_count
        for d in self.drives:
            d.position_counts = counts[d.joint]
            d.velocity_counts_ps = int(round(float(speed[d.joint])))
            if d.operational and d.send_tpdo1:
                self.network.send_message(
                    TPDO1.cob_id(d.id), TPDO1_STRUCT.pack(d.position_counts,
                                                          d.velocity_counts_ps))

    def serve(self, poll_s: float = 0.2) -> None:
        """Answer the bus until :meth:`stop` (a signal handler may call it)."""
        while self.running:
            msg = self.bus.recv(poll_s)
            if msg is not None:
                self.handle(msg)

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        self.bus.shutdown()


def _config_files(args) -> list[str]:
    files = [*(args.params_file or []), *(args.config or [])]
    return files or [str(f) for f in DEFAULT_CONFIG_FILES]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m rehab_canopen.emulator',
        description='Two emulated CiA 402 drives (cyclic synchronous torque) whose motors '
                    'are the simulated arm, on the bus of plant.canopen.')
    parser.add_argument('--config', action='append', metavar='FILE',
                        help='parameter file (repeatable; default config/rehab.yaml and '
                             'config/scenarios.yaml)')
    parser.add_argument('--ros-args', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--params-file', action='append', help=argparse.SUPPRESS)
    parser.add_argument('--channel', help='override plant.canopen.channel')
    parser.add_argument('--port', type=int, help='override plant.canopen.port')
    parser.add_argument('--inject', action='append', default=[], metavar='KIND[:NODE[:TICK]]',
                        help=f'fault injection: {", ".join(INJECTIONS.values())}')
    args = parser.parse_args(argv)
    files = _config_files(args)
    if args.params_file and not any('scenarios' in f for f in files):
        files.append(str(DEFAULT_CONFIG_FILES[1]))     # the scenarios live beside it
    overrides = {k: v for k, v in (('channel', args.channel), ('port', args.port))
                 if v is not None}
    cfg = load_config(files, {'plant': {'canopen': overrides}} if overrides else None)
    p = cfg.plant.canopen
    injections = [Injection.parse(text, p.node_ids) for text in args.inject]
    emulator = DriveEmulator(cfg, injections)
    signal.signal(signal.SIGTERM, emulator.stop)
    signal.signal(signal.SIGINT, emulator.stop)
    print(f'canopen emulator ready: nodes {list(p.node_ids)} on {p.interface} {p.channel}'
          f'{f":{p.port}" if p.interface == "udp_multicast" else ""}', flush=True)
    try:
        emulator.serve()
    finally:
        emulator.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())

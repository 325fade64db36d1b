"""Two CiA 402 drives over CANopen as a backend of the robot side (no rclpy).

One drive per joint, in cyclic synchronous torque mode (modes of operation 10), on the
bus of ``plant.canopen`` (python-can: ``socketcan`` on a robot PC, ``udp_multicast``
between processes on one host).  The PDO layout is in :mod:`rehab_canopen.od`.

* :meth:`on_configure`: open the bus, NMT pre-operational, check each drive (a 402
  device, its rated torque), write modes of operation 10, the communication cycle period
  and the PDO mapping over SDO, then NMT start.
* :meth:`on_activate`: the 402 state machine up to *operation enabled* (fault reset if
  the drive is in FAULT, shutdown, switch on, enable operation), over SDO.
* each tick: :meth:`read` sends the SYNC and waits for both drives' TPDO1 (position and
  velocity actual values, converted to rad and rad/s at the joint); :meth:`write` sends
  each drive's RPDO1 (controlword, target torque in per mille of the rated torque,
  joint torque / gear), acted on at the next SYNC.
* :meth:`stop_engaged` puts quick stop in the controlword; :meth:`stop_released` enables
  operation again (402 transition 16).

Faults, raised as :class:`HardwareFault` naming drive, node and cause: an EMCY, a fault
bit in the statusword, a drive that leaves *operation enabled*, no TPDO1 from a drive for
``plant.canopen.lost_tpdo_ticks`` ticks, a bus-off or any other CAN error frame, a frame
that cannot be sent.  The robot side stops the arm; the backend only reports.

In lockstep (``lockstep`` set by the robot side) time is the SYNC count: only the
emulated drives (rehab_canopen.emulator) wait for it, so a lockstep run on other drives
is refused.  On the wall clock a control period shorter than ``min_period_s`` is
refused: the bus and drives were measured not to keep it (docs/benchmarks/canopen.md).
"""
from __future__ import annotations

import time
from functools import partial

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from rehab_canopen.bus import add_drive, open_bus
from rehab_canopen.od import (
    CST_MODE,
    CW,
    DEVICE_TYPE_402,
    EMCY_DESCRIPTIONS,
    EMULATOR_PRODUCT_CODE,
    RPDO1,
    RPDO1_STRUCT,
    SW_BITS,
    SYNC_ID,
    TPDO1,
    TPDO1_STRUCT,
    TPDO2,
    TPDO2_STRUCT,
    JointUnits,
    PdoLayout,
    load_object_dictionary,
    state_of,
)
from rehab_config.errors import ConfigError
from rehab_hardware.interface import HardwareFault, HardwareInterface, Reading

__all__ = ['CanopenArm']


def _summary(values_ms: list[float]) -> dict:
    """p50 / p99 / max / count of the reply times, as the run summary shows them."""
    if not values_ms:
        return {'p50': None, 'p99': None, 'max': None, 'count': 0}
    p50, p99 = np.percentile(values_ms, [50, 99]).tolist()
    return {'p50': p50, 'p99': p99, 'max': max(values_ms), 'count': len(values_ms)}

ENABLED = 'OPERATION ENABLED'
QUICK_STOP = 'QUICK STOP ACTIVE'
PDO_NOT_VALID = 0x80000000
# wall clock: a SYNC's answers are waited for this part of the period at most (the rest
# is the controller's)
WALL_REPLY_FRACTION = 0.5


# lockstep capable: the emulated drives advance one tick per SYNC (real ones are refused
# in lockstep at configure)
class CanopenArm(HardwareInterface, name='canopen', lockstep_capable=True):

    # ------------------------------------------------------------ start-up
    def on_configure(self, cfg) -> None:
        p = self.params = cfg.plant.canopen
        self.units = JointUnits.from_params(p)
        self.joint_names = cfg.robot.joint_names
        self.dt_s = cfg.dt_s
        self.min_period_s = p.min_period_s
        self.lost_after_ticks = p.lost_tpdo_ticks
        if not self.lockstep and cfg.dt_s < p.min_period_s * (1 - 1e-9):
            raise ConfigError(
                f'plant.canopen.min_period_s: this bus and its drives keep a control period '
                f'of {p.min_period_s * 1e3:g} ms at the shortest (measured, '
                f'docs/benchmarks/canopen.md); loop.rate_hz {cfg.rate_hz:g} asks for '
                f'{cfg.dt_s * 1e3:g} ms on the wall clock: lower the rate or measure again')
        try:
            self.bus = open_bus(p)
        except (can.CanError, OSError, ValueError) as err:
            raise HardwareFault(f'bus {p.interface} {p.channel}: cannot open it ({err})') \
                from err
        self.network = canopen.Network(self.bus)
        self.network.notifier = can.Notifier(self.bus, self.network.listeners, 0.05)
        self.nodes = [add_drive(self.network, nid, load_object_dictionary(p.eds_file, nid),
                                p.sdo_wait_s) for nid in p.node_ids]
        self._reset_cycle_state()
        try:
            self.network.nmt.state = 'PRE-OPERATIONAL'
            for j, node in enumerate(self.nodes):
                node.emcy.add_callback(partial(self._on_emcy, j))
                self.network.subscribe(TPDO2.cob_id(node.id), partial(self._on_status, j))
                self._set_up_drive(j, node, cfg)
            for node in self.nodes:
                node.nmt.state = 'OPERATIONAL'
        except BaseException:
            self._close()
            raise

    def _drive(self, j: int) -> str:
        return f'drive {j + 1} (node {self.nodes[j].id}, {self.joint_names[j]})'

    def _sdo(self, j: int, what: str, action):
        try:
            return action()
        except SdoCommunicationError as err:
            raise HardwareFault(f'{self._drive(j)}: no answer to {what} within '
                                f'{self.params.sdo_wait_s:g} s ({err}): is it powered, on '
                                f'the bus, at this node id?') from err
        except SdoAbortedError as err:
            raise HardwareFault(f'{self._drive(j)}: {what} refused ({err})') from err

    def _set_up_drive(self, j: int, node, cfg) -> None:
        sdo = node.sdo
        device = self._sdo(j, 'SDO upload 0x1000 (device type)', lambda: sdo[0x1000].raw)
        if device & 0xFFFF != DEVICE_TYPE_402 & 0xFFFF:
            raise ConfigError(f'plant.canopen.node_ids: {self._drive(j)} is no CiA 402 drive '
                              f'(device type 0x{device:08X})')
        if self.lockstep:
            product = self._sdo(j, 'SDO upload 0x1018:2 (product code)',
                                lambda: sdo[0x1018][2].raw)
            if product != EMULATOR_PRODUCT_CODE:
                raise ConfigError(f'runtime.clock sim: {self._drive(j)} is a real drive '
                                  f'(product code 0x{product:08X}); real motors do not wait '
                                  f'for the SYNC: run it on the wall clock')
        rated_mnm = int(round(self.params.rated_torque_nm[j] * 1000))
        drive_mnm = self._sdo(j, 'SDO upload 0x6076 (motor rated torque)',
                              lambda: sdo[0x6076].raw)
        if drive_mnm == 0:            # not set on the drive: the config's value
            self._sdo(j, 'SDO download 0x6076', lambda: setattr(sdo[0x6076], 'raw', rated_mnm))
        elif drive_mnm != rated_mnm:
            raise ConfigError(f'plant.canopen.rated_torque_nm: {self._drive(j)} says its motor '
                              f'is rated {drive_mnm} mN m (0x6076), the config '
                              f'{rated_mnm} mN m: the torque would be off by '
                              f'{drive_mnm / rated_mnm:.3g}x')
        # 0x1006: the drive's sync monitor; 0 in lockstep, where time is the SYNC count
        period_us = 0 if self.lockstep else int(round(cfg.dt_s * 1e6))
        # quick stop option 6: brake on the quick stop ramp, then stay in quick stop
        # active, from where operation can be enabled again (transition 16)
        for what, index, value in (('modes of operation', 0x6060, CST_MODE),
                                   ('quick stop option code', 0x605A, 6),
                                   ('target torque', 0x6071, 0),
                                   ('communication cycle period', 0x1006, period_us)):
            self._sdo(j, f'SDO download 0x{index:04X} ({what})',
                      lambda i=index, v=value: setattr(sdo[i], 'raw', v))
        for layout, com, mapping in ((RPDO1, 0x1400, 0x1600), (TPDO1, 0x1800, 0x1A00),
                                     (TPDO2, 0x1801, 0x1A01)):
            self._map_pdo(j, node, layout, com, mapping)
        self._sdo(j, 'SDO download 0x1401:1 (RPDO2 off)',
                  lambda: setattr(sdo[0x1401][1], 'raw', PDO_NOT_VALID | (0x300 + node.id)))
        mode = self._sdo(j, 'SDO upload 0x6061', lambda: sdo[0x6061].raw)
        if mode != CST_MODE:
            raise HardwareFault(f'{self._drive(j)}: modes of operation display is {mode}, '
                                f'not {CST_MODE} (cyclic synchronous torque)')

    def _map_pdo(self, j: int, node, layout: PdoLayout, com: int, mapping: int) -> None:
        """The CiA 301 order: invalidate, clear the map, write it, count, validate."""
        sdo, cob = node.sdo, layout.cob_id(node.id)
        steps = [((com, 1), cob | PDO_NOT_VALID), ((com, 2), layout.trans_type),
                 ((mapping, 0), 0)]
        steps += [((mapping, i + 1), e.mapping) for i, e in enumerate(layout.entries)]
        steps += [((mapping, 0), len(layout.entries)), ((com, 1), cob)]
        for (index, sub), value in steps:
            self._sdo(j, f'SDO download 0x{index:04X}:{sub} (PDO mapping)',
                      lambda i=index, s=sub, v=value: setattr(sdo[i][s], 'raw', v))

    def _reset_cycle_state(self) -> None:
        n = len(self.nodes)
        self._tpdo1 = {TPDO1.cob_id(node.id): j for j, node in enumerate(self.nodes)}
        self._own = {RPDO1.cob_id(node.id) for node in self.nodes}
        self.lost = [False] * n              # declared lost: read() waits no more for it
        self.syncs = 0
        self.received = [0] * n              # TPDO1s counted against the SYNCs sent
        self.missing_run = [0] * n           # consecutive ticks without a TPDO1
        self.missing_total = [0] * n
        self.late_tpdos = 0
        self.counts = [[0, 0] for _ in range(n)]   # (position, velocity) of each drive
        self.have_reading = [False] * n
        self.controlword = [CW['enable_operation']] * n
        self.allowed = {ENABLED}             # the states a drive may report now
        self.status = [0] * n
        self.faults: list[str] = []          # every fault reason, in order
        self._unraised: list[str] = []
        self.quick_stops: list[str] = []
        self.enabled = False                 # cyclic phase: after on_activate
        self.reply_ms: list[float] = []       # SYNC -> this tick's TPDO1s [ms]

    def on_activate(self) -> None:
        """402 state machine to operation enabled, over SDO, then the cyclic phase."""
        for j, node in enumerate(self.nodes):
            self._enable(j, node)
        self.network.notifier.stop()         # from now on read() takes every frame itself
        self.network.notifier = None
        self.enabled = True

    def _statusword(self, j: int, node) -> int:
        return self._sdo(j, 'SDO upload 0x6041 (statusword)', lambda: node.sdo[0x6041].raw)

    def _command(self, j: int, node, word: int, target: str) -> None:
        self._sdo(j, f'SDO download 0x6040 = 0x{word:02X} (controlword)',
                  lambda: setattr(node.sdo[0x6040], 'raw', word))
        deadline = time.monotonic() + self.params.sdo_wait_s
        while True:
            sw = self._statusword(j, node)
            if state_of(sw) == target:
                self.status[j] = sw
                return
            if time.monotonic() > deadline:
                raise HardwareFault(f'{self._drive(j)}: did not reach {target} after '
                                    f'controlword 0x{word:02X} (statusword 0x{sw:04X}: '
                                    f'{state_of(sw)})')
            time.sleep(0.005)

    def _enable(self, j: int, node) -> None:
        state = state_of(self._statusword(j, node))
        if state in ('FAULT', 'FAULT REACTION ACTIVE'):
            # fault reset acts on the rising edge of bit 7
            self._sdo(j, 'SDO download 0x6040 = 0x00', lambda: setattr(node.sdo[0x6040],
                                                                         'raw', 0))
            self._command(j, node, CW['fault_reset'], 'SWITCH ON DISABLED')
        elif state in (ENABLED, QUICK_STOP, 'SWITCHED ON'):
            self._command(j, node, CW['disable_voltage'], 'SWITCH ON DISABLED')
        self._command(j, node, CW['shutdown'], 'READY TO SWITCH ON')
        self._command(j, node, CW['switch_on'], 'SWITCHED ON')
        self._command(j, node, CW['enable_operation'], ENABLED)

    # -------------------------------------------------------------- the cycle
    def _fault(self, reason: str) -> None:
        if reason not in self.faults:
            self.faults.append(reason)
            self._unraised.append(reason)

    def _on_emcy(self, j: int, err) -> None:
        if err.code & 0xFF00 == 0:
            return                           # error reset / no error
        what = EMCY_DESCRIPTIONS.get(err.code, err.get_desc() or 'drive-specific')
        self._fault(f'{self._drive(j)}: EMCY 0x{err.code:04X} ({what}), error register '
                    f'0x{err.register:02X}')

    def _on_status(self, j: int, _can_id, data, _timestamp) -> None:
        if len(data) != TPDO2_STRUCT.size:
            return
        sw, mode = TPDO2_STRUCT.unpack(bytes(data))
        self.status[j] = sw
        state = state_of(sw)
        if sw & SW_BITS['fault']:
            self._fault(f'{self._drive(j)}: fault bit in the statusword (0x{sw:04X}: {state})')
        elif state == ENABLED and self.controlword[j] == CW['enable_operation']:
            self.allowed = {ENABLED}         # back from a quick stop
        elif self.enabled and state not in self.allowed:
            self._fault(f'{self._drive(j)}: left OPERATION ENABLED, now {state} '
                        f'(statusword 0x{sw:04X})')
        if self.enabled and mode != CST_MODE:
            self._fault(f'{self._drive(j)}: modes of operation display changed to {mode}')

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            cls = msg.arbitration_id
            if cls & 0x40:
                self._fault('bus-off (CAN error frame): no drive can be heard or told')
                self.lost = [True] * len(self.nodes)
            else:
                self._fault(f'CAN error frame, class 0x{cls:03X}')
            return
        cid = msg.arbitration_id
        j = self._tpdo1.get(cid)
        if j is not None:
            self.counts[j][:] = TPDO1_STRUCT.unpack(bytes(msg.data))
            self.have_reading[j] = True
            self.lost[j] = False
            if self.received[j] >= self.syncs:
                self.late_tpdos += 1         # one more than the SYNCs: a late answer
            else:
                self.received[j] += 1
            return
        if cid == SYNC_ID or cid in self._own:
            return                           # our own frames, looped back
        self.network.notify(cid, msg.data, msg.timestamp)   # EMCY, TPDO2

    def _send(self, can_id: int, data: bytes, what: str) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        except can.CanError as err:
            self._fault(f'bus: cannot send {what} ({err}); bus-off?')

    def _raise_new_faults(self) -> None:
        if self._unraised:
            reasons, self._unraised = '; '.join(self._unraised), []
            raise HardwareFault(reasons)

    def read(self, t_s: float) -> Reading:
        if not self.enabled:
            raise HardwareFault('canopen: read() before on_activate()')
        while (msg := self.bus.recv(0.0)) is not None:   # what came since the last tick
            self._handle(msg)
        self._send(SYNC_ID, b'', 'SYNC')
        self.syncs += 1
        start = time.perf_counter()
        # the first answers may take their time on the wall clock too (nothing has run
        # yet); after them a SYNC's answers are due within part of the period
        wait_s = (self.params.reply_wait_s if self.lockstep or not all(self.have_reading)
                  else WALL_REPLY_FRACTION * self.dt_s)
        deadline = start + wait_s
        while not self._unraised and any(r < self.syncs and not lost for r, lost
                                         in zip(self.received, self.lost, strict=True)):
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            msg = self.bus.recv(remaining)
            if msg is not None:
                self._handle(msg)
        self.reply_ms.append((time.perf_counter() - start) * 1e3)
        for j in range(len(self.nodes)):
            if self.received[j] < self.syncs:   # this SYNC's TPDO1 is lost (or late)
                self.received[j] = self.syncs
                self.missing_run[j] += 1
                self.missing_total[j] += 1
                if self.missing_run[j] == self.lost_after_ticks:
                    self.lost[j] = True
                    self._fault(f'{self._drive(j)}: lost TPDO1, none for '
                                f'{self.missing_run[j]} ticks')
            else:
                self.missing_run[j] = 0
        self._raise_new_faults()
        if not all(self.have_reading):
            raise HardwareFault(f'{self._drive(self.have_reading.index(False))}: no TPDO1 '
                                f'yet (position unknown)')
        pos = self.units.counts_to_position([c[0] for c in self.counts])
        vel = self.units.counts_to_position([c[1] for c in self.counts])   # counts/s -> rad/s
        return Reading(pos, vel)

    def write(self, torque_nm: np.ndarray) -> None:
        try:
            mille = self.units.torque_to_mille(torque_nm)
        except ValueError as err:
            raise HardwareFault(str(err)) from err
        for j, node in enumerate(self.nodes):
            self._send(RPDO1.cob_id(node.id), RPDO1_STRUCT.pack(self.controlword[j], mille[j]),
                       f'RPDO1 to {self._drive(j)}')
        self._raise_new_faults()

    def stop_engaged(self, reason: str) -> None:
        """Quick stop in the controlword of both drives (sent with the next write)."""
        self.quick_stops.append(reason)
        self.allowed = {ENABLED, QUICK_STOP}
        self.controlword = [CW['quick_stop']] * len(self.nodes)

    def stop_released(self) -> None:
        """Enable operation again (402 transition 16, quick stop active -> enabled)."""
        self.controlword = [CW['enable_operation']] * len(self.nodes)

    def on_deactivate(self) -> None:
        """Shutdown (the motors are off), acted on at one more SYNC; NMT pre-operational."""
        if getattr(self, 'bus', None) is None:
            return
        if self.enabled:
            for j, node in enumerate(self.nodes):
                self._send(RPDO1.cob_id(node.id), RPDO1_STRUCT.pack(CW['shutdown'], 0),
                           f'RPDO1 to {self._drive(j)}')
            self._send(SYNC_ID, b'', 'SYNC')
            self.enabled = False
        try:
            self.network.nmt.state = 'PRE-OPERATIONAL'
        except can.CanError:
            pass                              # the bus is gone: nothing to tell the drives
        self._close()

    def _close(self) -> None:
        if self.network.notifier is not None:
            self.network.notifier.stop()
            self.network.notifier = None
        self.bus.shutdown()
        self.bus = None

    def report(self) -> dict:
        p = getattr(self, 'params', None)
        if p is None:
            return {}
        return {'canopen': {
            'bus': f'{p.interface} {p.channel}', 'node_ids': list(p.node_ids),
            'syncs': self.syncs, 'tpdo_missing_ticks': list(self.missing_total),
            'tpdo_late': self.late_tpdos, 'reply_ms': _summary(self.reply_ms),
            'faults': list(self.faults), 'quick_stops': list(self.quick_stops),
            'statusword': [f'0x{s:04X}' for s in self.status],
            'torque_step_nm': [float(x) for x in self.units.nm_per_mille],
            'position_step_rad': [float(x) for x in self.units.rad_per_count],
            'min_period_s': self.min_period_s, 'lockstep': bool(self.lockstep)}}

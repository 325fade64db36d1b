"""What the backend and the emulated drives agree on: the CiA 402 object dictionary,
the PDO layout, the state machine's words and the unit conversions (no rclpy).

**PDO layout** (one drive, node id n; written by the backend at start-up, over SDO):

* RPDO1 ``0x200 + n``, synchronous (acted on at the next SYNC):
  controlword 0x6040 (u16), target torque 0x6071 (i16, per mille of 0x6076);
* TPDO1 ``0x180 + n``, synchronous (sent at every SYNC):
  position actual value 0x6064 (i32, encoder counts at the motor), velocity actual
  value 0x606C (i32, counts per second at the motor);
* TPDO2 ``0x280 + n``, event-driven (sent when it changes):
  statusword 0x6041 (u16), modes of operation display 0x6061 (i8).

Classic CAN carries 8 bytes a frame: position and velocity fill TPDO1, so the statusword
rides its own event-driven TPDO (and every fault also comes as an EMCY).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from canopen import objectdictionary as odlib
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt

__all__ = [
    'CW', 'SW_BITS', 'CST_MODE', 'DEVICE_TYPE_402', 'EMULATOR_PRODUCT_CODE',
    'FAULT_INJECTION_INDEX', 'INJECTIONS',
    'EMCY_DESCRIPTIONS', 'JointUnits', 'PdoEntry', 'RPDO1', 'TPDO1', 'TPDO2',
    'drive_object_dictionary', 'load_object_dictionary', 'state_of', 'RPDO1_STRUCT',
    'TPDO1_STRUCT', 'TPDO2_STRUCT', 'SYNC_ID',
]

SYNC_ID = 0x080
CST_MODE = 10                        # modes of operation: cyclic synchronous torque
DEVICE_TYPE_402 = 0x00020192         # 0x1000: profile 402 (0x192), servo drive (bit 17)
EMULATOR_PRODUCT_CODE = 0x52450402   # 0x1018:2 of the emulated drives ('RE', 402)
FAULT_INJECTION_INDEX = 0x2000       # manufacturer-specific: the emulator's fault injection
# what 0x2000 takes (u8) and the emulator's --inject flag names
INJECTIONS = {1: 'drive_fault', 2: 'lost_tpdo', 3: 'late_sync', 4: 'bus_off'}

# Controlword commands (CiA 402, table "device control commands")
CW = {'shutdown': 0x06, 'switch_on': 0x07, 'enable_operation': 0x0F,
      'disable_voltage': 0x00, 'quick_stop': 0x02, 'fault_reset': 0x80}
SW_BITS = {'fault': 1 << 3, 'quick_stop': 1 << 5, 'warning': 1 << 7, 'remote': 1 << 9}
# statusword (mask, value) of each state
_STATES = (
    ('NOT READY TO SWITCH ON', 0x4F, 0x00), ('SWITCH ON DISABLED', 0x4F, 0x40),
    ('READY TO SWITCH ON', 0x6F, 0x21), ('SWITCHED ON', 0x6F, 0x23),
    ('OPERATION ENABLED', 0x6F, 0x27), ('QUICK STOP ACTIVE', 0x6F, 0x07),
    ('FAULT REACTION ACTIVE', 0x4F, 0x0F), ('FAULT', 0x4F, 0x08),
)
STATE_WORDS = {name: value for name, _, value in _STATES}


def state_of(statusword: int) -> str:
    """The 402 state a statusword reports ('UNKNOWN 0x....' for none)."""
    for name, mask, value in _STATES:
        if statusword & mask == value:
            return name
    return f'UNKNOWN 0x{statusword:04X}'


# The EMCY codes the emulator sends and the backend names (CiA 301 / 402)
EMCY_DESCRIPTIONS = {
    0x1000: 'generic error', 0x2310: 'continuous over-current', 0x8110: 'CAN overrun',
    0x8130: 'heartbeat error', 0x8140: 'recovered from bus-off', 0x8250: 'RPDO timeout',
    0x8700: 'sync controller: SYNC late',
}


@dataclass(frozen=True)
class PdoEntry:
    index: int
    subindex: int
    bits: int

    @property
    def mapping(self) -> int:
        """The 32-bit value of a PDO mapping entry (index << 16 | sub << 8 | bits)."""
        return self.index << 16 | self.subindex << 8 | self.bits


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its number (1..4), COB-ID base, transmission type and contents."""

    number: int
    cob_base: int
    trans_type: int                  # 1: every SYNC; 255: event-driven (on change)
    entries: tuple[PdoEntry, ...]

    def cob_id(self, node_id: int) -> int:
        return self.cob_base + node_id


RPDO1 = PdoLayout(1, 0x200, 1, (PdoEntry(0x6040, 0, 16), PdoEntry(0x6071, 0, 16)))
TPDO1 = PdoLayout(1, 0x180, 1, (PdoEntry(0x6064, 0, 32), PdoEntry(0x606C, 0, 32)))
TPDO2 = PdoLayout(2, 0x280, 255, (PdoEntry(0x6041, 0, 16), PdoEntry(0x6061, 0, 8)))
RPDO1_STRUCT = struct.Struct('<Hh')      # controlword, target torque [per mille]
TPDO1_STRUCT = struct.Struct('<ll')      # position [counts], velocity [counts/s]
TPDO2_STRUCT = struct.Struct('<Hb')      # statusword, modes of operation display


class JointUnits:
    """Joint units <-> the drive's: torque in per mille of the motor's rated torque,
    position and velocity in encoder counts at the motor."""

    def __init__(self, rated_torque_nm, gear_ratio, encoder_counts_per_rev):
        self.rated_torque_nm = np.asarray(rated_torque_nm, dtype=float)
        self.gear_ratio = np.asarray(gear_ratio, dtype=float)
        self.counts_per_rev = np.asarray(encoder_counts_per_rev, dtype=float)
        # joint [N m] per mille step; joint [rad] per count
        self.nm_per_mille = self.rated_torque_nm * self.gear_ratio / 1000.0
        self.rad_per_count = 2.0 * math.pi / (self.counts_per_rev * self.gear_ratio)

    @classmethod
    def from_params(cls, p) -> JointUnits:
        """From rehab_config.schema.CanopenParams."""
        return cls(p.rated_torque_nm, p.gear_ratio, p.encoder_counts_per_rev)

    def torque_to_mille(self, torque_nm: np.ndarray) -> list[int]:
        """Joint torque [N m] -> 0x6071 per joint (rounded); ValueError for a torque
        the i16 cannot carry (a units error, far beyond any torque limit)."""
        mille = np.rint(np.asarray(torque_nm, dtype=float) / self.nm_per_mille)
        if not np.all(np.abs(mille) <= 32767):
            raise ValueError(f'torque {np.asarray(torque_nm).tolist()} N m: not an i16 per '
                             f'mille of the rated torque (0x6071)')
        return [int(m) for m in mille]

    def mille_to_torque(self, mille) -> np.ndarray:
        return np.asarray(mille, dtype=float) * self.nm_per_mille

    def quantised_torque(self, torque_nm: np.ndarray) -> np.ndarray:
        """What the drives apply of ``torque_nm``: the per mille step."""
        return self.mille_to_torque(self.torque_to_mille(torque_nm))

    def position_to_counts(self, position_rad) -> list[int]:
        return [int(c) for c in np.rint(np.asarray(position_rad) / self.rad_per_count)]

    def counts_to_position(self, counts) -> np.ndarray:
        return np.asarray(counts, dtype=float) * self.rad_per_count


# ----------------------------------------------------------- the object dictionary
def _var(name: str, index: int, subindex: int, data_type: int, access: str = 'rw',
         default: int | None = 0, mappable: bool = False) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type, var.access_type, var.default = data_type, access, default
    var.pdo_mappable = mappable
    return var


def _record(od: ObjectDictionary, name: str, index: int, members) -> None:
    rec = ODRecord(name, index)
    for sub, (sub_name, data_type, default) in enumerate(members):
        rec.add_member(_var(sub_name, index, sub, data_type, 'ro' if sub == 0 and
                            'entries' in sub_name else 'rw', default))
    od.add_object(rec)


def _pdo_objects(od: ObjectDictionary, com_index: int, map_index: int,
                 layout: PdoLayout | None, cob_id: int) -> None:
    """A PDO's communication record and mapping array, with ``layout`` as default (a
    drive's factory mapping; the backend writes it again anyway)."""
    enabled = layout is not None
    _record(od, f'PDO communication 0x{com_index:04X}', com_index, [
        ('Highest sub-index supported', dt.UNSIGNED8, 5),
        ('COB-ID', dt.UNSIGNED32, cob_id if enabled else cob_id | 0x80000000),
        ('Transmission type', dt.UNSIGNED8, layout.trans_type if enabled else 255),
        ('Inhibit time', dt.UNSIGNED16, 0),
        ('Reserved', dt.UNSIGNED8, 0),
        ('Event timer', dt.UNSIGNED16, 0),
    ])
    entries = layout.entries if enabled else ()
    rec = ODRecord(f'PDO mapping 0x{map_index:04X}', map_index)
    rec.add_member(_var('Number of mapped objects', map_index, 0, dt.UNSIGNED8, 'rw',
                        len(entries)))
    for sub in range(1, 9):
        value = entries[sub - 1].mapping if sub <= len(entries) else 0
        rec.add_member(_var(f'Mapped object {sub}', map_index, sub, dt.UNSIGNED32, 'rw', value))
    od.add_object(rec)


def drive_object_dictionary(node_id: int) -> ObjectDictionary:
    """The CiA 402 defaults: the objects a torque-mode drive of this project needs."""
    od = ObjectDictionary()
    od.node_id = node_id
    for args in (
        ('Device type', 0x1000, 0, dt.UNSIGNED32, 'ro', DEVICE_TYPE_402),
        ('Error register', 0x1001, 0, dt.UNSIGNED8, 'ro', 0),
        ('Communication cycle period', 0x1006, 0, dt.UNSIGNED32, 'rw', 0),  # [us]
        ('Producer heartbeat time', 0x1017, 0, dt.UNSIGNED16, 'rw', 0),
        ('Fault injection', FAULT_INJECTION_INDEX, 0, dt.UNSIGNED8, 'rw', 0),
        ('Error code', 0x603F, 0, dt.UNSIGNED16, 'ro', 0),
        ('Controlword', 0x6040, 0, dt.UNSIGNED16, 'rw', 0, True),
        ('Statusword', 0x6041, 0, dt.UNSIGNED16, 'ro', 0, True),
        ('Quick stop option code', 0x605A, 0, dt.INTEGER16, 'rw', 6),
        ('Modes of operation', 0x6060, 0, dt.INTEGER8, 'rw', 0, True),
        ('Modes of operation display', 0x6061, 0, dt.INTEGER8, 'ro', 0, True),
        ('Position actual value', 0x6064, 0, dt.INTEGER32, 'ro', 0, True),
        ('Velocity actual value', 0x606C, 0, dt.INTEGER32, 'ro', 0, True),
        ('Target torque', 0x6071, 0, dt.INTEGER16, 'rw', 0, True),
        ('Max torque', 0x6072, 0, dt.UNSIGNED16, 'rw', 3000),      # [per mille]
        ('Motor rated torque', 0x6076, 0, dt.UNSIGNED32, 'rw', 0),  # [mN m]
        ('Torque actual value', 0x6077, 0, dt.INTEGER16, 'ro', 0, True),
    ):
        od.add_object(_var(*args))
    _record(od, 'Identity object', 0x1018, [
        ('Number of entries', dt.UNSIGNED8, 4), ('Vendor-ID', dt.UNSIGNED32, 0),
        ('Product code', dt.UNSIGNED32, EMULATOR_PRODUCT_CODE),
        ('Revision number', dt.UNSIGNED32, 1),
        ('Serial number', dt.UNSIGNED32, node_id)])
    for number in range(1, 3):
        rpdo = RPDO1 if number == 1 else None
        _pdo_objects(od, 0x1400 + number - 1, 0x1600 + number - 1, rpdo,
                     0x100 + 0x100 * number + node_id)
        tpdo = {1: TPDO1, 2: TPDO2}[number]
        _pdo_objects(od, 0x1800 + number - 1, 0x1A00 + number - 1, tpdo,
                     0x80 + 0x100 * number + node_id)
    return od


def load_object_dictionary(eds_file: str, node_id: int) -> ObjectDictionary:
    """``eds_file`` ('' = :func:`drive_object_dictionary`) for node ``node_id``."""
    if not eds_file:
        return drive_object_dictionary(node_id)
    return odlib.import_od(eds_file, node_id)

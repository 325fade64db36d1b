"""The topic contract of the graph, and numpy <-> message conversions that validate.

| topic | type | from -> to |
|---|---|---|
| /joint_states | sensor_msgs/JointState | plant/driver -> observer, ... |
| /reference | trajectory_msgs/JointTrajectory | reference -> controller (a horizon) |
| /observer/joint_states | sensor_msgs/JointState | observer -> controller |
| /effort_controller/commands | std_msgs/Float64MultiArray | controller -> plant/driver |
| /interaction_wrench | geometry_msgs/WrenchStamped | plant (handle sensor) |
| /plant/ground_truth | sensor_msgs/JointState | simulated plant only |
| /controller/status | sensor_msgs/JointState (named signals) | controller -> analysis |
| /clock | rosgraph_msgs/Clock | plant (sim clock only) |
| /diagnostics | diagnostic_msgs/DiagnosticArray | every node, ~1 Hz |
| /rehab/estop | std_msgs/Bool (latched) | anyone -> controller, plant |
| /rehab/run_info | std_msgs/String (latched JSON) | plant, at the end of a run |

Every decoder raises :class:`ShapeError` or :class:`NonFiniteError` (from
``rehab_msgs_py.errors``) with the topic and field in the message; the nodes count
and drop such messages instead of crashing.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rehab_msgs_py.contract import (  # noqa: F401  (re-exported: the whole contract)
    CLOCK,
    COMMANDS,
    CONTROLLER_STATUS,
    DIAGNOSTICS,
    ESTOP,
    GROUND_TRUTH,
    HOLD,
    JOINT_NAMES,
    JOINT_STATES,
    MESSAGE_TYPES,
    OBSERVER_STATES,
    REFERENCE,
    REFERENCE_HORIZON_TICKS,
    REFERENCE_RESEND_TICKS,
    RUN_INFO,
    SAFETY_STATE,
    STAMP_LABEL,
    STATUS_FIELDS,
    WRENCH,
    parse_stamp_label,
    tick_from_ns,
    tick_time_s,
)
from rehab_msgs_py.errors import (
    MalformedMessageError,
    NonFiniteError,
    ShapeError,
    UnknownJointError,
)
from rehab_msgs_py.fastpath import CommandCodec, JointStateCodec, TrajectoryCdr
from rehab_msgs_py.validation import as_finite_vector

__all__ = [
    'JOINT_NAMES', 'JOINT_STATES', 'REFERENCE', 'OBSERVER_STATES', 'COMMANDS', 'WRENCH',
    'GROUND_TRUTH', 'CONTROLLER_STATUS', 'CLOCK', 'DIAGNOSTICS', 'ESTOP', 'HOLD', 'RUN_INFO',
    'SAFETY_STATE', 'STATUS_FIELDS', 'QOS_DATA', 'QOS_DATA_REALTIME', 'QOS_STATE_READER_REALTIME',
    'QOS_COMMAND_READER', 'QOS_LATCHED',
    'QOS_CLOCK', 'data_qos', 'state_reader_qos', 'deserialize_checked', 'decode_bool',
    'STAMP_LABEL', 'MESSAGE_TYPES', 'parse_stamp_label', 'tick_time_s',
    'stamp_to_ns', 'ns_to_stamp', 'tick_from_ns',
    'joint_state_msg', 'decode_joint_state', 'check_joint_names',
    'command_msg', 'decode_command', 'wrench_msg', 'decode_wrench', 'status_msg',
    'decode_status', 'JointSample',
    'reference_horizon_msg', 'decode_reference_horizon', 'ReferenceHorizonMsg',
    'RawDecoder',
]

# Per-tick data topics are RELIABLE (so they match ros2_control's reliable
# endpoints) and VOLATILE.  Sim clock: keep-last 3000; in lockstep only one message
# per topic is in flight to the nodes, and the deep history lets a recorder that
# falls up to 3 s behind still get every message resent.  Wall clock: keep-last 1,
# so a late message is replaced by the newest instead of queueing up latency.
QOS_DATA = QoSProfile(depth=3000, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
QOS_DATA_REALTIME = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                               history=HistoryPolicy.KEEP_LAST,
                               durability=DurabilityPolicy.VOLATILE)
# The control loop's readers of the per-sample state (wall clock): best effort,
# keep-last 1, as rclcpp's SensorDataQoS.  They match a reliable writer (ours, a
# driver's; a recorder still reads it reliably), and a sample lost on a starved reader's
# port is skipped instead of holding back every later one until the writer's heartbeat
# repairs it.
QOS_STATE_READER_REALTIME = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                                       history=HistoryPolicy.KEEP_LAST,
                                       durability=DurabilityPolicy.VOLATILE)


# The plant/driver's command reader keeps a deeper queue than the keep-last-1 writers:
# the history is shared by all writers, so with depth 1 a flood of bad commands from
# another publisher would overwrite the good ones before they are taken (and the
# dropped ones would never be counted).  The plant applies the newest valid one.
# Depth 200: the wall-clock plant takes twice a tick; a 2 kHz flood and the 1 kHz good
# commands fill it only if its loop stalls for ~65 ms (tests/test_command_flood.py).
QOS_COMMAND_READER = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE,
                                history=HistoryPolicy.KEEP_LAST,
                                durability=DurabilityPolicy.VOLATILE)


def data_qos(clock_mode: str) -> QoSProfile:
    """QoS of the per-tick data topics for the ``sim`` or ``wall`` clock."""
    return QOS_DATA if clock_mode == 'sim' else QOS_DATA_REALTIME


def state_reader_qos(clock_mode: str) -> QoSProfile:
    """QoS of a control node's reader of /joint_states or /observer/joint_states."""
    return QOS_DATA if clock_mode == 'sim' else QOS_STATE_READER_REALTIME


# Late joiners still get the last value (readiness, emergency stop).
QOS_LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# rclpy's own /clock subscription is best-effort, depth 1; a reliable publisher with
# a deep history matches it and lets a (possibly lagging) recorder get every tick.
QOS_CLOCK = QoSProfile(depth=3000, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)

# ------------------------------------------------------------------------------ time
def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# ----------------------------------------------------------------------- joint state
class JointSample(NamedTuple):
    stamp_ns: int
    position_rad: np.ndarray         # (2,)
    velocity_radps: np.ndarray | None  # (2,) or None when the message has none


def joint_state_msg(stamp_ns: int, position_rad, velocity_radps=None,
                    names=JOINT_NAMES, effort_nm=None) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position_rad]
    if velocity_radps is not None:
        msg.velocity = [float(v) for v in velocity_radps]
    if effort_nm is not None:
        msg.effort = [float(v) for v in effort_nm]
    return msg


def decode_joint_state(msg: JointState, topic: str, *, need_velocity: bool = False,
                       names=JOINT_NAMES) -> JointSample:
    """Position (2,) of the joints ``names`` and, if present and finite, their velocity.

    As ros2_control's controllers do, the two joints are picked by name out of any
    JointState: other joints, and their NaN or missing fields, are ignored; the order
    of ``name`` defines the mapping.  A message without one of ``names``, or with an
    empty ``name``, is a ShapeError.  Empty or NaN velocity of our joints means "no
    velocity sensor" (joint_state_broadcaster fills NaN for position-only joints); it
    is an error only with ``need_velocity``.  Efforts are not read.
    """
    order = _joint_order(list(msg.name), topic, names)
    count = len(msg.name)
    position = _pick(msg.position, count, order, f'{topic}.position')
    velocity = None
    if len(msg.velocity):
        raw = _pick(msg.velocity, count, order, f'{topic}.velocity', finite=False)
        if not np.all(np.isnan(raw)):
            velocity = as_finite_vector(raw, 2, f'{topic}.velocity')
    if need_velocity and velocity is None:
        raise ShapeError(f'{topic}.velocity: expected 2 finite values (velocity sensor), '
                         f'got {list(msg.velocity)}')
    return JointSample(stamp_to_ns(msg.header.stamp), position, velocity)


def check_joint_names(names_in_msg: list[str], topic: str, names=JOINT_NAMES) -> None:
    """ShapeError unless the message names every joint of ``names`` (others may follow)."""
    _joint_order(names_in_msg, topic, names)


def _joint_order(names_in_msg: list[str], topic: str, names=JOINT_NAMES) -> list[int]:
    """Indices of ``names`` in a message's name list."""
    if not names_in_msg:
        raise ShapeError(f'{topic}.name: expected names including {list(names)}, got an '
                         f'empty list')
    try:
        return [names_in_msg.index(n) for n in names]
    except ValueError:
        raise UnknownJointError(f'{topic}.name: expected names including {list(names)}, '
                                f'got {names_in_msg[:4]!r:.120}') from None


def _pick(values, count: int, order: list[int], field: str, finite: bool = True
          ) -> np.ndarray:
    """``values[order]``, after checking there is one value per name."""
    array = np.asarray(values, dtype=float)
    if array.shape != (count,):
        raise ShapeError(f'{field}: expected {count} values (one per name), got '
                         f'{array.shape[0] if array.ndim == 1 else array.shape}')
    picked = array[order]
    return as_finite_vector(picked, 2, field) if finite else picked


# ------------------------------------------------------------------------- reference
class ReferenceHorizonMsg(NamedTuple):
    origin_ns: int                 # header.stamp: the stamp of tick 0
    ticks: np.ndarray              # (N,) int: time_from_start / dt
    position_rad: np.ndarray       # (N, 2)
    velocity_radps: np.ndarray     # (N, 2)
    acceleration_radps2: np.ndarray  # (N, 2)


def reference_horizon_msg(origin_ns: int, first_tick: int, dt_s: float, position_rad,
                          velocity_radps, acceleration_radps2, names=JOINT_NAMES
                          ) -> JointTrajectory:
    """The reference for ticks first_tick .. first_tick + N - 1, (N, 2) arrays.

    As a trajectory streamer sends it: ``header.stamp`` = the stamp of tick 0 (the
    trajectory's start), point j at ``time_from_start`` = (first_tick + j) dt.
    """
    msg = JointTrajectory()
    msg.header.stamp = ns_to_stamp(origin_ns)
    msg.joint_names = list(names)
    points = []
    for j, (q, dq, ddq) in enumerate(zip(np.asarray(position_rad).tolist(),
                                         np.asarray(velocity_radps).tolist(),
                                         np.asarray(acceleration_radps2).tolist(),
                                         strict=True)):
        point = JointTrajectoryPoint(positions=q, velocities=dq, accelerations=ddq)
        ns = (first_tick + j) * int(round(dt_s * 1e9))
        point.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        points.append(point)
    msg.points = points
    return msg


def reference_horizon_cdr(origin_ns: int, first_tick: int, dt_ns: int, position_rad,
                          velocity_radps, acceleration_radps2, names=JOINT_NAMES) -> bytes:
    """:func:`reference_horizon_msg` as raw CDR bytes (the fast path), with dt in ns;
    the values as (N, 2) arrays or sequences of pairs of floats."""
    ns = (first_tick + np.arange(len(position_rad), dtype=np.int64)) * dt_ns
    stamp = (int(origin_ns // 1_000_000_000), int(origin_ns % 1_000_000_000))
    return TrajectoryCdr.encode(stamp, list(names), ns // 1_000_000_000, ns % 1_000_000_000,
                                position_rad, velocity_radps, acceleration_radps2)


def decode_reference_horizon(msg: JointTrajectory, dt_ns: int, topic: str = REFERENCE,
                             names=JOINT_NAMES) -> ReferenceHorizonMsg:
    """Every point of a horizon, validated: finite, our 2 joints (by name), on the dt
    grid."""
    if not msg.points:
        raise ShapeError(f'{topic}.points: expected at least 1 point, got 0')
    order = _joint_order(list(msg.joint_names), topic, names)
    count = len(msg.joint_names)
    n = len(msg.points)
    ticks = np.empty(n, dtype=np.int64)
    arrays = np.empty((3, n, 2))
    for j, p in enumerate(msg.points):
        ns = int(p.time_from_start.sec) * 1_000_000_000 + int(p.time_from_start.nanosec)
        if ns % dt_ns:
            raise ShapeError(f'{topic}.points[{j}].time_from_start: expected a multiple of '
                             f'{dt_ns} ns, got {ns} ns')
        ticks[j] = ns // dt_ns
        for i, (field, values) in enumerate((('positions', p.positions),
                                             ('velocities', p.velocities),
                                             ('accelerations', p.accelerations))):
            arrays[i, j] = _pick(values, count, order, f'{topic}.points[{j}].{field}')
    return ReferenceHorizonMsg(stamp_to_ns(msg.header.stamp), ticks, *arrays)


# --------------------------------------------------------------------------- command
def command_msg(torque_nm, sample_stamp_ns: int | None = None) -> Float64MultiArray:
    """ros2_control JointGroupEffortController format: data[i] -> joints[i], N m.

    Float64MultiArray has no header, so the stamp of the sample the command was
    computed from rides in ``layout.dim[0].label`` as ``'stamp_ns=<int>'``.
    ros2_control ignores the layout; our plant uses it to match commands to samples
    and to measure sensor-to-command latency.  Commands without it are accepted.
    """
    msg = Float64MultiArray()
    msg.data = [float(v) for v in torque_nm]
    if sample_stamp_ns is not None:
        msg.layout.dim = [MultiArrayDimension(label=f'{STAMP_LABEL}{int(sample_stamp_ns)}',
                                              size=2, stride=2)]
    return msg


def decode_command(msg: Float64MultiArray, topic: str = COMMANDS
                   ) -> tuple[np.ndarray, int | None]:
    """Torque (2,) [N m] and the sample stamp it answers (None if not given)."""
    torque = as_finite_vector(np.asarray(msg.data, dtype=float), 2, f'{topic}.data')
    stamp = None
    if msg.layout.dim:
        try:
            stamp = parse_stamp_label(msg.layout.dim[0].label)
        except ValueError:
            raise ShapeError(f'{topic}.layout.dim[0].label: expected stamp_ns=<int>, '
                             f'got {msg.layout.dim[0].label!r}') from None
    return torque, stamp


# ---------------------------------------------------------------------------- wrench
WRENCH_FRAME = 'handle'      # the frame of /interaction_wrench


def wrench_msg(stamp_ns: int, force_n) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = WRENCH_FRAME
    msg.wrench.force.x = float(force_n[0])
    msg.wrench.force.y = float(force_n[1])
    return msg


def decode_wrench(msg: WrenchStamped, topic: str = WRENCH) -> tuple[int, np.ndarray]:
    force = as_finite_vector(np.array([msg.wrench.force.x, msg.wrench.force.y]), 2,
                             f'{topic}.wrench.force')
    return stamp_to_ns(msg.header.stamp), force


# ---------------------------------------------------------------------------- status
def status_msg(values: dict, stamp_ns: int) -> JointState:
    """One controller step as named numbers: ``name`` = STATUS_FIELDS, ``position`` =
    their values, ``header.stamp`` = the sample the step answered (the command's stamp).

    JointState is the one standard message with a header and a name per value, so
    PlotJuggler (``/controller/status/z1_1/position``), Foxglove
    (``/controller/status.position[:]{name=="z1_1"}``) and rosbags readers plot and
    decode it by name, with no custom interface package.
    """
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(STATUS_FIELDS)
    msg.position = [float(values[name]) for name in STATUS_FIELDS]
    return msg


def decode_status(msg: JointState, topic: str = CONTROLLER_STATUS) -> dict:
    """{field: value} of STATUS_FIELDS, picked by name (others ignored)."""
    order = _joint_order(list(msg.name), topic, STATUS_FIELDS)
    values = np.asarray(msg.position, dtype=float)
    if values.shape != (len(msg.name),):
        raise ShapeError(f'{topic}.position: expected {len(msg.name)} values (one per '
                         f'name), got {values.shape}')
    return dict(zip(STATUS_FIELDS, values[order].tolist(), strict=True))


# ------------------------------------------------------------------ raw fast path
# Raw command sizes accepted for full deserialization [bytes of CDR]: the smallest
# Float64MultiArray holding 2 doubles (no layout), and a bound far above our own
# labelled command (68) or a ros2_control client's (36); anything outside is refused
# before deserializing (named ShapeError, counted).
COMMAND_MIN_BYTES = 36
COMMAND_MAX_BYTES = 512


class RawDecoder:
    """Decode raw (``raw=True``) /joint_states-like and command buffers: the fast
    layout at checked offsets (rehab_msgs_py.fastpath), anything else by full
    deserialization and the validating decoders above.  Counts both paths."""

    def __init__(self, joint_names=JOINT_NAMES):
        self.joint_names = tuple(joint_names)
        self.joints = JointStateCodec(joint_names)
        self.commands = CommandCodec()
        self.fast = 0
        self.slow = 0

    def joint_state(self, buf: bytes, topic: str, *, need_velocity: bool = False
                    ) -> JointSample:
        fast = self.joints.decode(buf)
        if fast is None:
            self.slow += 1
            return decode_joint_state(deserialize_checked(buf, JointState, topic), topic,
                                      need_velocity=need_velocity, names=self.joint_names)
        self.fast += 1
        stamp_ns, position, velocity = fast
        # plain floats first (cheap); the array checks only name the bad field
        if not (math.isfinite(position[0]) and math.isfinite(position[1])):
            as_finite_vector(np.array(position), 2, f'{topic}.position')
        if velocity is not None and all(v != v for v in velocity):   # all NaN: no sensor
            velocity = None
        if velocity is not None and not (math.isfinite(velocity[0])
                                         and math.isfinite(velocity[1])):
            as_finite_vector(np.array(velocity), 2, f'{topic}.velocity')
        position = np.array(position)
        velocity = None if velocity is None else np.array(velocity)
        if need_velocity and velocity is None:
            raise ShapeError(f'{topic}.velocity: expected 2 finite values (velocity sensor), '
                             f'got none')
        return JointSample(stamp_ns, position, velocity)

    def command(self, buf: bytes, topic: str = COMMANDS) -> tuple[np.ndarray, int | None]:
        fast = self.commands.decode(buf)
        if fast is None:
            # cheap refusals first (a flood of bad commands must cost little): a buffer
            # too short to hold two doubles, or longer than any command we accept
            if not COMMAND_MIN_BYTES <= len(buf) <= COMMAND_MAX_BYTES:
                raise ShapeError(f'{topic}: {len(buf)} bytes: a command is '
                                 f'{COMMAND_MIN_BYTES}..{COMMAND_MAX_BYTES} bytes of CDR '
                                 f'(2 doubles and a short layout)')
            self.slow += 1
            return decode_command(deserialize_checked(buf, Float64MultiArray, topic), topic)
        self.fast += 1
        torque = fast[0]
        if not (math.isfinite(torque[0]) and math.isfinite(torque[1])):
            raise NonFiniteError(f'{topic}.data: expected finite values, got {list(torque)}')
        if fast[1] is not None and fast[1] >= 2 ** 63:   # as parse_stamp_label: no overflow
            raise ShapeError(f'{topic}.layout.dim[0].label: expected stamp_ns < 2**63, '
                             f'got {fast[1]}')
        return np.array(torque), fast[1]


    def reference_horizon(self, buf: bytes, dt_ns: int, topic: str = REFERENCE
                          ) -> ReferenceHorizonMsg:
        """A /reference horizon from raw bytes: parsed and checked as whole arrays;
        anything unusual (another layout, a bad point) takes the typed path, which
        raises the named error of :func:`decode_reference_horizon`."""
        parsed = TrajectoryCdr.parse_runs(buf)
        horizon = None if parsed is None else _horizon_arrays(parsed, dt_ns, self.joint_names)
        if horizon is None:
            self.slow += 1
            return decode_reference_horizon(deserialize_checked(buf, JointTrajectory, topic),
                                            dt_ns, topic, names=self.joint_names)
        self.fast += 1
        return horizon


def _horizon_arrays(parsed, dt_ns: int, names) -> ReferenceHorizonMsg | None:
    """decode_reference_horizon on a buffer parsed into runs of points
    (TrajectoryCdr.parse_runs), as whole arrays; None if any check fails (the caller
    then decodes the typed message to name the error)."""
    stamp_ns, _frame, msg_names, runs = parsed
    if not runs or not msg_names:
        return None
    try:
        order = [msg_names.index(n) for n in names]
    except ValueError:
        return None
    count = len(msg_names)
    if any(seq.shape[1] != count for run in runs for seq in run.sequences[:3]):
        return None
    ns = np.concatenate([run.sec * 1_000_000_000 + run.nanosec for run in runs])
    if np.any(ns % dt_ns):
        return None
    values = [np.concatenate([run.sequences[i] for run in runs])[:, order] for i in range(3)]
    if not all(np.isfinite(v).all() for v in values):
        return None
    return ReferenceHorizonMsg(stamp_ns, ns // dt_ns, *values)


DESERIALIZE_RETRIES = {'count': 0}   # retries that succeeded (see deserialize_checked)


def deserialize_checked(buf: bytes, msg_type, topic: str):
    """``msg_type`` from CDR bytes, or MalformedMessageError naming the topic.

    A failure is tried once more before the message is refused: in CI, twice in
    about ten runs of the broadcaster-driver test, rclpy raised a TypeError on a valid
    164-byte JointState (the same bytes deserialize every time offline; cause not
    found).  A retry that succeeds is counted in ``DESERIALIZE_RETRIES``."""
    from rclpy.serialization import deserialize_message
    try:
        return deserialize_message(buf, msg_type)
    except Exception as first:   # rclpy raises RMWError (or a TypeError) on bad bytes
        try:
            msg = deserialize_message(buf, msg_type)
        except Exception:
            raise MalformedMessageError(
                f'{topic}: cannot deserialize {len(buf)} bytes as {msg_type.__name__}: '
                f'{type(first).__name__}: {first}'[:300]) from None
        DESERIALIZE_RETRIES['count'] += 1
        return msg


def decode_bool(buf: bytes, topic: str) -> bool:
    """A std_msgs/Bool from CDR bytes, or MalformedMessageError: garbage, and also a
    bool byte other than 0 or 1, which rclpy's deserialization reads as true (CDR
    allows only 0 and 1)."""
    msg = deserialize_checked(buf, Bool, topic)
    if len(buf) < 5 or buf[4] not in (0, 1):
        raise MalformedMessageError(f'{topic}: bool byte {buf[4:5].hex() or "missing"} is '
                                    f'neither 0 nor 1')
    return bool(msg.data)

"""Recorder node: every topic of the graph into a rosbag2 bag (version 9, MCAP storage).

What ``ros2 bag record`` would do, which has no PyPI wheel: rclpy raw
subscriptions deliver the serialized CDR bytes, and the pure-Python ``rosbags``
writer stores them unchanged, so the bag reads like one from rosbag2.

    python -m rehab_recording.recorder_node --ros-args --params-file config/rehab.yaml \
        --params-file config/scenarios.yaml -p runtime.bag_dir:=recordings/my_run \
        [-p runtime.clock:=wall] [-p runtime.params_file:=<merged params.yaml>]

``bringup.py --record [DIR]`` starts it for a run (see :class:`BringupRecording`).

What it records: every topic of the contract in :mod:`rehab_msgs_py.topics`
(:data:`TOPIC_TABLE`, a static table of names and types).  A topic gets a
connection in the bag when its publishers are seen (their offered QoS and type
hash go into metadata.yaml, as rosbag2 does) or when its first message arrives.

* **No loss in lockstep.**  Subscriptions are RELIABLE + KEEP_ALL (latched topics
  TRANSIENT_LOCAL).  They belong to a helper node that no executor spins: a taker
  thread waits on them with its own wait set, lets ``runtime.batch_period_s`` of
  messages collect, takes them all, orders them by reception time and writes them
  (also in a composed process, where a timer of the executor measured no faster:
  docs/benchmarks/switches.md).  Taking in batches costs about half
  the CPU of one executor callback per message.  The recorder announces itself on
  /rehab/ready only once each per-tick subscription is matched to its publisher
  (plus ``runtime.ready_grace_s`` so the publishers match it too), and bringup adds
  it to the plant's ``runtime.expect_ready``, so time starts only then.
* **Receive time.**  Each message is stored with the time it was received, as
  rosbag2 does.  With ``runtime.clock: sim`` that is *sim* time: the newest /clock
  value received before it (what ``ros2 bag record --use-sim-time`` does, but from
  the recorder's own reliable /clock subscription rather than rclpy's best-effort,
  depth-1 one).  ``ros2 bag play`` then replays a run at its simulated pace,
  consistent with the recorded /clock topic.  A tick's sample, published just
  before its /clock, carries the previous tick's time; messages before the first
  tick carry 0.  With ``runtime.clock: wall`` it is the DDS reception time (system
  clock, ns since the epoch).  Times never decrease in file order.
* **Losses are counted, never silent.**  Each per-tick topic has one publisher, so
  a gap in the DDS publication sequence numbers is a message lost before the
  recorder (counted as it happens, with a warning); at the end each per-tick topic
  must hold as many messages as the plant published (/rehab/run_info).  Both are on
  /diagnostics (status ``rehab/recorder/bag``), in the bag's custom data and in the
  ``recording`` object of the summary.  Falling behind is reported too: the time
  the oldest message of a batch waited (``lag_ms``) is on /diagnostics, with a
  warning above ``runtime.lag_warn_s``.
* **Clean close** on SIGINT/SIGTERM: the recorder keeps taking messages until its
  subscriptions have been idle for ``runtime.drain_idle_s`` (at most
  ``runtime.drain_max_s``), then writes the rest, its statistics and metadata.yaml
  (a second signal skips the wait).  bringup stops it after the other nodes.
* **SIGKILL**: the writer closes an MCAP chunk and flushes the file every
  ``runtime.flush_period_s`` (0.5 s), so a killed recorder loses at most the last
  half second.  ``scripts/repair_bag.py BAG`` rebuilds the MCAP summary and
  metadata.yaml from what is on disk.

Besides ``metadata.yaml`` and ``<bag>.mcap`` the bag directory holds
``rehab_run.json`` (the run settings, written at start so a killed recording still
has them) and ``params.yaml`` (a copy of ``runtime.params_file``, bringup's merged
parameter file).  The same texts are in metadata.yaml's ``custom_data``
(``rehab.run``, ``rehab.params_yaml``), with the recorder's statistics
(``rehab.recorder``).
"""
from __future__ import annotations

import json
import resource
import shutil
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from rehab_config.errors import ConfigError
from rehab_msgs_py import topics
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node
from rehab_recording.bag_format import (
    CUSTOM_PARAMS,
    CUSTOM_RECORDER,
    CUSTOM_RUN,
    PARAMS_FILE,
    RUN_FILE,
    STREAMED_TOPICS,
    default_bag_dir,
    expected_samples,
    per_tick_topics,
    run_settings,
    set_ros_distro,
)

__all__ = ['NODE_NAME', 'TopicSpec', 'TOPIC_TABLE', 'RecorderNode', 'main']

NODE_NAME = 'recorder'
INFINITE_NS = 2 ** 63 - 1


@dataclass(frozen=True)
class TopicSpec:
    name: str
    msgtype: str              # ROS 2 type name as rosbag2 writes it
    cls: type                 # rclpy message class (for the raw subscription)
    latched: bool = False     # TRANSIENT_LOCAL
    per_tick: str = ''        # '' | 'plant' (published by the plant each tick) | 'graph'
    stamp: str = ''           # how to read the tick stamp: 'header' | 'command' | ''
    offered: str = 'data'     # what our publishers offer (the contract): see offered_qos()


_DIAG_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)

TOPIC_TABLE: tuple[TopicSpec, ...] = (
    TopicSpec(topics.CLOCK, 'rosgraph_msgs/msg/Clock', Clock, per_tick='plant',
              stamp='header', offered='clock'),
    TopicSpec(topics.JOINT_STATES, 'sensor_msgs/msg/JointState', JointState, per_tick='plant',
              stamp='header'),
    TopicSpec(topics.GROUND_TRUTH, 'sensor_msgs/msg/JointState', JointState, per_tick='plant',
              stamp='header'),
    TopicSpec(topics.WRENCH, 'geometry_msgs/msg/WrenchStamped', WrenchStamped,
              per_tick='plant', stamp='header'),
    TopicSpec(topics.REFERENCE, 'trajectory_msgs/msg/JointTrajectory', JointTrajectory),
    TopicSpec(topics.OBSERVER_STATES, 'sensor_msgs/msg/JointState', JointState,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.COMMANDS, 'std_msgs/msg/Float64MultiArray', Float64MultiArray,
              per_tick='graph', stamp='command'),
    TopicSpec(topics.CONTROLLER_STATUS, 'sensor_msgs/msg/JointState', JointState,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
              offered='diagnostics'),
    TopicSpec(topics.READY, 'std_msgs/msg/String', String, latched=True,
              offered='latched'),
    TopicSpec(topics.ESTOP, 'std_msgs/msg/Bool', Bool, latched=True, offered='latched'),
    TopicSpec(topics.RUN_INFO, 'std_msgs/msg/String', String, latched=True,
              offered='latched'),
    TopicSpec(topics.SAFETY_STATE, 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
              latched=True, offered='latched'),
)
TABLE = {spec.name: spec for spec in TOPIC_TABLE}


def offered_qos(spec: TopicSpec, clock: str) -> QoSProfile:
    """The QoS our publishers of this topic offer (used when the graph cannot tell)."""
    if spec.offered == 'clock':
        return topics.QOS_CLOCK
    if spec.offered == 'latched':
        return topics.QOS_LATCHED
    if spec.offered == 'diagnostics':
        return _DIAG_QOS
    data_qos = getattr(topics, 'data_qos', None)
    return data_qos(clock) if data_qos is not None else topics.QOS_DATA


# ---------------------------------------------------------------------- QoS to bag
def _qos_time(duration) -> QosTime:
    ns = int(getattr(duration, 'nanoseconds', 0))
    ns = min(max(ns, 0), INFINITE_NS)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags' Qos (what metadata.yaml calls offered_qos_profiles)."""
    def enum(target, value, default):
        try:
            return target[value.name]
        except (KeyError, AttributeError):
            return default
    return Qos(
        history=enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


# ------------------------------------------------------------------- CDR peeking
def _endian(data: bytes) -> str:
    return '<' if len(data) > 1 and data[1] & 1 else '>'


def header_stamp_ns(data: bytes) -> int:
    """Stamp of a message that starts with builtin_interfaces/Time (Header or Clock)."""
    sec, nsec = struct.unpack_from(_endian(data) + 'iI', data, 4)
    return sec * 1_000_000_000 + nsec


def command_stamp_ns(data: bytes) -> int | None:
    """The ``stamp_ns=<int>`` label of a Float64MultiArray command (layout.dim[0].label)."""
    e = _endian(data)
    (count,) = struct.unpack_from(e + 'I', data, 4)
    if count == 0:
        return None
    (length,) = struct.unpack_from(e + 'I', data, 8)
    label = data[12:12 + max(length - 1, 0)].decode('utf-8', 'replace')
    if not label.startswith(topics.STAMP_LABEL):
        return None
    try:
        return int(label[len(topics.STAMP_LABEL):])
    except ValueError:
        return None


def string_data(data: bytes) -> str:
    """std_msgs/String payload."""
    (length,) = struct.unpack_from(_endian(data) + 'I', data, 4)
    return data[8:8 + max(length - 1, 0)].decode('utf-8', 'replace')


_MCAP_MESSAGE = struct.Struct('<BQHIQQ')   # opcode, record length, channel, seq, 2 times
_CHUNK_LIMIT = 2 ** 20                       # rosbags' McapWriter closes chunks at 1 MiB


def _fast_mcap_writer(writer: Writer):
    """``writer.write`` in a third of the time, for rosbags' MCAP storage.

    Does exactly what rosbags 0.11.9 ``Writer.write`` + ``McapWriter.write`` do for a
    bag without per-message compression (append a Message record to the pending chunk,
    index it, count it, close the chunk at 1 MiB; the chunk is compressed when it is
    closed), in one struct.pack instead of a BytesIO per message.
    Returns None (use ``writer.write``) for any other storage or version.
    """
    from importlib.metadata import version
    storage = writer.storage
    if (version('rosbags') != '0.11.9' or type(storage).__name__ != 'McapWriter'
            or getattr(storage, 'compression', None) not in ('', 'zstd')
            or not all(hasattr(storage, a) for a in ('chunk', 'channel_stats', 'close_chunk'))):
        return None
    pack = _MCAP_MESSAGE.pack
    counts = writer.counts
    stats = storage.channel_stats

    def write(connection, timestamp: int, data: bytes) -> None:
        cid = connection.id
        chunk = storage.chunk
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(pack(0x05, 22 + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        if timestamp < storage.message_start_time:
            storage.message_start_time = timestamp
        if timestamp > storage.message_end_time:
            storage.message_end_time = timestamp
        if timestamp < writer.min_timestamp:
            writer.min_timestamp = timestamp
        if timestamp > writer.max_timestamp:
            writer.max_timestamp = timestamp
        stats[cid] += 1
        counts[cid] += 1
        if bio.tell() > _CHUNK_LIMIT:
            storage.close_chunk()
    return write


def _cpu_s() -> float:
    """CPU time (user + system) of this process so far [s]."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return float(usage.ru_utime + usage.ru_stime)


# ------------------------------------------------------------------------- node
def _noop(_msg) -> None:
    """Never called: the taker thread takes the messages itself."""


class RecorderNode(RehabNode):
    """See the module docstring.  Threads: the executor (main) runs readiness,
    diagnostics and the drain check; the taker thread owns the subscriptions and the
    bag writer."""

    def __init__(self):
        super().__init__(NODE_NAME)
        rt = self.rt
        self.bag_dir = Path(rt.bag_dir or default_bag_dir())
        self.params_file = rt.params_file
        # how long messages collect before one take: fewer, larger batches cost less
        self.batch_period_s = rt.batch_period_s
        self.lag_warn_s = rt.lag_warn_s
        self.flush_period_s = rt.flush_period_s
        self.drain_idle_s = rt.drain_idle_s
        self.drain_max_s = rt.drain_max_s
        self.ready_grace_s = rt.ready_grace_s
        self.ready_timeout_s = rt.ready_timeout_s
        self._created = time.monotonic()
        self.settings = run_settings(self.cfg, self.clock_mode)
        self.per_tick = per_tick_topics(self.cfg.run.mode, self.clock_mode)
        self._must_match = [*self.per_tick, *STREAMED_TOPICS]
        self.sim = self.clock_mode == 'sim'
        self.finished = False
        if self.sim:
            # Diagnostics carry sim time, as every other node's do, without a 1 kHz
            # /clock subscription in Python: this node's ROS clock follows the /clock
            # messages it records (what rclpy's TimeSource does per message), set by a
            # timer of the executor thread only (never from the taker thread).
            self.get_clock()._set_ros_time_is_active(True)
            self.get_clock().set_ros_time_override(Time(nanoseconds=0))
            self._clock_set_ns = 0

        # --- the bag (opened now, so a bad path fails before the run starts)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        self.compression = rt.bag_compression
        if self.compression not in ('zstd', 'none'):
            raise ConfigError(f'runtime.bag_compression: expected zstd or none, got '
                              f'{self.compression!r}')
        if self.compression == 'zstd':
            # MCAP chunk compression, as rosbag2's mcap plugin writes it (metadata.yaml
            # then says compression_mode ''); Foxglove, ros2 bag, rosbags and mcap read it
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        (self.bag_dir / RUN_FILE).write_text(json.dumps(self.settings, indent=2) + '\n')
        self.params_text = ''
        if self.params_file:
            shutil.copyfile(self.params_file, self.bag_dir / PARAMS_FILE)
            self.params_text = Path(self.params_file).read_text()
        self._fast_write = _fast_mcap_writer(self.writer)
        self.connections: dict[str, Any] = {}
        self.offered: dict[str, list[Qos]] = {}    # topic -> publishers' QoS (graph)
        self.type_hash: dict[str, str] = {}
        self.single_publisher: set[str] = set()    # per-tick topics with one writer

        # --- counters (written by the taker thread, read for diagnostics)
        # per TOPIC_TABLE index, for the hot loop
        self._count_by_index = [0] * len(TOPIC_TABLE)
        self._conn_by_index: list = [None] * len(TOPIC_TABLE)
        self._last_seq: list = [None] * len(TOPIC_TABLE)
        self._track_seq = [False] * len(TOPIC_TABLE)    # set once publishers are known
        self._tick_check = [False] * len(TOPIC_TABLE)   # fallback without sequence numbers
        self._clock_index = next(i for i, t in enumerate(TOPIC_TABLE) if t.name == topics.CLOCK)
        self._run_info_index = next(i for i, t in enumerate(TOPIC_TABLE)
                                    if t.name == topics.RUN_INFO)
        stamped = [t for t in self.per_tick if TABLE[t].stamp]
        self.tick_gaps = dict.fromkeys(stamped, 0)     # sim time: ticks missing in order
        self.duplicates = dict.fromkeys(stamped, 0)
        self.seq_gaps = dict.fromkeys(self.per_tick, 0)  # DDS sequence numbers skipped
        self._last_tick: dict[str, int] = {}
        self.run_info: dict | None = None
        self.missing: dict[str, int] | None = None
        self.sim_now_ns = 0
        self.last_stamp_ns = 0
        self.bytes_written = 0
        self.backlog = 0                 # messages found waiting at the last take
        self.backlog_peak = 0
        self.lag_ms = 0.0                # reception -> take, oldest of the last batch
        self.lag_peak_ms = 0.0
        self.batches = 0
        self.last_message_perf = time.perf_counter()
        self.write_error: str | None = None
        self.taker_cpu_s = 0.0
        self.take_cpu_s = 0.0
        self._held: list = []
        self._stop = threading.Event()
        self._drain_since: float | None = None
        self._signals = 0
        self.closed = False

        # --- subscriptions, on a helper node the executor never sees: the taker
        # thread waits on them with its own wait set and takes in batches, which
        # costs about half the CPU of one executor callback per message
        self.sub_node = rclpy.create_node(f'{NODE_NAME}_subscriptions', context=self.context,
                                          start_parameter_services=False)
        self.subs = {}
        for spec in TOPIC_TABLE:
            qos = QoSProfile(
                depth=1000, history=HistoryPolicy.KEEP_ALL,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.latched
                            else DurabilityPolicy.VOLATILE))
            self.subs[spec.name] = self.sub_node.create_subscription(
                spec.cls, spec.name, _noop, qos, raw=True)
        self._matched_since: float | None = None
        self._match_timer = self.create_timer(0.05, self._check_matched, clock=self.steady)
        self._bag_diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(1.0, self.publish_bag_diagnostics, clock=self.steady)
        self.create_timer(0.05, self._check_drained, clock=self.steady)
        if self.sim:
            self.create_timer(0.1, self._follow_sim_time, clock=self.steady)
        self._entries = [(i, spec, self.subs[spec.name]) for i, spec in enumerate(TOPIC_TABLE)]
        self._last_flush = time.monotonic()
        self._warned_at = 0.0
        self._thread = threading.Thread(target=self._take_loop, name='bag-taker',
                                        daemon=True)
        self._thread.start()
        if rt.drain_on_signal:
            signal.signal(signal.SIGINT, self._on_signal)
            signal.signal(signal.SIGTERM, self._on_signal)
        self.get_logger().info(
            f'recording to {self.bag_dir} ({self.clock_mode} time); per-tick topics '
            f'{self.per_tick}')

    # ------------------------------------------------------------- readiness
    def _check_matched(self) -> None:
        """Ready once every per-tick (and streamed) subscription is matched."""
        unmatched = [t for t in self._must_match if self.subs[t].get_publisher_count() < 1]
        now = time.monotonic()
        if unmatched and now - self._created > self.ready_timeout_s:
            # e.g. a hardware driver has no /plant/ground_truth: record what there is
            self.get_logger().warning(f'no publisher of {unmatched} after '
                                      f'{self.ready_timeout_s:g} s; recording the rest')
            self._match_timer.cancel()
            self.snapshot_publishers()
            self.announce_ready_when_connected(
                {}, {t: 1 for t in self._must_match if t not in unmatched})
            return
        if unmatched:
            self._matched_since = None
            return
        if self._matched_since is None:
            self._matched_since = now
            return
        if now - self._matched_since < self.ready_grace_s:
            return   # give the publishers' side time to match us as well
        self._match_timer.cancel()
        self.snapshot_publishers()
        self.announce_ready_when_connected({}, {t: 1 for t in self._must_match})

    def snapshot_publishers(self) -> None:
        """Publishers' offered QoS and type hash, for the bag's topic metadata."""
        for name in TABLE:
            try:
                infos = self.get_publishers_info_by_topic(name)
            except Exception:   # graph query failed: fall back to the contract
                continue
            if infos:
                self.offered[name] = [bag_qos(info.qos_profile) for info in infos]
                text = str(infos[0].topic_type_hash)
                if text.startswith('RIHS01_'):
                    self.type_hash[name] = text
                if len(infos) == 1 and name in self.per_tick:
                    self.single_publisher.add(name)
        for index, spec in enumerate(TOPIC_TABLE):
            self._track_seq[index] = spec.name in self.single_publisher
            # several publishers share one sequence-number space per writer only
            self._tick_check[index] = (self.sim and spec.name in self.tick_gaps
                                       and spec.name not in self.single_publisher)

    # ------------------------------------------------------------ taker thread
    def _take_loop(self) -> None:
        try:
            self._take_loop_inner()
        except Exception as err:   # kept for on_shutdown; never die silently
            self.write_error = f'{type(err).__name__}: {err}'
            self.get_logger().error(f'bag writer failed: {self.write_error}')
        finally:
            self.taker_cpu_s = time.thread_time()

    def _take_loop_inner(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        entries = self._entries
        with self.context.handle:
            wait_set = _rclpy.WaitSet(len(entries), 0, 0, 0, 0, 0, self.context.handle)
        while True:
            stopping = self._stop.is_set()
            try:
                if not stopping:
                    wait_set.clear_entities()
                    for _i, _spec, sub in entries:
                        wait_set.add_subscription(sub.handle)
                    wait_set.wait(50_000_000)                      # GIL released
                    if wait_set.get_ready_entities('subscription') and self.batch_period_s > 0:
                        time.sleep(self.batch_period_s)            # let a batch accumulate
                cutoff = time.time_ns()
                batch = self._take_all(entries)
            except Exception:
                if self.context.ok():
                    raise
                stopping, cutoff, batch = True, None, []   # the context is gone: finish
            self._write_batch(batch, None if stopping else cutoff)
            self._housekeeping()
            if stopping:
                break

    def _housekeeping(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period_s:
            self._flush()
            self._last_flush = now
        if self.lag_ms > self.lag_warn_s * 1e3 and now - self._warned_at > 1.0:
            self._warned_at = now
            self.get_logger().warning(
                f'falling behind: messages wait {self.lag_ms:.0f} ms to be taken '
                f'({self.backlog} at once)')

    def _take_all(self, entries) -> list:
        """Every message waiting in every subscription: (received ns, index, seq, bytes)."""
        batch = []
        for index, spec, sub in entries:
            handle = sub.handle
            with handle:
                while True:
                    taken = handle.take_message(spec.cls, True)
                    if taken is None:
                        break
                    data, info = taken
                    batch.append((info.get('received_timestamp') or time.time_ns(), index,
                                  info.get('publication_sequence_number'), data))
        return batch

    def _write_batch(self, batch: list, cutoff: int | None) -> None:
        """Write in reception order; messages received after ``cutoff`` wait for the
        next batch, which may still hold older ones from a subscription taken later."""
        if self._held:
            batch = self._held + batch
            self._held = []
        if not batch:
            self.backlog = 0
            return
        batch.sort(key=lambda m: m[0])
        if cutoff is not None:
            keep = len(batch)
            while keep and batch[keep - 1][0] > cutoff:
                keep -= 1
            self._held = batch[keep:]
            batch = batch[:keep]
        self.batches += 1
        self.backlog = len(batch)
        self.backlog_peak = max(self.backlog_peak, self.backlog)
        if batch:
            self.lag_ms = (time.time_ns() - batch[0][0]) * 1e-6
            self.lag_peak_ms = max(self.lag_peak_ms, self.lag_ms)
            self.last_message_perf = time.perf_counter()
        write = self._fast_write or self.writer.write
        conns, counts, last_seq = self._conn_by_index, self._count_by_index, self._last_seq
        track_seq, clock_index, sim = self._track_seq, self._clock_index, self.sim
        run_info_index = self._run_info_index
        sim_now, last_stamp, nbytes = self.sim_now_ns, self.last_stamp_ns, 0
        for n, (received, index, seq, data) in enumerate(batch):
            if sim:
                if index == clock_index:
                    try:
                        sim_now = max(sim_now, header_stamp_ns(data))
                    except struct.error:
                        pass
                stamp = sim_now
            else:
                stamp = received
            if stamp < last_stamp:
                stamp = last_stamp                   # keep file order monotonic
            last_stamp = stamp
            conn = conns[index]
            if conn is None:
                conn = conns[index] = self._connection(TOPIC_TABLE[index].name)
            write(conn, stamp, data)
            counts[index] += 1
            nbytes += len(data)
            if track_seq[index]:
                if seq is None:                      # no sequence numbers from this rmw
                    self._no_sequence_numbers(index)
                else:
                    last = last_seq[index]
                    if last is not None and seq != last + 1:
                        self._sequence_gap(index, last, seq)
                    last_seq[index] = seq
            if self._tick_check[index]:
                self._track_tick(index, data)
            elif index == run_info_index:
                self.sim_now_ns, self.last_stamp_ns = sim_now, last_stamp
                self._on_run_info(data)
            if n & 63 == 63:
                time.sleep(0)                        # let the executor thread in
        self.sim_now_ns, self.last_stamp_ns = sim_now, last_stamp
        self.bytes_written += nbytes

    @property
    def written(self) -> dict[str, int]:
        return {spec.name: n for spec, n in zip(TOPIC_TABLE, self._count_by_index, strict=True)}

    def _no_sequence_numbers(self, index: int) -> None:
        self._track_seq[index] = False
        self._tick_check[index] = self.sim and TOPIC_TABLE[index].name in self.tick_gaps

    def _sequence_gap(self, index: int, last: int, seq: int) -> None:
        name = TOPIC_TABLE[index].name
        if seq > last + 1:
            self.seq_gaps[name] += seq - last - 1
            self.get_logger().warning(f'{name}: {seq - last - 1} messages lost before the '
                                      f'recorder', throttle_duration_sec=1.0)

    def _track_tick(self, index: int, data: bytes) -> None:
        """Sim time without DDS sequence numbers: count gaps in the tick sequence."""
        spec = TOPIC_TABLE[index]
        name = spec.name
        try:
            stamp = header_stamp_ns(data) if spec.stamp == 'header' else command_stamp_ns(data)
        except struct.error:
            return
        if stamp is None:
            return
        tick = topics.tick_from_ns(stamp, 0, self.dt_ns)
        last = self._last_tick.get(name, -1)
        if tick > last + 1:
            self.tick_gaps[name] += tick - last - 1
            self.get_logger().warning(f'{name}: ticks {last + 1}..{tick - 1} missing from '
                                      f'the recording', throttle_duration_sec=1.0)
        elif tick <= last:
            self.duplicates[name] += 1
            return
        self._last_tick[name] = tick

    def _connection(self, name: str):
        conn = self.connections.get(name)
        if conn is None:
            spec = TABLE[name]
            offered = self.offered.get(name) or [bag_qos(offered_qos(spec, self.clock_mode))]
            msgdef, _ = self.typestore.generate_msgdef(spec.msgtype, ros_version=2)
            # the publisher's own type hash when the graph told us, as rosbag2 records it
            rihs01 = self.type_hash.get(name) or self.typestore.hash_rihs01(spec.msgtype)
            conn = self.writer.add_connection(name, spec.msgtype, msgdef=msgdef, rihs01=rihs01,
                                              offered_qos_profiles=offered)
            self.connections[name] = conn
        return conn

    def _on_run_info(self, data: bytes) -> None:
        try:
            self.run_info = json.loads(string_data(data))
        except (ValueError, struct.error):
            return
        self.missing = self.count_missing()
        dropped = self.dropped()
        if dropped:
            self.get_logger().warning(f'{dropped} per-tick messages missing from the recording: '
                                      f'{ {t: n for t, n in self.missing.items() if n} }')
        self.publish_bag_diagnostics()

    def count_missing(self) -> dict[str, int] | None:
        """Per-tick topic -> samples the plant published minus messages in the bag."""
        if not self.run_info:
            return None
        return {t: expected_samples(self.run_info) - self.written[t] for t in self.per_tick}

    def dropped(self) -> int:
        """Messages lost between the publishers and the bag (best estimate so far)."""
        online = sum(self.seq_gaps.values())
        if self.sim:
            online = max(online, sum(self.tick_gaps.values()))
        if self.missing is None:
            return online
        plant = sum(max(n, 0) for t, n in self.missing.items() if TABLE[t].per_tick == 'plant')
        commands = 0
        if topics.COMMANDS in self.per_tick:
            commands = max(0, int(self.run_info.get('commands_received', 0))
                           - self.written[topics.COMMANDS])
        return max(online, plant + commands)

    def _flush(self) -> None:
        """Close the MCAP chunk and flush: a SIGKILL loses at most one flush period."""
        storage = getattr(self.writer, 'storage', None)
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and hasattr(storage, 'close_chunk') and chunk.msgs:
            storage.close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()

    # ------------------------------------------------------------ diagnostics
    def diagnostic_values(self) -> dict:
        return {'messages': sum(self.written.values()), 'backlog': self.backlog,
                'lag_ms': f'{self.lag_ms:.1f}', 'dropped': self.dropped()}

    def stats(self) -> dict:
        return {
            'bag': str(self.bag_dir), 'clock': self.clock_mode,
            'messages': {t: n for t, n in self.written.items() if n or t in self.connections},
            'per_tick_topics': self.per_tick, 'missing': self.count_missing(),
            'sequence_gaps': self.seq_gaps,
            'tick_gaps': self.tick_gaps if self.sim else None,
            'duplicates': self.duplicates if self.sim else None,
            'dropped': self.dropped(), 'backlog_peak': self.backlog_peak,
            'lag_peak_ms': round(self.lag_peak_ms, 3), 'batches': self.batches,
            'bytes_payload': self.bytes_written, 'cpu_s': round(_cpu_s(), 3),
            'taker_cpu_s': round(self.taker_cpu_s, 3), 'take_cpu_s': round(self.take_cpu_s, 3),
            'write_error': self.write_error,
        }

    def publish_bag_diagnostics(self) -> None:
        if self.sim:
            self._follow_sim_time()
        dropped = self.dropped()
        level, message = DiagnosticStatus.OK, 'recording'
        if self.lag_ms > self.lag_warn_s * 1e3:
            level, message = DiagnosticStatus.WARN, f'falling behind: {self.lag_ms:.0f} ms'
        if dropped:
            level, message = DiagnosticStatus.WARN, f'{dropped} messages missing'
        if self.write_error:
            level, message = DiagnosticStatus.ERROR, f'writer failed: {self.write_error}'
        values = {'bag': str(self.bag_dir), 'backlog': self.backlog,
                  'backlog_peak': self.backlog_peak, 'lag_ms': f'{self.lag_ms:.1f}',
                  'lag_peak_ms': f'{self.lag_peak_ms:.1f}', 'dropped': dropped,
                  'messages_total': sum(self.written.values()),
                  'bytes_payload': self.bytes_written}
        values.update({f'count{t}': n for t, n in self.written.items() if n})
        values.update({f'sequence_gaps{t}': n for t, n in self.seq_gaps.items() if n})
        if self.sim:
            values.update({f'tick_gaps{t}': n for t, n in self.tick_gaps.items() if n})
        if self.missing is not None:
            values.update({f'missing{t}': n for t, n in self.missing.items()})
        status = DiagnosticStatus(level=level, name=f'rehab/{NODE_NAME}/bag', hardware_id='rehab',
                                  message=message,
                                  values=[KeyValue(key=str(k), value=str(v))
                                          for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._bag_diag_pub.publish(msg)
        except Exception:   # context already shut down
            pass

    # ------------------------------------------------------------- shutdown
    def _on_signal(self, signum, _frame) -> None:
        """First signal: keep taking messages until idle, then finish; second: now."""
        self._signals += 1
        if self._signals > 1:
            self.finished = True
            return
        self._drain_since = time.perf_counter()

    def _follow_sim_time(self) -> None:
        now = self.sim_now_ns
        if now != self._clock_set_ns:
            self._clock_set_ns = now
            self.get_clock().set_ros_time_override(Time(nanoseconds=now))

    def _check_drained(self) -> None:
        if self._drain_since is None or self.finished:
            return
        now = time.perf_counter()
        idle = now - self.last_message_perf >= self.drain_idle_s
        if idle or now - self._drain_since >= self.drain_max_s:
            self.finished = True

    def on_shutdown(self) -> None:
        if self.closed:
            return
        self._stop.set()
        self._thread.join()      # it takes and writes what is left, then ends
        self.closed = True
        # topics whose publishers were seen but which carried no message still get
        # an entry in metadata.yaml, as rosbag2 does
        for name in self.offered:
            if name not in self.connections:
                self._connection(name)
        self.missing = self.count_missing()
        stats = self.stats()
        self.writer.set_custom_data(CUSTOM_RUN, json.dumps(self.settings, sort_keys=True))
        self.writer.set_custom_data(CUSTOM_RECORDER, json.dumps(
            {k: v for k, v in stats.items() if k != 'bag'}, sort_keys=True))
        if self.params_text:
            self.writer.set_custom_data(CUSTOM_PARAMS, self.params_text)
        self.writer.close()
        set_ros_distro(self.bag_dir)
        total = sum(self.written.values())
        self.get_logger().info(f'bag closed: {self.bag_dir} ({total} messages, '
                               f'{stats["dropped"]} dropped, backlog peak {self.backlog_peak}, '
                               f'lag peak {self.lag_peak_ms:.1f} ms, cpu {stats["cpu_s"]:.2f} s)')
        self.write_log({}, stats)
        self.sub_node.destroy_node()
        if self.write_error:
            raise RuntimeError(f'bag writer failed: {self.write_error}')


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, RecorderNode, args)


if __name__ == '__main__':
    sys.exit(main())

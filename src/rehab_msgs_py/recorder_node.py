"""Recorder node: every topic of the graph into a rosbag2 bag (version 9, MCAP storage).

What ``ros2 bag record`` would do, which has no PyPI wheel: rclpy raw
subscriptions deliver the serialized CDR bytes, and the pure-Python ``rosbags``
writer stores them unchanged, so the bag plays and reads like one from rosbag2.

    python -m rehab_msgs_py.recorder_node --ros-args --params-file config/rehab.yaml \
        -p runtime.bag_dir:=recordings/my_run [-p runtime.clock:=wall]

What it records: every topic of the contract in :mod:`rehab_msgs_py.topics`
(:data:`TOPIC_TABLE`), with the types and QoS of that contract.  A topic gets a
connection in the bag when a publisher of it is seen or its first message arrives.

* **No loss in lockstep.**  Subscriptions are RELIABLE + KEEP_ALL (latched topics
  TRANSIENT_LOCAL), so every tick's message on every per-tick topic is kept.  The
  callback only appends ``(topic, time, bytes)`` to a queue; a writer thread writes
  the queue in batches.  The recorder announces itself on /rehab/ready only when
  each of its per-tick subscriptions is matched to its publisher (plus a short grace
  so the publishers match it too), and bringup makes the plant wait for it.
* **Receive time.**  Each message is stored with the time it arrived, as rosbag2
  does.  With ``runtime.clock: sim`` that is *sim* time: the newest /clock value this
  recorder had received when the message arrived (what ``ros2 bag record
  --use-sim-time`` does, but from the recorder's own reliable /clock subscription
  instead of rclpy's best-effort, depth-1 one).  ``ros2 bag play`` then replays the
  run at its simulated pace (1 kHz), consistent with the recorded /clock topic;
  messages before the first tick get time 0.  With ``runtime.clock: wall`` it is
  the system time (ns since the epoch).  Times never decrease in file order.
* **Falling behind** is reported, never silent: the queue length is on
  /diagnostics (``rehab/recorder/bag``), a warning is logged while it exceeds
  ``runtime.queue_warn`` messages, and messages beyond ``runtime.queue_max`` are
  counted as ``queue_overflow`` (the only way the recorder itself drops anything).
* **Drops** between the publishers and the recorder (possible in wall-clock runs)
  are counted: each per-tick topic must hold ``ticks_completed`` messages (from the
  plant's /rehab/run_info); in sim time, gaps in the tick sequence are also counted
  as they happen.  Both go to /diagnostics and into the bag's custom data.
* **Clean close** on SIGINT/SIGTERM: the recorder keeps taking messages until its
  subscriptions have been idle for ``runtime.drain_idle_s`` (at most
  ``runtime.drain_max_s``), then writes the queue, the summary and metadata.yaml.
  A second signal skips the wait.
* **SIGKILL**: the writer closes an MCAP chunk and flushes the file every
  ``runtime.flush_period_s`` (0.5 s), so a killed recorder loses at most the last
  half second.  ``scripts/repair_bag.py BAG`` rebuilds the MCAP summary and
  metadata.yaml from what is on disk.

Besides ``<bag>/metadata.yaml`` and ``<bag>/<bag>.mcap`` the bag directory holds
``rehab_run.json`` (the run settings, written at start so a killed recording still
has them) and ``params.yaml`` (a copy of ``runtime.params_file``, bringup's merged
parameter file).  The same texts are in metadata.yaml's ``custom_data``.
"""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from rehab_msgs_py import topics
from rehab_msgs_py.node_common import RehabNode, run_node

__all__ = ['NODE_NAME', 'TopicSpec', 'TOPIC_TABLE', 'per_tick_topics', 'RecorderNode',
           'default_bag_dir', 'run_settings', 'BringupRecording', 'main']

NODE_NAME = 'recorder'
RUN_FILE = 'rehab_run.json'          # side files in the bag directory
PARAMS_FILE = 'params.yaml'
CUSTOM_RUN = 'rehab.run'             # keys of metadata.yaml custom_data
CUSTOM_RECORDER = 'rehab.recorder'
CUSTOM_PARAMS = 'rehab.params_yaml'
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
    TopicSpec(topics.REFERENCE, 'trajectory_msgs/msg/JointTrajectory', JointTrajectory,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.OBSERVER_STATES, 'sensor_msgs/msg/JointState', JointState,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.COMMANDS, 'std_msgs/msg/Float64MultiArray', Float64MultiArray,
              per_tick='graph', stamp='command'),
    TopicSpec(topics.CONTROLLER_STATUS, 'std_msgs/msg/Float64MultiArray', Float64MultiArray,
              per_tick='graph'),
    TopicSpec(topics.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
              offered='diagnostics'),
    TopicSpec(topics.READY, 'std_msgs/msg/String', String, latched=True,
              offered='latched'),
    TopicSpec(topics.ESTOP, 'std_msgs/msg/Bool', Bool, latched=True, offered='latched'),
    TopicSpec(topics.RUN_INFO, 'std_msgs/msg/String', String, latched=True,
              offered='latched'),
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


def per_tick_topics(mode: str, clock: str) -> list[str]:
    """Topics that carry exactly one message per tick in a run of this mode and clock."""
    out = []
    for spec in TOPIC_TABLE:
        if not spec.per_tick:
            continue
        if spec.name == topics.CLOCK and clock != 'sim':
            continue
        if spec.name == topics.OBSERVER_STATES and mode != 'output_feedback':
            continue
        out.append(spec.name)
    return out


def default_bag_dir(root: Path | str = 'recordings') -> Path:
    """``recordings/rosbag2_<YYYY_MM_DD-HH_MM_SS>``, rosbag2's naming."""
    return Path(root) / time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def run_settings(cfg, clock: str) -> dict[str, Any]:
    """What the bag analysis needs to compute the same summary as the live run."""
    run = cfg.run
    return {'mode': run.mode, 'scenario': run.scenario, 'gains': run.gains,
            'duration_s': run.duration_s, 'settle_s': run.settle_s,
            'latency_ms': run.latency_ms,
            'stability_error_bound_rad': run.stability_error_bound_rad,
            'clock': clock, 'rate_hz': cfg.rate_hz, 'dt_ns': int(round(cfg.dt_s * 1e9)),
            'ticks': cfg.ticks, 'uses_observer': run.mode == 'output_feedback'}


def expected_samples(run_info: dict) -> int:
    """Samples the plant published: every tick in lockstep; in wall time the ticks it
    had to skip (late wake-ups) are integrated but not published."""
    ticks = int(run_info.get('ticks_completed', 0))
    return int(run_info.get('samples_published', ticks))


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
        rt = self.runtime
        self.bag_dir = Path(str(rt.get('bag_dir', '')) or default_bag_dir())
        self.params_file = str(rt.get('params_file', ''))
        self.batch_period_s = float(rt.get('batch_period_s', 0.01))
        self.lag_warn_s = float(rt.get('lag_warn_s', 0.5))
        self.flush_period_s = float(rt.get('flush_period_s', 0.5))
        self.drain_idle_s = float(rt.get('drain_idle_s', 0.3))
        self.drain_max_s = float(rt.get('drain_max_s', 5.0))
        self.ready_grace_s = float(rt.get('ready_grace_s', 0.25))
        nice = int(rt.get('nice', 0))
        if nice:
            os.nice(nice)
        self.settings = run_settings(self.cfg, self.clock_mode)
        self.per_tick = per_tick_topics(self.cfg.run.mode, self.clock_mode)
        self.sim = self.clock_mode == 'sim'
        self.finished = False

        # --- the bag (opened now, so a bad path fails before the run starts)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        (self.bag_dir / RUN_FILE).write_text(json.dumps(self.settings, indent=2) + '\n')
        self.params_text = ''
        if self.params_file:
            shutil.copyfile(self.params_file, self.bag_dir / PARAMS_FILE)
            self.params_text = Path(self.params_file).read_text()
        self.connections: dict[str, Any] = {}
        self.offered: dict[str, list[Qos]] = {}    # topic -> publishers' QoS (graph)
        self.type_hash: dict[str, str] = {}
        self.single_publisher: set[str] = set()    # per-tick topics with one writer

        # --- counters (written by the taker thread, read for diagnostics)
        self.written = dict.fromkeys(TABLE, 0)
        stamped = [t for t in self.per_tick if TABLE[t].stamp]
        self.tick_gaps = dict.fromkeys(stamped, 0)     # sim time: ticks missing in order
        self.duplicates = dict.fromkeys(stamped, 0)
        self.seq_gaps = dict.fromkeys(self.per_tick, 0)  # DDS sequence numbers skipped
        self._last_tick: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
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
        self._thread = threading.Thread(target=self._take_loop, name='bag-taker', daemon=True)
        self._thread.start()
        if str(rt.get('drain_on_signal', 'true')).lower() not in ('false', '0', 'no'):
            signal.signal(signal.SIGINT, self._on_signal)
            signal.signal(signal.SIGTERM, self._on_signal)
        self.get_logger().info(
            f'recording to {self.bag_dir} ({self.clock_mode} time); per-tick topics '
            f'{self.per_tick}')

    # ------------------------------------------------------------- readiness
    def _check_matched(self) -> None:
        """Ready once every per-tick subscription is matched to its publisher."""
        matched = all(self.subs[t].get_publisher_count() >= 1 for t in self.per_tick)
        now = time.monotonic()
        if not matched:
            self._matched_since = None
            return
        if self._matched_since is None:
            self._matched_since = now
            return
        if now - self._matched_since < self.ready_grace_s:
            return   # give the publishers' side time to match us as well
        self._match_timer.cancel()
        self.snapshot_publishers()
        self.announce_ready_when_connected({}, {t: 1 for t in self.per_tick})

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
        entries = [(i, spec, self.subs[spec.name]) for i, spec in enumerate(TOPIC_TABLE)]
        with self.context.handle:
            wait_set = _rclpy.WaitSet(len(entries), 0, 0, 0, 0, 0, self.context.handle)
        last_flush = time.monotonic()
        warned_at = 0.0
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
            now = time.monotonic()
            if now - last_flush >= self.flush_period_s:
                self._flush()
                last_flush = now
            if self.lag_ms > self.lag_warn_s * 1e3 and now - warned_at > 1.0:
                warned_at = now
                self.get_logger().warning(
                    f'falling behind: messages wait {self.lag_ms:.0f} ms to be taken '
                    f'({self.backlog} at once)')
            if stopping:
                break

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
        write = self.writer.write
        for received, index, seq, data in batch:
            spec = TOPIC_TABLE[index]
            name = spec.name
            if self.sim:
                if name == topics.CLOCK:
                    try:
                        self.sim_now_ns = max(self.sim_now_ns, header_stamp_ns(data))
                    except struct.error:
                        pass
                stamp = self.sim_now_ns
            else:
                stamp = received
            if stamp < self.last_stamp_ns:
                stamp = self.last_stamp_ns           # keep file order monotonic
            self.last_stamp_ns = stamp
            write(self.connections.get(name) or self._connection(name), stamp, data)
            self.written[name] += 1
            self.bytes_written += len(data)
            if spec.per_tick:
                self._track(name, spec, seq, data)
            elif name == topics.RUN_INFO:
                self._on_run_info(data)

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

    def _track(self, name: str, spec: TopicSpec, seq: int | None, data: bytes) -> None:
        """Count losses as they happen: DDS sequence gaps (one publisher), tick gaps."""
        if seq is not None and name in self.single_publisher:
            last = self._last_seq.get(name)
            if last is not None and seq > last + 1:
                self.seq_gaps[name] += seq - last - 1
                self.get_logger().warning(f'{name}: {seq - last - 1} messages lost before '
                                          f'the recorder', throttle_duration_sec=1.0)
            self._last_seq[name] = seq
        if not self.sim or name not in self.tick_gaps:
            return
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
            'taker_cpu_s': round(self.taker_cpu_s, 3), 'write_error': self.write_error,
        }

    def publish_bag_diagnostics(self) -> None:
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
        self.closed = True
        self._stop.set()
        self._thread.join()      # it takes and writes what is left, then ends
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
        total = sum(self.written.values())
        self.get_logger().info(f'bag closed: {self.bag_dir} ({total} messages, '
                               f'{stats["dropped"]} dropped, backlog peak {self.backlog_peak}, '
                               f'lag peak {self.lag_peak_ms:.1f} ms, cpu {stats["cpu_s"]:.2f} s)')
        self.write_log({}, stats)
        self.sub_node.destroy_node()
        if self.write_error:
            raise RuntimeError(f'bag writer failed: {self.write_error}')


def main(args=None) -> int:
    return run_node(NODE_NAME, RecorderNode, args)


# --------------------------------------------------------------------- bringup
class BringupRecording:
    """What ``bringup.py --record`` adds: one more supervised process, stopped last.

    The recorder runs in its own Supervisor so bringup can stop it only after the
    plant and the others have exited (it must get /rehab/run_info), also with
    ``--composed``.
    """

    def __init__(self, bag_dir: Path, params_file: Path, run_dir: Path, clock: str):
        self.bag_dir = Path(bag_dir)
        self.params_file = params_file
        self.run_dir = run_dir
        self.clock = clock
        self.supervisor = None
        if self.bag_dir.exists():
            raise FileExistsError(f'{self.bag_dir} exists already; rosbag2 will not overwrite')

    @staticmethod
    def add_argument(parser) -> None:
        parser.add_argument('--record', nargs='?', const='', default=None, type=str,
                            metavar='DIR',
                            help='record every topic into a rosbag2 (MCAP) bag in DIR '
                                 '(default recordings/rosbag2_<date-time>)')

    @classmethod
    def from_args(cls, args, params_file: Path, run_dir: Path) -> BringupRecording | None:
        if args.record is None:
            return None
        bag = Path(args.record) if args.record else default_bag_dir()
        return cls(bag, params_file, run_dir, args.clock)

    def expect_in(self, specs) -> None:
        """Make the plant (or the composed process) wait for the recorder."""
        for spec in specs:
            if 'runtime.expect_ready' in spec.parameters:
                names = [n for n in spec.parameters['runtime.expect_ready'].split(',') if n]
                spec.parameters['runtime.expect_ready'] = ','.join([*names, NODE_NAME])

    def start(self, env: dict[str, str]) -> None:
        from rehab_msgs_py.supervisor import NodeSpec, Supervisor
        self.bag_dir.parent.mkdir(parents=True, exist_ok=True)
        self.supervisor = Supervisor(env, self.run_dir)
        self.supervisor.start(NodeSpec(NODE_NAME, 'rehab_msgs_py.recorder_node',
                                       [self.params_file], {
                                           'runtime.clock': self.clock,
                                           'runtime.log_dir': str(self.run_dir),
                                           'runtime.bag_dir': str(self.bag_dir.resolve()),
                                           'runtime.params_file': str(self.params_file),
                                           'use_sim_time': 'false'}))

    def check(self) -> None:
        if self.supervisor is not None:
            self.supervisor.check()

    def stop(self) -> dict[str, int]:
        if self.supervisor is None:
            return {}
        return self.supervisor.stop(timeout_s=15.0)

    def add_to_summary(self, summary: dict) -> None:
        try:
            from rehab_msgs_py.bag import recording_report
            summary['recording'] = recording_report(self.bag_dir)
        except Exception as err:   # a broken bag must not hide the run's summary
            summary['recording'] = {'error': f'{type(err).__name__}: {err}'}

    def report(self) -> None:
        state = 'bag' if (self.bag_dir / 'metadata.yaml').exists() else \
            'bag (not closed; repair with scripts/repair_bag.py)'
        print(f'bringup: {state}: {self.bag_dir}', flush=True)


if __name__ == '__main__':
    sys.exit(main())

"""The bag being written and everything counted on the way in: connections with the
publishers' QoS, messages per topic, DDS sequence gaps, tick gaps (sim time), the
plant's count at the end (/rehab/run_info) and the receive-time clock.  Written by
one thread (the taker); read for diagnostics.

The files (split by size or duration) and what happens when a write fails:
:mod:`rehab_recording.bag_files`.  After a failed write the bag is closed at once
(readable up to its last complete chunk, metadata.yaml written), nothing more is
written, and what arrives is counted (``not_written``) but never waits: the taker
goes on taking, so no publisher's queue fills behind a recorder that cannot write."""
from __future__ import annotations

import json
import shutil
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from rehab_config.errors import ConfigError
from rehab_msgs_py import topics
from rehab_node_base.counters import ThrottledLog
from rehab_node_base.wall_clock import wall_ns
from rehab_recording.bag_files import BagFiles, is_disk_error
from rehab_recording.bag_format import (
    CUSTOM_PARAMS,
    CUSTOM_RECORDER,
    CUSTOM_RUN,
    PARAMS_FILE,
    RUN_FILE,
    expected_samples,
    set_ros_distro,
)
from rehab_recording.cdr_peek import command_stamp_ns, header_stamp_ns, string_data
from rehab_recording.fast_mcap import fast_mcap_writer
from rehab_recording.qos import bag_qos, offered_qos
from rehab_recording.topic_table import TABLE, TOPIC_TABLE

__all__ = ['BagSink']


class BagSink:
    """``on_run_info``: called once the plant's end-of-run count has been read;
    ``on_write_failed(reason)``: once, when a write failed and the bag was closed;
    ``max_bag_bytes`` / ``max_bag_duration_ns``: split limits (0: one file)."""

    def __init__(self, bag_dir: Path, settings: dict, per_tick: list[str], clock_mode: str,
                 dt_ns: int, compression: str, params_file: str, logger,
                 on_run_info: Callable[[], None], *, max_bag_bytes: int = 0,
                 max_bag_duration_ns: int = 0,
                 on_write_failed: Callable[[str], None] = lambda _reason: None):
        self.bag_dir, self.settings, self.per_tick = bag_dir, settings, per_tick
        self.clock_mode, self.sim, self.dt_ns = clock_mode, clock_mode == 'sim', dt_ns
        self.logger, self.on_run_info = logger, on_run_info
        # not rclpy's throttle_duration_sec: it costs 0.6 ms a call even when it
        # suppresses the line, and a gap per message then made the taker fall further
        # behind, which made more gaps (a 60 s wall-clock run lost 83 % of its messages)
        self.throttled = ThrottledLog(logger)
        # --- the bag (opened now, so a bad path fails before the run starts)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression not in ('zstd', 'none'):
            raise ConfigError(f'runtime.bag_compression: expected zstd or none, got '
                              f'{compression!r}')
        if compression == 'zstd':
            # MCAP chunk compression, as rosbag2's mcap plugin writes it (metadata.yaml
            # then says compression_mode ''); Foxglove, ros2 bag, rosbags and mcap read it
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.files = BagFiles(self.writer, max_bag_bytes, max_bag_duration_ns)
        self.files.open()
        if self.files.reserve_error:
            logger.warning(f'{bag_dir}: {self.files.reserve_error}; a full disk may then '
                           f'leave the last file without its summary')
        self.on_write_failed = on_write_failed
        self.write_failed: str | None = None   # why writing stopped (the bag is closed)
        self.not_written = 0                   # messages taken but not in the bag since
        self.bag_closed = False
        (bag_dir / RUN_FILE).write_text(json.dumps(settings, indent=2) + '\n')
        self.params_text = ''
        if params_file:
            shutil.copyfile(params_file, bag_dir / PARAMS_FILE)
            self.params_text = Path(params_file).read_text()
        self._write = fast_mcap_writer(self.writer) or self.writer.write
        self.connections: dict[str, Any] = {}
        self.offered: dict[str, list[Qos]] = {}    # topic -> publishers' QoS (graph)
        self.type_hash: dict[str, str] = {}
        self.single_publisher: set[str] = set()    # per-tick topics with one writer
        # per TOPIC_TABLE index, for the hot loop
        n = len(TOPIC_TABLE)
        self._count_by_index, self._conn_by_index = [0] * n, [None] * n
        self._last_seq: list = [None] * n
        self._track_seq = [False] * n      # set once publishers are known
        self._tick_check = [False] * n     # fallback without sequence numbers
        self._clock_index = next(i for i, t in enumerate(TOPIC_TABLE) if t.name == topics.CLOCK)
        self._run_info_index = next(i for i, t in enumerate(TOPIC_TABLE)
                                    if t.name == topics.RUN_INFO)
        stamped = [t for t in per_tick if TABLE[t].stamp]
        self.tick_gaps = dict.fromkeys(stamped, 0)     # sim time: ticks missing in order
        self.duplicates = dict.fromkeys(stamped, 0)
        self.seq_gaps = dict.fromkeys(per_tick, 0)     # DDS sequence numbers skipped
        self._last_tick: dict[str, int] = {}
        self.run_info: dict | None = None
        self.missing: dict[str, int] | None = None
        self.sim_now_ns = self.last_stamp_ns = self.bytes_written = 0
        self.backlog = self.backlog_peak = self.batches = 0
        self.lag_ms = self.lag_peak_ms = 0.0   # reception -> take, oldest of the last batch
        self.last_message_perf = time.perf_counter()
        self._held: list = []
        self.handed = 0      # messages handed to the writer

    def snapshot_publishers(self, infos_of: Callable[[str], list]) -> None:
        """Publishers' offered QoS and type hash, for the bag's topic metadata."""
        for name in TABLE:
            try:
                infos = infos_of(name)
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

    def write_batch(self, batch: list, cutoff: int | None) -> None:
        """Write (received ns, index, seq, bytes) in reception order; messages received
        after ``cutoff`` wait for the next batch, which may still hold older ones from
        a subscription taken later."""
        if self._held:
            batch = self._held + batch
            self._held = []
        if self.write_failed is not None:      # taken (no queue fills), not written
            self.not_written += len(batch)
            self.backlog = 0
            return
        try:
            self._write_batch(batch, cutoff)
        except OSError as err:
            if not is_disk_error(err):
                raise
            self._failed(err, len(batch) - len(self._held))   # this batch, tried
            return
        if self.files.split_due():
            try:
                self.files.next_file()
            except OSError as err:
                if not is_disk_error(err):
                    raise
                self._failed(err, 0)
                return
            self._write = fast_mcap_writer(self.writer) or self.writer.write

    def _write_batch(self, batch: list, cutoff: int | None) -> None:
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
            self.lag_ms = (wall_ns() - batch[0][0]) * 1e-6    # the taker's clock
            self.lag_peak_ms = max(self.lag_peak_ms, self.lag_ms)
            self.last_message_perf = time.perf_counter()
        write = self._write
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
                conn = conns[index] = self.connection(TOPIC_TABLE[index].name)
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
                self._read_run_info(data)
            if n & 63 == 63:    # the taker thread lets the executor thread in
                time.sleep(0)
        self.sim_now_ns, self.last_stamp_ns = sim_now, last_stamp
        self.bytes_written += nbytes
        self.handed += len(batch)

    def _failed(self, err: OSError, tried: int) -> None:
        """A write failed: the bag cut back to its last complete chunk and closed now;
        from here on messages are only counted.  ``tried``: messages of the batch
        being written when it failed."""
        handed = self.handed + tried
        self.files.roll_back()
        by_topic = {c.topic: self.writer.counts[c.id] for c in self.writer.connections}
        for index, spec in enumerate(TOPIC_TABLE):
            self._count_by_index[index] = by_topic.get(spec.name, 0)
        self.not_written = handed - sum(self._count_by_index)
        self._held = []
        reason = f'bag writer failed: {type(err).__name__}: {err}'
        self.write_failed = reason
        try:
            self._close_bag(self.stats())
            reason += f'; bag closed with {sum(self._count_by_index)} messages'
        except Exception as again:   # even the freed reserve was not enough
            reason += f'; closing it failed too ({type(again).__name__}: {again})'
        self.write_failed = reason
        self.logger.error(f'{reason}; recording stopped, the run goes on')
        self.on_write_failed(reason)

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
            self.throttled(f'gap {name}', lambda: f'{name}: {seq - last - 1} messages lost '
                           f'before the recorder ({self.seq_gaps[name]} so far)')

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
            self.throttled(f'ticks {name}', lambda: f'{name}: ticks {last + 1}..{tick - 1} '
                           f'missing from the recording ({self.tick_gaps[name]} so far)')
        elif tick <= last:
            self.duplicates[name] += 1
            return
        self._last_tick[name] = tick

    def connection(self, name: str):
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

    def _read_run_info(self, data: bytes) -> None:
        try:
            self.run_info = json.loads(string_data(data))
        except (ValueError, struct.error):
            return
        self.missing = self.count_missing()
        dropped = self.dropped()
        if dropped:
            self.logger.warning(f'{dropped} per-tick messages missing from the recording: '
                                f'{ {t: n for t, n in self.missing.items() if n} }')
        self.on_run_info()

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

    def flush(self) -> None:
        """Close the MCAP chunk (its writes go straight to the OS): a SIGKILL loses at
        most one flush period."""
        if self.write_failed is not None:
            return
        storage = self.writer.storage
        if storage is not None and storage.chunk.msgs:
            try:
                storage.close_chunk()
            except OSError as err:
                if not is_disk_error(err):
                    raise
                self._failed(err, 0)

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
            'bytes_payload': self.bytes_written, 'files': len(self.files.closed) + 1,
            'write_failed': self.write_failed, 'not_written': self.not_written,
        }

    def close(self, extra: dict) -> dict:
        """Metadata for topics seen without messages (as rosbag2 does), the custom data
        and metadata.yaml; returns the final statistics (with ``extra``).  A bag closed
        after a failed write gets only its recorder statistics updated, if it can."""
        self.missing = self.count_missing()
        stats = {**self.stats(), **extra}
        if not self.bag_closed:
            for name in self.offered:
                if name not in self.connections:
                    self.connection(name)
            self._close_bag(stats)
            return stats
        try:
            set_ros_distro(self.bag_dir, custom={CUSTOM_RECORDER: self._recorder_json(stats)})
        except OSError as err:
            self.logger.warning(f'{self.bag_dir}: final statistics not written: {err}')
        return stats

    @staticmethod
    def _recorder_json(stats: dict) -> str:
        return json.dumps({k: v for k, v in stats.items() if k != 'bag'}, sort_keys=True)

    def _close_bag(self, stats: dict) -> None:
        self.bag_closed = True
        self.writer.set_custom_data(CUSTOM_RUN, json.dumps(self.settings, sort_keys=True))
        self.writer.set_custom_data(CUSTOM_RECORDER, self._recorder_json(stats))
        if self.params_text:
            self.writer.set_custom_data(CUSTOM_PARAMS, self.params_text)
        files = self.files.close()
        set_ros_distro(self.bag_dir, files=files)

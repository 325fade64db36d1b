"""The MCAP files of one bag: split by size or duration, as ``ros2 bag record
--max-bag-size / --max-bag-duration`` does, and closed readable when a write fails.

Works on a rosbags ``Writer`` (pinned to rosbags 0.11.9, like ``fast_mcap``): the
Writer keeps the bag's connections and counts; this class swaps its MCAP storage.

* **Split.**  While a bag is split, the file being written is ``<bag>.mcap`` (the
  name rosbags gives it); a full one is closed (summary and footer) and renamed
  ``<bag>_<i>.mcap``, and the next one gets every schema and channel again, so each
  file reads alone.  At the end the last file is renamed too, and metadata.yaml
  (rosbag2 version 9) lists them all: ``relative_file_paths`` and ``files`` with each
  file's message count, start and duration.  The limits are checked between batches
  (:meth:`split_due`), against the bytes on disk and the receive times in the file,
  so a file overshoots by at most one batch and one chunk (1 MiB).
* **A failed write** (a full disk: ENOSPC, a file too large: EFBIG, an I/O error)
  must not cost what is already on disk.  Every write goes straight to the OS
  (:class:`_File`: nothing waits in a user-space buffer), and after each chunk that
  reached the disk the counts are noted.  On a failure (:meth:`roll_back`) the file
  is cut back to the end of its last complete chunk, the counts go back to what that
  chunk held, and :data:`RESERVE_BYTES` set aside when the bag was opened (a file
  ``.rehab_reserve`` in the bag) are freed, so the summary, footer and metadata.yaml
  can still be written.  The messages of the chunk being written are lost (at most
  one flush period, ``runtime.flush_period_s``) and counted.
"""
from __future__ import annotations

import errno
import os
from collections import defaultdict
from io import BytesIO, StringIO
from pathlib import Path

import yaml

__all__ = ['BagFiles', 'RESERVE_BYTES', 'RESERVE_NAME', 'is_disk_error']

RESERVE_BYTES = 4 * 2 ** 20     # the summary of an hour-long file, metadata.yaml, margin
RESERVE_NAME = '.rehab_reserve'


class _File:
    """The storage's file: every write reaches the OS or raises (no buffer to lose
    or to flush later over the cut), and the position is known."""

    def __init__(self, path: Path, position: int = 0):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY)
        self.position = position
        os.lseek(self.fd, position, os.SEEK_SET)

    def write(self, data) -> int:
        view = memoryview(data).cast('B')
        done = 0
        while done < len(view):
            done += os.write(self.fd, view[done:])
        self.position += done
        return done

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Nothing to do: every write has reached the OS already."""

    def truncate(self, position: int) -> None:
        os.ftruncate(self.fd, position)
        os.lseek(self.fd, position, os.SEEK_SET)
        self.position = position

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _qos_text(connection) -> str:
    """The channel's ``offered_qos_profiles`` as rosbags' Writer.add_connection dumps it."""
    from rosbags.rosbag2.metadata import dump_qos_v9
    return yaml.safe_dump(dump_qos_v9(list(connection.ext.offered_qos_profiles)),
                          default_flow_style=False).strip()


class BagFiles:
    """``max_bytes`` / ``max_duration_ns``: the split limits (0: none)."""

    def __init__(self, writer, max_bytes: int = 0, max_duration_ns: int = 0):
        self.writer = writer
        self.bag_dir = Path(writer.path)
        self.max_bytes, self.max_duration_ns = int(max_bytes), int(max_duration_ns)
        self.split = bool(self.max_bytes or self.max_duration_ns)
        self.closed: list[dict] = []      # metadata 'files' entries of the closed files
        self.reserve: Path | None = None
        self.reserve_error: str | None = None
        self._noted: dict | None = None

    # --------------------------------------------------------------- opening
    def open(self) -> None:
        """After ``writer.open()``: unbuffered writes, the counts noted, the reserve set."""
        self._adopt(self.writer.storage)
        path = self.bag_dir / RESERVE_NAME
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            try:
                os.posix_fallocate(fd, 0, RESERVE_BYTES)
            finally:
                os.close(fd)
            self.reserve = path
        except OSError as err:     # recording goes on; a full disk may then cost the end
            self.reserve_error = f'{RESERVE_BYTES} bytes not set aside: {err}'
            path.unlink(missing_ok=True)

    def _adopt(self, storage) -> None:
        buffered = storage.bio
        buffered.flush()              # the magic and header record
        storage.bio = _File(storage.path, buffered.tell())
        buffered.close()
        plain_close_chunk = storage.close_chunk

        def close_chunk() -> None:     # McapWriter and fast_mcap call it through the instance
            plain_close_chunk()
            self._note()
        storage.close_chunk = close_chunk
        self._note()

    def _note(self) -> None:
        """What is on disk now: where the file ends and the counts it holds."""
        s, w = self.writer.storage, self.writer
        self._noted = {'position': s.bio.tell(), 'chunks': len(s.chunks),
                       'channel_stats': dict(s.channel_stats),
                       'times': (s.message_start_time, s.message_end_time),
                       'counts': dict(w.counts), 'bag_times': (w.min_timestamp, w.max_timestamp)}

    # -------------------------------------------------------------- splitting
    def split_due(self) -> bool:
        if not self.split:
            return False
        s = self.writer.storage
        if self.max_bytes and s.bio.tell() + s.chunk.bio.tell() >= self.max_bytes:
            return True
        return bool(self.max_duration_ns and s.message_end_time >= s.message_start_time
                    and s.message_end_time - s.message_start_time >= self.max_duration_ns)

    def next_file(self) -> None:
        """Close the file being written and open the next, with every connection."""
        from rosbags.rosbag2.storage_mcap import McapWriter
        writer = self.writer
        old = writer.storage
        entry = self._file_entry(old, f'{self.bag_dir.name}_{len(self.closed)}.mcap')
        old.close(writer.version, self._file_metadata(entry))
        writer.storage = None
        old.path.rename(self.bag_dir / entry['path'])
        self.closed.append(entry)
        new = McapWriter(self.bag_dir, writer.compression_mode)
        added: set[str] = set()
        for conn in writer.connections:
            if conn.msgtype not in added:
                new.add_msgtype(conn)
                added.add(conn.msgtype)
            new.add_connection(conn, _qos_text(conn))
        writer.storage = new
        self._adopt(new)

    @staticmethod
    def _file_entry(storage, name: str) -> dict:
        count = int(sum(storage.channel_stats.values()))
        start = storage.message_start_time if count else 0
        return {'path': name, 'starting_time': {'nanoseconds_since_epoch': int(start)},
                'duration': {'nanoseconds': int(max(0, storage.message_end_time - start))
                             if count else 0},
                'message_count': count}

    def _file_metadata(self, entry: dict) -> str:
        """The rosbag2 metadata record a closed file carries: itself."""
        out = StringIO()
        yaml.safe_dump({'version': self.writer.version, 'storage_identifier': 'mcap',
                        'relative_file_paths': [entry['path']], 'files': [entry],
                        'message_count': entry['message_count']}, out)
        return out.getvalue().strip()

    # ---------------------------------------------------------------- closing
    def close(self) -> list[dict] | None:
        """``writer.close()`` (the last file, metadata.yaml), the last file renamed and
        the reserve freed; the metadata ``files`` of a split bag (None: not split)."""
        storage = self.writer.storage
        last = None
        if self.split and storage is not None:
            last = self._file_entry(storage, f'{self.bag_dir.name}_{len(self.closed)}.mcap')
        self.free_reserve()
        self.writer.close()
        if last is None:
            return None
        (self.bag_dir / f'{self.bag_dir.name}.mcap').rename(self.bag_dir / last['path'])
        return [*self.closed, last]

    def free_reserve(self) -> None:
        if self.reserve is not None:
            self.reserve.unlink(missing_ok=True)
            self.reserve = None

    def roll_back(self) -> int:
        """After a failed write: the file cut back to its last complete chunk, the
        counts to what it holds, the reserve freed; returns the messages lost."""
        from rosbags.rosbag2.storage_mcap import PendingChunk
        self.free_reserve()
        s, w, noted = self.writer.storage, self.writer, self._noted
        if s is None or noted is None:
            return 0
        before = sum(w.counts.values())
        s.bio.truncate(noted['position'])
        del s.chunks[noted['chunks']:]
        s.chunk = PendingChunk(2 ** 63 - 1, 0, BytesIO(), defaultdict(list))
        for cid in s.channel_stats:
            s.channel_stats[cid] = noted['channel_stats'].get(cid, 0)
        for cid in w.counts:
            w.counts[cid] = noted['counts'].get(cid, 0)
        s.message_start_time, s.message_end_time = noted['times']
        w.min_timestamp, w.max_timestamp = noted['bag_times']
        return before - sum(w.counts.values())


def is_disk_error(err: BaseException) -> bool:
    """A write the storage could not do (not a bug of ours): full, too large, I/O."""
    return isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EFBIG, errno.EIO,
                                                      errno.EDQUOT, errno.EROFS)

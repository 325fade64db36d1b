"""A node's per-tick log, written to disk in chunks as the run goes (no rclpy).

A node's memory must not grow with the length of a session (an hour at 1 kHz is
3.6 million rows).  So rows go into a fixed-size chunk of ``chunk_ticks`` ticks; a
chunk the ticks have moved past is handed to a writer thread, which saves it as
``<log_dir>/<node>.chunks/NNNNN.npz`` (NNNNN = the chunk's index, tick // chunk_ticks)
and gives its arrays back for reuse.  The 1 kHz path only swaps two references.

The chunk before the current one stays open for the first quarter of the current one
(256 ms, longer than ``safety.stamp_window_s``: a sample older than that is rejected
anyway), so a value that comes late (a command answering a sample of the previous
chunk) still finds its row; then it is handed over, so a process that is killed loses
at most its current chunk and that quarter.  A row older than the open chunks is
counted (``late_rows``), never written elsewhere.  Rows never written keep the
column's fill: NaN, False or 0.

Each chunk file holds the columns plus ``_tick0`` (its first tick) and ``_ticks``
(the run's planned ticks), so rehab_analysis.tick_chunks (the format and its reader)
rebuilds the whole log, also from a process that was killed (what it had not handed
over is lost) and from several processes of one node (a respawned one appends to the
same directory).

    log = TickLog(Path('run/plant.chunks'), ticks, {'t_s': ((), float), ...})
    a, i = log.at(k)             # the arrays of tick k's chunk and its row there
    a['t_s'][i] = t_s
    log.close()                  # the last chunks written, the writer joined
"""
from __future__ import annotations

import os
import queue
import shutil
import threading
from pathlib import Path

import numpy as np

from rehab_analysis.tick_chunks import assemble, chunk_path, fill_value, read_chunks

__all__ = ['CHUNK_TICKS', 'TickLog']

CHUNK_TICKS = 1024       # 1 s at 1 kHz: about 150 kB per chunk for the plant
_POOL = 4                # chunks allocated up front: two open, two being written


class _Chunk:
    __slots__ = ('arrays', 'index', 'rows')

    def __init__(self, columns: dict[str, tuple[tuple, type]], n: int):
        self.arrays = {name: np.full((n, *shape), fill_value(dtype), dtype=dtype)
                       for name, (shape, dtype) in columns.items()}
        self.index = -1
        self.rows = 0            # rows used: the highest row written + 1

    def reset(self) -> None:
        for a in self.arrays.values():
            a.fill(fill_value(a.dtype))
        self.index, self.rows = -1, 0


class TickLog:
    """``directory`` None: nothing is written (a node run without a log dir); with
    ``keep`` the chunks stay in memory (tests and short runs read :meth:`arrays`),
    else they are reused.  ``append``: keep the chunks already in the directory (a
    respawned process of the same node); otherwise they are removed."""

    def __init__(self, directory: Path | None, ticks: int,
                 columns: dict[str, tuple[tuple, type]], chunk_ticks: int = CHUNK_TICKS,
                 append: bool = False, keep: bool = False):
        self.directory = directory
        self._kept: list[dict[str, np.ndarray]] | None = [] if keep and directory is None \
            else None
        self.ticks, self.n = int(ticks), int(chunk_ticks)
        self.late_window = max(1, self.n // 4)   # rows the previous chunk stays open
        self._columns = columns
        self._free: queue.SimpleQueue[_Chunk] = queue.SimpleQueue()
        for _ in range(_POOL):
            self._free.put(_Chunk(columns, self.n))
        self.allocated = _POOL
        self._scratch = _Chunk(columns, self.n)   # where a too-late row goes
        self._cur = self._take(0)
        self._prev: _Chunk | None = None
        self.late_rows = 0
        self.chunks_written = 0
        self.write_errors: list[str] = []
        self._queue: queue.SimpleQueue[_Chunk | None] = queue.SimpleQueue()
        self._writer: threading.Thread | None = None
        if directory is not None:
            if directory.exists() and not append:
                shutil.rmtree(directory)
            directory.mkdir(parents=True, exist_ok=True)
            self._writer = threading.Thread(target=self._write_loop, daemon=True,
                                            name=f'tick-log {directory.name}')
            self._writer.start()

    # ------------------------------------------------------------ the tick path
    def at(self, k: int) -> tuple[dict[str, np.ndarray], int]:
        """(arrays, row) of tick ``k``: write ``arrays[column][row] = value``."""
        c, i = divmod(k, self.n)
        cur = self._cur
        if c == cur.index:
            chunk = cur
            if i >= self.late_window and self._prev is not None:
                self._hand_over(self._prev)
                self._prev = None
        elif c > cur.index:
            self._advance(c)
            chunk = self._cur
        elif self._prev is not None and c == self._prev.index:
            chunk = self._prev
        else:                      # older than both open chunks (or k < 0)
            self.late_rows += 1
            return self._scratch.arrays, 0
        if i >= chunk.rows:
            chunk.rows = i + 1
        return chunk.arrays, i

    def get(self, k: int, column: str):
        """The value of ``column`` at tick ``k``, or None once its chunk was handed over."""
        for chunk in (self._cur, self._prev):
            if chunk is not None and chunk.index == k // self.n:
                return chunk.arrays[column][k % self.n]
        return None

    def _advance(self, c: int) -> None:
        """Tick k reached chunk c: the older open chunk (both if c skips one) goes to
        the writer; a fresh chunk opens for c."""
        prev, cur = self._prev, self._cur
        if prev is not None:
            self._hand_over(prev)
        if c == cur.index + 1:
            self._prev = cur
        else:
            self._hand_over(cur)
            self._prev = None
        self._cur = self._take(c)

    def _take(self, index: int) -> _Chunk:
        try:
            chunk = self._free.get_nowait()
        except queue.Empty:        # the writer is behind: more memory, nothing lost
            chunk = _Chunk(self._columns, self.n)
            self.allocated += 1
        chunk.index = index
        return chunk

    def _hand_over(self, chunk: _Chunk) -> None:
        if self._writer is not None:
            self._queue.put(chunk)
            return
        if self._kept is not None:
            self._kept.append(self._as_file(chunk))
        chunk.reset()
        self._free.put(chunk)

    def _as_file(self, chunk: _Chunk) -> dict[str, np.ndarray]:
        """What a chunk's file holds (rehab_analysis.tick_chunks), as copies."""
        return {'_tick0': np.int64(chunk.index * self.n), '_ticks': np.int64(self.ticks),
                **{k: a[:chunk.rows].copy() for k, a in chunk.arrays.items()}}

    # ---------------------------------------------------------------- writer
    def _write_loop(self) -> None:
        while (chunk := self._queue.get()) is not None:
            self._save(chunk)
            chunk.reset()          # here, off the tick path
            self._free.put(chunk)

    def _save(self, chunk: _Chunk) -> None:
        rows = chunk.rows
        if rows == 0:
            return
        path = chunk_path(self.directory, chunk.index)
        if path.exists():          # another process of this node wrote this chunk
            path = chunk_path(self.directory, chunk.index, os.getpid())
        tmp = path.with_suffix('.tmp.npz')
        try:
            np.savez(tmp, _tick0=np.int64(chunk.index * self.n), _ticks=np.int64(self.ticks),
                     **{k: a[:rows] for k, a in chunk.arrays.items()})
            os.replace(tmp, path)
            self.chunks_written += 1
        except OSError as err:     # a full disk: named in the stats, the run goes on
            self.write_errors.append(f'{path.name}: {err}')

    def close(self) -> None:
        """Hand over the open chunks and wait until every chunk is written."""
        for chunk in (self._prev, self._cur):
            if chunk is not None:
                self._hand_over(chunk)
        self._prev = None
        self._cur = self._scratch          # a row after close goes nowhere
        if self._writer is not None:
            self._queue.put(None)
            self._writer.join()
            self._writer = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The whole log so far, open chunks included (for tests and short runs: it
        reads every chunk written)."""
        written = self._kept if self._kept is not None else []
        if self.directory is not None and self.directory.is_dir():
            on_disk = read_chunks(self.directory)
            written = [] if on_disk is None else [
                {'_tick0': np.int64(0), '_ticks': np.int64(self.ticks), **on_disk}]
        open_ = [self._as_file(c) for c in (self._prev, self._cur)
                 if c is not None and c is not self._scratch and c.rows]
        empty = {'_tick0': np.int64(0), '_ticks': np.int64(self.ticks),
                 **{k: a[:0] for k, a in self._scratch.arrays.items()}}
        return assemble([empty, *written, *open_])

    def report(self) -> dict:
        return {'chunk_ticks': self.n, 'chunks_written': self.chunks_written,
                'late_rows': self.late_rows, 'chunks_allocated': self.allocated,
                'write_errors': list(self.write_errors)}


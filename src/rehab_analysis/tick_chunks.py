"""The chunked per-tick log of a node on disk, and its reader (no rclpy).

A node writes its per-tick log as it runs (rehab_node_base.tick_log):
``<run_dir>/<node>.chunks/NNNNN.npz``, NNNNN the chunk's index (tick // chunk size),
each with the columns' rows plus ``_tick0`` (the chunk's first tick) and ``_ticks``
(the run's planned ticks).  A second process of the same node (a respawn) that writes
a chunk index already there adds ``NNNNN-<pid>.npz``.  Rows never written hold the
column's fill: NaN, False or 0.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ['assemble', 'chunk_path', 'fill_value', 'read_chunks']


def fill_value(dtype) -> float | bool | int:
    """What a row that was never written holds."""
    kind = np.dtype(dtype).kind
    return np.nan if kind == 'f' else (False if kind == 'b' else 0)


def chunk_path(directory: Path, index: int, pid: int | None = None) -> Path:
    return Path(directory) / (f'{index:05d}.npz' if pid is None else f'{index:05d}-{pid}.npz')


def read_chunks(directory: Path) -> dict[str, np.ndarray] | None:
    """The whole log of a chunk directory (None: no chunk): every column over the
    run's planned ticks (or as far as a row was written, if that is further)."""
    directory = Path(directory)
    files = sorted(f for f in directory.glob('*.npz') if not f.name.endswith('.tmp.npz')) \
        if directory.is_dir() else []
    if not files:
        return None
    chunks = []
    for f in files:
        with np.load(f) as data:
            chunks.append({k: data[k] for k in data.files})
    return assemble(chunks)


def assemble(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Chunks (columns plus ``_tick0`` and ``_ticks``), in order, as one log: a later
    chunk's rows win where two overlap."""
    total = 0
    for c in chunks:
        rows = max((len(v) for k, v in c.items() if not k.startswith('_')), default=0)
        total = max(total, int(c['_ticks']), int(c['_tick0']) + rows)
    out: dict[str, np.ndarray] = {}
    for c in chunks:
        t0 = int(c['_tick0'])
        for name, rows in c.items():
            if name.startswith('_'):
                continue
            if name not in out:
                out[name] = np.full((total, *rows.shape[1:]), fill_value(rows.dtype),
                                    dtype=rows.dtype)
            out[name][t0:t0 + len(rows)] = rows
    return out

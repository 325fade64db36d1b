"""The sweep's table: one row per run, Parquet files in the output directory.

Each finished batch is one file ``DIR/part-<first run>.parquet``, written under a
temporary name and renamed, so a crash loses only the batches still running and never
leaves half a file; the table is every part together (``pyarrow.parquet.read_table``
of the directory's ``*.parquet``).  ``DIR/sweep.json`` holds the spec's digest, so a
resumed sweep is known to be the same sweep.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from rehab_config.errors import ConfigError

__all__ = ['TableWriter', 'read_table', 'done_runs', 'write_csv', 'claim_directory']

STATE_FILE = 'sweep.json'


def _parts(directory: Path) -> list[Path]:
    return sorted(directory.glob('part-*.parquet'))


def read_table(directory: str | Path) -> pa.Table:
    """Every row written so far, ordered by run (columns missing in a part are null)."""
    parts = _parts(Path(directory))
    if not parts:
        return pa.table({'run': pa.array([], pa.int64())})
    table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options='permissive')
    return table.sort_by('run')


def done_runs(directory: str | Path) -> set[int]:
    parts = _parts(Path(directory))
    if not parts:
        return set()
    return {int(r) for p in parts for r in pq.read_table(p, columns=['run'])['run'].to_pylist()}


def claim_directory(directory: Path, digest: str, spec_text: str, resume: bool) -> None:
    """Make ``directory`` this sweep's: refuse another sweep's rows, or rows without
    ``--resume`` (nothing done is overwritten)."""
    directory.mkdir(parents=True, exist_ok=True)
    state = directory / STATE_FILE
    has_rows = bool(_parts(directory))
    if state.is_file():
        previous = json.loads(state.read_text()).get('digest')
        if previous != digest and (has_rows or resume):
            raise ConfigError(f'{directory}: holds another sweep (spec digest {previous}, '
                              f'this one {digest}); choose another --out')
    if has_rows and not resume:
        raise ConfigError(f'{directory}: already holds {len(done_runs(directory))} rows; '
                          f'--resume to continue that sweep, or choose another --out')
    for stale in directory.glob('.part-*.tmp'):
        stale.unlink()              # a batch that was being written when a run died
    state.write_text(json.dumps({'digest': digest}) + '\n')
    (directory / 'spec.yaml').write_text(spec_text)


class TableWriter:
    """Writes the rows of one finished batch as one Parquet part, atomically."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.rows_written = 0

    def write(self, rows: list[dict[str, Any]]) -> Path:
        first = min(r['run'] for r in rows)
        path = self.directory / f'part-{first:08d}.parquet'
        tmp = self.directory / f'.part-{first:08d}.tmp'
        pq.write_table(pa.Table.from_pylist(rows), tmp)
        os.replace(tmp, path)
        self.rows_written += len(rows)
        return path


def write_csv(directory: str | Path) -> Path:
    path = Path(directory) / 'runs.csv'
    pa_csv.write_csv(read_table(directory), path)
    return path

"""The chunked per-tick log (rehab_node_base.tick_log) and its reader
(rehab_analysis.tick_chunks): rows go to disk as the run goes, the reader rebuilds
the whole log, a late row finds its chunk, a respawned process appends.  Tier 1."""
from __future__ import annotations

import time

import numpy as np

from rehab_analysis.graph_log import load_node_log
from rehab_analysis.tick_chunks import read_chunks
from rehab_node_base.run_log import RunLog
from rehab_node_base.tick_log import TickLog

COLUMNS = {'t_s': ((), float), 'q': ((2,), float), 'flag': ((), bool)}
N = 64          # ticks per chunk, small so a short log spans many


def write_rows(log: TickLog, ticks) -> None:
    for k in ticks:
        a, i = log.at(k)
        a['t_s'][i] = k * 1e-3
        a['q'][i] = (k, -k)
        a['flag'][i] = k % 2 == 0


def wait_written(log: TickLog, n: int) -> None:
    deadline = time.monotonic() + 10.0
    while log.chunks_written < n and time.monotonic() < deadline:
        time.sleep(0.001)
    assert log.chunks_written >= n


def test_rows_go_to_disk_in_chunks_and_read_back_whole(tmp_path):
    log = TickLog(tmp_path / 'node.chunks', 1000, COLUMNS, chunk_ticks=N)
    write_rows(log, range(640 + 3))
    # a value for a row of the chunk before the current one still lands, within the
    # first quarter of the current chunk
    a, i = log.at(640 - 3)
    a['t_s'][i] = -1.0
    write_rows(log, range(640 + 3, 700))
    # the chunks the ticks moved past are written while the run goes on, by the writer
    # thread: wait for it to say so
    wait_written(log, 700 // N)
    written_during_run = sorted(p.name for p in (tmp_path / 'node.chunks').glob('*.npz'))
    assert written_during_run == [f'{c:05d}.npz' for c in range(700 // N)]
    log.close()
    data = read_chunks(tmp_path / 'node.chunks')
    assert data['t_s'].shape == (1000,) and data['q'].shape == (1000, 2)
    expected = np.arange(700) * 1e-3
    expected[637] = -1.0
    np.testing.assert_array_equal(data['t_s'][:700], expected)
    np.testing.assert_array_equal(data['q'][:700, 1], -np.arange(700))
    assert np.all(np.isnan(data['t_s'][700:])) and not np.any(data['flag'][700:])
    assert log.report()['late_rows'] == 0 and log.report()['write_errors'] == []


def test_memory_is_a_few_chunks_whatever_the_length(tmp_path):
    """At 1 kHz a chunk of 4096 ticks takes 4 s and its write a few ms: the writer
    keeps up.  Given that (waited for here), the same few chunks serve the whole run;
    a writer that falls behind costs memory (counted), never a row."""
    log = TickLog(tmp_path / 'n.chunks', 200 * N, COLUMNS, chunk_ticks=N)
    for c in range(200):
        write_rows(log, range(c * N, (c + 1) * N))
        wait_written(log, c)            # every chunk before the current one
    log.close()
    report = log.report()
    assert report['chunks_written'] == 200
    assert report['chunks_allocated'] == 4, report
    behind = TickLog(tmp_path / 'b.chunks', 50 * N, COLUMNS, chunk_ticks=N)
    write_rows(behind, range(50 * N))   # as fast as Python goes: the writer falls behind
    behind.close()
    assert behind.report()['chunks_written'] == 50
    np.testing.assert_array_equal(read_chunks(tmp_path / 'b.chunks')['q'][:, 0],
                                  np.arange(50 * N))


def test_a_row_older_than_the_open_chunks_is_counted_not_written(tmp_path):
    log = TickLog(tmp_path / 'n.chunks', 10 * N, COLUMNS, chunk_ticks=N)
    write_rows(log, range(N + N // 4 + 1))
    a, i = log.at(5)            # chunk 0: handed to the writer a quarter into chunk 1
    a['t_s'][i] = 99.0
    log.close()
    assert log.report()['late_rows'] == 1
    assert read_chunks(tmp_path / 'n.chunks')['t_s'][5] == 5e-3


def test_a_respawned_process_appends_and_a_new_run_starts_clean(tmp_path):
    first = TickLog(tmp_path / 'n.chunks', 10 * N, COLUMNS, chunk_ticks=N)
    write_rows(first, range(3 * N))
    first.close()
    again = TickLog(tmp_path / 'n.chunks', 10 * N, COLUMNS, chunk_ticks=N, append=True)
    write_rows(again, range(5 * N + 7, 6 * N))
    again.close()
    data = read_chunks(tmp_path / 'n.chunks')
    assert data['t_s'][3 * N - 1] == (3 * N - 1) * 1e-3 and data['t_s'][5 * N + 7] > 0
    assert np.all(np.isnan(data['t_s'][3 * N:5 * N + 7]))
    fresh = TickLog(tmp_path / 'n.chunks', 10 * N, COLUMNS, chunk_ticks=N)
    fresh.close()
    assert read_chunks(tmp_path / 'n.chunks') is None


def test_load_node_log_reads_the_chunks_and_the_final_stats(tmp_path):
    run_log = RunLog('plant', str(tmp_path), lambda: 0.0, dict)
    log = run_log.tick_log(500, COLUMNS)
    write_rows(log, range(300))
    run_log.write({}, {'ticks_completed': 300})
    arrays, stats = load_node_log(tmp_path, 'plant')
    assert stats['ticks_completed'] == 300 and stats['tick_log']['late_rows'] == 0
    assert arrays['t_s'].shape == (500,) and arrays['t_s'][299] == 0.299
    assert not (tmp_path / 'plant.npz').exists()        # no end-of-run arrays


def test_without_a_directory_the_log_is_kept_for_tests(tmp_path):
    log = TickLog(None, 4 * N, COLUMNS, chunk_ticks=N, keep=True)
    write_rows(log, range(3 * N + 1))
    np.testing.assert_array_equal(log.arrays()['t_s'][:3 * N + 1], np.arange(3 * N + 1) * 1e-3)
    assert log.get(3 * N, 't_s') == 3 * N * 1e-3 and log.get(0, 't_s') is None

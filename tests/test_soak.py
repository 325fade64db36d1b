"""Tier 3, slow: the soak benchmark for 2 minutes (bench/soak.py), as the hour runs.

The default wall-clock graph, recorded, with respawn off.  It fails on memory growth
(a node's RSS more than 30 MB up from the first minute to the end: the per-tick logs
go to disk in chunks, rehab_node_base.tick_log, so nothing should grow with the
session), on a per-tick log holding more than 8 chunks in memory at the end (it keeps
4 while the disk takes them),
on drift (latency or deadline misses of the last minute against the first, the schedule
against the wall), on any data loss (the recorder's, a tick log's) and on a stop.  The
hour itself is the lead's: ``bench/soak.py --minutes 60
--record``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from graphutil import PYTHON, ROOT, graph_env, stop, wait_for_text

pytestmark = [pytest.mark.slow, pytest.mark.graph]


def test_two_minutes_of_the_wall_clock_graph_keep_memory_flat_and_lose_nothing(
        tmp_path, domain_id):
    out = tmp_path / 'soak.json'
    result = subprocess.run(
        [PYTHON, str(ROOT / 'bench' / 'soak.py'), '--minutes', '2', '--domain-id',
         str(domain_id), '--json', str(out)], env=graph_env(domain_id), cwd=ROOT,
        capture_output=True, text=True, timeout=400)
    assert out.exists(), result.stdout[-3000:] + result.stderr[-3000:]
    report = json.loads(out.read_text())
    for name, m in report['memory'].items():
        print(f"{name}: RSS configured {m['configure_mb']:.1f} MB, time starts "
              f"{m['start_mb']:.1f}, minute 1 {m['minute_1_mb']:.1f}, end {m['end_mb']:.1f}; "
              f"growth {m['growth_mb']:.2f} MB ({m['growth_mb_per_hour']:.1f} MB/h)")
    print(json.dumps(report['per_minute']), report['data_losses'], report['timing_losses'])
    assert {'plant', 'controller', 'observer', 'reference', 'recorder'} <= set(report['memory'])
    assert report['bag_bytes'] > 0
    # the recorder reads the per-tick topics from the writers' taps, so its loss
    # counts like any other (it lost hundreds to thousands over DDS next to load)
    assert report['failures'] == [], report['failures']
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]


def test_a_ctrl_c_reports_the_part_of_the_soak_that_ran(tmp_path, domain_id):
    """Ctrl-C in the terminal reaches soak.py and bringup (one process group): bringup
    stops the graph and writes its summary, and the soak reports the minutes that ran."""
    out, keep = tmp_path / 'soak.json', tmp_path / 'kept'
    proc = subprocess.Popen(
        [PYTHON, str(ROOT / 'bench' / 'soak.py'), '--minutes', '2', '--domain-id',
         str(domain_id), '--json', str(out), '--keep', str(keep)],
        env=graph_env(domain_id), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True)
    try:
        wait_for_text(keep / 'run' / 'plant.log', 'time starts', timeout=120.0)
        time.sleep(15.0)
        os.killpg(proc.pid, signal.SIGINT)    # what the terminal's Ctrl-C sends
        output, _ = proc.communicate(timeout=120)
    finally:
        stop(proc, str(keep))
    assert 'soak: interrupted; waiting for bringup' in output, output[-3000:]
    assert 'the report covers that part' in output, output[-3000:]
    report = json.loads(out.read_text())
    assert 0.1 < report['minutes'] < 1.5, report['minutes']
    assert report['ticks'] > 0 and report['per_minute'][0]['ticks'] == report['ticks']
    assert {'plant', 'controller', 'recorder'} <= set(report['memory'])
    assert (keep / 'bag').is_dir()

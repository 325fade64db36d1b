"""rehab_node_base.stale_shm: a dead process's Fast DDS files go, a live one's stay.

The files are made here as Fast DDS leaves them; the locks are held by other processes,
as a live participant holds them.  The graph test plants the file that hung CI's
domain 5 (a zeroed port without a lock file) on the test's own domain."""
from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graphutil import run_script
from rehab_node_base.stale_shm import remove_stale_fastdds_files

OLD_S = 3600.0
SEGMENT = 'fastrtps_0123456789abcdef'


def _make(path: Path, size: int = 52400, age_s: float = OLD_S) -> Path:
    path.write_bytes(bytes(size))
    then = time.time() - age_s
    os.utime(path, (then, then))
    return path


class LockHolder:
    """Another process holding a flock on ``path``, as a live participant does."""

    def __init__(self, path: Path, shared: bool = False):
        mode = 'LOCK_SH' if shared else 'LOCK_EX'
        self.proc = subprocess.Popen(
            [sys.executable, '-c',
             'import fcntl, os, sys, time\n'
             f'fd = os.open({str(path)!r}, os.O_RDONLY | os.O_CREAT)\n'
             f'fcntl.flock(fd, fcntl.{mode})\n'
             'print("locked", flush=True)\n'
             'time.sleep(120)\n'],
            stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == 'locked'

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()


@pytest.fixture
def holders():
    held: list[LockHolder] = []
    yield lambda path, shared=False: held.append(LockHolder(path, shared))
    for holder in held:
        holder.close()


def test_a_port_without_a_lock_file_and_its_mutex_are_removed(tmp_path):
    port = _make(tmp_path / 'fastrtps_port8665')
    mutex = _make(tmp_path / 'sem.fastrtps_port8665_mutex', 32)
    report = remove_stale_fastdds_files(tmp_path)
    assert not port.exists() and not mutex.exists()
    assert sorted(report.removed) == ['fastrtps_port8665', 'sem.fastrtps_port8665_mutex']
    assert report.removed_bytes == 52400 + 32 and report.in_use == 0
    assert report.line().startswith('removed 2 stale Fast DDS shared-memory files (0.1 MB)')


def test_a_port_whose_lock_nobody_holds_is_removed_with_its_lock(tmp_path):
    port, lock = _make(tmp_path / 'fastrtps_port7411'), _make(tmp_path / 'fastrtps_port7411_el', 0)
    remove_stale_fastdds_files(tmp_path)
    assert not port.exists() and not lock.exists()


def test_a_live_readers_port_stays_exclusive_or_shared(tmp_path, holders):
    exclusive = _make(tmp_path / 'fastrtps_port7411')
    holders(_make(tmp_path / 'fastrtps_port7411_el', 0))
    shared = _make(tmp_path / 'fastrtps_port7400')
    holders(_make(tmp_path / 'fastrtps_port7400_sl', 0), shared=True)
    report = remove_stale_fastdds_files(tmp_path)
    assert exclusive.exists() and shared.exists()
    assert all((tmp_path / lock).exists() for lock in ('fastrtps_port7411_el',
                                                       'fastrtps_port7400_sl'))
    assert report.removed == [] and report.in_use == 2


def test_a_segment_goes_when_its_owner_is_dead_and_stays_while_it_lives(tmp_path, holders):
    dead, dead_lock = _make(tmp_path / SEGMENT, 549408), _make(tmp_path / f'{SEGMENT}_el', 0)
    live = _make(tmp_path / 'fastrtps_fedcba9876543210', 549408)
    holders(_make(tmp_path / 'fastrtps_fedcba9876543210_el', 0))
    report = remove_stale_fastdds_files(tmp_path)
    assert not dead.exists() and not dead_lock.exists()
    assert live.exists() and report.in_use == 1
    assert report.removed_bytes == 549408


def test_a_file_just_made_and_files_not_fast_ddss_stay(tmp_path):
    fresh = _make(tmp_path / 'fastrtps_port7413', age_s=0.0)      # a process starting now
    others = [_make(tmp_path / name) for name in
              ('lttng-ust-wait-6', 'sem.mp-7outbu2z', 'fastrtps_port7413_x', 'fastrtps_zz')]
    assert remove_stale_fastdds_files(tmp_path).removed == []
    assert fresh.exists() and all(path.exists() for path in others)


def _in_use(port: Path) -> bool:
    for lock in (Path(f'{port}_el'), Path(f'{port}_sl')):
        if lock.exists():
            with lock.open() as file:
                try:
                    fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    return True
    return False


@pytest.mark.graph
def test_a_half_made_port_left_on_the_domain_does_not_hang_the_next_run(tmp_path, domain_id):
    """CI's failure, planted: zeroed user-traffic ports without lock files for the first
    participant ids of this test's domain (port 7400 + 250 domain + 11 + 2 id).  Without
    the cleanup the node that gets such an id spins in its constructor and bringup stops
    with 'no /<node>/get_state service in time'."""
    planted = []
    for participant_id in range(6):
        port = Path(f'/dev/shm/fastrtps_port{7400 + 250 * domain_id + 11 + 2 * participant_id}')
        if _in_use(port):      # not ours to replace (no test runs on this domain but us)
            continue
        for lock in ('_el', '_sl'):
            Path(f'{port}{lock}').unlink(missing_ok=True)
        planted.append(_make(port))
    assert planted, 'every port of the domain is in use'
    try:
        run = run_script('bringup.py', ['--duration', '1', '--settle', '0.5', '--quiet',
                                        '--domain-id', domain_id,
                                        '--run-dir', tmp_path / 'run'], domain_id)
        assert run.returncode == 0, run.stdout + run.stderr
        assert 'stale Fast DDS shared-memory files' in run.stdout, run.stdout
    finally:
        for port in planted:   # ours if still there (the run's participants made new ones)
            if port.exists() and port.stat().st_size == 52400 and not any(port.read_bytes()):
                port.unlink()

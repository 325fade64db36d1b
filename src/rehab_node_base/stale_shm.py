"""Remove the shared-memory files that Fast DDS processes which died left in /dev/shm.

Why: a process killed while it creates its participant (kill -9, the OOM killer, a
test that stops a run at its start) can leave a port file ``fastrtps_port<N>`` whose
segment was never initialised and which has no lock file beside it.  Fast DDS takes a
port without a lock file for a live one, so the next participant that gets the same
participant id opens it and spins for ever inside boost (``managed_open_or_create_impl``
``spin_wait``) -- in the constructor of the node: every third process of that domain
then hangs at start-up, run after run, until the file goes.  Seen here: CI failed 10
graph tests, all on ROS domain 5, on a zeroed ``fastrtps_port8665`` (domain 5,
participant 2) left 1 h earlier by a test run next to two CPU hogs.
``fastdds shm clean`` does not help: it only looks at ports that have a lock file.

The recorder's taps (``rehab_tap_*`` directories of ``.ring`` files,
rehab_node_base.tap) follow the same rule: a ring is in use while its writer or its
reader holds a flock on it; a directory goes once it is empty.

The rule is Fast DDS's own notion of "in use", applied to every file: a port is in use
while its reader holds the flock of ``<port>_el`` (one reader) or ``<port>_sl``
(shared readers); a participant's segment ``fastrtps_<16 hex>`` while its owner holds
``<segment>_el``.  Everything else older than ``min_age_s`` belongs to a dead process
and is removed, with the port's ``sem.<port>_mutex``.  A flock is seen across PID
namespaces (containers sharing /dev/shm), so a live participant of another container is
never taken for a dead one.  The age keeps a file that a starting process has created
but not yet locked.
"""
from __future__ import annotations

import fcntl
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

SHM_DIR = Path('/dev/shm')
MIN_AGE_S = 10.0
_PORT = re.compile(r'^fastrtps_port\d+$')
_SEGMENT = re.compile(r'^fastrtps_[0-9a-f]{16}$')
# One cleaner at a time, and no participant of ours created while one cleans: the
# nodes of a bringup start together, and a port that a starting process opens between
# our check and our unlink would be lost to it.  Each process waits for the lock, cleans
# (a few ms once the directory is clean), and only then creates its participant; what
# it creates is younger than MIN_AGE_S when the next one cleans.
_CLEANER_LOCK = 'rehab_stale_shm.lock'
_TAP_PREFIX = 'rehab_tap_'          # rehab_bringup.recording's tap directories
_CLEANER_WAIT_S = 5.0


@dataclass
class StaleShmReport:
    """What one pass found: the removed files (names), their bytes, the files in use."""
    removed: list[str] = field(default_factory=list)
    removed_bytes: int = 0
    in_use: int = 0

    def line(self) -> str:
        return (f'removed {len(self.removed)} stale Fast DDS shared-memory files '
                f'({self.removed_bytes / 1e6:.1f} MB) left in /dev/shm by processes that died')


def _locked_by_someone(lock_path: Path) -> bool:
    """True if a process holds the flock of ``lock_path`` (Fast DDS's RobustExclusiveLock
    and RobustSharedLock are flocks); False if the file is free or absent."""
    try:
        fd = os.open(lock_path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        # exclusive: refused while any reader holds it, shared (_sl) or exclusive (_el)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        return False
    finally:
        os.close(fd)


def _old(path: Path, now: float, min_age_s: float) -> bool:
    try:
        return now - path.stat().st_mtime >= min_age_s
    except FileNotFoundError:
        return False


def _remove(path: Path, report: StaleShmReport) -> None:
    try:
        size = path.stat().st_size
        path.unlink()
    except FileNotFoundError:
        return                 # another cleaner, or Fast DDS itself, was first
    report.removed.append(path.name)
    report.removed_bytes += size


def _wait_for_lock(fd: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)


def _remove_stale_taps(tap_dir: Path, now: float, min_age_s: float,
                       report: StaleShmReport) -> None:
    dir_old = _old(tap_dir, now, min_age_s)     # before a removal touches it
    try:
        names = os.listdir(tap_dir)
    except OSError:
        return
    for name in names:
        ring = tap_dir / name
        try:
            if _locked_by_someone(ring):
                report.in_use += 1
                continue
        except OSError:
            continue
        if _old(ring, now, min_age_s):
            try:
                _remove(ring, report)
            except OSError:
                pass
    if dir_old:
        try:
            tap_dir.rmdir()          # only if empty
        except OSError:
            pass


def remove_stale_fastdds_files(shm_dir: Path = SHM_DIR,
                               min_age_s: float = MIN_AGE_S) -> StaleShmReport:
    """Remove dead processes' Fast DDS files from ``shm_dir``; call it before a process
    creates its participant.  Never raises for a file it cannot read or remove (another
    user's): what it could not judge it leaves."""
    report = StaleShmReport()
    try:
        guard = os.open(shm_dir / _CLEANER_LOCK, os.O_RDONLY | os.O_CREAT, 0o666)
    except OSError:
        return report
    try:
        if not _wait_for_lock(guard, _CLEANER_WAIT_S):
            return report      # a cleaner that hangs must not stop a node from starting
        now = time.time()
        for name in sorted(os.listdir(shm_dir)):
            if _PORT.match(name):
                locks = [shm_dir / f'{name}_el', shm_dir / f'{name}_sl']
                extra = [shm_dir / f'sem.{name}_mutex']
            elif _SEGMENT.match(name):
                locks, extra = [shm_dir / f'{name}_el'], []
            elif name.startswith(_TAP_PREFIX):
                _remove_stale_taps(shm_dir / name, now, min_age_s, report)
                continue
            else:
                continue
            path = shm_dir / name
            try:
                if any(_locked_by_someone(lock) for lock in locks):
                    report.in_use += 1
                    continue
            except OSError:
                continue       # a lock we may not open: not ours to judge
            if not _old(path, now, min_age_s):
                continue
            for stale in (path, *locks, *extra):
                try:
                    _remove(stale, report)
                except OSError:
                    pass       # another user's file
    finally:
        os.close(guard)
    return report

"""Real-time execution settings, as ros2_control's realtime_tools offers them (no rclpy).

Three ``runtime.*`` keys, all off by default (tests); bringup turns them on for
``--clock wall`` unless ``--realtime off``:

* ``runtime.rt_priority``: SCHED_FIFO priority 1..99 for the one thread that runs the
  node's loop (the executor's thread, or the plant's own 1 kHz loop thread), as
  ros2_control's realtime_tools does; 0 = off (the normal scheduler).  Every other
  thread (DDS receive and event threads, timers, threads started later) keeps the
  normal scheduler: at one fixed priority a DDS thread could hold a core or a lock
  that the loop waits for, and the kernel throttles all real-time threads together
  (sched_rt_runtime_us), so only the loop may preempt the rest.
* ``runtime.rt_cpus``: CPU affinity, a comma list of CPU numbers (``'1'``, ``'0,1'``);
  '' = off (any CPU).
* ``runtime.rt_lock_memory``: mlockall(MCL_CURRENT | MCL_FUTURE), so no page fault
  stalls the loop; false = off.

A bad value is a :class:`ConfigError` naming the key.  Where the OS refuses (no
CAP_SYS_NICE, a container, RLIMIT_MEMLOCK), :func:`apply_realtime` warns once
naming the key and carries on: real time is an improvement, not a precondition.
"""
from __future__ import annotations

import ctypes
import os
from collections.abc import Callable
from typing import NamedTuple

from rehab_config.errors import ConfigError

__all__ = ['RealtimeOptions', 'parse_realtime', 'apply_realtime', 'set_thread_priority']

_MCL_CURRENT, _MCL_FUTURE = 1, 2


class RealtimeOptions(NamedTuple):
    priority: int = 0               # SCHED_FIFO priority; 0 = off
    cpus: tuple[int, ...] = ()      # affinity; () = off
    lock_memory: bool = False

    @property
    def any(self) -> bool:
        return bool(self.priority or self.cpus or self.lock_memory)


def parse_realtime(runtime: dict) -> RealtimeOptions:
    """Validate the ``runtime.rt_*`` keys of a node's runtime options."""
    raw = runtime.get('rt_priority', 0)
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= 99:
        raise ConfigError(f'runtime.rt_priority: expected an integer 0..99, got {raw!r}')
    text = str(runtime.get('rt_cpus', '')).strip()
    try:
        cpus = tuple(int(c) for c in text.split(',') if c.strip()) if text else ()
    except ValueError:
        cpus = (-1,)
    if any(c < 0 for c in cpus):
        raise ConfigError(f'runtime.rt_cpus: expected CPU numbers like "1" or "0,1", '
                          f'got {text!r}')
    lock = runtime.get('rt_lock_memory', False)
    if isinstance(lock, str) and lock.lower() in ('true', 'false'):
        lock = lock.lower() == 'true'
    if not isinstance(lock, bool):
        raise ConfigError(f'runtime.rt_lock_memory: expected true or false, got {lock!r}')
    return RealtimeOptions(raw, cpus, lock)


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def apply_realtime(options: RealtimeOptions, warn: Callable[[str], None],
                   this_thread: bool = True) -> dict[str, bool]:
    """Apply what is asked; return what took effect.  CPU affinity and memory locking
    hold for the whole process; the priority only for the calling thread, and only
    if ``this_thread`` (a node whose loop has its own thread sets it there:
    :func:`set_thread_priority`).

    Each refusal is one ``warn()`` naming the key; nothing raises.
    """
    done = {}
    if options.cpus:
        try:
            for tid in _threads():
                os.sched_setaffinity(tid, options.cpus)
            done['rt_cpus'] = True
        except OSError as err:
            warn(f'runtime.rt_cpus={",".join(map(str, options.cpus))} refused by the OS '
                 f'({err.strerror}); running on any CPU')
            done['rt_cpus'] = False
    if options.priority and this_thread:
        done['rt_priority'] = set_thread_priority(options.priority, warn)
    if options.lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            warn(f'runtime.rt_lock_memory=true (mlockall) refused by the OS '
                 f'({os.strerror(err)}); memory may page')
            done['rt_lock_memory'] = False
        else:
            done['rt_lock_memory'] = True
    return done


def set_thread_priority(priority: int, warn: Callable[[str], None]) -> bool:
    """SCHED_FIFO ``priority`` for the calling thread only; True if it took effect.
    SCHED_RESET_ON_FORK: threads it starts later (DDS, timers) get the normal
    scheduler instead of inheriting it."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                              os.sched_param(priority))
        return True
    except OSError as err:
        warn(f'runtime.rt_priority={priority} (SCHED_FIFO) refused by the OS '
             f'({err.strerror}); running with the normal scheduler')
        return False

"""Real-time execution settings, as ros2_control's realtime_tools offers them (no rclpy).

Three ``runtime.*`` keys, all off by default (tests); bringup turns them on for
``--clock wall`` unless ``--realtime off``:

* ``runtime.rt_priority``: SCHED_FIFO priority 1..99 for every thread of the node's
  process (threads started later inherit it); 0 = off (the normal scheduler).  Every
  thread, not only the loop's (as realtime_tools would): the DDS receive threads carry
  each sample to the loop, and at the normal scheduler they queue behind other load
  (measured: docs/guides/wall-clock-stalls.md, "Where the real-time priority goes").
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

__all__ = ['RealtimeOptions', 'parse_realtime', 'apply_realtime']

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


def apply_realtime(options: RealtimeOptions, warn: Callable[[str], None]) -> dict[str, bool]:
    """Apply what is asked to every thread of this process; return what took effect.

    Each refusal is one ``warn()`` naming the key; nothing raises.
    """
    done = {}

    def each_thread(key: str, apply, refused: str) -> None:
        try:
            for tid in _threads():
                apply(tid)
            done[key] = True
        except OSError as err:
            warn(f'runtime.{key}={refused.format(err=err.strerror)}')
            done[key] = False

    if options.cpus:
        each_thread('rt_cpus', lambda tid: os.sched_setaffinity(tid, options.cpus),
                    f'{",".join(map(str, options.cpus))} refused by the OS ({{err}}); '
                    f'running on any CPU')
    if options.priority:
        param = os.sched_param(options.priority)
        each_thread('rt_priority', lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, param),
                    f'{options.priority} (SCHED_FIFO) refused by the OS ({{err}}); '
                    f'running with the normal scheduler')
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

"""Real-time execution settings, as ros2_control's realtime_tools offers them (no rclpy).

Three ``runtime.*`` keys, all off by default (tests); bringup turns them on for
``--clock wall`` unless ``--realtime off``:

* ``runtime.rt_priority``: SCHED_FIFO priority 1..99 for every thread of the node's
  process (threads started later inherit it); 0 = off (the normal scheduler).  Every
  thread, not only the loop's (as realtime_tools would): the DDS receive threads carry
  each sample to the loop, and at the normal scheduler they queue behind other load
  (measured: docs/guides/wall-clock-stalls.md, "Where the real-time priority goes").
* ``runtime.rt_receive_priority``: SCHED_FIFO priority of the process's DDS threads
  (``dds.*``: the shared-memory and UDP receive threads, the event thread) when it
  differs from ``rt_priority``; 0 = the same.  The recorder's own loop may fall
  seconds behind (its readers hold 30 s, config/fastdds.xml), but its receive thread
  must not: samples it has not moved into the reader's history wait in a port of 512,
  which a 1 kHz graph of six topics fills in under 0.1 s, and then are lost.  Measured
  next to a two-process sweep (load 10-12), a 30 s wall-clock run, the recorder's
  receive thread at its loop's 40 against 75: 1484 and 4276 samples lost against 127
  and 12 (docs/reference/clocks.md, "The recorder").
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
    receive_priority: int = 0       # SCHED_FIFO priority of the dds.* threads; 0 = priority

    @property
    def any(self) -> bool:
        return bool(self.priority or self.cpus or self.lock_memory or self.receive_priority)


def parse_realtime(runtime: dict) -> RealtimeOptions:
    """Validate the ``runtime.rt_*`` keys of a node's runtime options."""
    raw, receive = (_priority(runtime, key) for key in ('rt_priority', 'rt_receive_priority'))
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
    return RealtimeOptions(raw, cpus, lock, receive)


def _priority(runtime: dict, key: str) -> int:
    raw = runtime.get(key, 0)
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= 99:
        raise ConfigError(f'runtime.{key}: expected an integer 0..99, got {raw!r}')
    return raw


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def _dds_threads() -> list[int]:
    """This process's Fast DDS threads (their names start with ``dds.``)."""
    found = []
    for tid in _threads():
        try:
            name = open(f'/proc/self/task/{tid}/comm').read().strip()
        except OSError:
            continue
        if name.startswith('dds.'):
            found.append(tid)
    return found


def apply_realtime(options: RealtimeOptions, warn: Callable[[str], None]) -> dict[str, bool]:
    """Apply what is asked to every thread of this process; return what took effect.

    Each refusal is one ``warn()`` naming the key; nothing raises.
    """
    done = {}

    def each_thread(key: str, apply, refused: str, threads=_threads) -> None:
        try:
            for tid in threads():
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
    if options.receive_priority:
        param = os.sched_param(options.receive_priority)
        each_thread('rt_receive_priority',
                    lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, param),
                    f'{options.receive_priority} (SCHED_FIFO) refused by the OS ({{err}}); '
                    f'the DDS threads keep the node\'s priority', threads=_dds_threads)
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

"""One node process: rclpy started, the nodes spun on one executor until the run
ends or a signal comes, every node's log written, rclpy torn down in a fixed order
under a watchdog, and the process left with a code bringup understands.
"""
from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import NoReturn

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn

from rehab_config.errors import ConfigError
from rehab_config.schema import FASTDDS_PROFILE_FILE
from rehab_msgs_py.errors import RehabError
from rehab_node_base.exit_protocol import (
    EXIT_CONFIG,
    EXIT_CRASH,
    EXIT_OK,
    STACK_DUMP_SIGNAL,
    done_marker_line,
)
from rehab_node_base.node import RehabNode
from rehab_node_base.realtime import apply_realtime
from rehab_node_base.stale_shm import remove_stale_fastdds_files

__all__ = ['end_process', 'run_node', 'run_nodes', 'use_fastdds_profile']


def run_node(name: str, factory: Callable[[], RehabNode],
             args: list[str] | None = None) -> NoReturn:
    """Run one node in this process (see :func:`run_nodes`)."""
    return run_nodes([(name, factory)], args)


def use_fastdds_profile(environ=os.environ) -> None:
    """Point Fast DDS at config/fastdds.xml (a 100 ms writer heartbeat: a lost sample
    is repaired within 0.1 s, not 3 s) unless the user chose a profile file, and
    publish synchronously unless the user chose a publication mode.  Read when the
    first participant is created, so call it before rclpy.init."""
    if 'FASTRTPS_DEFAULT_PROFILES_FILE' not in environ and FASTDDS_PROFILE_FILE.is_file():
        environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE_FILE)
    # rmw_fastrtps publishes from a thread of its own by default (ASYNCHRONOUS); with
    # a keep-last-1 writer a sample that the next one replaces before that thread ran is
    # never sent.  Synchronous: publish() hands it to the transport in the caller's
    # thread.  Measured (bench/starved_driver.py, a driver at the normal priority, quiet):
    # the driver got 62 % of its samples answered with asynchronous writers, 90 % here.
    environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')


def run_nodes(factories: list[tuple[str, Callable[[], RehabNode]]],
              args: list[str] | None = None) -> NoReturn:
    """Create the nodes, spin them on one executor, shut down cleanly on SIGINT/SIGTERM.

    The nodes are managed (rehab_node_base.managed): with ``runtime.autostart``
    (the default, run alone) this process configures, then activates them, in the
    given order; under bringup its lifecycle manager does, over the services.
    The process ends when a node is ``finished`` (the plant at the end of a run, a
    node shut down through its lifecycle, a failed configuration) or on a signal.
    Exit codes: 0 normal, 2 invalid parameters (the message names the node and the
    key), 3 crash.  Every configured node's results are written in any case
    (end_run); then the process ends (:func:`end_process`), it does not return.
    """
    args = sys.argv if args is None else args
    use_fastdds_profile()
    # a node started on its own (a user's driver, a respawn) cleans too; under bringup
    # there is nothing left to remove by now (rehab_node_base.stale_shm)
    stale = remove_stale_fastdds_files()
    if stale.removed:
        print(f'rehab-node: {stale.line()}', file=sys.stderr, flush=True)
    # Our own signal handling, not rclpy's: rclpy's shuts the context down on the
    # signal itself, so end_run could no longer publish the latched end-of-run
    # message ("publisher's context is invalid" after a Ctrl-C under `ros2 run`).
    # Here a signal only ends the spin loop; the context lives until the logs are out.
    rclpy.init(args=args, signal_handler_options=rclpy.SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _stop_spinning)
    signal.signal(signal.SIGTERM, _stop_spinning)
    # `kill -USR1 <pid>` writes every thread's Python stack to stderr (the node's .log),
    # from C, so even a process stuck holding the GIL says where: bringup asks for it
    # before it escalates a stop that did not happen.
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    nodes: list[RehabNode] = []
    code = EXIT_OK
    current = factories[0][0]
    executor = None
    try:
        executor = EventsExecutor()
        for name, factory in factories:
            current = name   # named in the error message if its construction fails
            node = factory()
            nodes.append(node)
            executor.add_node(node)
        # Real-time habit: no long cyclic-GC pauses in the loop.  Everything built so
        # far is frozen out of collection; the per-tick code allocates no cycles.
        gc.collect()
        gc.freeze()
        gc.set_threshold(100_000, 50, 1000)
        _apply_realtime(nodes)
        code = _autostart(nodes)
        # spin_once(timeout), never spin(): EventsExecutor.spin() busy-loops when idle
        while code == EXIT_OK and rclpy.ok() and not any(n.finished for n in nodes):
            executor.spin_once(timeout_sec=0.1)
        code = code or max((n.exit_code for n in nodes), default=EXIT_OK)
    except (ConfigError, RehabError) as err:
        print(f'error: [{current}] invalid parameter: {err}', file=sys.stderr)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:  # a bug: say which node, and still write what we have
        if nodes and not rclpy.ok():
            # rclpy's experimental EventsExecutor can raise while a signal shuts the
            # context down; that is the end of a run, not a crash.
            print(f'warning: executor error during shutdown ignored: {err}', file=sys.stderr)
            end_process(_shutdown(nodes, code, executor))
        where = current if len(nodes) < len(factories) else '+'.join(n for n, _ in factories)
        print(f'error: [{where}] crashed: {type(err).__name__}: {err}', file=sys.stderr)
        import traceback
        traceback.print_exc()
        code = EXIT_CRASH
    end_process(_shutdown(nodes, code, executor))


def _autostart(nodes: list[RehabNode]) -> int:
    """Configure every node of ``runtime.autostart``, then activate them; the exit
    code of the first that fails (its error is printed), else 0."""
    starting = [n for n in nodes if n.autostart]
    for node in starting:
        node.trigger_configure()
        if not node.configured:
            return node.exit_code or EXIT_CONFIG
    for node in starting:
        if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            return node.exit_code or EXIT_CRASH
    return EXIT_OK


def _stop_spinning(signum, _frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _apply_realtime(nodes: list[RehabNode]) -> None:
    """One process, one setting: that of the node asking for the highest priority."""
    wanted = [n for n in nodes if n.realtime.any]
    if not wanted:
        return
    node = max(wanted, key=lambda n: n.realtime.priority)
    done = apply_realtime(node.realtime, node.get_logger().warning)
    node.realtime_applied = done
    node.get_logger().info(f'real-time settings {node.realtime._asdict()}: {done}')


def _shutdown(nodes: list[RehabNode], code: int, executor=None) -> int:
    """Run every node's end_run (its results are written), say so in the log (the done
    marker bringup reads), then tear rclpy down in a fixed order under a watchdog:
    executor, nodes, context."""
    # No second signal may interrupt writing the logs.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for node in nodes:
        try:
            node.end_run()
        except Exception as err:
            print(f'error: [{node.get_name()}] during shutdown: {err}', file=sys.stderr)
            code = code or EXIT_CRASH
    # The work is written: from here on nothing can be lost, and bringup treats a hang
    # or a watchdog exit after this line as a warning (exit_protocol).  The teardown
    # still runs, because a participant that leaves cleanly is gone from its peers at
    # once and removes its /dev/shm segments; one that just vanishes stays matched
    # until its lease expires.
    print(done_marker_line(code), file=sys.stderr, flush=True)
    guard = threading.Timer(SHUTDOWN_GRACE_S, _exit_hung, (code,))
    guard.daemon = True
    guard.start()
    # The timer needs the GIL.  A teardown that hangs holding it blocks it;
    # faulthandler's watchdog is a C thread: a second later it writes every thread's
    # stack to stderr (the node's .log, for the next person) and exits 1.
    faulthandler.dump_traceback_later(SHUTDOWN_GRACE_S + 1.0, exit=True)
    try:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        # The context last, here and not at interpreter exit: destroying it deletes the
        # DDS participant (and its shared-memory segments in /dev/shm).
        context = rclpy.get_default_context()
        context.try_shutdown()
        context.destroy()
    except Exception as err:   # the logs are written: a warning, the exit code stays
        print(f'warning: rclpy teardown failed: {type(err).__name__}: {err}', file=sys.stderr)
    faulthandler.cancel_dump_traceback_later()
    guard.cancel()
    return code


def end_process(code: int) -> NoReturn:
    """Leave without the interpreter's finalization.  Everything is written and torn
    down by now; what finalization would still run (garbage collection of handles in
    no fixed order, C++ static destructors, daemon threads frozen) is where a node
    twice hung in CI after its log was written and its watchdog cancelled (the
    reference node, then the observer, until bringup's SIGKILL)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


SHUTDOWN_GRACE_S = 3.0


def _exit_hung(code: int) -> None:
    print(f'warning: rclpy shutdown hung for {SHUTDOWN_GRACE_S:g} s after the logs were '
          f'written; exiting', file=sys.stderr, flush=True)
    os._exit(code)


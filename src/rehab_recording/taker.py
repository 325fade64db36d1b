"""Taking the recorder's messages: every subscription's waiting messages at once,
in batches, by a thread with its own wait set (or by an executor timer in a
composed process), handed to the BagSink in reception order."""
from __future__ import annotations

import resource
import threading
import time
from collections.abc import Callable

from rehab_node_base.tap import TapSet
from rehab_node_base.wall_clock import wall_ns
from rehab_recording.sink import BagSink
from rehab_recording.topic_table import TOPIC_TABLE

__all__ = ['Drain', 'Taker', 'subscribe_all']


def _noop(_msg) -> None:
    """Never called: the taker takes the messages itself."""


def subscribe_all(node, clock_mode: str, skip: list[str] = ()) -> dict:
    """A raw subscription to every topic of the table on ``node`` (one no executor
    spins), KEEP_ALL (Fast DDS holds 5000 waiting samples a topic); latched topics
    RELIABLE + TRANSIENT_LOCAL.  The per-tick topics are RELIABLE in lockstep, where
    their writers keep 3 s for a recorder that lags; on the wall clock, where they
    keep only the newest sample, BEST_EFFORT: a reliable reader gets nothing repaired
    from such a writer, but a sample it missed holds back the later ones until the
    writer's next heartbeat, and the ones queued behind it were lost.  Measured next
    to a two-process sweep, two 30 s wall-clock runs each: reliable lost 19040,
    6218, best effort 28, 183 (docs/reference/clocks.md, "The recorder").  Topics in
    ``skip`` (read from taps instead) get no subscription."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    def qos(spec) -> QoSProfile:
        reliable = spec.latched or not spec.per_tick or clock_mode == 'sim'
        return QoSProfile(
            depth=1000, history=HistoryPolicy.KEEP_ALL,
            reliability=(ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.latched
                        else DurabilityPolicy.VOLATILE))
    return {spec.name: node.create_subscription(spec.cls, spec.name, _noop, qos(spec), raw=True)
            for spec in TOPIC_TABLE if spec.name not in skip}


def take_all(entries, since_ns: int | None = None) -> list:
    """Every message waiting in every subscription: (received ns, index, seq, bytes).

    ``received``: on this process's wall clock that does not step
    (rehab_node_base.wall_clock), the time of the take less how long the message
    waited.  DDS stamps its receipt on the system clock, so the wait is measured
    there, right after the take, and bounded by the time since ``since_ns`` (the
    previous take began; it was not there yet): a step of the system clock between
    receipt and take cannot move a message by the step."""
    taken_all = []
    for index, spec, sub in entries:
        handle = sub.handle
        with handle:
            while True:
                taken = handle.take_message(spec.cls, True)
                if taken is None:
                    break
                data, info = taken
                taken_all.append((info.get('received_timestamp'), index,
                                  info.get('publication_sequence_number'), data))
    system_now, wall_now = time.time_ns(), wall_ns()
    longest = None if since_ns is None else max(0, wall_now - since_ns)
    batch = []
    for received, index, seq, data in taken_all:
        wait = max(0, system_now - received) if received else 0
        if longest is not None and wait > longest:
            wait = longest
        batch.append((wall_now - wait, index, seq, data))
    return batch


class Taker:
    """``subs``: topic -> raw subscription of a node no executor spins: a thread of
    its own takes them (also in a composed process, where an executor timer measured
    no faster)."""

    def __init__(self, sink: BagSink, subs: dict, context, logger, *, batch_period_s: float,
                 flush_period_s: float, lag_warn_s: float, taps: TapSet):
        self.sink, self.context, self.logger = sink, context, logger
        self.batch_period_s, self.flush_period_s = batch_period_s, flush_period_s
        self.lag_warn_s = lag_warn_s
        self.entries = [(i, spec, subs[spec.name]) for i, spec in enumerate(TOPIC_TABLE)
                        if spec.name in subs]
        self.taps = taps if taps.topics else None
        self._tap_index = {spec.name: i for i, spec in enumerate(TOPIC_TABLE)}
        self._last_scan = 0.0
        self.write_error: str | None = None
        self.taker_cpu_s = self.take_cpu_s = 0.0
        self.closed = False
        self._stop = threading.Event()
        self._last_flush = time.monotonic()
        self._warned_at = 0.0
        self._last_take_ns: int | None = None     # wall clock (wall_ns) [ns]
        self.thread = threading.Thread(target=self._loop, name='bag-taker', daemon=True)

    def start(self) -> None:
        self.thread.start()

    def finish(self) -> None:
        """Take and write what is left; then nothing more is taken."""
        self._stop.set()
        self.thread.join()
        self.closed = True
        if self.taps is not None:
            self.taps.close()

    def _loop(self) -> None:
        try:
            self._loop_inner()
        except Exception as err:   # kept for the end of the run; never die silently
            self.write_error = f'{type(err).__name__}: {err}'
            self.logger.error(f'bag writer failed: {self.write_error}')
        finally:
            self.taker_cpu_s = time.thread_time()

    def _loop_inner(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        entries = self.entries
        with self.context.handle:
            wait_set = _rclpy.WaitSet(len(entries), 0, 0, 0, 0, 0, self.context.handle)
        while True:
            stopping = self._stop.is_set()
            try:
                if not stopping:
                    wait_set.clear_entities()
                    for _i, _spec, sub in entries:
                        wait_set.add_subscription(sub.handle)
                    if self.taps is not None:
                        # the rings hold 8 s; nothing to wait on but the period
                        time.sleep(self.batch_period_s)
                    else:
                        wait_set.wait(50_000_000)                  # GIL released
                        if (wait_set.get_ready_entities('subscription')
                                and self.batch_period_s > 0):
                            time.sleep(self.batch_period_s)        # let a batch accumulate
                cutoff = wall_ns()
                batch = take_all(entries, self._last_take_ns)
                if self.taps is not None:
                    batch += self._take_taps(scan=stopping)
                self._last_take_ns = cutoff
            except Exception:
                if self.context.ok():
                    raise
                stopping, cutoff, batch = True, None, []   # the context is gone: finish
            self.sink.write_batch(batch, None if stopping else cutoff)
            self._housekeeping()
            if stopping:
                break

    def _take_taps(self, scan: bool) -> list:
        """What the rings hold, as take_all's (stamp ns, index, seq, bytes); the rings
        that appeared (a restarted node's) are opened twice a second, and at the end."""
        taps = self.taps
        now = time.monotonic()
        if scan or now - self._last_scan >= 0.5:
            self._last_scan = now
            taps.scan()
        index = self._tap_index
        return [(stamp, index[topic], seq, data) for topic, stamp, seq, data in taps.read()]

    def stats(self) -> dict:
        usage = resource.getrusage(resource.RUSAGE_SELF)     # the whole process
        return {'cpu_s': round(float(usage.ru_utime + usage.ru_stime), 3),
                'taker_cpu_s': round(self.taker_cpu_s, 3),
                'take_cpu_s': round(self.take_cpu_s, 3), 'write_error': self.write_error}

    def _housekeeping(self) -> None:
        now = time.monotonic()
        sink = self.sink
        if now - self._last_flush >= self.flush_period_s:
            sink.flush()
            self._last_flush = now
        if sink.lag_ms > self.lag_warn_s * 1e3 and now - self._warned_at > 1.0:
            self._warned_at = now
            self.logger.warning(f'falling behind: messages wait {sink.lag_ms:.0f} ms to be '
                                f'taken ({sink.backlog} at once)')


class Drain:
    """A clean close on SIGINT/SIGTERM: the first signal keeps the recorder taking
    messages until they have been idle for ``idle_s`` (at most ``max_s``); a second
    one ends it now.  ``last_message``: perf_counter of the newest message taken."""

    def __init__(self, idle_s: float, max_s: float, last_message: Callable[[], float]):
        self.idle_s, self.max_s, self.last_message = idle_s, max_s, last_message
        self.since: float | None = None
        self.signals = 0

    def on_signal(self, signum, _frame) -> None:
        self.signals += 1
        if self.since is None:
            self.since = time.perf_counter()

    def done(self) -> bool:
        if self.signals > 1:
            return True
        if self.since is None:
            return False
        now = time.perf_counter()
        return now - self.last_message() >= self.idle_s or now - self.since >= self.max_s

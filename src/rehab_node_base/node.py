"""What every rehab node shares: parameters, readiness, rejection counters,
diagnostics and the per-tick log.  The process around the nodes (start, spin,
signals, teardown, exit) is rehab_node_base.process.

A node is a thin adapter: it converts messages to arrays (rehab_msgs_py.topics),
calls the core code and publishes the result.  Everything here is plumbing.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool, String

from rehab_config.errors import ConfigError
from rehab_config.schema import (
    RuntimeParams,
    StackConfig,
    config_from_node_parameters,
    runtime_params,
)
from rehab_msgs_py import topics
from rehab_msgs_py.errors import MalformedMessageError
from rehab_node_base.realtime import parse_realtime
from rehab_node_base.running_stats import RunningStats
from rehab_safety.side import SafetySide

__all__ = ['RehabNode', 'RunningStats', 'parse_readers']

RUNTIME_PREFIX = 'runtime.'
UNNAMED = '<unnamed writer'   # a publisher whose node DDS has not named yet


def publisher_name(info) -> str:
    """'/namespace/node' of a TopicEndpointInfo, or '<unnamed writer GID>' while its
    node is ``_NODE_NAME_UNKNOWN_`` to the graph (not discovered yet, or no ROS node)."""
    if info.node_name == '_NODE_NAME_UNKNOWN_':
        gid = ''.join(f'{b:02x}' for b in info.endpoint_gid)
        return f'{UNNAMED} {gid[:24]}>'
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def rss_kb() -> int:
    """Resident set size of this process [KiB] (Linux)."""
    try:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') // 1024
    except OSError:
        return -1


_PARAMETER_SERVICES = ('describe_parameters', 'get_parameters', 'get_parameter_types',
                       'list_parameters', 'set_parameters', 'set_parameters_atomically')


def parse_readers(text: str) -> dict[str, int]:
    """``runtime.expect_readers``: ``'/joint_states=2,/clock=1'`` -> {topic: readers}."""
    out = {}
    for item in filter(None, text.split(',')):
        topic, _, count = item.partition('=')
        if not topic.startswith('/') or not count.isdigit():
            raise ConfigError(f'runtime.expect_readers: expected topic=count,..., got {item!r}')
        out[topic] = int(count)
    return out


class RehabNode(Node):
    """Base class: validated config, runtime options, readiness and diagnostics."""

    def __init__(self, name: str):
        super().__init__(name, automatically_declare_parameters_from_overrides=True)
        flat = {name: p.value for name, p in self.get_parameters_by_prefix('').items()}
        runtime = {k[len(RUNTIME_PREFIX):]: v for k, v in flat.items()
                   if k.startswith(RUNTIME_PREFIX)}
        stack = {k: v for k, v in flat.items() if not k.startswith(RUNTIME_PREFIX)}
        self.cfg: StackConfig = config_from_node_parameters(name, stack)
        self.runtime = runtime
        self.rt: RuntimeParams = runtime_params(runtime)   # every runtime.* key, validated
        self.clock_mode = self.rt.clock
        self.realtime = parse_realtime(runtime)     # runtime.rt_*: off unless asked
        self.raw = topics.RawDecoder(self.cfg.robot.joint_names)
        self.log_path = Path(self.rt.log_dir) / f'{name}.npz' if self.rt.log_dir else None
        self.dt_ns = int(round(self.cfg.dt_s * 1e9))
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.rejected: dict[str, int] = {}
        self._last_log_s: dict[str, float] = {}     # log_throttled: key -> monotonic [s]
        self.counters: dict[str, int] = {}
        # the wall-clock plant's loop thread counts its commands' rejections while the
        # executor thread counts the other topics' (shared reason counters)
        self._count_lock = threading.Lock()
        # messages delivered to us, per topic; may exist already (see create_subscription)
        self.received: dict[str, int] = self.__dict__.get('received', {})
        self._ready_sent = False
        # topic -> readers our writer of it must match before we say ready (bringup)
        self.expected_readers = parse_readers(self.rt.expect_readers)
        self.rss_kb_start = rss_kb()
        self._expected_pubs: dict[str, int] = {}
        self._expected_subs: dict[str, int] = {}
        self._single_topics: list[str] = []
        self._single_timer = None
        self.second_publishers: dict[str, list[str]] = {}   # topic -> publisher nodes
        self.safety_events: list[dict] = []   # record_event (nodes without a safety side)
        # the node's safety core (rehab_safety.side.SafetySide); set by plant, controller
        self.safety_side: SafetySide | None = None
        self._ready_pub = self.create_publisher(String, topics.READY, topics.QOS_LATCHED)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)
        # the safety state, latched, on every change (checked at 20 Hz, and at once on
        # an e-stop or a second publisher): _check_safety_state
        self._safety_pub = self.create_publisher(DiagnosticArray, topics.SAFETY_STATE,
                                                 topics.QOS_LATCHED)
        self._safety_state: tuple[bytes, str] | None = None
        self.create_timer(0.05, self._check_safety_state, clock=self.steady)
        self._ready_timer = None
        self.add_on_set_parameters_callback(self._refuse_parameter_changes)
        self._answer_every_parameter_request()

    def _answer_every_parameter_request(self) -> None:
        """Every parameter request gets an answer, never a crash.

        rclpy converts a request before any callback of ours runs, and a malformed one
        (``ParameterValue.type = 200``) raises ValueError inside the executor, which
        ends the node.  So each parameter service's callback is wrapped: an exception
        becomes a refusal with the reason (set) or an empty answer (get, list, ...),
        and is counted.
        """
        from rcl_interfaces.msg import SetParametersResult

        def guarded(callback, service_name):
            def answer(request, response):
                try:
                    return callback(request, response)
                except Exception as err:  # noqa: BLE001 - any malformed request
                    reason = f'refused: malformed request: {type(err).__name__}: {err}'
                    self.count('parameter_requests_malformed')
                    self.get_logger().warning(f'{service_name}: {reason}',
                                              throttle_duration_sec=1.0)
                    if hasattr(response, 'results'):          # SetParameters
                        response.results = [SetParametersResult(successful=False,
                                                                reason=reason)
                                            for _ in request.parameters]
                    elif hasattr(response, 'result'):         # SetParametersAtomically
                        response.result = SetParametersResult(successful=False,
                                                              reason=reason)
                    return response
            return answer

        for service in self.services:
            if service.srv_name.rsplit('/', 1)[-1] in _PARAMETER_SERVICES:
                service.callback = guarded(service.callback, service.srv_name)

    def _refuse_parameter_changes(self, parameters):
        """Parameters are validated once, at start-up; safety limits never change live."""
        from rcl_interfaces.msg import SetParametersResult
        names = [p.name for p in parameters]
        if not names:
            return SetParametersResult(successful=True)
        safety = [n for n in names if n.startswith('safety.')]
        if 'use_sim_time' in names:
            reason = ('refused: use_sim_time is fixed by the run\'s clock (runtime.clock); '
                      'switching clocks mid-run would break the watchdogs and the pairing')
        elif safety:
            reason = (f'refused: {safety[0]} is a safety limit and cannot be changed at '
                      f'runtime; restart the node with a new parameter file')
        else:
            reason = (f'refused: {names[0]} is read at start-up only; restart the node '
                      f'with a new parameter file')
        self.get_logger().warning(reason)
        self.count('parameter_changes_refused')
        return SetParametersResult(successful=False, reason=reason)

    def create_subscription(self, msg_type, topic, callback, qos_profile, *, raw=False,
                            counted_by_callback: bool = False, **kwargs):
        """Node.create_subscription, counting every delivery (the per-tick message
        budget in bench/benchmark_graph.py is read from these counts) and every
        message that cannot be deserialized.

        A typed subscription would lose those silently: rmw_fastrtps drops CDR it cannot
        deserialize inside the take, before any callback or exception (checked with
        rclpy 7.1.6).  So every subscription takes the raw bytes, and a typed one
        deserializes them here (the same C conversion rclpy would run): garbage is a
        named MalformedMessageError, counted and logged like any rejected message.  A
        ``raw=True`` caller decodes (and counts) the bytes itself (RawDecoder).

        A hot callback (1 kHz) counts its own delivery (``counted_by_callback=True``: it
        does ``self.received[topic] += 1``); raw, it then has no wrapper call at all.
        With ``use_sim_time`` rclpy's TimeSource subscribes to /clock from inside
        ``Node.__init__``, before ours has run, so the counter is created here too."""
        received = self.__dict__.setdefault('received', {})
        received.setdefault(topic, 0)
        if raw and counted_by_callback:
            counted = callback
        elif raw:
            def counted(msg, _callback=callback, _topic=topic):
                received[_topic] += 1
                _callback(msg)
        else:
            step = 0 if counted_by_callback else 1

            def counted(buf, _callback=callback, _topic=topic, _type=msg_type):
                received[_topic] += step
                try:
                    msg = topics.deserialize_checked(buf, _type, _topic)
                except MalformedMessageError as err:
                    self.reject(_topic, err)
                    return
                _callback(msg)
        return super().create_subscription(msg_type, topic, counted, qos_profile, raw=True,
                                           **kwargs)

    # ------------------------------------------------- hot topics (fast path)
    def decode_state(self, msg: bytes, topic: str, need_velocity: bool = False):
        """A JointSample from a raw buffer."""
        return self.raw.joint_state(msg, topic, need_velocity=need_velocity)

    def decode_reference(self, msg: bytes):
        """The /reference horizon (rehab_msgs_py.topics.decode_reference_horizon) from
        a raw buffer."""
        return self.raw.reference_horizon(msg, self.dt_ns)

    def decode_command(self, msg: bytes):
        return self.raw.command(msg)

    def state_out(self, stamp_ns: int, position_rad, velocity_radps=None) -> bytes:
        """What to publish on a JointState topic: prebuilt CDR."""
        return self.raw.joints.encode(stamp_ns, position_rad, velocity_radps)

    def command_out(self, torque_nm, stamp_ns: int) -> bytes:
        return self.raw.commands.encode(torque_nm, stamp_ns)

    # ---------------------------------------------------------------- readiness
    def announce_ready_when_connected(self, publishers: dict[str, int],
                                      subscriptions: dict[str, int]) -> None:
        """Publish our name on /rehab/ready once these topics have enough peers.

        ``publishers``: topic of one of our publishers -> readers it needs at least
        (more if ``runtime.expect_readers`` names more: bringup knows the graph);
        ``subscriptions``: topic of one of our subscriptions -> publishers it needs.
        """
        self._expected_pubs = {t: max(n, self.expected_readers.get(t, 0))
                               for t, n in publishers.items()}
        self._expected_subs = subscriptions
        self._ready_timer = self.create_timer(0.02, self._check_ready, clock=self.steady)

    def start_when_graph_ready(self, start: Callable[[], None], readers: dict[str, int],
                               before: Callable[[], None] | None = None) -> None:
        """Call ``start`` once, when every node of ``runtime.expect_ready`` said it is
        ready (on /rehab/ready) and our writers have matched ``readers`` (topic ->
        count).  Discovery is asymmetric: a node may say it is ready before our writer
        has matched its reader, and a volatile sample sent then would be lost.
        ``before`` runs at every check until then (the plant counts early commands)."""
        expected = set(self.rt.expect_ready.split(',')) - {''}
        ready: set[str] = set()
        timer = None

        def check(msg: String | None = None) -> None:
            if msg is not None:
                ready.add(msg.data)
            if timer.is_canceled():
                return
            if before is not None:
                before()
            if expected <= ready and self.writers_matched(readers):
                timer.cancel()
                self.get_logger().info('graph connected; time starts')
                start()
        self.create_subscription(String, topics.READY, check, topics.QOS_LATCHED)
        timer = self.create_timer(0.02, check, clock=self.steady)
        self.get_logger().info(f'waiting for {sorted(expected) or "nobody"} and readers '
                               f'{readers}')

    def matched_readers(self, topic: str) -> int:
        """Readers our own writer of ``topic`` has matched: what delivery needs.  The
        graph's count (count_subscribers) may already see a reader our writer has not
        matched yet, so a sample sent then would be lost (volatile QoS)."""
        pub = next((p for p in self.publishers if p.topic_name == topic), None)
        return self.count_subscribers(topic) if pub is None else pub.get_subscription_count()

    def writers_matched(self, readers: dict[str, int]) -> bool:
        return all(self.matched_readers(t) >= n for t, n in readers.items())

    def _check_ready(self) -> None:
        ok = self.writers_matched(self._expected_pubs) and \
            all(self.count_publishers(t) >= n for t, n in self._expected_subs.items())
        if ok and not self._ready_sent:
            self._ready_sent = True
            self._ready_pub.publish(String(data=self.get_name()))
            self.get_logger().info('connected; ready')
            self._ready_timer.cancel()

    # ---------------------------------------------------------------- bad input
    def reject(self, topic: str, err: Exception) -> None:
        """Count a dropped message and warn (throttled to one line per second)."""
        with self._count_lock:
            self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.count(f'rejected.{type(err).__name__}')     # why: one counter per reason
        self.log_throttled(f'reject {topic}', lambda: f'dropped message on {topic} '
                           f'({self.rejected[topic]} so far): {err}')

    def log_throttled(self, key: str, text, level: str = 'warning',
                      period_s: float = 1.0) -> None:
        """Log at most once per ``period_s`` per ``key``; ``text``: a str or a callable
        making it (formatted only when logged).

        rclpy's own ``throttle_duration_sec`` finds the caller's frame and source line
        on every call, also when it then suppresses the line, so a 2 kHz flood of bad
        commands kept the plant's executor busy and delayed the good ones (issue 10).
        This check is one clock read and a dict lookup."""
        now = time.monotonic()
        if now - self._last_log_s.get(key, -math.inf) < period_s:
            return
        self._last_log_s[key] = now
        message = text() if callable(text) else text
        # one call site per severity: rclpy refuses (ValueError) a call site whose
        # severity changes between calls
        if level == 'error':
            self.get_logger().error(message)
        elif level == 'info':
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)

    # ------------------------------------------------------ single publishers
    def watch_single_publisher(self, topic: str, period_s: float = 0.05) -> None:
        """``topic`` must have exactly one publisher: check the graph periodically
        (get_publishers_info_by_topic) and call :meth:`on_second_publisher` once.

        Every 50 ms: the controller must stop commanding within 0.25 s of a second
        publisher's appearance, and discovery itself takes part of that."""
        if topic in self._single_topics:
            return
        self._single_topics.append(topic)
        if self._single_timer is None:
            self._single_timer = self.create_timer(period_s, self._check_single_publishers,
                                                   clock=self.steady)

    @property
    def second_publisher_stops(self) -> bool:
        """safety.second_publisher_response, with auto = stop with the wall clock."""
        response = self.cfg.safety.second_publisher_response
        return response == 'stop' or (response == 'auto' and self.clock_mode == 'wall')

    def _check_single_publishers(self) -> None:
        for topic in self._single_topics:
            known = self.second_publishers.get(topic)
            if known is not None:
                self._rename_publishers(topic, known)
                continue
            # the count is cheap; the endpoint infos (names, QoS objects) are not
            if self.count_publishers(topic) <= 1:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if len(infos) > 1:
                names = sorted(publisher_name(i) for i in infos)
                self.second_publishers[topic] = names
                self.get_logger().error(f'{len(names)} publishers on {topic} (exactly one '
                                        f'expected): {names}')
                self.on_second_publisher(topic, names)
                self._check_safety_state()

    def _rename_publishers(self, topic: str, known: list[str]) -> None:
        """A writer whose node DDS has not named yet (``_NODE_NAME_UNKNOWN_``: its
        participant's node list arrives after its endpoints) is shown by its GID
        first; once a second, look again, so the report ends with its node's name."""
        if not any(n.startswith(UNNAMED) for n in known) or \
                time.monotonic() - self._last_log_s.get(f'rename {topic}', 0.0) < 1.0:
            return
        self._last_log_s[f'rename {topic}'] = time.monotonic()
        names = sorted(publisher_name(i) for i in self.get_publishers_info_by_topic(topic))
        if len(names) > 1 and names != known:
            self.second_publishers[topic] = names
            self.get_logger().error(f'publishers on {topic} now: {names}')

    def on_second_publisher(self, topic: str, names: list[str]) -> None:
        """Stop, or only record the event (``safety.second_publisher_response``).  A
        node without a safety side (the observer) records the event itself."""
        reason = f'second publisher on {topic}: {names}'
        if self.safety_side is not None:
            self.safety_side.second_publisher(reason, stop=self.second_publisher_stops)
        else:
            self.record_event('second_publisher', reason)

    def record_event(self, kind: str, reason: str) -> None:
        """A safety event of a node without a safety side, for the summary's
        ``safety.events`` (written with the node's log), at :meth:`event_time_s`."""
        self.safety_events.append({'t_s': self.event_time_s(), 'kind': kind,
                                   'reason': reason})

    def event_time_s(self) -> float:
        """Run time [s] of an event this node records; override (nan: unknown)."""
        return math.nan

    # ---------------------------------------------------------------- e-stop
    def offer_estop(self) -> None:
        """/rehab/estop (``true`` engages the e-stop of :attr:`safety_side`) and the
        ``~/reset_estop`` service, behind the latch of rehab_safety.estop."""
        from std_srvs.srv import Trigger

        from rehab_safety.estop import EstopLatch
        self.estop_latch = EstopLatch(self.cfg.safety.stop.rest_velocity_radps)
        self.create_service(Trigger, '~/reset_estop', self._on_reset_estop)
        self.create_subscription(Bool, topics.ESTOP, self._on_estop_bytes, topics.QOS_LATCHED,
                                 raw=True)

    def _on_estop_bytes(self, buf: bytes) -> None:
        """/rehab/estop, raw: a message that is no valid Bool (garbage, or a bool byte
        other than 0 or 1, which rclpy would read as true) is counted as malformed
        (``rejected/rehab/estop`` and ``estop_malformed``, in the summary's
        ``safety``) AND engages the e-stop.  Only ``true`` engages and nothing on
        the topic releases, so an unreadable message can only have meant "stop"; and a
        stop is the side a fault must fail to (as a broken e-stop circuit does)."""
        try:
            value = topics.decode_bool(buf, topics.ESTOP)
        except MalformedMessageError as err:
            self.reject(topics.ESTOP, err)
            self.count('estop_malformed')
            value = True
        self._on_estop(Bool(data=value))

    def _on_estop(self, msg: Bool) -> None:
        if not msg.data:
            self.refuse_topic_reset()      # only ~/reset_estop, at rest, releases
            return
        self.estop_latch.engage()
        newly = self.safety_side.engage_estop()
        if newly:
            self.get_logger().error('EMERGENCY STOP engaged: stopping the arm until reset')
        self.on_estop_engaged()
        if newly:   # at once, as diagnostic_updater's force_update, not at the 1 Hz timer
            self._check_safety_state()

    def on_estop_engaged(self) -> None:
        """Override: an immediate reaction to the e-stop (the controller's 0 N m)."""

    def _on_reset_estop(self, request, response):
        side = self.safety_side
        response.success, response.message = self.estop_latch.request_reset(side.speed_radps)
        if response.success and side.reset_estop():
            self.get_logger().warning('emergency stop reset through the service')
        self.get_logger().info(f'reset_estop: {response.message}')
        return response

    def refuse_topic_reset(self) -> None:
        """``false`` on /rehab/estop: never a release (rehab_safety.estop).  While an
        e-stop is latched it is refused, counted (``estop_topic_resets_refused``, in
        /diagnostics and the node's log) and logged; otherwise there is nothing to do."""
        if not self.estop_latch.engaged:
            return
        reason = self.estop_latch.topic_false()
        self.count('estop_topic_resets_refused')
        self.log_throttled('estop false', lambda: f'{reason} '
                           f'({self.counters["estop_topic_resets_refused"]} so far)')

    def refused_resets_note(self) -> str:
        """'; N false on /rehab/estop refused' for a diagnostics message, or ''."""
        n = self.counters.get('estop_topic_resets_refused', 0)
        return f'; {n} false on {topics.ESTOP} refused (reset: ~/reset_estop at rest)' \
            if n else ''

    def plausibility_gate(self, topic: str):
        """A PlausibilityGate for ``topic``'s positions (rehab_safety.plausibility)."""
        from rehab_safety.plausibility import PlausibilityGate
        safety = self.cfg.safety
        # The plant's velocity limit, not the controller's: the samples of an arm
        # between the two must reach the controller, whose velocity limit then stops
        # it (rejected, they would hide the overspeed); beyond the plant's own limit
        # the plant stops by itself.  Doubt shorter than the controller's watchdog:
        # one bad sample stops nothing.
        self._doubt_estop = self.create_publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
        return PlausibilityGate(safety.plant_velocity_limit_radps, safety.sample_noise_rad,
                                self.dt_ns, topic,
                                doubt_ticks=max(1, safety.measurement_timeout_ticks // 2),
                                acceleration_limit_radps2=safety.sample_acceleration_limit_radps2)

    def withhold_in_doubt(self, gate, received_ns: int) -> bool:
        """Whether to publish nothing for this (accepted) sample: its stream had an
        implausible sample within the gate's doubt (rehab_safety.plausibility),
        counted in ``samples_withheld``.  Wall clock only: in lockstep time moves
        only with our output, nothing moves the arm meanwhile, and the sim's stamps
        are the only ones a rogue cannot know ahead."""
        if self.clock_mode != 'wall':
            return False
        if gate.unconfirmed and gate.latched is None:
            writers = self.second_publishers.get(gate.topic) if gate.stretched else None
            if not writers:      # accepted after a gap: the next sample must confirm it
                self.count('samples_unconfirmed')
                return True
            # with two writers a sample after a gap has no known source, and a rogue's
            # stream confirms itself (rehab_safety.plausibility): the doubt latches
            gate.latch(f'{gate.topic}: a sample far off the last after a gap, while '
                       f'{writers} publish it: its source is unknown; measurement in doubt '
                       f'until restart')
        if not gate.in_doubt(received_ns):
            return False
        if gate.latched is not None and not self.counters.get('measurement_doubt_latched'):
            self.count('measurement_doubt_latched')
            # at once, on the e-stop path: through the plant's command watchdog the last
            # commands, computed on samples a rogue may have written, acted 20 ms more
            self._doubt_estop.publish(Bool(data=True))
            self.record_event('measurement_doubt', f'{gate.latched}; /rehab/estop sent: the '
                              f'plant\'s own stop on its own sensors takes over at once')
            self.get_logger().error(gate.latched)
        self.count('samples_withheld')
        self.log_throttled('withheld', lambda: f'{gate.topic} in doubt (an implausible '
                           f'sample within {gate.doubt_ns // 1_000_000} ms): '
                           f'{self.counters["samples_withheld"]} samples withheld so far',
                           level='error')
        return True

    def reject_implausible(self, topic: str, err: Exception) -> None:
        """An implausible sample: dropped and counted like any rejected message, and
        ``implausible_samples`` (the summary's ``safety``); the first one is a safety
        event: a sensor or a publisher is lying."""
        self.count('implausible_samples')
        if self.counters['implausible_samples'] == 1:
            self.record_event('implausible_sample', f'{err} (dropped; later ones counted)')
        self.reject(topic, err)

    def stamp_gate(self, topic: str):
        """A StampGate for ``topic`` with the configured window (rehab_safety.stamps)."""
        from rehab_safety.stamps import StampGate
        return StampGate(int(round(self.cfg.safety.stamp_window_s * 1e9)), topic,
                         against_clock=self.clock_mode == 'wall')

    def gate_now_ns(self, gate) -> int:
        """The clock a StampGate compares with: ours with the wall clock; unused in
        lockstep (the gate anchors on the last stamp), so not read there."""
        return self.now_ns() if gate.against_clock else 0

    def now_ns(self) -> int:
        """This node's clock [ns]: sim time with use_sim_time, else system time."""
        return self.get_clock().now().nanoseconds

    def count(self, name: str, n: int = 1) -> None:
        with self._count_lock:
            self.counters[name] = self.counters.get(name, 0) + n

    # -------------------------------------------------------------- diagnostics
    def diagnostic_values(self) -> dict:
        """Override to add node-specific key/values."""
        return {}

    def safety_state(self) -> tuple[bytes, str]:
        """(level, message) of this node's safety, diagnostic_msgs conventions: ERROR
        for a stop (e-stop, safe stop), a second publisher or a measurement in doubt;
        WARN for a watchdog trip; else OK.  The message names the reason."""
        side = self.safety_side
        stop = side.stop_status() if side is not None else None
        if stop is not None:
            return DiagnosticStatus.ERROR, stop + self.refused_resets_note()
        if self.second_publishers:
            return DiagnosticStatus.ERROR, '; '.join(
                f'second publisher on {t}: {n}' for t, n in self.second_publishers.items())
        doubt = [e['reason'] for e in self.safety_events if e['kind'] == 'measurement_doubt']
        if doubt:
            return DiagnosticStatus.ERROR, doubt[0]
        trip = side.watchdog_status() if side is not None else None
        if trip is not None:
            return DiagnosticStatus.WARN, trip
        return DiagnosticStatus.OK, 'ok'

    def diagnostic_level(self) -> tuple[bytes, str]:
        """(level, message) for /diagnostics: :meth:`safety_state`, and WARN for
        rejected messages (named with their counts) where the safety state is OK or
        WARN."""
        level, message = self.safety_state()
        if level == DiagnosticStatus.ERROR or not self.rejected:
            return level, message
        topics_ = ', '.join(f'{t} ({n})' for t, n in sorted(self.rejected.items()))
        rejected = f'rejected messages: {topics_}'
        return DiagnosticStatus.WARN, rejected if message == 'ok' else f'{message}; {rejected}'

    def _check_safety_state(self) -> None:
        """On a change of :meth:`safety_state`: publish it on the latched
        /rehab/safety_state (a console that subscribes later gets it at once), and
        /diagnostics now, not at the next 1 Hz beat (which repeats it while it lasts)."""
        state = self.safety_state()
        if state == self._safety_state:
            return
        first = self._safety_state is None
        self._safety_state = state
        self._safety_pub.publish(self._status_array(*state, values={}))
        if not first:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        with self._count_lock:        # copies: another thread may add a key meanwhile
            rejected, counters = dict(self.rejected), dict(self.counters)
        values = {'rejected_total': sum(rejected.values())}
        values.update({f'rejected{t}': n for t, n in rejected.items()})
        values.update(counters)
        values.update(self.diagnostic_values())
        self._diag_pub.publish(self._status_array(*self.diagnostic_level(), values=values))

    def _status_array(self, level: bytes, message: str, values: dict) -> DiagnosticArray:
        """This node's status as /diagnostics and /rehab/safety_state carry it."""
        status = DiagnosticStatus(
            level=level, name=f'rehab/{self.get_name()}', hardware_id='rehab',
            message=message,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg

    # -------------------------------------------------------------- the tick log
    def write_log(self, arrays: dict[str, np.ndarray], stats: dict) -> None:
        """Save this node's per-tick log and final statistics for bringup."""
        if self.log_path is None:
            return
        path = Path(self.log_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix('.tmp.npz')
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        # a safety side's events (stats) and the node's own (record_event), in time order
        stats = dict(stats)       # the caller may send the same stats on (run_info)
        events = sorted([*self.safety_events, *stats.pop('safety_events', [])],
                        key=lambda e: e['t_s'] if e['t_s'] == e['t_s'] else math.inf)
        stats = {'node': self.get_name(), 'rejected': self.rejected,
                 'second_publishers': self.second_publishers,
                 'safety_events': events,
                 'counters': self.counters, 'received': self.received,
                 'decoded_fast': self.raw.fast, 'decoded_full': self.raw.slow,
                 'deserialize_retries': topics.DESERIALIZE_RETRIES['count'],
                 'rss_kb_start': self.rss_kb_start,
                 'rss_kb_end': rss_kb(), **stats}
        path.with_suffix('.json').write_text(json.dumps(stats, indent=2, default=float))

    def publish_latched(self, publisher, text: str, wait_s: float = 1.0) -> None:
        """Send a String on a latched topic at the end of a run and wait for the acks,
        so a recorder has it in the bag.  After a signal rclpy has already shut the
        context down and nothing can be sent: a warning, not a crash."""
        from rclpy.duration import Duration
        try:
            publisher.publish(String(data=text))
            publisher.wait_for_all_acked(Duration(seconds=wait_s))
        except Exception as err:  # rclpy raises RCLError subclasses here
            self.get_logger().warning(f'{publisher.topic_name} not sent: {err}')

    def on_shutdown(self) -> None:
        """Override: called once when the node stops (normal end or signal)."""

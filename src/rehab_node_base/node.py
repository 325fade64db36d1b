"""What every rehab node shares, composed of small parts: parameters (params),
counters and the throttled log (counters), /diagnostics and the safety state
(diagnostics), the single-publisher watch (publisher_watch), the e-stop input
(estop_input), the sample checks (sample_checks), the hot topics' wire format
(wire), the connection wait (readiness) and the run log (run_log); the lifecycle
(configure, activate, deactivate, cleanup, shutdown) is rehab_node_base.managed.
The process around the nodes (start, spin, signals, teardown, exit) is
rehab_node_base.process.

A node is a thin adapter: it converts messages to arrays, calls the core code and
publishes the result.
"""
from __future__ import annotations

import math

from rclpy.clock import Clock, ClockType
from std_msgs.msg import Bool

from rehab_msgs_py import topics
from rehab_msgs_py.errors import MalformedMessageError
from rehab_node_base.counters import Counters, ThrottledLog
from rehab_node_base.diagnostics import Diagnostics, safety_status
from rehab_node_base.estop_input import EstopInput
from rehab_node_base.managed import ManagedNode
from rehab_node_base.params import guard_parameter_services, load_params, refuse_changes
from rehab_node_base.publisher_watch import PublisherWatch
from rehab_node_base.readiness import Readiness
from rehab_node_base.realtime import parse_realtime
from rehab_node_base.run_log import RunLog
from rehab_node_base.running_stats import RunningStats
from rehab_node_base.sample_checks import SampleChecks
from rehab_node_base.tap import TappedPublisher
from rehab_node_base.wall_clock import StepWatch, wall_ns
from rehab_node_base.wire import Wire
from rehab_safety.side import SafetySide

__all__ = ['RehabNode', 'RunningStats']


class RehabNode(ManagedNode):
    """Base class: validated config, runtime options, the parts every node composes.
    A subclass's ``configure`` calls this one's first."""

    safety_side: SafetySide | None = None   # the node's safety core (plant, controller)

    def __init__(self, name: str):
        # before Node.__init__: with use_sim_time rclpy's TimeSource subscribes to
        # /clock from inside it, through our counted create_subscription
        self.counts = Counters()
        super().__init__(name, automatically_declare_parameters_from_overrides=True)
        self.counts.log = self.log_throttled = ThrottledLog(self.get_logger())
        # runtime.autostart: run alone, the process configures and activates its nodes
        # itself; under bringup, its lifecycle manager does (rehab_bringup.lifecycle)
        autostart = self.get_parameters_by_prefix('runtime').get('autostart')
        self.autostart = autostart is None or autostart.value in (True, 'true')
        self.estop: EstopInput | None = None
        # process options, known before configuration (run_nodes applies them)
        self.realtime = parse_realtime({k: p.value for k, p in
                                        self.get_parameters_by_prefix('runtime').items()})
        refuse_changes(self, self.counts.count)
        guard_parameter_services(self, self.counts.count)

    def configure(self) -> None:
        name = self.get_name()
        self.cfg, self.runtime, self.rt = load_params(self, name)
        self.clock_mode = self.rt.clock
        self.dt_ns = int(round(self.cfg.dt_s * 1e9))
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.wire = Wire(self.cfg.robot.joint_names, self.dt_ns)
        self.run_log = RunLog(name, self.rt.log_dir, self.event_time_s, self._log_extra,
                              append=self.rt.respawned)
        self.watch = PublisherWatch(self, self.on_second_publisher, self.steady)
        self.checks = SampleChecks(
            self.cfg, self.dt_ns, self.clock_mode, self.counts, self.run_log, self.get_logger(),
            self.watch.second_publishers, self._estop_sender)
        self.readiness = Readiness(self, self.rt)
        self.diagnostics = Diagnostics(self, self.counts, self.safety_state,
                                       self.diagnostic_values, self.steady)
        if self.clock_mode == 'wall':
            self.clock_steps = StepWatch(self)

    def create_recorded_publisher(self, msg_type, topic: str, qos_profile):
        """The publisher of a per-tick topic.  When bringup records on the wall clock
        (``runtime.tap_dir``) it also hands the bytes it publishes to the recorder's
        tap (rehab_node_base.tap), which then needs no DDS reader of the topic."""
        publisher = self.create_publisher(msg_type, topic, qos_profile)
        return TappedPublisher.of(publisher, self.rt.tap_dir) if self.rt.tap_dir else publisher

    def _estop_sender(self):
        """The call that sends ``true`` on /rehab/estop (a latched measurement doubt)."""
        publisher = self.create_publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
        return lambda: publisher.publish(Bool(data=True))

    def cleanup(self) -> None:
        self.estop = None     # its service and subscription go with the node's entities

    def create_subscription(self, msg_type, topic, callback, qos_profile, *, raw=False,
                            counted_by_callback: bool = False, **kwargs):
        """Node.create_subscription, counting every delivery (the per-tick message
        budget in bench/benchmark_graph.py is read from these counts) and every
        message that cannot be deserialized.

        A typed subscription would lose those silently: rmw_fastrtps drops CDR it cannot
        deserialize inside the take, before any callback.  So every subscription takes
        the raw bytes, and a typed one deserializes them here: garbage is a named
        MalformedMessageError, counted like any rejected message.  A ``raw=True``
        caller decodes (and counts) the bytes itself.  A hot callback (1 kHz) counts
        its own delivery (``counted_by_callback=True``)."""
        received = self.counts.received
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
                    self.counts.reject(_topic, err)
                    return
                _callback(msg)
        return super().create_subscription(msg_type, topic, counted, qos_profile, raw=True,
                                           **kwargs)

    # ---------------------------------------------------------------- safety
    def offer_estop(self, polled: bool = False) -> None:
        """/rehab/estop and ``~/reset_estop`` for :attr:`safety_side` (estop_input)."""
        self.estop = EstopInput(self, self.safety_side, self.counts,
                                self.cfg.safety.stop.rest_velocity_radps,
                                self.on_estop_engaged, self.diagnostics.force_update, polled)

    def on_estop_engaged(self) -> None:
        """Override: an immediate reaction to the e-stop (the controller's 0 N m)."""

    @property
    def second_publisher_stops(self) -> bool:
        """safety.second_publisher_response, with auto = stop with the wall clock."""
        response = self.cfg.safety.second_publisher_response
        return response == 'stop' or (response == 'auto' and self.clock_mode == 'wall')

    def on_second_publisher(self, topic: str, names: list[str]) -> None:
        """Stop, or only record the event (``safety.second_publisher_response``).  A
        node without a safety side (the observer) records the event itself."""
        reason = f'second publisher on {topic}: {names}'
        if self.safety_side is not None:
            self.safety_side.second_publisher(reason, stop=self.second_publisher_stops)
        else:
            self.run_log.record_event('second_publisher', reason)
        self.diagnostics.force_update()

    def safety_state(self) -> tuple[bytes, str]:
        note = self.estop.refused_note() if self.estop is not None else ''
        return safety_status(self.safety_side, self.watch.second_publishers,
                             self.run_log.events, note)

    def event_time_s(self) -> float:
        """Run time [s] of an event this node records; override (nan: unknown)."""
        return math.nan

    def gate_now_ns(self, gate) -> int:
        """The clock a StampGate compares with: ours with the wall clock; unused in
        lockstep (the gate anchors on the last stamp), so not read there."""
        return self.now_ns() if gate.against_clock else 0

    def now_ns(self) -> int:
        """This node's clock [ns]: with the wall clock, system time that does not step
        (rehab_node_base.wall_clock: the robot side's stamps do not follow a step
        either); else rclpy's (sim time with use_sim_time)."""
        if self.clock_mode == 'wall':
            return wall_ns()
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------- reports and logs
    def diagnostic_values(self) -> dict:
        """Override to add node-specific key/values."""
        return {}

    def _log_extra(self) -> dict:
        return {'rejected': self.counts.rejected,
                'second_publishers': self.watch.second_publishers,
                'counters': self.counts.counters, 'received': self.counts.received,
                **self.wire.stats(),
                'deserialize_retries': topics.DESERIALIZE_RETRIES['count']}

    def write_log(self, arrays: dict, stats: dict) -> None:
        """Save this node's per-tick log and final statistics for bringup."""
        self.run_log.write(arrays, stats)

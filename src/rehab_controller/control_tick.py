"""One step of the controller node: the complete input set of tick k through the law
and the stop logic (``control()``, as offline) to the command or its hand-over, the
/controller/status, the tick log and the timing statistics; and the run's report.

The node owns the ROS wiring (subscriptions, input pairing, lifecycle) and hands its
publishers in, as it does to CommandStops.
"""
from __future__ import annotations

import time

from rehab_controller.command_stops import CommandStops
from rehab_controller.controller import build_controller, control
from rehab_controller.safety import build_safety
from rehab_controller.step_log import ControllerLog, diagnostic_values, status_values
from rehab_msgs_py import topics
from rehab_node_base.running_stats import RunningStats
from rehab_node_base.wall_clock import wall_ns

__all__ = ['ControlTick']


class ControlTick:
    """Commands go out only while ``active`` (the node's lifecycle sets it)."""

    def __init__(self, cfg, clock_mode: str, pub_cmd, pub_status, wire, logger, throttled,
                 dt_ns: int, estop_sender, tick_log=None):
        self.dt_s, self.wall = cfg.dt_s, clock_mode == 'wall'
        self.pub_cmd, self.pub_status, self.wire = pub_cmd, pub_status, wire
        self.logger, self.throttled = logger, throttled
        self.controller = build_controller(cfg)
        self.safety = build_safety(cfg.safety, cfg.robot, cfg.dt_s)
        self.stops = CommandStops(cfg, self.safety, pub_cmd, wire, logger, dt_ns, estop_sender)
        self.log = ControllerLog(cfg.ticks, tick_log)
        # sample stamp -> command publish, on the wall clock that does not step
        self.latency_ms = RunningStats()
        self.compute_us = RunningStats(limit=100_000.0, resolution=1.0)   # us
        # with the wall clock, a second publisher on a measurement topic hands the arm
        # over to the driver's own stop (SafetyMonitor.second_publisher); in lockstep
        # nothing moves without our command, so the stop is ours
        self.hands_over = self.wall
        if self.wall:     # the arm moves to the reference first (rehab_controller.reentry)
            self.safety.reentry.start_gently()
        self.active = False
        self.held = False      # the robot side holds the arm after an outage (hold)

    def hold(self, held: bool) -> None:
        """/rehab/hold: while the robot side holds the arm after an outage, the law
        stays frozen and nothing is sent; after the resume the next step re-enters
        from the held arm (rehab_controller.reentry), the torque ramped."""
        if self.held and not held:
            self.logger.info('the robot side resumed: re-entering from the held arm')
            self.safety.reentry.after_stop()
        self.held = bool(held)

    def step(self, stamp_ns: int, k: int, inputs: dict) -> None:
        start = time.perf_counter()
        ref, state = inputs['reference'], inputs['state']
        t_s = topics.tick_time_s(k, self.dt_s)
        # the re-entry's lateness check needs the sample stamp with the wall clock
        if self.safety.measurement_received(time.monotonic_ns(),
                                            stamp_ns if self.wall else None):
            self.logger.info('fresh measurements again; control resumes')
        if self.held:
            return
        result = control(self.controller, self.safety, t_s, ref, state.position_rad,
                         state.velocity_radps, inputs.get('wrench'), self.dt_s)
        if result.fault is not None and result.law is None and self.safety.active_stop:
            self.throttled('safe stop', lambda: f'safe stop ({self.safety.stop.phase}): '
                           f'{result.fault}', level='error')
        self.safety.reentry.note_start_move(result.torque_nm, state.velocity_radps)
        late_handover = self.safety.reentry.handing_over
        if late_handover:
            self.throttled('late handover', lambda: 'samples late for '
                           f'{self.safety.params.resume.late_handover_steps} steps in a row: '
                           'no commands; the robot side stops the arm', level='error')
        if not self.hand_over_in_doubt() and self.active and not late_handover:
            self.pub_cmd.publish(self.wire.command_out(result.torque_nm, stamp_ns))
        if self.wall:
            self.latency_ms.add((wall_ns() - stamp_ns) * 1e-6)
        if self.pub_status.get_subscription_count():     # only where someone listens
            self.pub_status.publish(self.wire.status_out(
                status_values(t_s, state.velocity_radps, result), stamp_ns))
        self.log.record(k, ref, state.position_rad, state.velocity_radps, result)
        self.compute_us.add((time.perf_counter() - start) * 1e6)

    def hand_over_in_doubt(self) -> bool:
        """With the measurement in doubt (wall clock), send nothing more; True if so."""
        if self.hands_over and self.safety.measurement_doubt is not None:
            self.stops.hand_over()
            return True
        return False

    def stats(self) -> dict:
        return {'steps': self.log.steps, 'handed_over': self.stops.handed_over,
                'saturated_ticks': self.controller.saturated_ticks,
                'faulted_ticks': self.controller.faulted_ticks, **self.safety.report()}

    def diagnostic_values(self) -> dict:
        return diagnostic_values(self.stats(), self.log, self.safety, self.latency_ms)

    def results(self) -> dict:
        return {**self.stats(), 'latency_ms': self.latency_ms.summary(),
                'compute_us': self.compute_us.summary()}

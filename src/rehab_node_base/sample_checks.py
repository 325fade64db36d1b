"""The checks a node runs on the samples it takes: the stamp gate and the
plausibility gate (rehab_safety), what is rejected or withheld, and the counts."""
from __future__ import annotations

from collections.abc import Callable

from rehab_node_base.counters import Counters
from rehab_node_base.run_log import RunLog
from rehab_safety.plausibility import PlausibilityGate
from rehab_safety.stamps import StampGate

__all__ = ['SampleChecks']


class SampleChecks:
    """``second_publishers``: topic -> the writers a PublisherWatch found (read, not
    written); ``estop_sender``: makes (once, at the first plausibility gate) the call
    that sends ``true`` on /rehab/estop, which a latched doubt makes."""

    def __init__(self, cfg, dt_ns: int, clock_mode: str, counters: Counters, run_log: RunLog,
                 logger, second_publishers: dict[str, list[str]],
                 estop_sender: Callable[[], Callable[[], None]]):
        self.safety, self.dt_ns, self.clock_mode = cfg.safety, dt_ns, clock_mode
        self.counters, self.run_log, self.logger = counters, run_log, logger
        self.second_publishers = second_publishers
        self._estop_sender = estop_sender
        self._send_estop: Callable[[], None] | None = None

    def stamp_gate(self, topic: str) -> StampGate:
        return StampGate(int(round(self.safety.stamp_window_s * 1e9)), topic,
                         against_clock=self.clock_mode == 'wall')

    def plausibility_gate(self, topic: str) -> PlausibilityGate:
        # The plant's velocity limit, not the controller's: the samples of an arm
        # between the two must reach the controller, whose velocity limit then stops
        # it (rejected, they would hide the overspeed); beyond the plant's own limit
        # the plant stops by itself.  Doubt shorter than the controller's watchdog:
        # one bad sample stops nothing.
        safety = self.safety
        if self._send_estop is None:
            self._send_estop = self._estop_sender()
        return PlausibilityGate(safety.plant_velocity_limit_radps, safety.sample_noise_rad,
                                self.dt_ns, topic,
                                doubt_ticks=max(1, safety.measurement_timeout_ticks // 2),
                                acceleration_limit_radps2=safety.sample_acceleration_limit_radps2)

    def reject_implausible(self, topic: str, err: Exception) -> None:
        """Dropped and counted like any rejected message, and ``implausible_samples``;
        the first one is a safety event: a sensor or a publisher is lying."""
        self.counters.count('implausible_samples')
        if self.counters.get('implausible_samples') == 1:
            self.run_log.record_event('implausible_sample',
                                      f'{err} (dropped; later ones counted)')
        self.counters.reject(topic, err)

    def withhold_in_doubt(self, gate: PlausibilityGate, received_ns: int) -> bool:
        """Whether to publish nothing for this (accepted) sample: its stream had an
        implausible sample within the gate's doubt, counted in ``samples_withheld``.
        Wall clock only: in lockstep nothing moves the arm between our outputs, and
        the sim's stamps are the only ones a rogue cannot know ahead."""
        if self.clock_mode != 'wall':
            return False
        counters = self.counters
        if gate.unconfirmed and gate.latched is None:
            writers = self.second_publishers.get(gate.topic) if gate.stretched else None
            if not writers:      # accepted after a gap: the next sample must confirm it
                counters.count('samples_unconfirmed')
                return True
            # with two writers a sample after a gap has no known source, and a rogue's
            # stream confirms itself (rehab_safety.plausibility): the doubt latches
            gate.latch(f'{gate.topic}: a sample far off the last after a gap, while '
                       f'{writers} publish it: its source is unknown; measurement in doubt '
                       f'until restart')
        if not gate.in_doubt(received_ns):
            return False
        if gate.latched is not None and not counters.get('measurement_doubt_latched'):
            counters.count('measurement_doubt_latched')
            # at once, on the e-stop path: through the plant's command watchdog the last
            # commands, computed on samples a rogue may have written, acted 20 ms more
            self._send_estop()
            self.run_log.record_event('measurement_doubt', f'{gate.latched}; /rehab/estop sent: '
                                      f'the plant\'s own stop on its own sensors takes over '
                                      f'at once')
            self.logger.error(gate.latched)
        counters.count('samples_withheld')
        counters.log('withheld', lambda: f'{gate.topic} in doubt (an implausible sample '
                     f'within {gate.doubt_ns // 1_000_000} ms): '
                     f'{counters.get("samples_withheld")} samples withheld so far',
                     level='error')
        return True

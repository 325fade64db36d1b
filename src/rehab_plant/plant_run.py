"""One run of the simulated plant as a driver sees it (no rclpy).

Holds the robot, its command guard and actuation delay, the per-tick log and the
counters; the plant node only moves messages in and out.

* **Lockstep**: only the command answering the sample we wait for moves time on
  (:meth:`take_lockstep_command`).
* **Wall clock**: the newest command is held (:meth:`hold_command`) and applied,
  zero-order hold, at every tick (:meth:`apply_held`).  A command's age counts from
  the sample it answers (the tick in its stamp label; from its arrival if it has
  none), so a command delayed in transit or in our own executor queue is as old as
  the measurement it was computed from.  Once the command watchdog has stopped the
  arm, only a command answering a sample taken *after* the stop began releases it:
  that proves a controller alive and seeing the stopping arm.  The last commands of
  a dead controller (killed, or stalled with commands still queued) answer older
  samples, so they can never resume its torque, however late they are delivered
  (``late_commands`` counts them).

In both, the guard sees the arm's sensors and replaces the command by the plant's
own stop (``safety.stop``) while the e-stop is latched, when the command is older
than ``command_timeout_ticks``, or once a joint passed the plant's own limits.
"""
from __future__ import annotations

import threading

import numpy as np

from rehab_analysis.running_stats import RunningStats
from rehab_plant.actuation import ActuationDelay
from rehab_plant.command_guard import CommandGuard
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import Measurement, SimulatedPlant, apply
from rehab_plant.wall_schedule import WallSchedule

__all__ = ['PlantRun']


class PlantRun:
    def __init__(self, cfg):
        self.plant = SimulatedPlant.from_config(cfg)
        # the driver's own stop compensates gravity with the nominal model (Table 1)
        self.guard = CommandGuard(cfg.safety, TwoLinkArm(cfg.robot).gravity)
        self.delay = ActuationDelay.from_config(cfg)
        self.ticks = cfg.ticks
        self.schedule = WallSchedule(int(round(cfg.dt_s * 1e9)), cfg.ticks - 1)
        n = self.ticks
        self.log = {
            't_s': np.full(n, np.nan), 'position_rad': np.full((n, 2), np.nan),
            'velocity_radps': np.full((n, 2), np.nan), 'force_n': np.full((n, 2), np.nan),
            'applied_torque_nm': np.full((n, 2), np.nan),
            'command_latency_ms': np.full(n, np.nan), 'period_ms': np.full(n, np.nan),
            # the plant's own stop replaced the command over this tick
            'plant_stop': np.zeros(n, dtype=bool),
            # wall clock: ticks between the sample the applied command answers and the
            # tick it acts over (0: the answer to the last sample arrived in time)
            'command_age_ticks': np.full(n, np.nan),
        }
        self.age_counts = [0, 0, 0, 0]             # command ages 0, 1, 2, 3+ [ticks]
        self.latency = RunningStats()          # sample stamp -> command arrival [ms]
        self.commands_received = 0
        self.stale_commands = 0
        self.samples_published = 0
        self.samples_skipped = 0
        self.awaiting_stamp: int | None = None     # lockstep: the sample we wait for
        self._lock = threading.Lock()              # wall: the loop thread vs the executor
        self._held = np.zeros(2)
        self._held_tick = -1            # tick of the sample the held command answers
        self._watchdog_since: int | None = None   # tick the watchdog stop began
        self.late_commands = 0

    @property
    def tick(self) -> int:
        return self.plant.tick

    @property
    def done(self) -> bool:
        return self.plant.tick >= self.ticks

    def sample(self) -> tuple[Measurement, np.ndarray, np.ndarray]:
        """Sample tick k and log the true state; (measurement, true q, true dq)."""
        k = self.plant.tick
        true_q, true_dq = self.plant.position_rad, self.plant.velocity_radps
        m = self.plant.sample()
        self.log['t_s'][k] = m.t_s
        self.log['position_rad'][k] = true_q
        self.log['velocity_radps'][k] = true_dq
        self.log['force_n'][k] = m.force_n
        return m, true_q, true_dq

    # ---------------------------------------------------------------- lockstep
    def take_lockstep_command(self, torque_nm: np.ndarray, stamp_ns: int | None) -> bool:
        """Apply the answer to the awaited sample; False (counted) for any other."""
        self.commands_received += 1
        torque = self.guard.clamp(torque_nm)
        if self.awaiting_stamp is None or (stamp_ns is not None
                                           and stamp_ns != self.awaiting_stamp):
            self.stale_commands += 1
            return False
        self.awaiting_stamp = None
        torque = self._guarded(torque, 0)     # e-stop and the plant's limits still win
        self.log['applied_torque_nm'][self.plant.tick] = torque
        self.log['plant_stop'][self.plant.tick] = self.guard.stopping
        apply(self.plant, self.delay, torque)
        return True

    # -------------------------------------------------------------- wall clock
    def hold_command(self, torque_nm: np.ndarray, latency_ms: float | None,
                     stamp_tick: int | None) -> None:
        self.commands_received += 1
        torque = self.guard.clamp(torque_nm)
        with self._lock:
            now = self.plant.tick
            # a stamp from the future (a bogus label) cannot make a command younger
            answers = now if stamp_tick is None else min(stamp_tick, now)
            if answers < self._held_tick or (self._watchdog_since is not None
                                              and answers < self._watchdog_since):
                self.late_commands += 1   # older than the held one, or than the stop
            else:
                self._held, self._held_tick = torque, answers
        if latency_ms is not None:
            self.latency.add(latency_ms)
            if stamp_tick is not None and 0 <= stamp_tick < self.ticks:
                self.log['command_latency_ms'][stamp_tick] = latency_ms

    def apply_held(self) -> int | None:
        """Zero-order hold of the newest command over tick k; return its age [ticks]
        (None before the first command)."""
        with self._lock:
            held, held_tick = self._held, self._held_tick
        # before the first command the plant holds the arm itself (a driver at start-up)
        k = self.plant.tick
        age = k - held_tick if held_tick >= 0 else None
        if age is not None:
            self.log['command_age_ticks'][k] = age
            self.age_counts[min(age, 3)] += 1
        stale = age is not None and age > self.guard.timeout_ticks
        with self._lock:
            if not stale:
                self._watchdog_since = None
            elif self._watchdog_since is None:
                self._watchdog_since = k
        torque = self._guarded(held, age)
        self.log['applied_torque_nm'][k] = torque
        self.log['plant_stop'][k] = self.guard.stopping
        apply(self.plant, self.delay, torque)
        return age

    def _guarded(self, torque_nm: np.ndarray, age_ticks: int | None) -> np.ndarray:
        p = self.plant
        return self.guard.torque_to_apply(torque_nm, age_ticks, p.t_s, p.position_rad,
                                          p.velocity_radps)

    def catch_up(self, slot: int) -> None:
        """Wall clock: integrate up to tick ``slot`` with the held command; samples of
        the ticks passed over are logged, not published (a frame lost on a bus)."""
        while self.plant.tick < slot:
            self.apply_held()
            if self.plant.tick < slot:
                self.samples_skipped += 1
                self.sample()

    def stats(self) -> dict:
        g, s = self.guard, self.schedule
        return {
            'ticks_completed': int(self.plant.tick), 'ticks_planned': int(self.ticks),
            'commands_received': self.commands_received, 'stale_commands': self.stale_commands,
            'late_commands': self.late_commands,
            'samples_published': self.samples_published, 'samples_skipped': self.samples_skipped,
            'command_watchdog_ticks': g.watchdog_ticks, 'command_watchdog_trips': g.watchdog_trips,
            'estop_ticks': g.estop_ticks, 'clamped_commands': g.clamped_commands,
            'stopped_ticks': g.stopped_ticks, 'limit_stop': g.limit_stop_reason,
            'stop': g.stop.report(), 'safety_events': list(g.events),
            'latency_ms': self.latency.summary(), 'completed': bool(self.done),
            'command_age_ticks': dict(zip(('0', '1', '2', '3+'), self.age_counts, strict=True)),
            'deadline_misses': s.deadline_misses, 'period_ms': s.period.summary(),
            'period_within_1_5ms': s.period.fraction_within(0.5, 1.5),
        }

    def diagnostics(self) -> dict:
        """The 1 Hz /diagnostics key/values."""
        stats = self.stats()
        values = {k: stats[k] for k in ('commands_received', 'samples_skipped',
                                        'command_watchdog_ticks', 'clamped_commands',
                                        'stale_commands', 'late_commands',
                                        'deadline_misses')}
        values.update(tick=self.plant.tick, estop=self.guard.estop)
        for name in ('period_ms', 'latency_ms'):
            if stats[name]['count']:
                values.update({f'{name}.{q}': f'{stats[name][q]:.3f}'
                               for q in ('p50', 'p99', 'max')})
        return values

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

**Start-up hold** (wall clock): until its controller is in control, the plant holds the
arm with its own stop, and the first late commands of a new graph are no fault
(rehab_safety.startup_hold, the rule it shares with the MuJoCo driver).

In both, the guard sees the arm's sensors and replaces the command by the plant's
own stop (``safety.stop``) while the e-stop is latched, when the command is older
than ``command_timeout_ticks``, or once a joint passed the plant's own limits.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from rehab_msgs_py.contract import tick_from_ns
from rehab_node_base.running_stats import RunningStats
from rehab_plant.actuation import ActuationDelay
from rehab_plant.command_guard import CommandGuard
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import Measurement, SimulatedPlant, apply
from rehab_plant.wall_schedule import WallSchedule
from rehab_safety.startup_hold import StartupHold

__all__ = ['PlantRun']


class PlantRun:
    def __init__(self, cfg, clock: str = 'sim'):
        self.plant = SimulatedPlant.from_config(cfg)
        self.clock = clock                 # 'sim' (lockstep) or 'wall'
        # the driver's own stop compensates gravity with the nominal model (Table 1)
        self.guard = CommandGuard(cfg.safety, TwoLinkArm(cfg.robot).gravity)
        self.delay = ActuationDelay.from_config(cfg)
        self.ticks = cfg.ticks
        self.dt_ns = int(round(cfg.dt_s * 1e9))
        self.schedule = WallSchedule(self.dt_ns, cfg.ticks - 1)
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
        self.startup = StartupHold(self.guard.timeout_ticks, cfg.safety.startup_timeout_ticks)
        self.late_commands = 0
        self._watchdog_reported = 0
        # stamp of tick k = wall_origin_ns + k dt: 0 in lockstep (sim time starts at
        # 0), system time at tick 0 on the wall clock
        self.wall_origin_ns = 0
        self.start_perf: float | None = None     # perf_counter when time started [s]
        self.end_perf: float | None = None       # ... and when the run ended [s]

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

    def next_sample(self) -> tuple[int, Measurement, np.ndarray, np.ndarray]:
        """Sample tick k for publishing: (stamp [ns], its nominal sampling instant;
        measurement; true q; true dq).  In lockstep it is the sample we then wait for."""
        stamp_ns = self.wall_origin_ns + self.plant.tick * self.dt_ns
        m, true_q, true_dq = self.sample()
        self.samples_published += 1
        self.awaiting_stamp = stamp_ns
        return stamp_ns, m, true_q, true_dq

    def last_applied_nm(self) -> np.ndarray | None:
        """The torque that acted over the tick that just ended (None before tick 1)."""
        k = self.plant.tick - 1
        return self.log['applied_torque_nm'][k] if k >= 0 else None

    def new_watchdog_trip(self) -> bool:
        """True once for each trip of the command watchdog (for the node's log)."""
        new = self.guard.watchdog_trips > self._watchdog_reported
        self._watchdog_reported = self.guard.watchdog_trips
        return new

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
    def take_command(self, torque_nm: np.ndarray, stamp_ns: int | None,
                     arrival_ns: int) -> bool:
        """A decoded command, in either clock; True when (lockstep) it moved time on.

        ``stamp_ns``: the stamp of the sample it answers (its label; None without
        one); ``arrival_ns``: when it was received (system time) [ns]."""
        if self.clock == 'sim':
            return self.take_lockstep_command(torque_nm, stamp_ns)
        latency = None if stamp_ns is None else (arrival_ns - stamp_ns) * 1e-6
        tick = None if stamp_ns is None else tick_from_ns(stamp_ns, self.wall_origin_ns,
                                                          self.dt_ns)
        self.hold_command(torque_nm, latency, tick)
        return False

    def hold_command(self, torque_nm: np.ndarray, latency_ms: float | None,
                     stamp_tick: int | None) -> None:
        self.commands_received += 1
        torque = self.guard.clamp(torque_nm)
        with self._lock:
            now = self.plant.tick
            self.startup.command_arrived(now)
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
        k = self.plant.tick
        age = k - held_tick if held_tick >= 0 else None
        if age is not None:
            self.log['command_age_ticks'][k] = age
            self.age_counts[min(age, 3)] += 1
        # what the watchdog sees: the command's age, or during the start-up hold None
        # (the plant holds the arm: no fault) until the start has failed
        watched = self.startup.watched_age(k, age)
        stale = watched is not None and watched > self.guard.timeout_ticks
        with self._lock:
            if not stale:
                self._watchdog_since = None
            elif self._watchdog_since is None:
                self._watchdog_since = k
        torque = self._guarded(held, watched)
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

    def run_wall(self, publish_sample: Callable[[], None], stopped: Callable[[], bool],
                 take_commands: Callable[[], None] = lambda: None) -> None:
        """The wall clock: publish sample 0, then at every absolute 1 kHz deadline
        apply the held command over the ticks passed (catch_up) and publish the next
        sample; the last command is applied once more to end the run.

        ``take_commands`` hands the commands that arrived to :meth:`hold_command`; it
        runs before the sleep (while the controller computes: off the critical path)
        and after it (the answer to the last sample, if it is here)."""
        last = self.ticks - 1
        self.schedule.start()
        self.wall_origin_ns = time.time_ns()
        publish_sample()
        while self.tick < last and not stopped():
            take_commands()
            wake = self.schedule.wait_for(self.tick + 1)
            take_commands()
            self.log['period_ms'][min(self.tick + 1, last)] = wake.period_ms
            self.catch_up(wake.slot)
            publish_sample()
        take_commands()
        self.apply_held()

    def mark_start(self) -> None:
        self.start_perf = time.perf_counter()

    def mark_end(self) -> bool:
        """Note the end of the run; True the first time."""
        first = self.end_perf is None
        if first:
            self.end_perf = time.perf_counter()
        return first

    # ---------------------------------------------------------- safety side
    # (rehab_safety.side.SafetySide: what the node base wires to topics/services)
    @property
    def speed_radps(self) -> float:
        """max |q'_i| of the arm now [rad/s] (the e-stop reset's test)."""
        v = self.plant.velocity_radps
        return max(abs(float(v[0])), abs(float(v[1])))

    def engage_estop(self) -> bool:
        newly = not self.guard.estop
        self.guard.set_estop(True, self.plant.t_s)
        return newly

    def reset_estop(self) -> bool:
        was = self.guard.estop
        self.guard.set_estop(False, self.plant.t_s)
        return was

    def second_publisher(self, reason: str, stop: bool) -> None:
        reason = f'plant: {reason}'
        if stop:
            self.guard.latch_stop(reason, self.plant.t_s)
        else:
            self.guard.events.append({'t_s': self.plant.t_s, 'kind': 'second_publisher',
                                      'reason': reason})

    def stop_status(self) -> str | None:
        g = self.guard
        if g.estop:
            return f'emergency stop: stopping ({g.stop.phase or "next tick"})'
        if g.limit_stop_reason:
            return f'safe stop ({g.stop.phase or "next tick"}): {g.limit_stop_reason}'
        return None

    def watchdog_status(self) -> str | None:
        trips = self.guard.watchdog_trips
        return f'command watchdog tripped {trips} times (own stop each time)' if trips else None

    def stats(self) -> dict:
        g, s = self.guard, self.schedule
        return {
            'ticks_completed': int(self.plant.tick), 'ticks_planned': int(self.ticks),
            'commands_received': self.commands_received, 'stale_commands': self.stale_commands,
            'late_commands': self.late_commands,
            **self.startup.report(),
            'samples_published': self.samples_published, 'samples_skipped': self.samples_skipped,
            'command_watchdog_ticks': g.watchdog_ticks, 'command_watchdog_trips': g.watchdog_trips,
            'estop_ticks': g.estop_ticks, 'clamped_commands': g.clamped_commands,
            'stopped_ticks': g.stopped_ticks, 'limit_stop': g.limit_stop_reason,
            'stop': g.stop.report(), 'safety_events': list(g.events),
            'latency_ms': self.latency.summary(), 'completed': bool(self.done),
            'command_age_ticks': dict(zip(('0', '1', '2', '3+'), self.age_counts, strict=True)),
            'deadline_misses': s.deadline_misses, 'period_ms': s.period.summary(),
            'period_within_1_5ms': s.period.fraction_within(0.5, 1.5),
            'clock': self.clock, 'wall_origin_ns': self.wall_origin_ns,   # stamp of sample 0
            'run_wall_s': 0.0 if self.start_perf is None else
            (self.end_perf or time.perf_counter()) - self.start_perf,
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

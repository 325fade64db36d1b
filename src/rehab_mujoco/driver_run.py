"""The MuJoCo arm's driver, as the driver contract asks (docs/guides/connect-robot.md).

Written from the contract alone (no rehab_plant, rehab_controller or rehab_observer):
what a driver must do with the commands it gets, whoever sends them.

* **Own clamp**: every command within +-``safety.torque_limit_nm`` (counted).
* **Own stop** (``safety.stop``, rehab_safety.stop: category 1 brake with the arm's own
  gravity model, then hold) while the e-stop is latched, when no fresh command came for
  ``command_timeout_ticks`` ticks (the watchdog), and once a joint passed the driver's
  own limits (``plant_position_limit_rad`` / ``plant_velocity_limit_radps``, latched).
  Until its controller is in control it holds the arm the same way, as a brake does at
  start-up: a new graph's first answers come late while its message paths warm up
  (rehab_safety.startup_hold, the simulated plant's rule).  A start that fails is a
  watchdog trip: no caught-up command within ``command_timeout_ticks`` of the first
  command's arrival.
* **End stops**: the mechanical range (``plant.end_stops``) is MuJoCo's joint range.
* **Lockstep** (sim clock): only the command whose stamp label is the awaited sample's
  moves time on; any other is counted stale.  Deterministic, like the simulated plant.
* **Wall clock**: an absolute 1 kHz schedule (tick k due at origin + k dt, no drift);
  the newest command is held (zero-order hold); its age counts from the sample it
  answers; after a watchdog stop only a command answering a sample taken after the
  stop began releases it (a dead controller's queued commands cannot).

The per-tick log and the statistics use the simulated plant's column and key names,
so bringup summarises a MuJoCo run as any other.  No rclpy.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import mujoco
import numpy as np

from rehab_config.schema import StackConfig
from rehab_msgs_py.contract import tick_from_ns
from rehab_mujoco.plant import MujocoPlant
from rehab_node_base.running_stats import RunningStats
from rehab_safety.startup_hold import StartupHold
from rehab_safety.stop import ControlledStop

__all__ = ['DriverGuard', 'MujocoDriverRun']


class DriverGuard:
    """The driver's own clamp, limits, watchdog and e-stop, and the stop they engage."""

    def __init__(self, cfg: StackConfig, gravity: Callable[[np.ndarray], np.ndarray]):
        s = cfg.safety
        self.limit = np.asarray(s.torque_limit_nm, dtype=float)
        self.timeout_ticks = s.command_timeout_ticks
        self.position_limit = np.asarray(s.plant_position_limit_rad, dtype=float)
        self.velocity_limit = np.asarray(s.plant_velocity_limit_radps, dtype=float)
        self.stop = ControlledStop(s.stop, s.torque_limit_nm, gravity)
        self.estop = False
        self.limit_stop_reason: str | None = None
        self.clamped_commands = self.watchdog_ticks = self.watchdog_trips = 0
        self.estop_ticks = self.stopped_ticks = 0
        self.events: list[dict] = []
        self.stopping = False
        self._stale = False

    def clamp(self, torque_nm: np.ndarray) -> np.ndarray:
        clamped = np.clip(torque_nm, -self.limit, self.limit)
        if not np.array_equal(clamped, torque_nm):      # NaN too: NaN != NaN
            self.clamped_commands += 1
        return clamped

    def latch(self, reason: str, t_s: float) -> None:
        if self.limit_stop_reason is None:
            self.limit_stop_reason = reason
            self.events.append({'t_s': t_s, 'kind': 'plant_limit_stop', 'reason': reason})

    def torque(self, command_nm: np.ndarray, age_ticks: int | None, t_s: float,
               position_rad: np.ndarray, velocity_radps: np.ndarray) -> np.ndarray:
        """What acts over this tick: the command, or the driver's own stop."""
        for j in range(2):
            q, v = float(position_rad[j]), float(velocity_radps[j])
            if not abs(q) <= self.position_limit[j]:          # NaN included
                self.latch(f'mujoco driver: joint{j + 1} position {q:.3f} rad beyond '
                           f'+-{self.position_limit[j]} rad', t_s)
            elif not abs(v) <= self.velocity_limit[j]:
                self.latch(f'mujoco driver: joint{j + 1} velocity {v:.3f} rad/s beyond '
                           f'+-{self.velocity_limit[j]} rad/s', t_s)
        stale = age_ticks is not None and age_ticks > self.timeout_ticks
        if stale:
            self.watchdog_ticks += 1
            if not self._stale:
                self.watchdog_trips += 1
                self.events.append({'t_s': t_s, 'kind': 'command_watchdog',
                                    'reason': f'no fresh command for {age_ticks} ticks'})
        self._stale = stale
        self.estop_ticks += self.estop
        self.stopping = bool(self.estop or stale or age_ticks is None
                             or self.limit_stop_reason)
        if not self.stopping:
            self.stop.release()
            return command_nm
        self.stopped_ticks += age_ticks is not None
        self.stop.engage(t_s)
        return self.stop.torque(t_s, position_rad, velocity_radps)


class MujocoDriverRun:
    """One run of the MuJoCo arm behind the driver contract, lockstep or wall clock."""

    def __init__(self, cfg: StackConfig, clock: str = 'sim'):
        self.plant = MujocoPlant.from_config(cfg)
        self.clock = clock
        self.guard = DriverGuard(cfg, self._own_gravity(cfg))
        self.ticks = cfg.ticks
        self.dt_ns = int(round(cfg.dt_s * 1e9))
        n = self.ticks
        self.log = {
            't_s': np.full(n, np.nan), 'position_rad': np.full((n, 2), np.nan),
            'velocity_radps': np.full((n, 2), np.nan), 'force_n': np.full((n, 2), np.nan),
            'applied_torque_nm': np.full((n, 2), np.nan),
            'command_latency_ms': np.full(n, np.nan), 'period_ms': np.full(n, np.nan),
            'plant_stop': np.zeros(n, dtype=bool),
            'command_age_ticks': np.full(n, np.nan),
        }
        self.latency, self.period = RunningStats(), RunningStats()
        self.commands_received = self.stale_commands = self.late_commands = 0
        self.samples_published = self.samples_skipped = self.deadline_misses = 0
        self.awaiting_stamp: int | None = None
        self.wall_origin_ns = 0
        self.start_perf: float | None = None
        self.end_perf: float | None = None
        self._lock = threading.Lock()
        self._held = np.zeros(2)
        self._held_tick = -1
        self._watchdog_since: int | None = None
        # without a startup timeout: before any command the arm is held, however long
        self.startup = StartupHold(self.guard.timeout_ticks)
        self._sensors = (np.zeros(2), np.zeros(2))     # the newest sample (q, q')

    def _own_gravity(self, cfg: StackConfig) -> Callable[[np.ndarray], np.ndarray]:
        """G(q) of this arm as the driver knows it: MuJoCo's bias force at rest."""
        model, data = self.plant.model, mujoco.MjData(self.plant.model)

        def gravity(q: np.ndarray) -> np.ndarray:
            data.qpos[:] = q
            data.qvel[:] = 0.0
            mujoco.mj_forward(model, data)
            return data.qfrc_bias.copy()
        return gravity

    @property
    def tick(self) -> int:
        return self.plant.tick

    @property
    def done(self) -> bool:
        return self.plant.tick >= self.ticks

    # ------------------------------------------------------------- sensors
    def sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample tick k: (measured q (2,) [rad], q' (2,) [rad/s], f (2,) [N]); logged."""
        k = self.plant.tick
        true_q, true_v = self.plant.position_rad, self.plant.velocity_radps
        y1, y2, f1, f2 = self.plant.sample_values()
        measured, force = np.array((y1, y2)), np.array((f1, f2))
        self._sensors = (measured, true_v)
        self.log['t_s'][k] = self.plant.t_s
        self.log['position_rad'][k] = true_q
        self.log['velocity_radps'][k] = true_v
        self.log['force_n'][k] = force
        return measured, true_v, force

    def next_sample(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Sample tick k for publishing: (stamp [ns] = its nominal instant, q, q', f)."""
        stamp_ns = self.wall_origin_ns + self.plant.tick * self.dt_ns
        measured, velocity, force = self.sample()
        self.samples_published += 1
        self.awaiting_stamp = stamp_ns
        return stamp_ns, measured, velocity, force

    def last_applied_nm(self) -> np.ndarray | None:
        k = self.plant.tick - 1
        return self.log['applied_torque_nm'][k] if k >= 0 else None

    def _apply(self, command_nm: np.ndarray, age_ticks: int | None) -> None:
        k = self.plant.tick
        q, v = self._sensors
        torque = self.guard.torque(command_nm, age_ticks, self.plant.t_s, q, v)
        self.log['applied_torque_nm'][k] = torque
        self.log['plant_stop'][k] = self.guard.stopping
        self.plant.step(((self.dt_ns * 1e-9, torque),))

    # ------------------------------------------------------------ commands
    def take_command(self, torque_nm: np.ndarray, stamp_ns: int | None,
                     arrival_ns: int) -> bool:
        """A decoded command; True when (lockstep) it answered the awaited sample and
        time moved on.  ``stamp_ns``: its label's stamp (None without one)."""
        self.commands_received += 1
        torque = self.guard.clamp(np.asarray(torque_nm, dtype=float))
        if self.clock == 'sim':
            if self.awaiting_stamp is None or (stamp_ns is not None
                                               and stamp_ns != self.awaiting_stamp):
                self.stale_commands += 1
                return False
            self.awaiting_stamp = None
            self._apply(torque, 0)
            return True
        tick = None if stamp_ns is None else tick_from_ns(stamp_ns, self.wall_origin_ns,
                                                          self.dt_ns)
        with self._lock:
            now = self.plant.tick
            answers = now if tick is None else min(tick, now)
            if answers < self._held_tick or (self._watchdog_since is not None
                                              and answers < self._watchdog_since):
                self.late_commands += 1
            else:
                self._held, self._held_tick = torque, answers
            self.startup.command_arrived(now)
        if stamp_ns is not None:
            latency_ms = (arrival_ns - stamp_ns) * 1e-6
            self.latency.add(latency_ms)
            if 0 <= tick < self.ticks:
                self.log['command_latency_ms'][tick] = latency_ms
        return False

    # ----------------------------------------------------------- wall clock
    def apply_held(self) -> None:
        """Zero-order hold of the newest command over tick k (wall clock)."""
        k = self.plant.tick
        with self._lock:
            held, held_tick = self._held, self._held_tick
            age = k - held_tick if held_tick >= 0 else None
            watched = self.startup.watched_age(k, age)
            stale = watched is not None and watched > self.guard.timeout_ticks
            if not stale:
                self._watchdog_since = None
            elif self._watchdog_since is None:
                self._watchdog_since = k
        if age is not None:
            self.log['command_age_ticks'][k] = age
        self._apply(held, watched)

    def run_wall(self, publish_sample: Callable[[], None], stopped: Callable[[], bool],
                 take_commands: Callable[[], None] = lambda: None) -> None:
        """Publish sample 0, then at each absolute deadline integrate the ticks passed
        with the held command and publish the next sample (late wake-ups: the samples
        in between are skipped, as frames lost on a bus)."""
        last = self.ticks - 1
        origin = time.monotonic_ns()
        self.wall_origin_ns = time.time_ns()
        previous_wake = origin
        publish_sample()
        while self.tick < last and not stopped():
            take_commands()
            due = origin + (self.tick + 1) * self.dt_ns
            remaining = due - time.monotonic_ns()
            if remaining > 0:
                time.sleep(remaining * 1e-9)
            wake = time.monotonic_ns()
            take_commands()
            period_ms = (wake - previous_wake) * 1e-6
            previous_wake = wake
            self.period.add(period_ms)
            self.deadline_misses += wake - due > self.dt_ns // 2
            slot = min(max((wake - origin) // self.dt_ns, self.tick + 1), last)
            self.log['period_ms'][slot] = period_ms
            while self.tick < slot:
                self.apply_held()
                if self.tick < slot:
                    self.samples_skipped += 1
                    self.sample()
            publish_sample()
        take_commands()
        self.apply_held()

    def mark_start(self) -> None:
        self.start_perf = time.perf_counter()

    def mark_end(self) -> bool:
        first = self.end_perf is None
        if first:
            self.end_perf = time.perf_counter()
        return first

    # ------------------------------------------- safety side (rehab_safety.side)
    @property
    def speed_radps(self) -> float:
        v = self.plant.velocity_radps
        return max(abs(float(v[0])), abs(float(v[1])))

    def engage_estop(self) -> bool:
        newly = not self.guard.estop
        if newly:
            self.guard.events.append({'t_s': self.plant.t_s, 'kind': 'estop',
                                      'reason': 'emergency stop'})
        self.guard.estop = True
        return newly

    def reset_estop(self) -> bool:
        was, self.guard.estop = self.guard.estop, False
        return was

    def second_publisher(self, reason: str, stop: bool) -> None:
        reason = f'mujoco driver: {reason}'
        if stop:
            self.guard.latch(reason, self.plant.t_s)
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

    # ---------------------------------------------------------------- report
    def stats(self) -> dict:
        g = self.guard
        return {
            'plant': 'mujoco',
            'effects': {k: np.asarray(v).tolist() for k, v in self.plant.effects},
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
            'deadline_misses': self.deadline_misses, 'period_ms': self.period.summary(),
            'period_within_1_5ms': self.period.fraction_within(0.5, 1.5),
            'clock': self.clock, 'wall_origin_ns': self.wall_origin_ns,
            'run_wall_s': 0.0 if self.start_perf is None else
            (self.end_perf or time.perf_counter()) - self.start_perf,
        }

    def diagnostics(self) -> dict:
        stats = self.stats()
        values = {k: stats[k] for k in ('commands_received', 'samples_skipped',
                                        'command_watchdog_ticks', 'clamped_commands',
                                        'stale_commands', 'late_commands', 'deadline_misses')}
        values.update(tick=self.plant.tick, estop=self.guard.estop)
        for name in ('period_ms', 'latency_ms'):
            if stats[name]['count']:
                values.update({f'{name}.{q}': f'{stats[name][q]:.3f}'
                               for q in ('p50', 'p99', 'max')})
        return values

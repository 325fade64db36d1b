"""One run of the robot side over a hardware backend (no rclpy).

The robot side owns the tick and every duty of the driver contract; the backend
(rehab_hardware.interface) only reads and writes.  Each tick k:

    reading = backend.read(t_k)    -> published (the node), logged
    torque  = guard(command)       -> backend.write(torque), over [t_k, t_k+1)

* **Lockstep** (sim clock, a ``lockstep_capable`` backend): only the command answering
  the sample we wait for moves time on (:meth:`take_lockstep_command`).
* **Wall clock**: the newest command is held (:meth:`hold_command`) and applied,
  zero-order hold, at every tick (:meth:`apply_held`) of an absolute 1 kHz schedule.
  A command's age counts from the sample it answers (the tick in its stamp label; from
  its arrival if it has none), so a command delayed in transit or in our own executor
  queue is as old as the measurement it was computed from.  Once the command watchdog
  has stopped the arm, only a command answering a sample taken *after* the stop began
  releases it: that proves a controller alive and seeing the stopping arm.  The last
  commands of a dead controller answer older samples, so they can never resume its
  torque, however late they are delivered (``late_commands`` counts them).

**Outage hold**: a node of the graph died (bringup's supervisor calls ``~/hold``): the
guard holds the arm with the robot's own stop, whatever commands come, until a resume
request (:meth:`resume`, at rest).  Each outage is reported (``outages``): from the
start of the watchdog stop that the death caused (or from the hold, if none), the
ticks held and how far the arm moved from where that stop began.

**Start-up hold** (wall clock): until its controller is in control, the robot holds the
arm with its own stop, and the first late commands of a new graph are no fault
(rehab_safety.startup_hold).

The guard (rehab_robot.guard) sees the arm's sensors and replaces the command by the
robot's own stop while the e-stop is latched, when the command is older than
``command_timeout_ticks``, once a joint passed the robot's own limits, or after the
hardware reported a fault.  The stop's gravity compensation is the backend's
``gravity(q)`` or, without one, the robot description's (never zeros).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from rehab_config.errors import ConfigError
from rehab_hardware.interface import HardwareFault, HardwareInterface, Reading
from rehab_msgs_py.contract import tick_from_ns
from rehab_node_base.running_stats import RunningStats
from rehab_node_base.tick_log import TickLog
from rehab_node_base.wall_clock import wall_ns
from rehab_robot.guard import RobotGuard
from rehab_robot.wall_schedule import WallSchedule
from rehab_safety.startup_hold import StartupHold

__all__ = ['LOG_COLUMNS', 'RobotRun', 'backend_gravity']

# the robot side's per-tick log: column -> (row shape, dtype)
LOG_COLUMNS = {
    't_s': ((), float), 'position_rad': ((2,), float), 'velocity_radps': ((2,), float),
    'force_n': ((2,), float), 'applied_torque_nm': ((2,), float),
    'command_latency_ms': ((), float), 'period_ms': ((), float),
    # wall clock: the loop's wake-up minus its deadline (a miss: more than half a tick)
    'wake_late_ms': ((), float),
    # the robot's own stop replaced the command over this tick
    'plant_stop': ((), bool),
    # wall clock: ticks between the sample the applied command answers and the tick it
    # acts over (0: the answer to the last sample arrived in time)
    'command_age_ticks': ((), float),
}


def backend_gravity(backend: HardwareInterface, cfg) -> Callable[[np.ndarray], np.ndarray]:
    """The stop's G(q): the backend's own, else the robot description's (MuJoCo reads
    the URDF as a library); a robot side with neither refuses to start."""
    own = getattr(backend, 'gravity', None)
    if callable(own):
        return own
    try:
        from rehab_mujoco.description_gravity import description_gravity
        return description_gravity(cfg.robot, cfg.safety)
    except Exception as err:      # no MuJoCo, or a description it refuses
        raise ConfigError(f'backend {type(backend).__name__} gives no gravity(q) and the '
                          f'robot description cannot supply one ({err}): the stop would '
                          f'let the arm fall; refusing to start') from err


class RobotRun:
    """``tick_log``: where the per-tick log goes (the node's, written in chunks as the
    run goes: rehab_node_base.tick_log); None: kept in memory (tests, short runs)."""

    def __init__(self, cfg, clock: str, backend: HardwareInterface,
                 tick_log: TickLog | None = None):
        if clock == 'sim' and not backend.lockstep_capable:
            raise ConfigError(f'backend {type(backend).__name__} cannot run in lockstep '
                              f'(runtime.clock sim): real hardware does not wait; use the '
                              f'wall clock')
        self.backend = backend
        self.clock = clock                 # 'sim' (lockstep) or 'wall'
        # a fieldbus backend waits for its drives in lockstep, keeps the period on the wall
        backend.lockstep = clock == 'sim'
        backend.on_configure(cfg)
        self.guard = RobotGuard(cfg.safety, backend_gravity(backend, cfg))
        self.ticks = cfg.ticks
        self.dt_s = cfg.dt_s
        self.dt_ns = int(round(cfg.dt_s * 1e9))
        self.schedule = WallSchedule(self.dt_ns, cfg.ticks - 1)
        self.tick = 0
        self.tick_log = tick_log if tick_log is not None else TickLog(
            None, self.ticks, LOG_COLUMNS, keep=True)
        self.age_counts = [0, 0, 0, 0]             # command ages 0, 1, 2, 3+ [ticks]
        self.latency = RunningStats()          # sample stamp -> command arrival [ms]
        self.commands_received = 0
        self.stale_commands = 0
        self.samples_published = 0
        self.samples_skipped = 0
        self.hardware_faults = 0
        self.awaiting_stamp: int | None = None     # lockstep: the sample we wait for
        self._lock = threading.Lock()              # wall: the loop thread vs the executor
        self._held = np.zeros(2)
        self._held_tick = -1            # tick of the sample the held command answers
        self._watchdog_since: int | None = None   # tick the watchdog stop began
        self._stop_q: np.ndarray | None = None     # ... the arm's position then
        self._stop_move = 0.0                      # ... max |q - _stop_q| since [rad]
        self.outages: list[dict] = []              # every outage hold (module docstring)
        self._outage: dict | None = None           # the one holding now
        self.rest_velocity_radps = cfg.safety.stop.rest_velocity_radps
        self.startup = StartupHold(self.guard.timeout_ticks, cfg.safety.startup_timeout_ticks)
        self.late_commands = 0
        self._watchdog_reported = 0
        self._stop_told = False                    # backend.stop_engaged called
        # the newest sensors, for the guard: (q, q') at this tick
        self.reading: Reading | None = None
        self._sensed = (np.zeros(2), np.zeros(2))
        # stamp of tick k = wall_origin_ns + k dt: 0 in lockstep (sim time starts at
        # 0), system time at tick 0 on the wall clock
        self.wall_origin_ns = 0
        self.start_perf: float | None = None     # perf_counter when time started [s]
        self.end_perf: float | None = None       # ... and when the run ended [s]

    @property
    def t_s(self) -> float:
        return self.tick * self.dt_s

    @property
    def log(self) -> dict[str, np.ndarray]:
        """The whole per-tick log so far, assembled (tests and short runs)."""
        return self.tick_log.arrays()

    @property
    def done(self) -> bool:
        return self.tick >= self.ticks

    # ------------------------------------------------------------- sensors
    def sample(self) -> Reading:
        """Read the hardware at tick k, log it and keep it for the guard."""
        k, t_s = self.tick, self.t_s
        previous = self.reading
        try:
            r = self.backend.read(t_s)
        except HardwareFault as err:
            self.fault(str(err))
            r = previous if previous is not None else Reading(np.full(2, np.nan))
        q = np.asarray(r.position_rad, dtype=float)
        if r.velocity_radps is not None:
            v = np.asarray(r.velocity_radps, dtype=float)
        elif previous is not None:         # no velocity sensor: the encoder's difference
            v = (q - np.asarray(previous.position_rad, dtype=float)) / self.dt_s
        else:
            v = np.zeros(2)
        self.reading, self._sensed = r, (q, v)
        log, i = self.tick_log.at(k)
        log['t_s'][i] = t_s
        log['position_rad'][i] = q if r.true_position_rad is None else r.true_position_rad
        log['velocity_radps'][i] = v if r.true_velocity_radps is None \
            else r.true_velocity_radps
        if r.force_n is not None:
            log['force_n'][i] = r.force_n
        return r

    def next_sample(self) -> tuple[int, Reading]:
        """Sample tick k for publishing: (stamp [ns], its nominal sampling instant;
        the reading).  In lockstep it is the sample we then wait for."""
        stamp_ns = self.wall_origin_ns + self.tick * self.dt_ns
        r = self.sample()
        self.samples_published += 1
        self.awaiting_stamp = stamp_ns
        return stamp_ns, r

    @property
    def sensed_velocity_radps(self) -> np.ndarray:
        return self._sensed[1]

    def last_applied_nm(self) -> np.ndarray | None:
        """The torque that acted over the tick that just ended (None before tick 1)."""
        k = self.tick - 1
        return self.tick_log.get(k, 'applied_torque_nm') if k >= 0 else None

    def new_watchdog_trip(self) -> bool:
        """True once for each trip of the command watchdog (for the node's log)."""
        new = self.guard.watchdog_trips > self._watchdog_reported
        self._watchdog_reported = self.guard.watchdog_trips
        return new

    def fault(self, reason: str) -> None:
        """The hardware reported a fault: the robot's own stop, latched and named."""
        self.hardware_faults += 1
        self.guard.latch_stop(f'{self.backend.name}: {reason}', self.t_s,
                              kind='hardware_fault')

    def _apply(self, command_nm: np.ndarray, age_ticks: int | None) -> None:
        """The guarded torque over tick k: written to the hardware; time moves on."""
        k = self.tick
        q, v = self._sensed
        torque = self.guard.torque_to_apply(command_nm, age_ticks, self.t_s, q, v)
        stopping = self.guard.stopping
        if self._stop_q is not None and (self._watchdog_since is not None
                                         or self._outage is not None):
            moved = max(abs(float(q[0] - self._stop_q[0])), abs(float(q[1] - self._stop_q[1])))
            self._stop_move = max(self._stop_move, moved)
        if self._outage is not None:
            # from where the outage's stop began: a watchdog trip within the hold (the new
            # controller's commands, then silence again) re-anchors _stop_q, not this
            anchor = self._outage['anchor_rad']
            self._outage['max_move_rad'] = max(self._outage['max_move_rad'],
                                               abs(float(q[0]) - anchor[0]),
                                               abs(float(q[1]) - anchor[1]))
        if stopping and not self._stop_told and self.guard.stop.engaged \
                and age_ticks is not None:
            self._stop_told = True
            self.backend.stop_engaged(self.guard.limit_stop_reason or 'robot stop')
        elif not stopping:
            if self._stop_told and callable(getattr(self.backend, 'stop_released', None)):
                self.backend.stop_released()      # the hardware's own stop ends with ours
            self._stop_told = False
        log, i = self.tick_log.at(k)
        log['applied_torque_nm'][i] = torque
        log['plant_stop'][i] = stopping
        try:
            self.backend.write(torque)
        except HardwareFault as err:
            self.fault(str(err))
        self.tick += 1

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
        self._apply(torque, 0)     # e-stop and the robot's limits still win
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
            now = self.tick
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
            # (a stamp from the future must not move the log's open chunks on)
            if stamp_tick is not None and 0 <= stamp_tick <= self.tick:
                log, i = self.tick_log.at(stamp_tick)
                log['command_latency_ms'][i] = latency_ms

    def apply_held(self) -> int | None:
        """Zero-order hold of the newest command over tick k; return its age [ticks]
        (None before the first command)."""
        with self._lock:
            held, held_tick = self._held, self._held_tick
        k = self.tick
        age = k - held_tick if held_tick >= 0 else None
        if age is not None:
            log, i = self.tick_log.at(k)
            log['command_age_ticks'][i] = age
            self.age_counts[min(age, 3)] += 1
        # what the watchdog sees: the command's age, or during the start-up hold None
        # (the robot holds the arm: no fault) until the start has failed
        watched = self.startup.watched_age(k, age)
        stale = watched is not None and watched > self.guard.timeout_ticks
        with self._lock:
            if not stale:
                self._watchdog_since = None
            elif self._watchdog_since is None:
                self._watchdog_since = k
                self._stop_q, self._stop_move = self._sensed[0].copy(), 0.0
        self._apply(held, watched)
        return age

    def catch_up(self, slot: int) -> None:
        """Wall clock: write the held command over the ticks up to ``slot``; samples of
        the ticks passed over are read and logged, not published (a frame lost on a
        bus)."""
        while self.tick < slot:
            self.apply_held()
            if self.tick < slot:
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
        self.wall_origin_ns = wall_ns()      # the clock every node compares stamps on
        publish_sample()
        while self.tick < last and not stopped():
            take_commands()
            wake = self.schedule.wait_for(self.tick + 1)
            take_commands()
            log, i = self.tick_log.at(min(self.tick + 1, last))
            log['period_ms'][i] = wake.period_ms
            log['wake_late_ms'][i] = wake.late_ns * 1e-6
            self.catch_up(wake.slot)
            publish_sample()
        take_commands()
        self.apply_held()

    def mark_start(self) -> None:
        self.start_perf = time.perf_counter()
        self.backend.on_activate()

    def mark_end(self) -> bool:
        """Note the end of the run; True the first time."""
        first = self.end_perf is None
        if first:
            self.end_perf = time.perf_counter()
            self.backend.on_deactivate()
        return first

    # ---------------------------------------------------------- safety side
    # (rehab_safety.side.SafetySide: what the node base wires to topics/services)
    @property
    def speed_radps(self) -> float:
        """max |q'_i| of the arm now [rad/s] (the e-stop reset's test)."""
        v = self._sensed[1]
        return max(abs(float(v[0])), abs(float(v[1])))

    def engage_estop(self) -> bool:
        newly = not self.guard.estop
        self.guard.set_estop(True, self.t_s)
        return newly

    def reset_estop(self) -> bool:
        was = self.guard.estop
        self.guard.set_estop(False, self.t_s)
        return was

    def hold_outage(self, reason: str) -> bool:
        """Hold the arm after an outage (a node died: ``reason`` names it) until
        :meth:`resume`; True if newly held."""
        with self._lock:
            if not self.guard.hold_outage(reason, self.t_s):
                return False
            since = self._watchdog_since
            if since is None or self._stop_q is None:   # no watchdog stop (yet): from now
                since, self._stop_q, self._stop_move = self.tick, self._sensed[0].copy(), 0.0
            self._outage = {'reason': reason, 'tick_start': int(since),
                            'tick_hold': int(self.tick), 'tick_end': None,
                            'ticks_held': None, 'max_move_rad': float(self._stop_move),
                            'anchor_rad': [float(x) for x in self._stop_q]}
            self.outages.append(self._outage)
        return True

    def resume(self) -> tuple[bool, str]:
        """The operator's (or the configured automatic) resume: released only at rest,
        as an e-stop reset (rehab_safety.estop); (released?, message)."""
        if self.guard.outage is None:
            return True, 'not held'
        if not self.speed_radps <= self.rest_velocity_radps:
            return False, (f'refused: the arm is not at rest (max |dq| {self.speed_radps:.3f} '
                           f'rad/s > {self.rest_velocity_radps} rad/s)')
        with self._lock:
            reason = self.guard.resume()
            o, self._outage = self._outage, None
            if o is not None:
                o['tick_end'] = int(self.tick)
                o['ticks_held'] = int(self.tick - o['tick_start'])
            self.guard.events.append({'t_s': self.t_s, 'kind': 'outage_resume',
                                      'reason': f'resumed after: {reason}'})
        return True, f'resumed after: {reason}'

    def second_publisher(self, reason: str, stop: bool) -> None:
        reason = f'plant: {reason}'
        if stop:
            self.guard.latch_stop(reason, self.t_s)
        else:
            self.guard.events.append({'t_s': self.t_s, 'kind': 'second_publisher',
                                      'reason': reason})

    def stop_status(self) -> str | None:
        g = self.guard
        if g.estop:
            return f'emergency stop: stopping ({g.stop.phase or "next tick"})'
        if g.outage:
            return f'held after an outage ({g.outage}); resume from the console'
        if g.limit_stop_reason:
            return f'safe stop ({g.stop.phase or "next tick"}): {g.limit_stop_reason}'
        return None

    def watchdog_status(self) -> str | None:
        trips = self.guard.watchdog_trips
        return f'command watchdog tripped {trips} times (own stop each time)' if trips else None

    def stats(self) -> dict:
        g, s = self.guard, self.schedule
        return {
            'plant': self.backend.name, **self.backend.report(),
            'ticks_completed': int(self.tick), 'ticks_planned': int(self.ticks),
            'commands_received': self.commands_received, 'stale_commands': self.stale_commands,
            'late_commands': self.late_commands,
            **self.startup.report(),
            'samples_published': self.samples_published, 'samples_skipped': self.samples_skipped,
            'command_watchdog_ticks': g.watchdog_ticks, 'command_watchdog_trips': g.watchdog_trips,
            'estop_ticks': g.estop_ticks, 'clamped_commands': g.clamped_commands,
            'stopped_ticks': g.stopped_ticks, 'limit_stop': g.limit_stop_reason,
            'hardware_faults': self.hardware_faults, 'held': g.outage,
            'outages': [dict(o) for o in self.outages],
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
                                        'deadline_misses', 'hardware_faults')}
        values.update(tick=self.tick, estop=self.guard.estop)
        for name in ('period_ms', 'latency_ms'):
            if stats[name]['count']:
                values.update({f'{name}.{q}': f'{stats[name][q]:.3f}'
                               for q in ('p50', 'p99', 'max')})
        return values

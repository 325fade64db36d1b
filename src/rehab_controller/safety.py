"""Controller-side safety: joint limits, the measurement watchdog and the e-stop.

Pure logic on tick counts and arrays, so it is tested without ROS.  Every reaction
is the configured stop (``safety.stop``, rehab_safety.stop): by default a controlled
category-1 stop (brake with damping plus gravity compensation, then hold), or 0 N m
at once (category 0, what ros2_control's JointGroupEffortController writes when
deactivated).  Every one is counted, has a reason string and a time (``events``).
"""
from __future__ import annotations

import math

import numpy as np

from rehab_config.schema import RobotParams, SafetyParams
from rehab_controller.reentry import ReEntry
from rehab_plant.dynamics import TwoLinkArm
from rehab_safety.limits import JointLimits, beyond_limits, first_violation
from rehab_safety.stop import ControlledStop, GravityModel

__all__ = ['SafetyMonitor', 'build_safety', 'runs_to_check']


def _no_gravity(q: np.ndarray) -> np.ndarray:
    return np.zeros(2)


class SafetyMonitor:
    """Decides, per control step, whether the law's torque may be sent.

    * A joint beyond its position or velocity limit latches a **safe stop**.
    * An **emergency stop** latches until :meth:`reset_estop` is called.
    * The **measurement watchdog**: :meth:`measurement_received` arms it with the
      time of each fresh measurement; :meth:`check_measurement` (the node's timer)
      says when the newest is older than ``measurement_timeout_ticks``, and counts
      the trips and the zero commands.
    """

    def __init__(self, params: SafetyParams, gravity: GravityModel = _no_gravity,
                 dt_ns: int = 1_000_000):
        self.params = params
        self.stop = ControlledStop(params.stop, params.torque_limit_nm, gravity)
        # how the law takes the arm back after a watchdog stop (rehab_controller.reentry)
        self.reentry = ReEntry(params.resume, params.command_timeout_ticks, dt_ns, gravity,
                               params.stop, params.torque_limit_nm)
        self.events: list[dict] = []    # {'t_s', 'kind', 'reason'}, in order
        self._last_t_s = math.nan         # time of the newest checked state [s]
        self.speed_radps: float | None = None   # its max |q'_i| [rad/s]
        # the state limits, checked by rehab_safety.limits (as the robot side does)
        self.limits = JointLimits.symmetric(params.position_limit_rad,
                                            params.velocity_limit_radps)
        self.safe_stop_reason: str | None = None
        self.estop = False
        self.stopped_ticks = 0
        self.estop_count = 0
        self.limit_trips = 0
        self.last_measurement_ns: int | None = None   # monotonic [ns]; None: not armed
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.watchdog_commands = 0
        # why this side no longer trusts its measurement (a second publisher on it),
        # or None; with ``hand_over`` the node then stops commanding (see second_publisher)
        self.measurement_doubt: str | None = None
        self._undated: dict | None = None   # an e-stop event awaiting its tick

    @property
    def active_stop(self) -> str | None:
        """Why torque is held at zero (e-stop first), or None."""
        if self.estop:
            return 'emergency stop'
        return self.safe_stop_reason

    def check_state(self, position_rad: np.ndarray, velocity_radps: np.ndarray,
                    t_s: float = math.nan) -> str | None:
        """Latch a safe stop if a limit is exceeded; return the active stop reason.

        Parameters
        ----------
        position_rad : (2,) ndarray
            q [rad], against ``position_limit_rad``.
        velocity_radps : (2,) ndarray
            q' [rad/s], against ``velocity_limit_radps``.

        Returns
        -------
        str or None
            The reason torque must be zero this tick, or None.
        """
        # Plain floats: this runs every tick, and numpy on (2,) arrays is slower.
        q1, q2 = float(position_rad[0]), float(position_rad[1])
        v1, v2 = float(velocity_radps[0]), float(velocity_radps[1])
        # one test for the usual case (runs_to_check makes it for a batch); first_violation
        # names the first limit passed
        if self.safe_stop_reason is None and not self.estop and \
                beyond_limits(q1, q2, v1, v2, self.limits):
            self.safe_stop_reason = first_violation((q1, q2), (v1, v2), self.limits,
                                                    'controller')
            self.limit_trips += 1
            self.events.append({'t_s': t_s, 'kind': 'safe_stop',
                                'reason': self.safe_stop_reason})
        self._last_t_s = t_s
        if self._undated is not None:      # an e-stop engaged since the last tick
            self._undated['t_s'], self._undated = float(t_s), None
        self.speed_radps = max(abs(v1), abs(v2))
        reason = self.active_stop
        if reason is not None:
            self.stopped_ticks += 1
        elif self.stop.engaged:
            self.stop.release()           # the e-stop was reset: the law takes over again,
            self.reentry.after_stop()     # from where the stop held the arm (reentry)
        return reason

    @property
    def last_t_s(self) -> float:
        """Time of the newest checked state [s] (nan before the first)."""
        return self._last_t_s

    def latch_safe_stop(self, reason: str, t_s: float = math.nan) -> str:
        """Latch a safe stop for a reason found outside check_state (a non-finite law)."""
        if self.safe_stop_reason is None:
            self.safe_stop_reason = reason
            self.events.append({'t_s': t_s, 'kind': 'safe_stop', 'reason': reason})
        return self.active_stop

    def stop_torque(self, t_s: float, position_rad: np.ndarray,
                    velocity_radps: np.ndarray) -> np.ndarray:
        """The configured stop's torque (2,) [N m] at ``t_s``; engages it on first call."""
        self.stop.engage(t_s)
        return self.stop.torque(t_s, position_rad, velocity_radps)

    def engage_estop(self) -> bool:
        """Engage the e-stop; True if it was not engaged before."""
        newly = not self.estop
        self.estop = True
        self.estop_count += newly
        if newly:   # dated by the next checked tick, when it takes effect (check_state)
            self._undated = {'t_s': math.nan, 'kind': 'estop', 'reason': 'emergency stop'}
            self.events.append(self._undated)
        return newly

    def reset_estop(self) -> bool:
        """Release the e-stop (an explicit reset); True if it was engaged."""
        was = self.estop
        self.estop = False
        return was

    def second_publisher(self, reason: str, stop: bool) -> None:
        """A second publisher on a measurement topic: a safe stop, or only the event.

        With ``stop`` the measurement is in doubt from now on (``measurement_doubt``):
        any sample may be the rogue's, so a stop braking on the estimate could be
        steered by it.  The node then hands the arm to the driver's own stop on its
        own sensors (it stops commanding, ControlTick.step) instead of braking.
        """
        if stop:
            self.measurement_doubt = reason
            self.latch_safe_stop(reason, self._last_t_s)
        else:
            self.events.append({'t_s': self._last_t_s, 'kind': 'second_publisher',
                                'reason': reason})

    def stop_status(self) -> str | None:
        """'stopped (phase): reason' while a stop is active, else None."""
        reason = self.active_stop
        if self.estop and self.safe_stop_reason:     # our own decision sent the e-stop:
            reason = f'{self.safe_stop_reason} (emergency stop)'    # name the cause
        return None if reason is None else f'stopped ({self.stop.phase or "next tick"}): {reason}'

    def watchdog_status(self) -> str | None:
        """The measurement watchdog, now tripped or tripped before; else None."""
        if self.watchdog_tripped:
            return 'measurement watchdog: no fresh measurement'
        if self.watchdog_trips:
            return f'measurement watchdog tripped {self.watchdog_trips} times'
        return None

    def report(self) -> dict:
        """This side's safety statistics for the node's log (rehab_safety.events).  An
        e-stop after the last tick is dated at it (never a null time)."""
        if self._undated is not None and not math.isnan(self._last_t_s):
            self._undated['t_s'], self._undated = self._last_t_s, None
        return {'measurement_doubt': self.measurement_doubt,
                'watchdog_trips': self.watchdog_trips,
                'watchdog_commands': self.watchdog_commands,
                'estop_count': self.estop_count, 'stopped_ticks': self.stopped_ticks,
                'safe_stop': self.safe_stop_reason, 'stop': self.stop.report(),
                **self.reentry.report(), 'safety_events': list(self.events)}

    def measurement_stale(self, ticks_since_measurement: int) -> bool:
        """Whether a sample that old (in ticks) is past ``measurement_timeout_ticks``."""
        return ticks_since_measurement > self.params.measurement_timeout_ticks

    def measurement_received(self, now_ns: int, stamp_ns: int | None = None) -> bool:
        """Arm/feed the watchdog; True if it was tripped (control resumes now).

        Parameters
        ----------
        now_ns : int
            Monotonic time of the fresh measurement [ns].
        stamp_ns : int, optional
            Its stamp (wall clock [ns]): the re-entry's check whether the arm was out
            of our hands (rehab_controller.reentry); None: not checked (lockstep).
        """
        self.last_measurement_ns = now_ns
        was = self.watchdog_tripped
        self.watchdog_tripped = False
        if was:
            self.reentry.out_of_hands()
        if stamp_ns is not None:
            self.reentry.observe(stamp_ns, now_ns)
        return was

    def check_measurement(self, now_ns: int, dt_ns: int) -> tuple[int, bool] | None:
        """None while fresh (or before the first measurement); otherwise the age in
        ticks and whether this check tripped the watchdog.  A stale result means
        "command 0 N m" and is counted in ``watchdog_commands``.

        Parameters
        ----------
        now_ns : int
            Monotonic time of the check [ns].
        dt_ns : int
            Tick length [ns].

        Returns
        -------
        (int, bool) or None
            (age [ticks], newly tripped) when stale, else None.
        """
        if self.last_measurement_ns is None:
            return None
        age_ticks = (now_ns - self.last_measurement_ns) // dt_ns
        if not self.measurement_stale(age_ticks):
            return None
        newly = not self.watchdog_tripped
        self.watchdog_tripped = True
        self.watchdog_trips += newly
        if newly:
            # The event's time is when the silence passed the timeout, not when this
            # check ran: a starved process checks late, at worst after the run's end.
            onset_s = self._last_t_s + (self.params.measurement_timeout_ticks + 1) * dt_ns * 1e-9
            self.events.append({'t_s': onset_s, 'kind': 'measurement_watchdog',
                                'reason': f'no fresh measurement for {age_ticks} ticks '
                                          f'(stale from {onset_s:.3f} s)'})
        self.watchdog_commands += 1
        return int(age_ticks), newly


def runs_to_check(monitors: list[SafetyMonitor], limits: JointLimits, stopped: np.ndarray,
                  position_rad: np.ndarray, velocity_radps: np.ndarray) -> np.ndarray:
    """The runs of a batch whose :meth:`SafetyMonitor.check_state` may not return None
    this tick, (B,) bool: the stopped ones and those the monitor's own state test
    (``beyond_limits``, with ``limits`` the monitors' limits stacked,
    ``JointLimits.stacked``) flags.  Every other run's check_state would only count
    and return None, so the batch asks each flagged run's monitor and no other.  A new
    state test of check_state goes here too; ``tests/test_batch.py`` holds the batch's
    stops to the single runs'."""
    return stopped | beyond_limits(position_rad[:, 0], position_rad[:, 1],
                                   velocity_radps[:, 0], velocity_radps[:, 1], limits)


def build_safety(params: SafetyParams, robot: RobotParams,
                 dt_s: float = 0.001) -> SafetyMonitor:
    """The monitor whose stop (and re-entry) compensate gravity with the nominal model
    (Table 1); ``dt_s`` the tick [s]."""
    return SafetyMonitor(params, TwoLinkArm(robot).gravity, int(round(dt_s * 1e9)))

"""Re-entry: how the law takes the arm back after a stop that ended by itself (no rclpy).

A watchdog stop ends by itself once fresh data flows again: the controller's
measurement watchdog (no sample for ``measurement_timeout_ticks``) and the plant's
command watchdog (our commands came later than ``command_timeout_ticks``).  Meanwhile
the plant's own stop held the arm, but the reference moved on.  Resumed as it was,
the law sees the whole distance at once: with K1 K2 = 12 000 N m/rad (joint 1, the
paper's output-feedback gains) 4 mrad of reference motion already saturate the
torque, and a saturated law on a starved loop drove the arm to 25 rad/s.

So the first fresh step after the arm was out of our hands starts a re-entry at
t_r, with the measured position q(t_r):

* **Reference re-aligned, blended back.**  The law sees q_d + e(t) instead of q_d,
  with e(t_r) = q(t_r) - q_d(t_r), e'(t_r) = -q_d'(t_r), e''(t_r) = -q_d''(t_r): the
  blended reference starts at rest where the arm is (the stop held it), so z1 = 0 and
  alpha1 = 0 at t_r and the law's first torque is -K2 v plus the network's term.
  e(t) is the quintic that reaches e = e' = e'' = 0 at t_r + ``blend_s``
  (s = (t - t_r) / blend_s):

      e(s) = e0 H0(s) + T e1 H1(s) + T^2 e2 H2(s)
      H0 = 1 - 10 s^3 + 15 s^4 - 6 s^5,  H1 = s - 6 s^3 + 8 s^4 - 3 s^5,
      H2 = (s^2 - 3 s^3 + 3 s^4 - s^5) / 2

  Bounded: the offset's own speed is at most 1.875 |e0| / T (plus the reference's
  own); with |e0| <= 2 rad (both position limits) and T = 0.5 s that is 7.5 rad/s,
  below the velocity limit.
* **Torque ramped from the hold.**  Over ``torque_ramp_s`` the command goes linearly
  from a hold to the law's: tau = (1 - w) hold + w tau_law.  The hold is the
  configured stop (rehab_safety.stop, our own instance: not latched, no safety
  event): brake, capture, then hold the captured position with gravity
  compensation, as the plant's own stop does; at rest it is G(q).  Its anchor stays
  until a ramp completes, so a loop that keeps being starved (re-entering again and
  again) is held where the series began, instead of drifting with a reference
  re-aligned to wherever the arm went.  Both terms are inside the torque limit, so
  their blend is.

When the arm was out of our hands (:meth:`ReEntry.observe`): after a measurement
watchdog trip, after a gap in the stamps of the steps we ran, or while our steps run
late.  Late is measured on our own clock only: the sample's age at the step,
monotonic receive time minus stamp, less the smallest such age seen (the path's own
latency and any clock offset between the hosts).  The threshold of both is half the
plant's ``command_timeout_ticks`` (the command still has its way back to travel), or
``safety.resume.late_sample_ms`` if less: the gains' measured latency margin (5 ms for the
deployment gains, docs/guides/sweeps.md); a re-entry that was not needed costs only a
gentle blend.

* **A late step holds.**  Its command may or may not be applied: a plant that is
  starved too counts its ticks late and takes it as fresh.  So it must be safe in
  either case, and the law's, computed against a reference that moved on while the
  plant held the arm, is not (it was +-50 N m).  A late step sends the configured
  stop's hold instead (the same hold as the ramp's), as the plant's own stop would
  on its sensors.
* **Late for long, handed over.**  ``late_handover_steps`` late steps in a row: our
  measurement keeps coming late (a starved driver, a starved loop), and the robot
  side has fresher sensors than we do.  We send nothing more (counted:
  ``late_handovers``) until a step is on time again; the robot side's watchdog then
  stops the arm on its own sensors, and the next fresh step re-enters.
* **The next fresh step re-enters** as above.  So does a fresh step after a gap or a
  measurement watchdog trip.

**The gentle start** (wall clock, so every hardware backend): the first step of a run
is a re-entry too (:meth:`ReEntry.start_gently`), from wherever the robot's start-up
hold keeps the arm: it moves within the torque limit to the reference before tracking
begins, instead of the paper's transient (over 200 N m from q = 0 with the paper's
gains).  The lockstep keeps the paper's start, so the paper's figures do not change.
The move's peak torque and speed are reported (``start_move``).
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rehab_config.schema import ResumeParams, StopParams
from rehab_controller.reference import ReferenceSample
from rehab_safety.stop import ControlledStop

__all__ = ['ReEntry', 'blend_offset']


def blend_offset(coefficients, s: float, blend_s: float) -> tuple[float, float, float]:
    """(e, e', e'') of one joint's quintic at s in [0, 1] (1 and beyond: 0, 0, 0)."""
    if s >= 1.0:
        return 0.0, 0.0, 0.0
    c0, c1, c2, c3, c4, c5 = coefficients
    e = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    de = (c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / blend_s
    dde = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / (blend_s * blend_s)
    return e, de, dde


def _quintic(e0: float, e1: float, e2: float, blend_s: float) -> tuple[float, ...]:
    """Coefficients in s of e0 H0 + T e1 H1 + T^2 e2 H2 (module docstring)."""
    a, b, c = e0, blend_s * e1, blend_s * blend_s * e2
    return (a, b, c / 2, -10 * a - 6 * b - 1.5 * c, 15 * a + 8 * b + 1.5 * c,
            -6 * a - 3 * b - 0.5 * c)


class ReEntry:
    """Detects when the arm was out of the law's hands and blends the law back in.

    Parameters
    ----------
    resume : ResumeParams
        ``blend_s``: time over which the re-aligned reference returns to q_d [s];
        ``torque_ramp_s``: over which the torque goes from the hold to the law's [s];
        ``late_sample_ms``: a step later than this holds [ms] (with half the plant's
        timeout, whichever is less); ``late_handover_steps``: so many late steps in a
        row hand the arm over to the robot side's stop.
    timeout_ticks : int
        The plant's ``command_timeout_ticks``.
    dt_ns : int
        Tick length [ns].
    gravity : callable
        q (2,) -> G(q) (2,) [N m], the nominal gravity model.
    stop : StopParams
        The hold of late steps and the ramp's start; with ``torque_limit_nm`` (2,) [N m].
    """

    def __init__(self, resume: ResumeParams, timeout_ticks: int,
                 dt_ns: int, gravity: Callable[[np.ndarray], np.ndarray],
                 stop: StopParams, torque_limit_nm):
        self.hold = ControlledStop(stop, torque_limit_nm, gravity)
        self.holding = False         # this step is late: it holds (module docstring)
        self.hold_steps = 0
        self.blend_s = float(resume.blend_s)
        self.torque_ramp_s = float(resume.torque_ramp_s)
        # a gap: half the plant's timeout (the command's way back); late: that, or the
        # gains' latency margin if less (module docstring)
        self.gap_ns = max(1, int(timeout_ticks) // 2) * int(dt_ns)
        self.late_ns = min(self.gap_ns, int(resume.late_sample_ms * 1e6))
        self._late_in_a_row = 0
        self._handover_steps = int(resume.late_handover_steps)
        self.handing_over = False    # late for so long: the robot side's stop takes over
        self.handovers = 0
        self._best_age_ns: int | None = None     # smallest receive - stamp seen [ns]
        self._last_stamp_ns: int | None = None
        self._out_of_hands = False
        self.pending = False         # the next law step starts a re-entry
        self.started_s = math.nan    # t_r of the newest re-entry [s]
        self._coefficients: tuple[tuple[float, ...], ...] | None = None
        self.count = 0
        self.max_offset_rad = 0.0    # largest |e0| of any re-entry [rad]
        self._start_move: dict | None = None    # the gentle start's move (wall clock)

    @property
    def active(self) -> bool:
        return self._coefficients is not None

    def out_of_hands(self) -> None:
        """The arm is not driven by us (a measurement watchdog trip)."""
        self._out_of_hands = True

    def start_gently(self) -> None:
        """The run's first law step re-enters from the measured arm (module docstring)
        and the move that follows is measured (:meth:`note_start_move`)."""
        self.pending = True
        self._start_move = {'peak_torque_nm': [0.0, 0.0], 'peak_velocity_radps': [0.0, 0.0],
                            'offset_rad': None}

    def note_start_move(self, torque_nm, velocity_radps) -> None:
        """Peaks of |tau| and |q'| while the gentle start's blend runs."""
        move = self._start_move
        if move is None or self.count > 1 or (self.count == 1 and not self.active):
            return
        for j in range(2):
            move['peak_torque_nm'][j] = max(move['peak_torque_nm'][j], abs(float(torque_nm[j])))
            move['peak_velocity_radps'][j] = max(move['peak_velocity_radps'][j],
                                                 abs(float(velocity_radps[j])))

    def after_stop(self) -> None:
        """A stop of ours ended (an e-stop reset at rest): the next law step re-enters."""
        self.pending = True

    def observe(self, stamp_ns: int, received_ns: int) -> str:
        """Note a step on the sample stamped ``stamp_ns`` (wall clock [ns]), run at
        ``received_ns`` (monotonic [ns]), before it runs.  Returns what it does
        (module docstring): ``'hold'`` (late: :attr:`holding`), ``'reenter'`` (the
        next :meth:`reference` call starts a re-entry) or ``'law'``."""
        age = received_ns - stamp_ns
        if self._best_age_ns is None or age < self._best_age_ns:
            self._best_age_ns = age
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if last is not None and stamp_ns - last > self.gap_ns:
            self._out_of_hands = True
        self.holding = age - self._best_age_ns > self.late_ns and last is not None
        self._late_in_a_row = self._late_in_a_row + 1 if self.holding else 0
        handing_over = self._late_in_a_row >= self._handover_steps
        self.handovers += handing_over and not self.handing_over
        self.handing_over = handing_over
        if self.holding:
            self.hold_steps += 1
            self._out_of_hands = True
            return 'hold'
        if self._out_of_hands:
            self._out_of_hands = False
            self.pending = True
        return 'reenter' if self.pending else 'law'

    def hold_torque(self, t_s: float, position_rad, velocity_radps) -> tuple[float, float]:
        """The hold (2,) [N m] on our measurement: the stop's brake, capture and hold
        with gravity compensation, anchored where this series of events began."""
        self.hold.engage(t_s)
        return tuple(self.hold.torque(t_s, np.asarray(position_rad, dtype=float),
                                      np.asarray(velocity_radps, dtype=float)).tolist())

    def reference(self, t_s: float, position_rad, ref: ReferenceSample) -> ReferenceSample:
        """The reference the law is given at ``t_s``: ``ref`` itself, or, during a
        re-entry, ``ref`` plus the blend offset (a re-entry pending starts here, at
        the measured ``position_rad``)."""
        if self.pending:
            self._start(t_s, position_rad, ref)
        if self._coefficients is None:
            return ref
        s = (t_s - self.started_s) / self.blend_s
        if s >= 1.0:
            self._coefficients = None
            return ref
        (e1, de1, dde1), (e2, de2, dde2) = (blend_offset(c, s, self.blend_s)
                                            for c in self._coefficients)
        q, v, a = (np.asarray(x, dtype=float) for x in ref)
        return ReferenceSample(q + (e1, e2), v + (de1, de2), a + (dde1, dde2))

    def _start(self, t_s: float, position_rad, ref: ReferenceSample) -> None:
        self.pending = False
        self.count += 1
        self.started_s = float(t_s)
        q = np.asarray(position_rad, dtype=float)
        qd, vd, ad = (np.asarray(x, dtype=float) for x in ref)
        e0 = q - qd
        if self.count == 1 and self._start_move is not None:
            self._start_move['offset_rad'] = [float(v) for v in e0]
        self.max_offset_rad = max(self.max_offset_rad, float(np.max(np.abs(e0))))
        self._coefficients = tuple(_quintic(float(e0[j]), -float(vd[j]), -float(ad[j]),
                                            self.blend_s) for j in range(2))

    def torque(self, t_s: float, position_rad, velocity_radps,
               law_torque_nm) -> tuple[float, float]:
        """The command (2,) [N m]: the law's, or during the ramp (1 - w) hold + w law.
        The hold keeps its anchor until a ramp completes: a loop that keeps being
        starved keeps re-entering and is held there, instead of drifting with a
        reference re-aligned to wherever the arm went."""
        w = (t_s - self.started_s) / self.torque_ramp_s
        if not w < 1.0:          # also nan: no re-entry yet
            self.hold.release()
            return law_torque_nm
        h1, h2 = self.hold_torque(t_s, position_rad, velocity_radps)
        w = max(w, 0.0)
        return ((1.0 - w) * h1 + w * float(law_torque_nm[0]),
                (1.0 - w) * h2 + w * float(law_torque_nm[1]))

    def report(self) -> dict:
        return {'reentries': self.count, 'late_steps_held': self.hold_steps,
                'late_handovers': self.handovers,
                'reentry_max_offset_rad': self.max_offset_rad,
                'last_reentry_s': None if math.isnan(self.started_s) else self.started_s,
                'start_move': self._start_move}

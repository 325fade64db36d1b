"""Which position samples are plausible: the arm cannot jump (no rclpy).

A finite sample can still be no measurement of this arm: one bit flip makes q2 =
1e200 rad, a rogue publisher sends 0.5 rad while the arm is at 0.1.  Fed to the
high-gain observer, one such sample gives a velocity estimate of 1e202 rad/s, and
the stop that follows brakes against that invented velocity.  So a sample is
accepted only if, on every joint,

    |q - q_last| <= v_limit * n * dt + noise

where q_last is the last accepted sample, n the ticks elapsed since it, v_limit
``safety.plant_velocity_limit_radps`` and noise ``safety.sample_noise_rad`` (the
sensor's noise, both samples' worth).  The plant's limit, wider than the
controller's ``velocity_limit_radps``: a real arm moving between the two must still
be seen, so that the controller's velocity limit stops it; beyond the plant's own
limit the plant stops the arm by itself, whatever the samples say.

Prediction (with ``acceleration_limit_radps2``): a rogue that starts where the arm
is and drifts away slowly passes the jump check for its first samples (each within
the 0.030 rad a tick the velocity limit allows); interleaved with the arm's own,
those make a sawtooth that the high-gain observer (eps = 0.001) turns into tens of
rad/s.  So a sample must also lie near the straight line through the last two
accepted ones: with r = n / n_prev (the ticks since the last accepted sample over
those between the last two) and a the arm's acceleration limit (what the torque
limit can give it),

    |q - (q_last + r (q_last - q_prev))| <= noise (1 + r) + a/2 (n dt) (n + n_prev) dt

(each sample within noise/2 of the truth; the difference quotient is the velocity
somewhere between the two samples, at most a n_prev dt off the last one's).  At
1 kHz, 1500 rad/s^2 and noise 0.005 rad that is 0.0115 rad a tick instead of 0.030,
and an accepted rogue sample bends the line, so the arm's next one is rejected
already at half that offset: the doubt below latches within a few ticks.

Elapsed ticks: the stamps' difference, but never more than the local receive times
allow plus ``BURST_TICKS``: a rogue stamping its sample ahead cannot widen the bound
by more than that, and samples a stalled process takes in a burst (their receive
times closer than their stamps) still get the ticks that passed between them.

Doubt: two interleaved streams (the arm's and a rogue's) defeat a check against the
last accepted sample alone.  A rogue that starts where the arm is and drifts away
slowly is accepted at first, and whichever stream was accepted last when the two
part wins: the arm's samples are then the ones rejected.  So a rejection puts the
measurement in doubt for ``doubt_ticks`` (of the receive clock): while it lasts
the node vouches for no sample (it publishes nothing), and a rejection every few
ticks keeps it in doubt, so the controller's measurement watchdog hands the arm to
the plant's own stop on its own sensors.  A single corrupt sample costs
``doubt_ticks`` of silence, shorter than that watchdog's timeout.  A sustained
attack (``SUSTAINED`` rejections within ``SUSTAINED_TICKS``: no random sensor fault
looks like that) latches the doubt until restart, as a second publisher does: a
rogue that publishes unevenly must not let control resume between its samples
(each resume hands a stale law a moving reference).

Confirmation: the reach grows with the ticks since the last accepted sample, so after
a gap (a starved reader that got one sample in 17) a rogue's 0.5 rad is within reach
of an arm at 0.07 rad and is accepted; one such sample made the observer estimate 16
rad/s and the controller command -50 N m.  So a sample accepted more than
``BURST_TICKS`` after the last one, and farther from it than one tick allows
(``stretched``: only the gap's reach admitted it), is ``unconfirmed``: the node
withholds it until the next sample, accepted within ``BURST_TICKS`` of it, confirms
it (the arm's next sample rejects a rogue's, and the doubt follows).  A rogue's own stream confirms
itself, though: with a second writer on the topic known, the node latches the doubt
(:meth:`latch`) at a stretched sample, since nothing tells its source.  An arm's own
sample after a gap is near where it was, and so is every sample of a source slower
than 1 kHz (a 100 Hz sensor): those pass at once.

Recovery: a rejected sample does not move q_last, so the bound grows with the time
since the last accepted sample.  If the true arm really moved while nothing was
accepted (a long gap, a real fast motion), its samples are accepted again as soon as
the velocity limit could have carried it there: after at most
(range of travel) / v_limit, 0.12 s for +-1.5 rad at 25 rad/s.  A sample that no
motion within the limit reaches (1e200 rad) is never accepted; the controller's
measurement watchdog then hands the arm to the plant's own stop.
"""
from __future__ import annotations

import math

from rehab_msgs_py.errors import ImplausibleSampleError

__all__ = ['BURST_TICKS', 'PlausibilityGate', 'SUSTAINED', 'SUSTAINED_TICKS']

BURST_TICKS = 5          # receive-time slack of the elapsed ticks (module docstring)
SUSTAINED = 3            # rejections ...
SUSTAINED_TICKS = 100    # ... within this many ticks: doubt latched


class PlausibilityGate:
    """Per-topic jump check of (2,) position samples; counted rejections."""

    def __init__(self, velocity_limit_radps, noise_rad: float, dt_ns: int, topic: str,
                 doubt_ticks: int = 10, acceleration_limit_radps2=None):
        self.v_limit = tuple(float(v) for v in velocity_limit_radps)
        # None: the jump check alone; else (2,) [rad/s^2], the prediction (docstring)
        self.a_limit = (None if acceleration_limit_radps2 is None else
                        tuple(float(a) for a in acceleration_limit_radps2))
        self._previous: tuple[float, float, int] | None = None   # q1, q2, stamp before last
        self.doubt_ns = int(doubt_ticks) * int(dt_ns)
        self.last_rejected_received_ns: int | None = None
        self._recent: list[int] = []   # receive times (or stamps) of the newest rejections [ns]
        self.latched: str | None = None          # why the doubt is latched, or None
        # accepted after a gap: withheld until the next sample confirms it (docstring)
        self.unconfirmed = False
        self.stretched = False     # ... and farther from the last than one tick allows
        self.noise_rad = float(noise_rad)
        self.dt_ns = int(dt_ns)
        self.topic = topic
        self.last_position: tuple[float, float] | None = None
        self.last_stamp_ns = 0
        self.last_received_ns: int | None = None
        self.rejected = 0
        self.first_rejected_stamp_ns: int | None = None

    def elapsed_ticks(self, stamp_ns: int, received_ns: int | None) -> int:
        """Ticks since the last accepted sample, >= 1 (module docstring)."""
        ticks = (stamp_ns - self.last_stamp_ns) // self.dt_ns
        if received_ns is not None and self.last_received_ns is not None:
            ticks = min(ticks, (received_ns - self.last_received_ns) // self.dt_ns
                        + BURST_TICKS)
        return max(1, ticks)

    def check(self, position_rad, stamp_ns: int, received_ns: int | None = None) -> None:
        """Raise ImplausibleSampleError (counted) unless ``position_rad`` (2,) [rad] is
        within reach of the last accepted sample; nothing is updated either way
        (:meth:`accept` does, once every other check passed too).

        ``stamp_ns``: the sample's stamp; ``received_ns``: a monotonic receive time
        [ns], or None to trust the stamps alone."""
        last = self.last_position
        if last is None:
            return
        q1, q2 = float(position_rad[0]), float(position_rad[1])
        n = self.elapsed_ticks(stamp_ns, received_ns)
        reach = n * self.dt_ns * 1e-9
        bound1 = self.v_limit[0] * reach + self.noise_rad
        bound2 = self.v_limit[1] * reach + self.noise_rad
        jump1, jump2 = abs(q1 - last[0]), abs(q2 - last[1])
        if not (jump1 <= bound1 and jump2 <= bound2):       # NaN never passes
            self._rejected(stamp_ns, received_ns)
            j, jump, bound = (1, jump1, bound1) if not jump1 <= bound1 else (2, jump2, bound2)
            raise ImplausibleSampleError(
                f'{self.topic}: joint{j} jumps {_fmt(jump)} rad from the last accepted '
                f'sample, more than the {bound:.3f} rad the velocity limit allows in {n} ticks')
        if self.a_limit is not None and self._previous is not None:
            self._check_prediction(q1, q2, n, stamp_ns, received_ns)

    def _check_prediction(self, q1: float, q2: float, n: int, stamp_ns: int,
                          received_ns: int | None) -> None:
        """Raise ImplausibleSampleError (counted) unless (q1, q2) lies near the line
        through the last two accepted samples (module docstring)."""
        p1, p2, p_stamp = self._previous
        (l1, l2), dt = self.last_position, self.dt_ns * 1e-9
        n_prev = max(1, (self.last_stamp_ns - p_stamp) // self.dt_ns)
        r = n / n_prev
        slack = self.noise_rad * (1.0 + r)
        reach = 0.5 * n * (n + n_prev) * dt * dt
        miss1, miss2 = abs(q1 - (l1 + r * (l1 - p1))), abs(q2 - (l2 + r * (l2 - p2)))
        bound1, bound2 = slack + self.a_limit[0] * reach, slack + self.a_limit[1] * reach
        if miss1 <= bound1 and miss2 <= bound2:
            return
        self._rejected(stamp_ns, received_ns)
        j, miss, bound = (1, miss1, bound1) if not miss1 <= bound1 else (2, miss2, bound2)
        raise ImplausibleSampleError(
            f'{self.topic}: joint{j} is {_fmt(miss)} rad off the line through the last two '
            f'accepted samples, more than the {bound:.4f} rad the acceleration limit '
            f'allows in {n} ticks')

    def check_velocity(self, velocity_radps, stamp_ns: int,
                       received_ns: int | None = None) -> None:
        """Raise ImplausibleSampleError (counted, as :meth:`check`) for a measured
        velocity (2,) [rad/s] beyond v_limit: the stop would brake against it, and an
        arm really that fast is stopped by the plant's own limit anyway."""
        v1, v2 = float(velocity_radps[0]), float(velocity_radps[1])
        if abs(v1) <= self.v_limit[0] and abs(v2) <= self.v_limit[1]:
            return
        self._rejected(stamp_ns, received_ns)
        raise ImplausibleSampleError(f'{self.topic}: velocity [{_fmt(v1)}, {_fmt(v2)}] '
                                     f'rad/s beyond the plant\'s own limit {self.v_limit}')

    def in_doubt(self, received_ns: int) -> bool:
        """Whether a sample was rejected within ``doubt_ticks`` before ``received_ns``
        (monotonic [ns]); the node then publishes nothing (module docstring)."""
        last = self.last_rejected_received_ns
        return self.latched is not None or (last is not None
                                            and received_ns - last < self.doubt_ns)

    def latch(self, reason: str) -> None:
        """Latch the doubt for a reason found outside (a sample after a gap while two
        writers publish the topic); the first reason stays."""
        if self.latched is None:
            self.latched = reason

    def _rejected(self, stamp_ns: int, received_ns: int | None) -> None:
        """Count a rejection; the doubt and its latch (module docstring)."""
        self.rejected += 1
        self.last_rejected_received_ns = received_ns
        self._recent.append(stamp_ns if received_ns is None else received_ns)
        del self._recent[:-SUSTAINED]
        if (self.latched is None and len(self._recent) == SUSTAINED
                and self._recent[-1] - self._recent[0] <= SUSTAINED_TICKS * self.dt_ns):
            self.latched = (f'{self.topic}: {SUSTAINED} implausible samples within '
                            f'{SUSTAINED_TICKS} ticks: measurement in doubt until restart')
        if self.first_rejected_stamp_ns is None:
            self.first_rejected_stamp_ns = stamp_ns

    def accept(self, position_rad, stamp_ns: int, received_ns: int | None = None) -> None:
        """``position_rad`` becomes the last accepted sample (``unconfirmed`` if it is
        the first, or comes more than BURST_TICKS after the last one and farther from
        it than one tick allows: ``stretched``)."""
        last = self.last_position
        q1, q2 = float(position_rad[0]), float(position_rad[1])
        # after a gap, and it needed the gap's reach: more than one tick's allows
        # (module docstring).  A slow source's samples, each after a gap but near the
        # last, need no confirmation: they cannot move the estimate far.
        tick_s = self.dt_ns * 1e-9
        self.stretched = (last is not None
                          and self.elapsed_ticks(stamp_ns, received_ns) > BURST_TICKS
                          and (abs(q1 - last[0]) > self.v_limit[0] * tick_s + self.noise_rad
                               or abs(q2 - last[1]) > self.v_limit[1] * tick_s
                               + self.noise_rad))
        self.unconfirmed = last is None or self.stretched
        self._previous = None if last is None else (*last, self.last_stamp_ns)
        self.last_position = (q1, q2)
        self.last_stamp_ns = int(stamp_ns)
        self.last_received_ns = received_ns

    def reset(self) -> None:
        """Forget the last sample: the next one is accepted (a restarted source)."""
        self.last_position = None
        self._previous = None
        self.last_received_ns = None


def _fmt(value: float) -> str:
    return f'{value:.3g}' if math.isfinite(value) and abs(value) < 1e6 else f'{value:.3e}'

"""Tier 1: the plausibility gate of position samples (rehab_safety.plausibility),
against hand-derived bounds: v_limit = (20, 10) rad/s, noise 0.005 rad, dt = 1 ms, so
one tick allows 0.025 rad on joint 1 and 0.015 rad on joint 2."""
from __future__ import annotations

import pytest

from rehab_msgs_py.errors import ImplausibleSampleError
from rehab_safety.plausibility import BURST_TICKS, SUSTAINED, SUSTAINED_TICKS, PlausibilityGate

MS = 1_000_000


def gate(doubt_ticks: int = 10) -> PlausibilityGate:
    g = PlausibilityGate((20.0, 10.0), 0.005, MS, '/joint_states', doubt_ticks=doubt_ticks)
    g.accept((0.1, 0.1), 0, 0)
    return g


def test_the_first_sample_is_accepted_and_anchors_the_gate():
    g = PlausibilityGate((20.0, 10.0), 0.005, MS, '/joint_states')
    g.check((0.7, -0.3), 0, 0)          # nothing to compare with
    g.accept((0.7, -0.3), 0, 0)
    assert g.last_position == (0.7, -0.3) and g.rejected == 0


def test_a_jump_within_one_ticks_reach_is_accepted_and_one_beyond_it_is_not():
    g = gate()
    g.check((0.1 + 0.0249, 0.1 - 0.0149), MS, MS)    # 0.025 / 0.015 rad allowed
    with pytest.raises(ImplausibleSampleError, match='joint1 jumps 0.0251 rad'):
        g.check((0.1 + 0.0251, 0.1), MS, MS)
    with pytest.raises(ImplausibleSampleError, match='joint2'):
        g.check((0.1, 0.1 + 0.0151), MS, MS)
    assert g.rejected == 2 and g.last_position == (0.1, 0.1)   # untouched


def test_a_huge_finite_sample_is_rejected_and_changes_nothing():
    g = gate()
    with pytest.raises(ImplausibleSampleError, match='1.000e\\+200'):
        g.check((0.1, 1e200), MS, MS)
    assert g.last_position == (0.1, 0.1) and g.last_stamp_ns == 0
    g.check((0.1, 0.101), MS, MS)             # the arm's next sample passes
    with pytest.raises(ImplausibleSampleError):
        g.check((float('nan'), 0.1), MS, MS)  # NaN never passes


def test_the_bound_grows_with_the_time_since_the_last_accepted_sample():
    """Recovery: a rejected sample leaves the anchor where it was, so after a gap the
    arm's real new position is reachable again: 0.4 rad on joint 1 needs
    (0.4 - 0.005) / 20 = 19.75 ms, i.e. 20 ticks."""
    g = gate()
    with pytest.raises(ImplausibleSampleError):
        g.check((0.5, 0.1), 19 * MS, 19 * MS)
    g.check((0.5, 0.1), 20 * MS, 20 * MS)


def test_a_stamp_far_ahead_does_not_widen_the_bound_beyond_the_receive_time():
    """A rogue stamps 200 ms ahead: 200 ticks by the stamps, but received 1 ms after
    the last accepted sample, so 1 + BURST_TICKS = 6 ticks: 20 * 0.006 + 0.005 =
    0.125 rad on joint 1."""
    g = gate()
    assert BURST_TICKS == 5
    assert g.elapsed_ticks(200 * MS, MS) == 6
    g.check((0.1 + 0.124, 0.1), 200 * MS, MS)
    with pytest.raises(ImplausibleSampleError, match='in 6 ticks'):
        g.check((0.1 + 0.126, 0.1), 200 * MS, MS)
    assert g.elapsed_ticks(200 * MS, None) == 200       # stamps only (lockstep)
    assert g.elapsed_ticks(-5 * MS, MS) == 1            # never below one tick


def test_samples_taken_in_a_burst_keep_the_ticks_between_their_stamps():
    """A stalled process takes two samples 2 ticks apart by their stamps within the
    same millisecond: 2 ticks allowed (0.045 rad), not 1."""
    g = gate()
    g.check((0.1 + 0.044, 0.1), 2 * MS, 0)


def test_a_rejection_puts_the_stream_in_doubt_for_doubt_ticks_only():
    g = gate(doubt_ticks=10)
    with pytest.raises(ImplausibleSampleError):
        g.check((0.1, 1e200), MS, MS)
    assert g.in_doubt(MS) and g.in_doubt(10 * MS)
    assert not g.in_doubt(11 * MS) and g.latched is None


def test_sustained_rejections_latch_the_doubt():
    g = gate(doubt_ticks=10)
    for k in range(1, SUSTAINED + 1):
        assert g.latched is None
        with pytest.raises(ImplausibleSampleError):
            g.check((0.5, 0.5), 2 * k * MS, 2 * k * MS)
    assert g.latched is not None and 'until restart' in g.latched
    assert g.in_doubt(10_000 * MS)


def test_rejections_spread_wider_than_the_window_do_not_latch():
    g = gate()
    for k in range(SUSTAINED + 2):
        with pytest.raises(ImplausibleSampleError):
            t = k * (SUSTAINED_TICKS // 2 + 1) * MS
            g.check((50.0, 50.0), t, t)
    assert g.latched is None


def test_a_measured_velocity_beyond_the_limit_is_rejected_and_counted():
    g = gate()
    g.check_velocity((19.9, -9.9), MS, MS)
    with pytest.raises(ImplausibleSampleError, match='velocity'):
        g.check_velocity((0.0, 1e200), MS, MS)
    with pytest.raises(ImplausibleSampleError):
        g.check_velocity((float('nan'), 0.0), MS, MS)
    assert g.rejected == 2 and g.in_doubt(MS)


def predicting_gate() -> PlausibilityGate:
    """Velocity limits (20, 10) rad/s, noise 0.005 rad, acceleration limits (1500,
    5000) rad/s^2: one tick after two consecutive ones allows noise (1 + 1) + a/2 *
    1 * 2 ms^2 = 0.0115 rad on joint 1 and 0.015 rad on joint 2 off the line."""
    return PlausibilityGate((20.0, 10.0), 0.005, MS, '/joint_states',
                            acceleration_limit_radps2=(1500.0, 5000.0))


def test_a_sample_must_lie_near_the_line_through_the_last_two():
    g = predicting_gate()
    g.accept((0.1, 0.1), 0, 0)
    g.accept((0.11, 0.1), MS, MS)           # joint 1 moving at 10 rad/s: next 0.12
    g.check((0.12 + 0.0114, 0.1), 2 * MS, 2 * MS)
    with pytest.raises(ImplausibleSampleError, match='joint1 is 0.0116 rad off the line'):
        g.check((0.12 + 0.0116, 0.1), 2 * MS, 2 * MS)      # the jump (0.0216) passes
    with pytest.raises(ImplausibleSampleError, match='joint1 is 0.0116 rad off the line'):
        g.check((0.12 - 0.0116, 0.1), 2 * MS, 2 * MS)
    g.check((0.12, 0.1 + 0.0149), 2 * MS, 2 * MS)
    assert g.rejected == 2 and g.last_position == (0.11, 0.1)


def test_the_line_stretches_over_a_gap():
    # last two 2 ticks apart, the next 1 tick on: r = 1/2, predicted 0.1 + 0.01 / 2;
    # noise * 1.5 + 1500/2 * 1 * 3 ms^2 = 0.0075 + 0.00225 = 0.00975 rad on joint 1
    g = predicting_gate()
    g.accept((0.1, 0.1), 0, 0)
    g.accept((0.11, 0.1), 2 * MS, 2 * MS)
    g.check((0.115 + 0.0097, 0.1), 3 * MS, 3 * MS)
    with pytest.raises(ImplausibleSampleError, match='0.0098 rad off'):
        g.check((0.115 + 0.0098, 0.1), 3 * MS, 3 * MS)


def _offset_ramp(g: PlausibilityGate, ramp_radps: float = 1.0, ticks: int = 60):
    """The arm at rest at 0.1 rad sampled every tick; from tick 10 a rogue sends the
    arm's position plus ramp_radps * t every other tick, stamped half a tick later.
    Returns (tick the doubt latched, largest rogue offset accepted [rad])."""
    accepted_offset, q = 0.0, (0.1, 0.1)
    for k in range(ticks):
        samples = [(q, k * MS)]
        if k >= 10 and k % 2 == 0:
            offset = ramp_radps * (k - 10) * 1e-3
            samples.append(((0.1 + offset, 0.1 + offset), k * MS + MS // 2))
        for position, stamp in samples:
            try:
                g.check(position, stamp, stamp)
            except ImplausibleSampleError:
                pass
            else:
                g.accept(position, stamp, stamp)
                if position is not q:
                    accepted_offset = max(accepted_offset, position[0] - 0.1)
        if g.latched:
            return k, accepted_offset
    return None, accepted_offset


def test_an_offset_ramp_latches_the_doubt_sooner_with_the_line():
    # without the line, every rogue sample up to 0.025 rad passes the jump check, and
    # the doubt waits for them to part by more than that
    late, late_offset = _offset_ramp(PlausibilityGate((20.0, 10.0), 0.005, MS,
                                                      '/joint_states'))
    k, offset = _offset_ramp(predicting_gate())
    print(f'jump check alone: latched at tick {late}, rogue accepted up to '
          f'{late_offset:.4f} rad; with the line: tick {k}, {offset:.4f} rad')
    # measured: tick 30 and 0.014 rad alone, tick 21 and 0.010 rad with the line (the
    # noise allowance, 0.005 rad, is most of the 0.0115 rad a tick)
    assert k is not None and offset <= 0.010 + 1e-12
    assert late is not None and late > k and late_offset > offset


def test_a_sample_after_a_gap_waits_for_the_next_to_confirm_it():
    # 17 ticks after the last accepted one, a rogue's 0.5 rad is within the velocity
    # limit's reach of an arm at 0.07 rad (17 * 0.025 + 0.005 = 0.43): accepted, but
    # unconfirmed; the arm's next sample rejects it
    g = PlausibilityGate((25.0, 25.0), 0.005, MS, '/joint_states')
    g.accept((0.07, 0.07), 0, 0)
    assert g.unconfirmed                                   # the first one, too
    g.accept((0.07, 0.07), MS, MS)
    assert not g.unconfirmed
    g.check((0.5, 0.5), 18 * MS, 18 * MS)
    g.accept((0.5, 0.5), 18 * MS, 18 * MS)
    assert g.unconfirmed and g.stretched                   # 17 ticks on: withheld
    with pytest.raises(ImplausibleSampleError):
        g.check((0.07, 0.07), 19 * MS, 19 * MS)
    g.check((0.51, 0.5), 19 * MS, 19 * MS)                 # a consistent next one ...
    g.accept((0.51, 0.5), 19 * MS, 19 * MS)
    assert not g.unconfirmed                               # ... confirms
    g.accept((0.51, 0.5), (19 + BURST_TICKS) * MS, (19 + BURST_TICKS) * MS)
    assert not g.unconfirmed                               # BURST_TICKS on: still ours


def test_a_latch_from_outside_keeps_the_first_reason():
    g = gate()
    assert not g.in_doubt(0)
    g.latch('a sample after a gap while two writers publish it')
    g.latch('another reason')
    assert g.in_doubt(10**12) and g.latched == 'a sample after a gap while two writers publish it'


def test_an_arms_own_sample_after_a_gap_is_not_stretched():
    # 20 ticks on, 0.02 rad moved: within one tick's 0.025 + 0.005 rad
    g = PlausibilityGate((25.0, 25.0), 0.005, MS, '/joint_states')
    g.accept((0.07, 0.07), 0, 0)
    g.accept((0.07, 0.07), MS, MS)
    g.accept((0.09, 0.07), 21 * MS, 21 * MS)
    # near the last: nothing to confirm (every sample of a slower source is like this)
    assert not g.unconfirmed and not g.stretched
    g.accept((0.6, 0.07), 41 * MS, 41 * MS)      # only the gap's reach admits it
    assert g.unconfirmed and g.stretched

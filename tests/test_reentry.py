"""Tier 1: the law's re-entry after a watchdog stop (rehab_controller.reentry), against
hand-derived values, and offline in the closed loop: an arm held by the plant's stop
for 0.3 s while the reference moves on is taken back without a saturated command."""
from __future__ import annotations

import numpy as np
import pytest

from rehab_closed_loop.loop import ClosedLoop
from rehab_config.schema import load_config
from rehab_controller.controller import build_controller, control
from rehab_controller.reentry import ReEntry, blend_offset
from rehab_controller.reference import ReferenceSample
from rehab_controller.safety import build_safety
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import apply
from rehab_safety.stop import ControlledStop

DT_NS = 1_000_000
T = 0.5


def _gravity(q):
    return np.array([3.0, 1.0])


def _reentry(**kw) -> ReEntry:
    cfg = load_config()
    resume = cfg.safety.resume.model_copy(update={
        'blend_s': kw.get('blend_s', T), 'torque_ramp_s': kw.get('ramp_s', 0.05),
        'late_sample_ms': kw.get('late_ms', 10.0), 'late_handover_steps': 20})
    return ReEntry(resume, 20, DT_NS, _gravity, cfg.safety.stop, cfg.safety.torque_limit_nm)


def test_the_quintic_against_hand_derived_values():
    # e0 = 1 alone: H0(1/2) = 1 - 10/8 + 15/16 - 6/32 = 1/2, H0'(1/2) = -30/4 + 60/8
    # - 30/16 = -1.875 (per T), H0''(1/2) = -30 + 45 - 15 = 0
    from rehab_controller.reentry import _quintic
    c = _quintic(1.0, 0.0, 0.0, T)
    assert blend_offset(c, 0.5, T) == pytest.approx((0.5, -1.875 / T, 0.0), abs=1e-12)
    # e1 = 1 alone: T H1(1/2) = T (1/2 - 6/8 + 8/16 - 3/32) = 0.15625 T
    c = _quintic(0.0, 1.0, 0.0, T)
    assert blend_offset(c, 0.5, T)[0] == pytest.approx(0.15625 * T, abs=1e-12)
    # the start values, and nothing left at the end (from either side)
    c = _quintic(0.2, -0.07, 0.3, T)
    assert blend_offset(c, 0.0, T) == pytest.approx((0.2, -0.07, 0.3), abs=1e-12)
    assert blend_offset(c, 1.0 - 1e-9, T) == pytest.approx((0.0, 0.0, 0.0), abs=1e-7)
    assert blend_offset(c, 1.0, T) == (0.0, 0.0, 0.0)


def test_the_blended_reference_starts_at_rest_where_the_arm_is_and_ends_at_q_d():
    r = _reentry()
    ref = ReferenceSample(np.array([0.1, 0.2]), np.array([0.07, -0.03]),
                          np.array([0.01, 0.02]))
    r.pending = True
    start = r.reference(3.0, (0.05, 0.25), ref)
    np.testing.assert_allclose(start.position_rad, [0.05, 0.25], atol=1e-15)
    np.testing.assert_allclose(start.velocity_radps, [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(start.acceleration_radps2, [0.0, 0.0], atol=1e-15)
    half = r.reference(3.0 + T / 2, (0.0, 0.0), ref)     # same ref: the offset alone
    np.testing.assert_allclose(half.position_rad - ref.position_rad,
                               0.5 * np.array([-0.05, 0.05])
                               + 0.15625 * T * np.array([-0.07, 0.03])
                               + T * T * (0.25 - 3 / 8 + 3 / 16 - 1 / 32) / 2
                               * np.array([-0.01, -0.02]), atol=1e-12)
    assert r.reference(3.0 + T, (0.0, 0.0), ref) is ref and not r.active
    assert r.count == 1 and r.max_offset_rad == pytest.approx(0.05)


def test_the_torque_ramps_from_the_hold_to_the_law_and_the_hold_keeps_its_anchor():
    r = _reentry(ramp_s=0.05)
    law, rest = (40.0, -20.0), (0.0, 0.0)
    assert r.torque(1.0, (0.0, 0.0), rest, law) is law            # no re-entry yet
    r.pending = True
    r.reference(1.0, (0.0, 0.0), ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2)))
    # at rest the hold captures there: G(q) alone (w = 0), then halfway, then the law
    assert r.torque(1.0, (0.0, 0.0), rest, law) == pytest.approx((3.0, 1.0))
    assert r.torque(1.025, (0.0, 0.0), rest, law) == pytest.approx((21.5, -9.5))
    # re-entered again before the ramp completed: the hold is still anchored at 0,
    # so 0.1 rad away its spring (K_hold = 200, 80 N m/rad) pulls back
    r.pending = True
    r.reference(1.03, (0.1, 0.1), ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2)))
    assert r.torque(1.03, (0.1, 0.1), rest, law) == pytest.approx((3.0 - 20.0, 1.0 - 8.0))
    assert r.torque(1.08, (0.1, 0.1), rest, law) is law
    assert not r.hold.engaged                    # a completed ramp lets the anchor go


def test_when_the_arm_was_out_of_our_hands():
    r = _reentry()
    base = 10**12
    stamp = lambda k: base + k * DT_NS             # noqa: E731
    zero = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    # the first step (the start-up hold's end) and steady steps: the law
    assert [r.observe(stamp(k), 5_000 + stamp(k)) for k in range(5)] == ['law'] * 5
    # a gap of 10 ticks (half the plant's 20) is still ours, 11 is not
    assert r.observe(stamp(14), 5_000 + stamp(14)) == 'law'
    assert r.observe(stamp(25), 5_000 + stamp(25)) == 'reenter'
    r.reference(0.025, (0.0, 0.0), zero)
    assert r.observe(stamp(26), 5_000 + stamp(26)) == 'law'
    # a step 11 ticks late (a queue of old samples) holds; the first fresh one after
    # it re-enters, though its stamp follows on; 10 ticks late is still on time
    assert r.observe(stamp(27), 5_000 + stamp(27) + 10 * DT_NS) == 'law'
    assert r.observe(stamp(28), 5_000 + stamp(28) + 11 * DT_NS) == 'hold' and r.holding
    assert r.observe(stamp(29), 5_000 + stamp(29)) == 'reenter' and not r.holding
    r.reference(0.029, (0.0, 0.0), zero)
    assert r.hold_steps == 1 and r.count == 2
    # a measurement watchdog trip
    r.out_of_hands()
    assert r.observe(stamp(30), 5_000 + stamp(30)) == 'reenter'
    # a constant clock offset between hosts is no lateness
    other = _reentry()
    assert {other.observe(stamp(k), stamp(k) - 3 * 10**9) for k in range(50)} == {'law'}


def test_a_sample_later_than_the_gains_latency_margin_holds_and_a_long_run_hands_over():
    r = _reentry(late_ms=5.0)          # the deployment gains: stable to 5 ms, not 6
    stamp = lambda k: 10**12 + k * DT_NS             # noqa: E731
    assert r.observe(stamp(0), 5_000 + stamp(0)) == 'law'
    assert r.observe(stamp(1), 5_000 + stamp(1) + 5 * DT_NS) == 'law'       # 5 ms: on time
    assert r.observe(stamp(2), 5_000 + stamp(2) + 6 * DT_NS) == 'hold'      # 6 ms: held
    assert not r.handing_over
    for k in range(3, 22):             # 20 late steps in a row: the robot side's stop
        assert r.observe(stamp(k), 5_000 + stamp(k) + 8 * DT_NS) == 'hold'
    assert r.handing_over and r.report()['late_handovers'] == 1
    assert r.observe(stamp(22), 5_000 + stamp(22)) == 'reenter'              # on time again
    assert not r.handing_over and r.report()['late_steps_held'] == 20


def _law_at_rest_off_its_reference():
    """(monitor, controller, gravity, q, ref): the default config's safety monitor and
    law, the arm at rest at q, 0.3 and 0.5 rad off the reference it should follow."""
    cfg = load_config()
    q, ref = np.array([0.1, -0.2]), ReferenceSample(np.array([0.4, 0.3]), np.zeros(2),
                                                    np.zeros(2))
    return (build_safety(cfg.safety, cfg.robot, cfg.dt_s), build_controller(cfg),
            TwoLinkArm(cfg.robot).gravity, q, ref)


def test_a_late_step_holds_with_the_stop_and_never_runs_the_law():
    monitor, controller, gravity, q, ref = _law_at_rest_off_its_reference()
    monitor.measurement_received(0, 0)
    monitor.measurement_received(5 * DT_NS, DT_NS)   # 4 ticks later than the best: law
    law = control(controller, monitor, 0.001, ref, q, np.zeros(2), None, 0.001)
    assert law.law is not None and law.saturated        # 0.3 rad away: +-50 N m
    monitor.measurement_received(20 * DT_NS, 2 * DT_NS)  # 18 ticks late: hold
    held = control(controller, monitor, 0.002, ref, q, np.zeros(2), None, 0.001)
    # at rest: captured where it is, so the hold is the gravity torque alone
    assert held.law is None and held.fault == 'late step: holding'
    np.testing.assert_allclose(held.torque_nm, gravity(q), atol=1e-12)
    assert monitor.active_stop is None and monitor.events == []   # no safety event
    monitor.measurement_received(20 * DT_NS, 19 * DT_NS)  # fresh again: re-entry
    back = control(controller, monitor, 0.019, ref, q, np.zeros(2), None, 0.001)
    np.testing.assert_allclose(back.torque_nm, gravity(q), atol=1e-12)   # w = 0
    assert back.law is not None and back.law.errors.z1 == pytest.approx((0.0, 0.0))


def _hold_then_resume(use_reentry: bool, hold_ticks: int = 300):
    """Offline closed loop (output feedback, the paper's gains): 2 s of control, then
    the plant's own stop holds the arm for ``hold_ticks`` while the controller gets
    nothing (the observer still samples), then control resumes.  Returns the commands
    and the true velocities of the 300 ticks after the resume, and the true arm's
    tracking error at their end."""
    cfg = load_config()
    loop = ClosedLoop(cfg)
    for _ in range(2000):
        loop.tick()
    plant, stop = loop.plant, ControlledStop(cfg.safety.stop, cfg.safety.torque_limit_nm,
                                             TwoLinkArm(cfg.robot).gravity)
    stop.engage(plant.t_s)
    for _ in range(hold_ticks):
        m = plant.sample()
        loop.observer.update(m.position_rad)
        apply(plant, loop.delay, stop.torque(plant.t_s, plant.position_rad,
                                             plant.velocity_radps))
    if use_reentry:      # what the node's step does with the sample's stamp
        dt_ns = int(round(cfg.dt_s * 1e9))
        loop.safety.measurement_received(0, 1999 * dt_ns)
        loop.safety.measurement_received(0, plant.tick * dt_ns)   # 300 ticks on: a gap
        assert loop.safety.reentry.pending
    torques, speeds = [], []
    for _ in range(300):
        rec = loop.tick()
        torques.append(rec.result.torque_nm)
        speeds.append(plant.velocity_radps)
    q, qd = plant.position_rad, loop.reference.sample(plant.t_s).position_rad
    return np.array(torques), np.array(speeds), float(np.max(np.abs(q - qd))), loop


def test_without_the_reentry_the_resumed_law_saturates():
    torques, _, _, _ = _hold_then_resume(use_reentry=False)
    assert np.max(np.abs(torques[0])) == pytest.approx(50.0)     # the defect, offline


def test_the_reentry_takes_the_held_arm_back_gently_and_tracks_again():
    cfg = load_config()
    torques, speeds, error, loop = _hold_then_resume(use_reentry=True)
    gravity = TwoLinkArm(cfg.robot).gravity(loop.plant.position_rad)
    # the first command is the gravity torque the plant held with (w = 0) ...
    np.testing.assert_allclose(torques[0], gravity, atol=0.5)
    # ... and no command of the re-entry saturates; the arm moves slowly
    print(f'max |tau| {np.max(np.abs(torques), axis=0)}, max |v| '
          f'{np.max(np.abs(speeds), axis=0)}, error after 0.3 s {error:.2e} rad')
    assert np.max(np.abs(torques)) < 0.5 * float(np.min(cfg.safety.torque_limit_nm))
    assert np.max(np.abs(speeds)) < 1.0
    # after the blend the law tracks q_d as before the hold
    for _ in range(500):
        loop.tick()
    q = loop.plant.position_rad
    qd = loop.reference.sample(loop.plant.t_s).position_rad
    assert np.max(np.abs(q - qd)) < 2e-3


def test_after_an_estop_reset_the_law_re_enters_from_where_the_stop_held_the_arm():
    monitor, controller, gravity, q, ref = _law_at_rest_off_its_reference()
    monitor.engage_estop()
    stopped = control(controller, monitor, 1.0, ref, q, np.zeros(2), None, 0.001)
    assert stopped.fault == 'emergency stop'
    monitor.reset_estop()
    back = control(controller, monitor, 2.0, ref, q, np.zeros(2), None, 0.001)
    np.testing.assert_allclose(back.torque_nm, gravity(q), atol=1e-12)   # not +-50 N m
    assert back.law.errors.z1 == pytest.approx((0.0, 0.0)) and monitor.reentry.count == 1

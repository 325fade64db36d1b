"""The offline closed loop for B independent runs at once, numpy over a leading batch axis.

Run b of a batch is exactly the run ``ClosedLoop(cfgs[b])`` would make, to the last bit:
every step below performs, per run, the same IEEE operations in the same order as
the scalar tick in :mod:`rehab_closed_loop.loop` (which the graph nodes run).  Where
the scalar code calls BLAS (the RBF basis, W^T S, the norms, the 2x2 products of the
model-based law) the batch uses stacked ``np.matmul``, which calls the same BLAS
kernel once per run; a single ``(B, 8) @ (8, 256)`` GEMM would sum in another order
and differ in the last bit.  ``tests/test_batch.py`` checks the equality.

What may differ between the runs of one batch: the noise seeds and noise levels, the
gain set, the latency, the scenario (reference and mass change), the NN's Gamma and
sigma, and the joint limits.  What must be the same (BatchConfigError otherwise): the law
(mode), the network's centres and scaling, the observer, the robot, the torque limit,
the rate, the duration and the integrator.

The state-independent inputs (user force, position noise, reference) are computed for
all ticks before the loop: the noise generators are drawn in one call per run, which
gives the same numbers as the scalar code's one draw per tick.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from rehab_analysis.summary import Trajectory, compute_summary
from rehab_closed_loop.loop import no_gc
from rehab_config.schema import StackConfig
from rehab_controller.laws import make_law
from rehab_plant.dynamics import TwoLinkArm
from rehab_safety.stop import ControlledStop

__all__ = ['BatchLoop', 'run_batch', 'BatchConfigError', 'seed_configs']


class BatchConfigError(ValueError):
    """The configs of one batch differ in something the batch cannot vary per run."""


def _same(cfgs: Sequence[StackConfig], what: str, get, key=None) -> None:
    """``key(get(cfg))`` equal for every config (``key`` None: the value itself); the
    same object (seed_configs shares every section but the plant) needs no key."""
    first_object = get(cfgs[0])
    first = first_object if key is None else key(first_object)
    for i, cfg in enumerate(cfgs[1:], 1):
        other_object = get(cfg)
        if other_object is first_object:
            continue
        other = other_object if key is None else key(other_object)
        equal = (np.array_equal(first, other) if isinstance(first, np.ndarray)
                 else first == other)
        if not equal:
            raise BatchConfigError(f'batch: {what} must be the same for every run; run 0 has '
                                   f'{first!r}, run {i} has {other!r}')


def _arm_arrays(arms: Sequence[TwoLinkArm]) -> dict[str, np.ndarray]:
    """The dynamics constants of one TwoLinkArm per run, as (B,) arrays, with the two
    products of constants the expressions start with (2.0 * a2 and -l2) folded."""
    out = {name: np.array([getattr(a, name) for a in arms])
           for name in ('_a1', '_a2', '_a3', '_g1', '_g2', 'l1', 'l2')}
    out['2a2'] = 2.0 * out['_a2']
    out['-l2'] = -out['l2']
    return out


def _with_contact(tau, q, v, lower, upper, k, b):
    """rehab_plant.end_stops.contact_torque added to tau on (B,) arrays, only where
    a joint is in contact (elsewhere tau is returned unchanged, as in ArmWithEndStops)."""
    above, below = q > upper, q < lower
    if not (above.any() or below.any()):
        return tau
    c = np.where(above, np.minimum(0.0, -k * (q - upper) - b * v),
                 np.where(below, np.maximum(0.0, -k * (q - lower) - b * v), 0.0))
    return np.where(c != 0.0, tau + c, tau)


def _end_stop_arrays(cfgs) -> dict[str, np.ndarray]:
    """plant.end_stops per run as (B,) arrays; a run without them never touches."""
    out = {}
    for j in range(2):
        rows = [(c.plant.end_stops.lower_rad[j], c.plant.end_stops.upper_rad[j],
                 c.plant.end_stops.stiffness_nm_per_rad[j],
                 c.plant.end_stops.damping_nms_per_rad[j]) if c.plant.end_stops.enabled
                else (-1e300, 1e300, 0.0, 0.0) for c in cfgs]
        for i, name in enumerate(('lo', 'hi', 'k', 'b')):
            out[f'es_{name}{j + 1}'] = np.array([r[i] for r in rows], dtype=float)
    out['es_lo'] = np.stack((out['es_lo1'], out['es_lo2']))      # (2, B)
    out['es_hi'] = np.stack((out['es_hi1'], out['es_hi2']))
    return out


def _acceleration(p: dict, q, v, tau1, tau2, f1, f2):
    """TwoLinkArm.acceleration on (2, B) arrays q, v (rows: joints): the same expression
    trees per element, returned as one (2, B) array.  The trigonometry of q1, q2 and
    q1 + q2 is one np.sin and one np.cos call on a (3, B) array (elementwise, so the
    same values as six calls): at B = 100 numpy's per-call cost, not the arithmetic,
    is what the plant costs."""
    q1, q2 = q
    dq1, dq2 = v
    # end stops (ArmWithEndStops.acceleration): one test for both joints and bounds,
    # the contact torques only when some joint is beyond a stop
    if 'es_hi' in p and ((q > p['es_hi']).any() or (q < p['es_lo']).any()):
        tau1 = _with_contact(tau1, q1, dq1, p['es_lo1'], p['es_hi1'], p['es_k1'], p['es_b1'])
        tau2 = _with_contact(tau2, q2, dq2, p['es_lo2'], p['es_hi2'], p['es_k2'], p['es_b2'])
    a1, a2, a3, g1c, g2c, l1, l2 = (p['_a1'], p['_a2'], p['_a3'], p['_g1'], p['_g2'],
                                    p['l1'], p['l2'])
    angles = np.empty((3, q1.shape[0]))
    angles[:2] = q
    np.add(q1, q2, out=angles[2])
    s1, s2, s12 = np.sin(angles)
    c1, c2, c12 = np.cos(angles)
    m11 = a1 + p['2a2'] * c2                # 2.0 * a2 * c2, (2.0 * a2) folded
    m12 = a3 + a2 * c2
    m22 = a3
    h = a2 * s2
    cq1 = -h * dq2 * dq1 - h * (dq1 + dq2) * dq2
    cq2 = h * dq1 * dq1
    g1 = g1c * c1 + g2c * c12
    g2 = g2c * c12
    j11 = -(l1 * s1 + l2 * s12)
    j12 = p['-l2'] * s12                     # -l2 * s12, (-l2) folded
    j21 = l1 * c1 + l2 * c12
    j22 = l2 * c12
    jtf1 = j11 * f1 + j21 * f2
    jtf2 = j12 * f1 + j22 * f2
    r1 = tau1 - jtf1 - cq1 - g1
    r2 = tau2 - jtf2 - cq2 - g2
    det = m11 * m22 - m12 * m12
    out = np.empty((2, q1.shape[0]))
    np.subtract(m22 * r1, m12 * r2, out=out[0])
    np.subtract(m11 * r2, m12 * r1, out=out[1])
    out /= det
    return out


def _rk4(p: dict, state, dt_s, tau1, tau2, f1, f2):
    """TwoLinkArm.rk4_step on (2, B) arrays (q, v) (dt_s may be a (B,) array); both
    joints of each stage in one numpy call, the same operations per element."""
    q, v = state
    a = _acceleration(p, q, v, tau1, tau2, f1, f2)
    h2 = 0.5 * dt_s
    k2q = v + h2 * a
    b = _acceleration(p, q + h2 * v, k2q, tau1, tau2, f1, f2)
    k3q = v + h2 * b
    c = _acceleration(p, q + h2 * k2q, k3q, tau1, tau2, f1, f2)
    k4q = v + dt_s * c
    d = _acceleration(p, q + dt_s * k3q, k4q, tau1, tau2, f1, f2)
    s = dt_s / 6.0
    return (q + s * (v + 2.0 * k2q + 2.0 * k3q + k4q),
            v + s * (a + 2.0 * b + 2.0 * c + d))


def _reference_arrays(sc, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference.sample at every t, as (N, 2) arrays q_d, q_d', q_d'' (the same
    expressions per element)."""
    n = len(t)
    ref_q, ref_v, ref_a = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    if sc.reference == 'step':
        ref_q[:] = np.asarray(sc.offset_rad, dtype=float)
        ref_v[:] = 0.0
        ref_a[:] = 0.0
        return ref_q, ref_v, ref_a
    w = sc.frequency_radps
    for j in range(2):
        a, ph, o = float(sc.amplitude_rad[j]), float(sc.phase_rad[j]), float(sc.offset_rad[j])
        arg = w * t + ph
        sj, cj = np.sin(arg), np.cos(arg)
        ref_q[:, j] = o + a * sj
        ref_v[:, j] = a * w * cj
        ref_a[:, j] = -a * w * w * sj
    return ref_q, ref_v, ref_a


# what compute_summary reads of a trajectory, every tick (of the law's logs only the
# last row of weight_norm)
_SUMMARY_LOGS = ('position_rad', 'velocity_radps', 'velocity_estimate_radps', 'torque_nm')


def _select(mask, a, b):
    return tuple(np.where(mask, x, y) for x, y in zip(a, b, strict=True))


class BatchLoop:
    """B closed loops advanced together; ``run()`` gives one (Trajectory, summary) each."""

    def __init__(self, cfgs: Sequence[StackConfig]):
        cfgs = list(cfgs)
        if not cfgs:
            raise BatchConfigError('batch: expected at least one config')
        for what, get, *key in (('run.mode', lambda c: c.run.mode),
                          ('loop.rate_hz', lambda c: c.rate_hz),
                          ('the number of ticks', lambda c: c.ticks),
                          ('the network', lambda c: c.controller.nn.structure),
                          ('observer', lambda c: c.observer, repr),
                          ('robot', lambda c: c.robot, repr),
                          ('safety.torque_limit_nm', lambda c: c.safety.torque_limit_nm, repr),
                          ('controller.robust', lambda c: c.controller.robust, repr),
                          ('plant initial state / substeps',
                           lambda c: (repr(c.plant.initial_position_rad),
                                      repr(c.plant.initial_velocity_radps),
                                      c.plant.integrator_substeps)),
                          ('model_based_knows_mass_change',
                           lambda c: c.controller.model_based_knows_mass_change)):
            _same(cfgs, what, get, *key)
        self.cfgs = cfgs
        cfg = cfgs[0]
        self.size = len(cfgs)
        self.mode = cfg.run.mode
        self.dt_s = cfg.dt_s
        self.ticks = cfg.ticks
        self.uses_observer = self.mode == 'output_feedback'
        self.uses_force = self.mode == 'model_based'
        self.substeps = cfg.plant.integrator_substeps
        self._prepare_inputs()
        self._prepare_plant()
        self._prepare_observer()
        self._prepare_law()

    # ------------------------------------------------------------------ set-up
    def _prepare_inputs(self) -> None:
        """Force, position noise and reference of every tick, (N, B) per component."""
        n, dt = self.ticks, self.dt_s
        t = np.arange(n) * dt                                # t_k = k dt (tick_time_s)
        rows = np.empty((self.size, 2, n))     # force per (run, joint), contiguous rows
        noise = np.zeros((n, self.size, 2))
        self.has_position_noise = np.zeros(self.size, dtype=bool)
        # One (N, 2) reference per distinct scenario; when every run follows the same one,
        # the (N, B, 2) arrays are read-only broadcast views of it (seed studies: 1/B of
        # the memory and of the sin/cos)
        refs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        keys = [repr(cfg.scenario) for cfg in self.cfgs]
        for cfg, key in zip(self.cfgs, keys, strict=True):
            if key not in refs:
                refs[key] = _reference_arrays(cfg.scenario, t)
        if len(refs) == 1:
            ref_q, ref_v, ref_a = (np.broadcast_to(r[:, None, :], (n, self.size, 2))
                                   for r in refs[keys[0]])
        else:
            ref_q, ref_v, ref_a = (np.stack([refs[key][i] for key in keys], axis=1)
                                   for i in range(3))
        trig: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        for b, cfg in enumerate(self.cfgs):
            p = cfg.plant
            force_rng, position_rng = (np.random.default_rng(s)
                                       for s in np.random.SeedSequence(p.seed).spawn(2))
            uf = p.user_force
            d = (force_rng.normal(0.0, uf.noise_std_n, size=n) if uf.noise_std_n > 0.0
                 else np.zeros(n))
            w = float(uf.frequency_radps)
            if w not in trig:                    # sin/cos of w t once per frequency
                wt = w * t
                trig[w] = (np.sin(wt), np.cos(wt))
            s, c = trig[w]
            for j in range(2):
                rows[b, j] = (float(uf.bias_n[j]) + float(uf.sin_amplitude_n[j]) * s
                              + float(uf.cos_amplitude_n[j]) * c + d)
            if p.position_noise_std_rad > 0.0:
                self.has_position_noise[b] = True
                noise[:, b, :] = position_rng.normal(0.0, p.position_noise_std_rad,
                                                     size=(n, 2))
        self.t_s = t
        # (N, 2, B): the plant's f1, f2 rows of tick k; force_n is its (N, B, 2) view
        self.force_t = np.ascontiguousarray(rows.transpose(2, 1, 0))
        self.position_noise_rad = noise
        self.reference = (ref_q, ref_v, ref_a)

    def _prepare_plant(self) -> None:
        nominal = [TwoLinkArm(c.robot) for c in self.cfgs]
        changed = [TwoLinkArm(c.robot.with_masses(c.scenario.mass_change_link_mass_kg))
                   if c.scenario.has_mass_change else arm
                   for c, arm in zip(self.cfgs, nominal, strict=True)]
        stops = _end_stop_arrays(self.cfgs)
        self._arm_nominal = {**_arm_arrays(nominal), **stops}
        self._arm_changed = {**_arm_arrays(changed), **stops}
        self.change_time_s = np.array([c.scenario.mass_change_time_s
                                       if c.scenario.has_mass_change else math.inf
                                       for c in self.cfgs])
        self._first_change_s = float(np.min(self.change_time_s)) - 1e-12
        self._arm_cache: dict[bytes, dict] = {}
        # Latency, as ActuationDelay: tick k sees tau_{k-m-1} for r s, then tau_{k-m}.
        whole, rest = [], []
        for c in self.cfgs:
            latency_s = c.run.latency_ms * 1e-3
            m = int(math.floor(latency_s / self.dt_s + 1e-9))
            r = latency_s - m * self.dt_s
            whole.append(m)
            rest.append(r if r > 1e-12 else 0.0)
        self.whole_ticks = np.array(whole)
        self.remainder_s = np.array(rest)
        self.has_remainder = self.remainder_s > 0.0
        self._first_h = self.remainder_s / self.substeps
        self._second_h = (self.dt_s - self.remainder_s) / self.substeps

    def _prepare_observer(self) -> None:
        if not self.uses_observer:
            return
        from rehab_observer.high_gain import HighGainObserver
        ob = HighGainObserver.from_config(self.cfgs[0])
        self._obs_phi = ob._phi_f
        self._obs_g1 = ob._gamma1_f
        self._obs_g2 = ob._gamma2_f
        self._obs_newest = ob._hold_newest
        # HighGainObserver.update's per-joint floats as (2,) rows over the joints, so one
        # numpy call serves both joints with the same operations per element
        phi, g1, g2 = self._obs_phi, self._obs_g1, self._obs_g2
        self._obs_coefficients = tuple(np.array([get(j) for j in range(2)]) for get in (
            lambda j: phi[j][0][0], lambda j: phi[j][0][1], lambda j: phi[j][1][0],
            lambda j: phi[j][1][1], lambda j: g1[j][0], lambda j: g1[j][1],
            lambda j: g2[j][0], lambda j: g2[j][1]))
        self.epsilon = ob.epsilon
        p11, p12, p21, p22, g11, g12, g21, g22 = self._obs_coefficients
        # (2, 1, 2) factors of the stacked update: [row pi_1, row pi_2] x (run) x (joint)
        self._obs_stacked = tuple(np.stack((a, b))[:, None, :] for a, b in (
            (p11, p21), (p12, p22), (g11, g12), (g21, g22)))

    def _prepare_law(self) -> None:
        cfg = self.cfgs[0]
        self.k1 = np.array([c.gain_set.k1 for c in self.cfgs])       # (B, 2)
        self.k2 = np.array([c.gain_set.k2 for c in self.cfgs])
        self.limit = np.asarray(cfg.safety.torque_limit_nm, dtype=float)
        self._minus_limit = -self.limit
        self.q_limit = np.array([c.safety.position_limit_rad for c in self.cfgs])   # (B, 2)
        self.v_limit = np.array([c.safety.velocity_limit_radps for c in self.cfgs])
        # a stopped run gets the configured stop, as ClosedLoop's (one object per run)
        self._stops = [ControlledStop(c.safety.stop, c.safety.torque_limit_nm,
                                      TwoLinkArm(c.robot).gravity) for c in self.cfgs]
        if self.mode == 'model_based':
            self._mb_knows = cfg.controller.model_based_knows_mass_change
            return
        law = make_law(self.mode, cfg.gain_set, cfg.controller, cfg.robot, cfg.scenario)
        self.network = law.network
        self.use_robust_term = law.use_robust_term
        self.robust = cfg.controller.robust
        gamma = np.array([c.controller.nn.gamma for c in self.cfgs])  # (B, 2)
        sigma = np.array([c.controller.nn.sigma for c in self.cfgs])
        dt = self.dt_s
        self._rate = dt * gamma
        self._decay = 1.0 - dt * gamma * sigma
        # (B, 2, l): W *= decay as a contiguous product (a (B, 2, 1) broadcast over l was
        # 2-4x slower per element, measured at B = 100); the same factors per element
        self._decay_full = np.repeat(self._decay[:, :, None], law.network.size, axis=2)
        if np.all(self._decay == self._decay.flat[0]):   # one factor (a seed batch): a
            self._decay_full = float(self._decay.flat[0])  # scalar product, the same values
        self.l1, self.l2 = law.l1, law.l2
        self.weight_bound = np.array([float(c.controller.nn.weight_bound) for c in self.cfgs])
        self.weight_bound = self.weight_bound[:, None]                  # (B, 1)
        self._step_buffer = None

    # ------------------------------------------------------------------ run
    def run(self, progress=None, progress_every: int = 1000, keep_trajectories: bool = True
            ) -> tuple[list[Trajectory] | None, list[dict]]:
        """Advance every run cfg.ticks ticks; return their trajectories and summaries.

        ``progress(k, ticks, log, row)`` is called every ``progress_every`` ticks.
        Without ``keep_trajectories`` the trajectories are None and only what the
        summaries read is logged (not W^T S and z2, and ||W_i|| of the last tick only):
        3 of the 7 per-tick logs, ~0.19 GB at 100 runs x 40 s, are never written.

        ``wall_time_s`` of each summary is the batch's wall time (the runs share it).
        """
        n, bsz = self.ticks, self.size
        # every row of every column is written each tick (NaN where a run is faulted), so
        # np.empty: a NaN fill first would touch ~0.45 GB twice at 100 runs x 40 s
        law_rows = n if keep_trajectories else 1     # 1: row 0 holds the newest tick
        log = {name: np.empty((n if name in _SUMMARY_LOGS else law_rows, bsz, 2))
               for name in ('position_rad', 'velocity_radps', 'velocity_estimate_radps',
                            'torque_nm', 'weight_norm', 'nn_torque_nm', 'z2_radps')}
        if not self.uses_observer:
            log['velocity_estimate_radps'].fill(np.nan)
        saturated_log = np.zeros((n, bsz), dtype=bool)
        pad = int(self.whole_ticks.max()) + 2
        # tau_k^T in row k % pad of a ring: a lookback of at most whole_ticks + 1 < pad
        # rows, and rows not yet written hold the zeros that act before the first command
        history = np.zeros((pad, 2, bsz))
        force_t = self.force_t
        cfg0 = self.cfgs[0]
        q0, dq0 = cfg0.plant.initial_position_rad, cfg0.plant.initial_velocity_radps
        state = (np.array([[float(q0[0])], [float(q0[1])]]).repeat(bsz, axis=1),
                 np.array([[float(dq0[0])], [float(dq0[1])]]).repeat(bsz, axis=1))
        stopped = np.zeros(bsz, dtype=bool)
        self.stop_reason: list[str | None] = [None] * bsz
        self.saturated_ticks = np.zeros(bsz, dtype=int)
        self.faulted_ticks = np.zeros(bsz, dtype=int)
        self.stopped_ticks = np.zeros(bsz, dtype=int)
        start = time.perf_counter()
        with no_gc():
            self._loop(log, saturated_log, history, force_t, state, stopped, pad, progress,
                       progress_every, law_rows)
        self.wall_time_s = time.perf_counter() - start
        trajs, summaries = self._results(log, saturated_log)
        return (trajs if keep_trajectories else None), summaries

    def _loop(self, log, saturated_log, history, force_t, state, stopped, pad, progress,
              progress_every, law_rows) -> None:
        """The tick loop of run() (its set-up and results around it); the law's logs
        have ``law_rows`` rows (tick k goes to row k % law_rows)."""
        n, bsz, dt = self.ticks, self.size, self.dt_s
        rows = np.arange(bsz)
        if self.uses_observer:
            pi = np.zeros((2, bsz, 2))          # pi[0] = pi_1, pi[1] = pi_2 per (run, joint)
            previous = None
        weights = None if self.mode == 'model_based' else np.zeros((bsz, 2, self.network.size))
        ref_q, ref_v, ref_a = self.reference
        any_noise = bool(self.has_position_noise.any())
        ones = np.ones(bsz, dtype=bool)
        uniform_delay = bool(np.all(self.whole_ticks == self.whole_ticks[0]))
        whole0 = int(self.whole_ticks[0])
        any_remainder = bool(self.has_remainder.any())
        all_remainder = bool(self.has_remainder.all())
        for k in range(n):
            t_s = k * dt
            # 1. sample
            true_q = state[0].T                      # (B, 2) views of the (2, B) state
            true_v = state[1].T
            if any_noise:
                position = np.where(self.has_position_noise[:, None],
                                    true_q + self.position_noise_rad[k], true_q)
            else:
                position = true_q.copy()
            force = force_t[k].T                         # (B, 2) view
            # 2. observe
            if self.uses_observer:
                if previous is not None:
                    held = position if self._obs_newest else previous
                    du = position - previous
                    # both rows of pi in each call: pi_1 = p11 pi_1 + p12 pi_2 + g11 u +
                    # g21 du and pi_2 = p21 pi_1 + p22 pi_2 + g12 u + g22 du, in that order
                    phi_a, phi_b, gamma1, gamma2 = self._obs_stacked
                    pi = phi_a * pi[0] + phi_b * pi[1] + gamma1 * held + gamma2 * du
                previous = position
                velocity = pi[1] / self.epsilon
                log['velocity_estimate_radps'][k] = velocity
            else:
                velocity = true_v
            # 3. control: safety first (latched), then the law
            over = (np.abs(position) > self.q_limit) | (np.abs(velocity) > self.v_limit)
            if over.any():
                newly = ~stopped & over.any(axis=1)
                if newly.any():
                    self._latch_stops(np.flatnonzero(newly), position, velocity)
                    stopped |= newly
            finite_in = ones
            if not (np.isfinite(position).all() and np.isfinite(velocity).all()
                    and (not self.uses_force or np.isfinite(force).all())):
                finite_in = np.isfinite(position).all(axis=1) & np.isfinite(velocity).all(axis=1)
                if self.uses_force:
                    finite_in &= np.isfinite(force).all(axis=1)
            if stopped.any() or finite_in is not ones:
                active = ~stopped & finite_in
                self.stopped_ticks += stopped
                self.faulted_ticks += ~stopped & ~finite_in
            else:
                active = ones
            qd, vd, ad = ref_q[k], ref_v[k], ref_a[k]
            raw, z2, nn_torque, norms = self._law(t_s, position, velocity, qd, vd, ad, force,
                                                  weights, active)
            clipped = np.minimum(np.maximum(raw, self._minus_limit), self.limit)
            if active is ones and np.isfinite(raw).all():
                ok = ones
                sat = (clipped != raw).any(axis=1)
                torque = clipped
            else:
                finite_out = np.isfinite(raw).all(axis=1)
                ok = active & finite_out
                self.faulted_ticks += active & ~finite_out
                sat = ok & (clipped != raw).any(axis=1)
                torque = np.where(ok[:, None], clipped, 0.0)
                for b in np.flatnonzero(stopped):
                    stop = self._stops[b]
                    stop.engage(t_s)
                    torque[b] = stop.torque(t_s, position[b], velocity[b])
            self.saturated_ticks += sat
            # 4. apply (delayed), RK4 per piece
            history[k % pad] = torque.T
            if uniform_delay:
                newest = history[(k - whole0) % pad]
            else:
                newest = history[(k - self.whole_ticks) % pad, :, rows].T
            arm = self._arm_at(t_s)
            f1, f2 = force_t[k]
            if any_remainder:
                prev = (history[(k - 1 - whole0) % pad] if uniform_delay
                        else history[(k - 1 - self.whole_ticks) % pad, :, rows].T)
                moved = state
                for _ in range(self.substeps):
                    moved = _rk4(arm, moved, self._first_h, prev[0], prev[1], f1, f2)
                state = moved if all_remainder else _select(self.has_remainder, moved, state)
            for _ in range(self.substeps):
                state = _rk4(arm, state, self._second_h, newest[0], newest[1], f1, f2)
            # record
            log['position_rad'][k] = true_q
            log['velocity_radps'][k] = true_v
            log['torque_nm'][k] = torque
            saturated_log[k] = sat
            all_ok = bool(ok.all())
            if norms is None:
                norms = nn_torque = np.zeros((bsz, 2))
            row = k % law_rows
            if all_ok:
                log['weight_norm'][row] = norms
                log['nn_torque_nm'][row] = nn_torque
                log['z2_radps'][row] = z2
            else:
                log['weight_norm'][row] = np.where(ok[:, None], norms, np.nan)
                log['nn_torque_nm'][row] = np.where(ok[:, None], nn_torque, np.nan)
                log['z2_radps'][row] = np.where(ok[:, None], z2, np.nan)
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, n, log, k)

    @property
    def force_n(self) -> np.ndarray:
        """The user force of every tick and run, (N, B, 2) [N] (a view of force_t)."""
        return self.force_t.transpose(0, 2, 1)

    def _arm_mixed(self, t_s: float) -> dict:
        """The plant constants in force at t_s: per run nominal or changed (cached)."""
        changed = t_s >= self.change_time_s - 1e-12
        key = changed.tobytes()
        cached = self._arm_cache.get(key)
        if cached is None:
            cached = self._arm_cache[key] = {
                k: np.where(changed, self._arm_changed[k], v)
                for k, v in self._arm_nominal.items()}
        return cached

    def _arm_at(self, t_s: float) -> dict:
        if t_s < self._first_change_s:
            return self._arm_nominal
        return self._arm_mixed(t_s)

    def _latch_stops(self, runs, position, velocity) -> None:
        for b in runs:
            for j in range(2):
                q, v = float(position[b, j]), float(velocity[b, j])
                q_limit, v_limit = float(self.q_limit[b, j]), float(self.v_limit[b, j])
                if abs(q) > q_limit:
                    self.stop_reason[b] = (f'joint{j + 1} position {q:.3f} rad beyond '
                                           f'+-{q_limit} rad')
                    break
                if abs(v) > v_limit:
                    self.stop_reason[b] = (f'joint{j + 1} velocity {v:.3f} rad/s beyond '
                                           f'+-{v_limit} rad/s')
                    break

    # ------------------------------------------------------------------ laws
    def _law(self, t_s, q, v, qd, vd, ad, force, weights, adapt):
        """One law step for every run: (raw torque, z2, W^T S, ||W_i||), each (B, 2)."""
        z1 = q - qd
        alpha1 = -self.k1 * z1 + vd
        z2 = v - alpha1
        alpha1_dot = -self.k1 * (v - vd) + ad
        if self.mode == 'model_based':
            return self._model_based(t_s, q, v, z1, z2, alpha1, alpha1_dot, force), z2, \
                None, None
        z = np.concatenate((q, v, alpha1, alpha1_dot), axis=1)       # (B, 8)
        s = self.network.basis_batch(z)                              # (B, l)
        nn_torque = np.matmul(weights, s[:, :, None])[:, :, 0]      # (B, 2) per-run gemv
        if self.use_robust_term:
            robust = -self._robust(q, z2)
        else:
            robust = 0.0          # the single law adds r_i = 0.0 (x + 0.0: -0.0 becomes 0.0)
        torque = -z1 - self.k2 * z2 + robust + nn_torque
        if adapt.all() and np.isfinite(torque).all():
            weights *= self._decay_full
            step = self._step_buffer
            if step is None or step.shape != weights.shape:
                step = self._step_buffer = np.empty_like(weights)
            rate_z2 = self._rate * z2                                   # (B, 2)
            # step[b, i, :] = rate_z2[b, i] * s[b, :]: one product per element, as the
            # single law's (2, 1) * (l,); einsum without a summed index is that product
            # (~2x faster here than two (B, l) * (B, 1) broadcasts, measured)
            np.einsum('bi,bl->bil', rate_z2, s, out=step)
            weights -= step
        elif (update := adapt & np.isfinite(torque).all(axis=1)).any():
            new = weights * self._decay[:, :, None]
            new -= s[:, None, :] * (self._rate * z2)[:, :, None]
            weights[update] = new[update]
        norms = self._norms(weights)
        over = norms > self.weight_bound
        if over.any():                      # projection, as _AdaptiveNNLaw._project
            factor = np.where(over, self.weight_bound / np.where(over, norms, 1.0), 1.0)
            weights[over] *= factor[over][:, None]
            norms = self._norms(weights)
        return torque, z2, nn_torque, norms

    @staticmethod
    def _norms(weights: np.ndarray) -> np.ndarray:
        """||W_i|| per run, (B, 2): per-row ddot as math.sqrt(w @ w) in the single law."""
        return np.sqrt(np.matmul(weights[:, :, None, :], weights[:, :, :, None])[:, :, 0, 0])

    def _robust(self, q, z2):
        """robust_term() per run: J built as _AdaptiveNNLaw._jacobian, (B, 2)."""
        p = self.robust
        if p.term == 'none':
            return np.zeros_like(z2)
        s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
        q12 = q[:, 0] + q[:, 1]
        s12, c12 = np.sin(q12), np.cos(q12)
        jac = np.empty((len(q), 2, 2))
        jac[:, 0, 0] = -(self.l1 * s1 + self.l2 * s12)
        jac[:, 0, 1] = -self.l2 * s12
        jac[:, 1, 0] = self.l1 * c1 + self.l2 * c12
        jac[:, 1, 1] = self.l2 * c12
        jt = jac.transpose(0, 2, 1)
        if p.term == 'bounded':
            jt = np.abs(jt)
        gain = np.matmul(jt, np.asarray(p.force_bound_n, dtype=float))
        if p.sign == 'boundary_layer':
            switch = np.clip(z2 / p.boundary_layer_width, -1.0, 1.0)
        else:
            switch = np.sign(z2)
        return switch * gain

    def _model_based(self, t_s, q, v, z1, z2, alpha1, alpha1_dot, force):
        """ModelBasedLaw.update per run, the model's 2x2 products as per-run BLAS calls."""
        p = self._arm_nominal
        if self._mb_knows:
            p = self._arm_at(t_s)
        a1, a2, a3, g1c, g2c, l1, l2 = (p['_a1'], p['_a2'], p['_a3'], p['_g1'], p['_g2'],
                                        p['l1'], p['l2'])
        bsz = len(q)
        q0, q1 = q[:, 0], q[:, 1]
        s1, c1 = np.sin(q0), np.cos(q0)
        s12, c12 = np.sin(q0 + q1), np.cos(q0 + q1)
        jac = np.empty((bsz, 2, 2))
        jac[:, 0, 0] = -(l1 * s1 + l2 * s12)
        jac[:, 0, 1] = -l2 * s12
        jac[:, 1, 0] = l1 * c1 + l2 * c12
        jac[:, 1, 1] = l2 * c12
        h = a2 * np.sin(q1)
        cor = np.empty((bsz, 2, 2))
        cor[:, 0, 0] = -h * v[:, 1]
        cor[:, 0, 1] = -h * (v[:, 0] + v[:, 1])
        cor[:, 1, 0] = h * v[:, 0]
        cor[:, 1, 1] = 0.0
        grav = np.stack((g1c * np.cos(q0) + g2c * c12, g2c * c12), axis=1)
        c2 = np.cos(q1)
        m12 = a3 + a2 * c2
        mass = np.empty((bsz, 2, 2))
        mass[:, 0, 0] = a1 + 2.0 * a2 * c2
        mass[:, 0, 1] = m12
        mass[:, 1, 0] = m12
        mass[:, 1, 1] = a3
        mv = lambda m, x: np.matmul(m, x[:, :, None])[:, :, 0]   # noqa: E731
        force = np.ascontiguousarray(force)      # (B, 2) rows for the per-run products
        model = (mv(jac.transpose(0, 2, 1), force) + mv(cor, alpha1) + grav
                 + mv(mass, alpha1_dot))
        return -z1 - self.k2 * z2 + model

    # ------------------------------------------------------------------ results
    def _results(self, log: dict, saturated_log: np.ndarray):
        n = self.ticks
        ref_q, ref_v, _ = self.reference
        trajs, summaries = [], []
        for b, cfg in enumerate(self.cfgs):
            traj = Trajectory(
                t_s=self.t_s.copy(),
                position_rad=log['position_rad'][:, b],
                velocity_radps=log['velocity_radps'][:, b],
                reference_rad=ref_q[:, b],
                reference_velocity_radps=ref_v[:, b],
                velocity_estimate_radps=log['velocity_estimate_radps'][:, b],
                torque_nm=log['torque_nm'][:, b],
                saturated=saturated_log[:, b],
                weight_norm=log['weight_norm'][:, b],
                nn_torque_nm=log['nn_torque_nm'][:, b],
                z2_radps=log['z2_radps'][:, b],
                force_n=self.force_n[:, b])
            assert len(traj.t_s) == n
            summaries.append(compute_summary(traj, cfg.run, clock='offline',
                                             wall_time_s=self.wall_time_s,
                                             uses_observer=self.uses_observer))
            trajs.append(traj)
        return trajs, summaries


def seed_configs(cfg: StackConfig, seeds: Sequence[int]) -> list[StackConfig]:
    """``cfg`` once per noise seed (plant.seed), without re-reading the parameter files."""
    return [replace(cfg, plant=cfg.plant.replace(seed=int(seed))) for seed in seeds]


def run_batch(cfgs: Sequence[StackConfig], keep_trajectories: bool = True
              ) -> tuple[list[Trajectory] | None, list[dict]]:
    """Run the configs as one batch (see :class:`BatchLoop`); without
    ``keep_trajectories`` only the summaries come back.  Batches over several processes
    or machines: rehab_sweep (scripts/sweep.py, simulate.py --workers)."""
    return BatchLoop(cfgs).run(keep_trajectories=keep_trajectories)

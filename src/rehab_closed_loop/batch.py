"""The offline closed loop for B independent runs at once, numpy over a leading batch axis.

Run b of a batch is the run ``ClosedLoop(cfgs[b])`` would make, up to rounding: every
step calls the same elementwise kernels as the single run (the plant's dynamics and
RK4, the observer, the law, the torque limit, the reference and the user force), on
(B,) or (B, 2) arrays instead of floats, and the network's products on (B, 2, l)
weights.  The stop logic is the single run's own: each run has its SafetyMonitor,
asked whenever a run is beyond a limit, stopped or faulted.  ``tests/test_batch.py``
holds the trajectories within 1e-9 of the single runs.

What may differ between the runs of one batch: the noise seeds and noise levels, the
gain set, the latency, the scenario (reference and mass change), the NN's Gamma and
sigma, and the joint limits.  What must be the same (BatchConfigError otherwise): the law
(mode), the network's centres and scaling, the observer, the robot, the torque limit,
the rate, the duration and the integrator.  The law's tick is its own ``step`` (the one
a single run calls), on (B,) arrays (rehab_controller.laws.ControlLaw.batched); a law
without a batch step is refused.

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
from rehab_config.user_force import force_component
from rehab_controller.controller import build_controller, inputs_finite, limited_torque
from rehab_controller.reference import circle_point
from rehab_controller.safety import build_safety, runs_to_check
from rehab_observer.high_gain import HighGainObserver, observer_step
from rehab_plant.actuation import ActuationDelay
from rehab_plant.dynamics import ARRAYS
from rehab_plant.end_stops import ArmWithEndStops
from rehab_plant.plant import SimulatedPlant, noise_generators
from rehab_safety.limits import JointLimits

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


def _reference_arrays(sc, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference.sample at every t, as (N, 2) arrays q_d, q_d', q_d''."""
    n = len(t)
    ref_q, ref_v, ref_a = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    if sc.reference == 'step':
        ref_q[:] = np.asarray(sc.offset_rad, dtype=float)
        ref_v[:] = 0.0
        ref_a[:] = 0.0
        return ref_q, ref_v, ref_a
    for j in range(2):
        ref_q[:, j], ref_v[:, j], ref_a[:, j] = circle_point(
            ARRAYS, float(sc.amplitude_rad[j]), sc.frequency_radps, float(sc.phase_rad[j]),
            float(sc.offset_rad[j]), t)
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
                          ('its law', lambda c: c.laws.get(c.run.mode)),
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
        spec = cfg.law
        if spec.batch_step is None:
            raise BatchConfigError(f'batch: law {self.mode!r} ({spec.path}) has no batch step '
                                   f'(rehab_controller.laws.ControlLaw.batched); run it '
                                   f'alone (ClosedLoop)')
        self.dt_s = cfg.dt_s
        self.ticks = cfg.ticks
        self.uses_observer = spec.uses_velocity_estimate
        self.uses_force = spec.uses_force
        self.substeps = cfg.plant.integrator_substeps
        self._prepare_inputs()
        self._prepare_plant()
        self._prepare_observer()
        self._prepare_law()
        self._prepare_safety()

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
            force_rng, position_rng = noise_generators(p.seed)
            uf = p.user_force
            d = (force_rng.normal(0.0, uf.noise_std_n, size=n) if uf.noise_std_n > 0.0
                 else np.zeros(n))
            w = float(uf.frequency_radps)
            if w not in trig:                    # sin/cos of w t once per frequency
                wt = w * t
                trig[w] = (np.sin(wt), np.cos(wt))
            s, c = trig[w]
            for j in range(2):
                rows[b, j] = force_component(float(uf.bias_n[j]), float(uf.sin_amplitude_n[j]),
                                             float(uf.cos_amplitude_n[j]), s, c, d)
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
        # the single run's plants, for their arms (the mass change and the end stops)
        self._plants = [SimulatedPlant.from_config(c) for c in self.cfgs]
        self._arm_nominal = ArmWithEndStops.stacked([p.arm(0.0) for p in self._plants])
        self._first_change_s = min(c.scenario.mass_change_time_s if c.scenario.has_mass_change
                                   else math.inf for c in self.cfgs) - 1e-9
        self._arm_cache: dict[tuple, ArmWithEndStops] = {}
        # Latency, as ActuationDelay: tick k sees tau_{k-m-1} for r s, then tau_{k-m}.
        delays = [ActuationDelay.from_config(c) for c in self.cfgs]
        self.whole_ticks = np.array([d.whole_ticks for d in delays])
        self.remainder_s = np.array([d.remainder_s for d in delays])
        self.has_remainder = self.remainder_s > 0.0
        self._first_h = self.remainder_s / self.substeps
        self._second_h = (self.dt_s - self.remainder_s) / self.substeps

    def _arm_at(self, t_s: float) -> ArmWithEndStops:
        """The plants' arms in force at t_s, stacked (cached per combination)."""
        if t_s < self._first_change_s:
            return self._arm_nominal
        arms = [p.arm(t_s) for p in self._plants]
        key = tuple(id(a) for a in arms)
        stacked = self._arm_cache.get(key)
        if stacked is None:
            stacked = self._arm_cache[key] = ArmWithEndStops.stacked(arms)
        return stacked

    def _prepare_observer(self) -> None:
        if not self.uses_observer:
            return
        observer = HighGainObserver.from_config(self.cfgs[0])
        self._observer = observer.coefficients          # (2,) per coefficient: the joints
        self.epsilon = observer.epsilon

    def _prepare_law(self) -> None:
        cfg = self.cfgs[0]
        self._controllers = [build_controller(c) for c in self.cfgs]
        self.limit = tuple(float(x) for x in cfg.safety.torque_limit_nm)   # per joint
        # the single runs' laws as one: their step, on (B,) arrays
        try:
            self.law = type(self._controllers[0].law).batched([c.law for c in self._controllers])
        except ValueError as err:
            raise BatchConfigError(f'batch: {err}') from None

    def _prepare_safety(self) -> None:
        # the single run's monitors: the limits, the latch, its reasons and the stop
        self._monitors = [build_safety(c.safety, c.robot) for c in self.cfgs]
        self._limits = JointLimits.stacked([m.limits for m in self._monitors])

    @property
    def stop_reason(self) -> list[str | None]:
        """Why each run was stopped (None: it was not)."""
        return [m.safe_stop_reason for m in self._monitors]

    @property
    def stopped_ticks(self) -> np.ndarray:
        """Ticks each run spent stopped, (B,)."""
        return np.array([m.stopped_ticks for m in self._monitors])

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
        self.saturated_ticks = np.zeros(bsz, dtype=int)
        self.faulted_ticks = np.zeros(bsz, dtype=int)
        start = time.perf_counter()
        with no_gc():
            self._loop(log, saturated_log, progress, progress_every, law_rows)
        self.wall_time_s = time.perf_counter() - start
        trajs, summaries = self._results(log, saturated_log)
        return (trajs if keep_trajectories else None), summaries

    def _loop(self, log, saturated_log, progress, progress_every, law_rows) -> None:
        """The tick loop of run() (its set-up and results around it); the law's logs
        have ``law_rows`` rows (tick k goes to row k % law_rows)."""
        n, bsz, dt = self.ticks, self.size, self.dt_s
        pad = int(self.whole_ticks.max()) + 2
        # tau_k^T in row k % pad of a ring: a lookback of at most whole_ticks + 1 < pad
        # rows, and rows not yet written hold the zeros that act before the first command
        history = np.zeros((pad, 2, bsz))
        rows = np.arange(bsz)
        cfg0 = self.cfgs[0]
        q0, dq0 = cfg0.plant.initial_position_rad, cfg0.plant.initial_velocity_radps
        state = tuple(np.full(bsz, float(x)) for x in (q0[0], q0[1], dq0[0], dq0[1]))
        if self.uses_observer:
            pi1, pi2 = np.zeros((bsz, 2)), np.zeros((bsz, 2))   # per (run, joint)
            previous = None
        stopped = np.zeros(bsz, dtype=bool)
        force_t = self.force_t
        ref_q, ref_v, ref_a = self.reference
        any_noise = bool(self.has_position_noise.any())
        uniform_delay = bool(np.all(self.whole_ticks == self.whole_ticks[0]))
        whole0 = int(self.whole_ticks[0])
        any_remainder = bool(self.has_remainder.any())
        all_remainder = bool(self.has_remainder.all())
        monitors = self._monitors
        for k in range(n):
            t_s = k * dt
            # 1. sample
            true_q = np.stack(state[:2], axis=1)             # (B, 2)
            true_v = np.stack(state[2:], axis=1)
            if any_noise:
                position = np.where(self.has_position_noise[:, None],
                                    true_q + self.position_noise_rad[k], true_q)
            else:
                position = true_q
            force = force_t[k].T                         # (B, 2) view
            # 2. observe
            if self.uses_observer:
                if previous is not None:
                    pi1, pi2 = observer_step(self._observer, pi1, pi2, previous, position)
                previous = position
                velocity = pi2 / self.epsilon
                log['velocity_estimate_radps'][k] = velocity
            else:
                velocity = true_v
            # 3. control, as rehab_controller.controller.control per run: the limits and
            # the latched stop first (each run's own monitor), then the law
            check = runs_to_check(monitors, self._limits, stopped, position, velocity)
            if check.any():
                for b in np.flatnonzero(check):
                    stopped[b] = monitors[b].check_state(position[b], velocity[b],
                                                         t_s) is not None
            # as Controller.step per run, on (B,) arrays
            q, v = (position[:, 0], position[:, 1]), (velocity[:, 0], velocity[:, 1])
            f = (force[:, 0], force[:, 1]) if self.uses_force else None
            finite_in = inputs_finite(ARRAYS, q, v, f)
            active = ~stopped & finite_in
            self.faulted_ticks += ~stopped & ~finite_in
            ref = tuple((r[k, :, 0], r[k, :, 1]) for r in (ref_q, ref_v, ref_a))
            out = self.law.step(ARRAYS, t_s, dt, q, v, ref, f, active)
            torque1, torque2, finite, sat = limited_torque(ARRAYS, *out.torque_nm, *self.limit)
            ok = active & finite
            sat &= active
            torque = np.stack((torque1, torque2), axis=1)            # (B, 2)
            if not ok.all():
                torque = np.where(ok[:, None], torque, 0.0)
                for b in np.flatnonzero(active & ~ok):      # a non-finite law output
                    self.faulted_ticks[b] += 1
                    monitors[b].latch_safe_stop('non-finite law output', t_s)
                    stopped[b] = True
                for b in np.flatnonzero(stopped):
                    torque[b] = monitors[b].stop_torque(t_s, position[b], velocity[b])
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
                    moved = arm.rk4_step(moved, self._first_h, prev[0], prev[1], f1, f2)
                state = moved if all_remainder else _select(self.has_remainder, moved, state)
            for _ in range(self.substeps):
                state = arm.rk4_step(state, self._second_h, newest[0], newest[1], f1, f2)
            # record
            log['position_rad'][k] = true_q
            log['velocity_radps'][k] = true_v
            log['torque_nm'][k] = torque
            saturated_log[k] = sat
            row = k % law_rows
            for name, values in (('weight_norm', out.weight_norm),
                                 ('nn_torque_nm', out.nn_torque_nm), ('z2_radps', out.errors.z2)):
                values = np.stack(values, axis=1)
                log[name][row] = values if ok.all() else np.where(ok[:, None], values, np.nan)
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, n, log, k)

    @property
    def force_n(self) -> np.ndarray:
        """The user force of every tick and run, (N, B, 2) [N] (a view of force_t)."""
        return self.force_t.transpose(0, 2, 1)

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

"""One definition of a control tick, used by the offline simulator and the graph.

Tick k covers [t_k, t_k+1) with t_k = k dt:

1. **sample**   the plant reads its sensors at t_k            (plant node)
2. **observe**  the observer takes x1_k, gives x2_hat_k         (observer node)
3. **control**  the controller turns (x1_k, v_k, q_d(t_k)) into tau_k (controller node)
4. **apply**    tau_k acts on the plant over [t_k + latency, ...) (plant node)

The graph runs the same four functions in four processes, with the values passed
as float64 message fields, so a lockstep run reproduces this loop bit for bit.
"""
from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from itertools import chain
from typing import NamedTuple

import numpy as np

from rehab_analysis.summary import Trajectory, compute_summary
from rehab_config.schema import StackConfig
from rehab_controller.controller import ControlResult, build_controller, control, control_values
from rehab_controller.laws import BacksteppingErrors, LawOutput
from rehab_controller.reference import Reference, ReferenceSample
from rehab_controller.safety import build_safety
from rehab_msgs_py.contract import tick_time_s
from rehab_observer.high_gain import HighGainObserver
from rehab_plant.actuation import ActuationDelay
from rehab_plant.plant import Measurement, SimulatedPlant, apply

__all__ = ['observe', 'control', 'apply', 'ClosedLoop', 'TickRecord', 'record_tick',
           'trajectory_from_records', 'no_gc']


@contextmanager
def no_gc() -> Iterator[None]:
    """The cyclic garbage collector paused for a run loop.  The loop makes no reference
    cycles, but it creates tuples and arrays every tick, so the collector kept scanning
    the growing list of tick records (5-10 % of a 40 s run, measured)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def observe(observer: HighGainObserver | None, measurement: Measurement) -> np.ndarray:
    """Step 2 of a tick: the velocity (2,) [rad/s] the controller uses, estimated by
    the observer or, without one, read from the velocity sensor."""
    if observer is None:
        return measurement.velocity_radps
    return observer.update(measurement.position_rad)


class TickRecord(NamedTuple):
    measurement: Measurement
    true_position_rad: np.ndarray
    true_velocity_radps: np.ndarray
    reference: ReferenceSample
    velocity_estimate_radps: np.ndarray | None
    result: ControlResult


def record_tick(traj: Trajectory, k: int, rec: TickRecord) -> None:
    """Write one tick into the trajectory log (the graph's logs use the same rows)."""
    traj.t_s[k] = rec.measurement.t_s
    traj.position_rad[k] = rec.true_position_rad
    traj.velocity_radps[k] = rec.true_velocity_radps
    traj.reference_rad[k] = rec.reference.position_rad
    traj.reference_velocity_radps[k] = rec.reference.velocity_radps
    if rec.velocity_estimate_radps is not None:
        traj.velocity_estimate_radps[k] = rec.velocity_estimate_radps
    traj.torque_nm[k] = rec.result.torque_nm
    traj.saturated[k] = rec.result.saturated
    traj.force_n[k] = rec.measurement.force_n
    law = rec.result.law
    if law is not None:
        traj.weight_norm[k] = law.weight_norm
        traj.nn_torque_nm[k] = law.nn_torque_nm
        traj.z2_radps[k] = law.errors.z2


def trajectory_from_records(records: list[TickRecord]) -> Trajectory:
    """The trajectory of a run's TickRecords, filled column by column at the end of the run:
    the same values record_tick() writes row by row, at a fraction of its per-tick cost
    (one numpy row assignment per field and tick was 11-15 us of the 60 us tick)."""
    traj = Trajectory.empty(len(records))
    if not records:
        return traj
    m = [r.measurement for r in records]
    traj.t_s[:] = [x.t_s for x in m]
    traj.force_n[:] = [x.force_n for x in m]
    traj.position_rad[:] = [r.true_position_rad for r in records]
    traj.velocity_radps[:] = [r.true_velocity_radps for r in records]
    traj.reference_rad[:] = [r.reference.position_rad for r in records]
    traj.reference_velocity_radps[:] = [r.reference.velocity_radps for r in records]
    results = [r.result for r in records]
    traj.torque_nm[:] = [x.torque_nm for x in results]
    traj.saturated[:] = [x.saturated for x in results]
    rows = [k for k, r in enumerate(records) if r.velocity_estimate_radps is not None]
    if rows:
        traj.velocity_estimate_radps[rows] = [records[k].velocity_estimate_radps for k in rows]
    rows = [k for k, x in enumerate(results) if x.law is not None]
    if rows:
        laws = [results[k].law for k in rows]
        traj.weight_norm[rows] = [x.weight_norm for x in laws]
        traj.nn_torque_nm[rows] = [x.nn_torque_nm for x in laws]
        traj.z2_radps[rows] = [x.errors.z2 for x in laws]
    return traj


# the columns of a _run_values row, in order: (name, width)
_ROW_COLUMNS = (('t_s', 1), ('position_rad', 2), ('velocity_radps', 2), ('reference_rad', 2),
                ('reference_velocity_radps', 2), ('velocity_estimate_radps', 2),
                ('torque_nm', 2), ('saturated', 1), ('weight_norm', 2), ('nn_torque_nm', 2),
                ('z2_radps', 2), ('force_n', 2))


def _trajectory_from_rows(rows: list[tuple]) -> Trajectory:
    """The Trajectory of _run_values's flat float rows (one numpy conversion in all)."""
    traj = Trajectory.empty(len(rows))
    if not rows:
        return traj
    row_width = len(rows[0])  # fromiter over the flat floats: ~2x faster than np.array(rows)
    table = np.fromiter(chain.from_iterable(rows), float, count=len(rows) * row_width)
    table = table.reshape(len(rows), row_width)
    column = 0
    for name, width in _ROW_COLUMNS:
        values = table[:, column] if width == 1 else table[:, column:column + width]
        getattr(traj, name)[:] = values != 0.0 if name == 'saturated' else values
        column += width
    return traj


def _record_of_values(k, t_s, sample, state, ref, estimate, control_values_) -> TickRecord:
    """The TickRecord of one _run_values tick (for the progress callback)."""
    y1, y2, f1, f2 = sample
    torque, saturated, law, fault = control_values_
    if law is not None:
        raw, errors, nn, robust, norms = law
        law = LawOutput(np.array(raw), BacksteppingErrors(*map(np.array, errors)),
                        np.array(nn), np.array(robust), np.array(norms))
    m = Measurement(k, t_s, np.array((y1, y2)), np.array(state[2:]), np.array((f1, f2)))
    return TickRecord(m, np.array(state[:2]), np.array(state[2:]),
                      ReferenceSample(*map(np.array, ref)),
                      None if estimate is None else np.array(estimate),
                      ControlResult(np.array(torque), saturated, law, fault))


class ClosedLoop:
    """The offline loop: plant, observer, controller and reference in one process."""

    def __init__(self, cfg: StackConfig):
        self.cfg = cfg
        self.plant = SimulatedPlant.from_config(cfg)
        self.uses_observer = cfg.run.mode == 'output_feedback'
        self.observer = HighGainObserver.from_config(cfg) if self.uses_observer else None
        self.controller = build_controller(cfg)
        self.safety = build_safety(cfg.safety, cfg.robot)
        self.uses_force = cfg.run.mode == 'model_based'
        self.reference = Reference(cfg.scenario)
        self.delay = ActuationDelay.from_config(cfg)

    def tick(self) -> TickRecord:
        cfg = self.cfg
        m = self.plant.sample()                                           # 1. sample
        true_q, true_dq = self.plant.position_rad, m.velocity_radps
        t_s = tick_time_s(m.tick, cfg.dt_s)
        ref = self.reference.sample(t_s)
        velocity = observe(self.observer, m)                              # 2. observe
        result = control(self.controller, self.safety, t_s, ref,          # 3. control
                         m.position_rad, velocity, m.force_n if self.uses_force else None,
                         cfg.dt_s)
        apply(self.plant, self.delay, result.torque_nm)                   # 4. apply
        estimate = velocity if self.uses_observer else None
        return TickRecord(m, true_q, true_dq, ref, estimate, result)

    def run(self, progress: Callable[[int, int, TickRecord], None] | None = None,
            progress_every: int = 1000) -> tuple[Trajectory, dict]:
        """Run cfg.ticks ticks; return the trajectory and the summary dict.

        The NN laws run :meth:`tick`'s steps on plain floats (:meth:`_run_values`: the
        components' ``*_values`` methods, which their array methods wrap), the same
        operations in the same order; tests/test_closed_loop_values.py holds the two
        equal to the last bit.
        """
        start = time.perf_counter()
        with no_gc():
            if self.runs_on_values:
                traj = self._run_values(progress, progress_every)
            else:
                traj = self._run_ticks(progress, progress_every)
        wall = time.perf_counter() - start
        return traj, self.summary(traj, wall, clock='offline')

    @property
    def runs_on_values(self) -> bool:
        """Whether run() takes the plain-float path (every law with ``update_values``,
        i.e. the NN laws; the model-based law's 2x2 products stay on arrays)."""
        return hasattr(self.controller.law, 'update_values') and not self.uses_force

    def _run_ticks(self, progress, progress_every: int) -> Trajectory:
        """cfg.ticks calls of :meth:`tick`, recorded."""
        ticks = self.cfg.ticks
        records = []
        keep = records.append
        for k in range(ticks):
            rec = self.tick()
            keep(rec)
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, ticks, rec)
        return trajectory_from_records(records)

    def _run_values(self, progress, progress_every: int) -> Trajectory:
        """:meth:`tick` ``cfg.ticks`` times on plain floats, one flat row per tick."""
        cfg = self.cfg
        dt_s, ticks = cfg.dt_s, cfg.ticks
        plant, observer, delay = self.plant, self.observer, self.delay
        controller, safety, reference = self.controller, self.safety, self.reference
        nan2 = no_estimate = (math.nan, math.nan)
        no_law = (nan2, (nan2,) * 4, nan2, nan2, nan2)    # a faulted tick logs NaN
        rows = []
        keep = rows.append
        for k in range(ticks):
            t_s = tick_time_s(k, dt_s)
            q1, q2, v1, v2 = plant.state_values
            y1, y2, f1, f2 = plant.sample_values()                        # 1. sample
            ref = reference.sample_values(t_s)
            velocity = ((v1, v2) if observer is None                     # 2. observe
                        else observer.update_values(y1, y2))
            torque, saturated, law, fault = control_values(              # 3. control
                controller, safety, t_s, ref, (y1, y2), velocity, dt_s)
            plant.step(delay.segments_values(*torque))                    # 4. apply
            _, (_, _, z2, _), nn, _, norms = law or no_law
            keep((t_s, q1, q2, v1, v2, *ref[0], *ref[1],
                  *(no_estimate if observer is None else velocity), *torque, saturated,
                  *norms, *nn, *z2, f1, f2))
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, ticks, _record_of_values(
                    k, t_s, (y1, y2, f1, f2), (q1, q2, v1, v2), ref,
                    None if observer is None else velocity,
                    (torque, saturated, law, fault)))
        return _trajectory_from_rows(rows)

    def summary(self, traj: Trajectory, wall_time_s: float, clock: str) -> dict:
        return compute_summary(traj, self.cfg.run, clock=clock, wall_time_s=wall_time_s,
                               uses_observer=self.uses_observer)

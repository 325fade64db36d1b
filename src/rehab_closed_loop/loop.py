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
from rehab_controller.controller import ControlResult, build_controller, control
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
    cycles, but it creates tuples and arrays every tick, so the collector would keep
    scanning the growing list of tick records."""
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
    return observer.update_values(*measurement.position_rad)


class TickRecord(NamedTuple):
    """One tick's values (2-vectors as pairs of floats)."""

    measurement: Measurement
    true_position_rad: tuple[float, float]
    true_velocity_radps: tuple[float, float]
    reference: ReferenceSample
    velocity_estimate_radps: tuple[float, float] | None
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


# the columns of a tick's row, in order: (name, width)
_ROW_COLUMNS = (('t_s', 1), ('position_rad', 2), ('velocity_radps', 2), ('reference_rad', 2),
                ('reference_velocity_radps', 2), ('velocity_estimate_radps', 2),
                ('torque_nm', 2), ('saturated', 1), ('weight_norm', 2), ('nn_torque_nm', 2),
                ('z2_radps', 2), ('force_n', 2))
_NAN2 = (math.nan, math.nan)


def _row(rec: TickRecord) -> tuple[float, ...]:
    """The floats of one tick in _ROW_COLUMNS order (NaN where there is no value)."""
    m, ref, result = rec.measurement, rec.reference, rec.result
    law = result.law
    return (m.t_s, *rec.true_position_rad, *rec.true_velocity_radps, *ref.position_rad,
            *ref.velocity_radps, *(rec.velocity_estimate_radps or _NAN2), *result.torque_nm,
            result.saturated, *(law.weight_norm if law else _NAN2),
            *(law.nn_torque_nm if law else _NAN2), *(law.errors.z2 if law else _NAN2),
            *m.force_n)


def _trajectory_from_rows(rows: list[tuple]) -> Trajectory:
    """The Trajectory of _row()'s flat rows (one numpy conversion in all)."""
    traj = Trajectory.empty(len(rows))
    if not rows:
        return traj
    row_width = len(rows[0])  # fromiter over the flat floats: no per-row array objects
    table = np.fromiter(chain.from_iterable(rows), float, count=len(rows) * row_width)
    table = table.reshape(len(rows), row_width)
    column = 0
    for name, width in _ROW_COLUMNS:
        values = table[:, column] if width == 1 else table[:, column:column + width]
        getattr(traj, name)[:] = values != 0.0 if name == 'saturated' else values
        column += width
    return traj


def trajectory_from_records(records: list[TickRecord]) -> Trajectory:
    """The trajectory of a run's TickRecords, filled column by column at the end of the run:
    the same values record_tick() writes row by row."""
    return _trajectory_from_rows([_row(r) for r in records])


class ClosedLoop:
    """The offline loop: plant, observer, controller and reference in one process.

    ``plant``: any object with the simulated plant's sample/step interface (the MuJoCo
    arm, rehab_closed_loop.plants); default the simulated plant of ``cfg``."""

    def __init__(self, cfg: StackConfig, plant=None):
        self.cfg = cfg
        self.dt_s = cfg.dt_s
        self.plant = SimulatedPlant.from_config(cfg) if plant is None else plant
        self.uses_observer = cfg.law.uses_velocity_estimate
        self.observer = HighGainObserver.from_config(cfg) if self.uses_observer else None
        self.controller = build_controller(cfg)
        self.safety = build_safety(cfg.safety, cfg.robot)
        self.uses_force = cfg.law.uses_force
        self.reference = Reference(cfg.scenario)
        self.delay = ActuationDelay.from_config(cfg)

    def tick(self) -> TickRecord:
        """One tick: the four steps as the graph's nodes run them (observe, control and
        apply are the functions the nodes call), on pairs of floats."""
        plant, dt_s = self.plant, self.dt_s
        k = plant.tick
        true_state = plant.state_values
        t_s = tick_time_s(k, dt_s)
        y1, y2, f1, f2 = plant.sample_values()                            # 1. sample
        m = Measurement(k, t_s, (y1, y2), true_state[2:], (f1, f2))
        ref = ReferenceSample(*self.reference.sample_values(t_s))
        velocity = observe(self.observer, m)                              # 2. observe
        result = control(self.controller, self.safety, t_s, ref,          # 3. control
                         m.position_rad, velocity, m.force_n if self.uses_force else None,
                         dt_s)
        apply(plant, self.delay, result.torque_nm)                        # 4. apply
        estimate = velocity if self.uses_observer else None
        return TickRecord(m, true_state[:2], true_state[2:], ref, estimate, result)

    def run(self, progress: Callable[[int, int, TickRecord], None] | None = None,
            progress_every: int = 1000) -> tuple[Trajectory, dict]:
        """Run cfg.ticks ticks; return the trajectory and the summary dict.

        ``progress(k, ticks, record)`` is called every ``progress_every`` ticks."""
        start = time.perf_counter()
        ticks = self.cfg.ticks
        rows = []
        keep = rows.append
        tick = self.tick
        with no_gc():
            for k in range(ticks):
                rec = tick()
                keep(_row(rec))      # flat floats: the record's objects are freed at once
                if progress is not None and (k + 1) % progress_every == 0:
                    progress(k + 1, ticks, rec)
            traj = _trajectory_from_rows(rows)
        wall = time.perf_counter() - start
        return traj, self.summary(traj, wall, clock='offline')

    def summary(self, traj: Trajectory, wall_time_s: float, clock: str) -> dict:
        return compute_summary(traj, self.cfg.run, clock=clock, wall_time_s=wall_time_s,
                               uses_observer=self.uses_observer)

"""Pairs the controller's inputs by sample stamp (no rclpy).

The state (``/observer/joint_states`` or ``/joint_states``) and, for the
model-based law, the wrench carry the stamp t_k of the sample they belong to.  The
reference arrives ahead of time as a horizon of points (``/reference``, a
JointTrajectory re-sent every 50 ms, 100 ms ahead) and is looked up by tick,
k = (t_k - origin) / dt, where origin is the horizon's header stamp.

* **Lockstep** (sim clock): a step runs only when every stamped input of one stamp
  is there *and* the held horizon covers its tick, so the graph computes exactly
  what the offline loop computes.
* **Real time** (wall clock): each new state triggers a step at once, with the
  newest wrench not newer than it and the reference point of its tick (or the
  newest point held, counted, if the horizon fell behind).
"""
from __future__ import annotations

import numpy as np

from rehab_controller.reference import ReferenceSample
from rehab_msgs_py.contract import tick_from_ns

__all__ = ['InputSync', 'ReferenceHorizon', 'STATE', 'REFERENCE']

STATE, REFERENCE = 'state', 'reference'


class ReferenceHorizon:
    """The reference points held, by tick; points before the last tick used are pruned."""

    def __init__(self, dt_ns: int):
        self.dt_ns = dt_ns
        self.origin_ns: int | None = None
        self.points: dict[int, ReferenceSample] = {}
        self.newest_tick = -1
        self._used_tick = -1
        self._oldest: int | None = None     # smallest tick held (pruning cursor)

    def add(self, origin_ns: int, ticks, position_rad, velocity_radps,
            acceleration_radps2) -> None:
        """Take one horizon: ticks (N,), (N, 2) arrays.  A new origin starts afresh."""
        if origin_ns != self.origin_ns:
            self.origin_ns, self.points, self.newest_tick, self._used_tick = \
                origin_ns, {}, -1, -1
            self._oldest = None
        # pairs of floats, as the offline loop's Reference gives them (and cheaper to
        # build than array rows: this runs in the thread that answers the samples)
        points, used = self.points, self._used_tick
        for k, q, v, a in zip(ticks.tolist(), np.asarray(position_rad).tolist(),
                              np.asarray(velocity_radps).tolist(),
                              np.asarray(acceleration_radps2).tolist(), strict=True):
            if k > used and k not in points:     # half of a re-sent horizon is held
                points[k] = ReferenceSample(tuple(q), tuple(v), tuple(a))
                self.newest_tick = max(self.newest_tick, k)
                self._oldest = k if self._oldest is None else min(self._oldest, k)

    def tick_of(self, stamp_ns: int) -> int | None:
        if self.origin_ns is None:
            return None
        return tick_from_ns(stamp_ns, self.origin_ns, self.dt_ns)

    def take(self, k: int) -> ReferenceSample | None:
        """The point of tick k, and forget older ones (ticks only move forward)."""
        ref = self.points.get(k)
        if ref is not None and k > self._used_tick:
            while self._oldest < k:          # each tick is pruned once: O(1) per tick
                self.points.pop(self._oldest, None)
                self._oldest += 1
            self._used_tick = k
        return ref


class InputSync:
    """Collects inputs; :meth:`add` and :meth:`add_reference` return the steps now due.

    A step is ``(stamp_ns, k, inputs)`` with ``inputs[kind]`` for every need and
    ``inputs['reference']`` the ReferenceSample of tick k.

    Parameters
    ----------
    needs : set of str
        Stamped input kinds a step needs; must include ``'state'``.
    lockstep : bool
        True: exact pairing; False: newest-held (real time).
    dt_ns : int
        Tick period [ns].
    counters : dict, optional
        Where the fault counters go (the node's diagnostics counters).
    max_pending : int
        Stamps that may wait for their other inputs; older ones are dropped.
    """

    def __init__(self, needs: set[str], lockstep: bool, dt_ns: int,
                 counters: dict | None = None, max_pending: int = 200):
        if STATE not in needs:
            raise ValueError(f'needs: expected to include {STATE!r}, got {sorted(needs)}')
        self.needs = frozenset(needs)
        self.lockstep = lockstep
        self.horizon = ReferenceHorizon(dt_ns)
        self.counters = {} if counters is None else counters
        self.max_pending = max_pending
        self.pending: dict[int, dict] = {}      # lockstep: stamp -> stamped inputs so far
        self.complete: list[tuple[int, dict]] = []   # lockstep: waiting for the reference
        self.held: dict[str, tuple[int, object]] = {}  # real time: kind -> (stamp, value)

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def add_reference(self, origin_ns: int, ticks, position_rad, velocity_radps,
                      acceleration_radps2) -> list[tuple[int, int, dict]]:
        self.horizon.add(origin_ns, ticks, position_rad, velocity_radps, acceleration_radps2)
        return self._release() if self.lockstep else []

    def add(self, stamp_ns: int, kind: str, value) -> list[tuple[int, int, dict]]:
        """Take one stamped input; return the steps it completes (in stamp order)."""
        if kind not in self.needs:
            raise ValueError(f'kind: expected one of {sorted(self.needs)}, got {kind!r}')
        if not self.lockstep:
            return self._add_realtime(stamp_ns, kind, value)
        entry = self.pending.setdefault(stamp_ns, {})
        entry[kind] = value
        if self.needs <= entry.keys():
            del self.pending[stamp_ns]
            for old in [s for s in self.pending if s < stamp_ns]:   # can never complete
                del self.pending[old]
                self._count('incomplete_ticks_dropped')
            self.complete.append((stamp_ns, entry))
            return self._release()
        if len(self.pending) > self.max_pending:
            del self.pending[min(self.pending)]
            self._count('incomplete_ticks_dropped')
        return []

    def _release(self) -> list[tuple[int, int, dict]]:
        """Lockstep: the complete stamps whose reference is held, oldest first."""
        steps = []
        while self.complete:
            stamp_ns, entry = self.complete[0]
            k = self.horizon.tick_of(stamp_ns)
            ref = None if k is None else self.horizon.take(k)
            if ref is None:
                if len(self.complete) > self.max_pending:
                    self.complete.pop(0)
                    self._count('incomplete_ticks_dropped')
                    continue
                break
            self.complete.pop(0)
            steps.append((stamp_ns, k, {**entry, REFERENCE: ref}))
        return steps

    def _add_realtime(self, stamp_ns: int, kind: str, value) -> list[tuple[int, int, dict]]:
        if kind != STATE:
            held = self.held.get(kind)
            if held is None or stamp_ns >= held[0]:
                self.held[kind] = (stamp_ns, value)
            return []
        k = self.horizon.tick_of(stamp_ns)
        if k is None or not self.horizon.points:
            self._count('ticks_without_reference')
            return []
        ref = self.horizon.take(k)
        if ref is None:     # the horizon fell behind (or ahead): its nearest point
            self._count('ticks_with_older_reference')
            newest = self.horizon.newest_tick
            ref = self.horizon.points.get(newest) if k > newest else \
                self.horizon.points[min(self.horizon.points)]
        inputs = {STATE: value, REFERENCE: ref}
        for other in self.needs - {STATE}:
            held = self.held.get(other)
            if held is None:
                self._count('ticks_without_wrench')
                return []
            inputs[other] = held[1]
        return [(stamp_ns, k, inputs)]

"""Pairs the controller's inputs by sample stamp (no rclpy).

Inputs arrive as separate messages: the state (``/observer/joint_states`` or
``/joint_states``), the reference and, for the model-based law, the wrench.  Each
carries the stamp t_k of the sample it belongs to.

* **Lockstep** (sim clock): a step runs only when every input of one stamp is
  there, so the graph computes exactly what the offline loop computes.
* **Real time** (wall clock): each new state triggers a step at once, with the
  newest other inputs not newer than it; waiting for an exact match would add
  latency, and a reference one tick old differs by ~1e-4 rad.
"""
from __future__ import annotations

__all__ = ['InputSync', 'STATE']

STATE = 'state'


class InputSync:
    """Collects inputs by stamp; :meth:`add` returns a complete set, or None.

    Parameters
    ----------
    needs : set of str
        Input kinds a step needs; must include ``'state'``.
    lockstep : bool
        True: exact pairing by stamp; False: newest-held (real time).
    counters : dict, optional
        Where the fault counters go (the node's diagnostics counters).
    max_pending : int
        Stamps that may wait for their other inputs; older ones are dropped.
    """

    def __init__(self, needs: set[str], lockstep: bool, counters: dict | None = None,
                 max_pending: int = 200):
        if STATE not in needs:
            raise ValueError(f'needs: expected to include {STATE!r}, got {sorted(needs)}')
        self.needs = frozenset(needs)
        self.lockstep = lockstep
        self.counters = {} if counters is None else counters
        self.max_pending = max_pending
        self.pending: dict[int, dict] = {}          # lockstep: stamp -> inputs so far
        self.held: dict[str, tuple[int, object]] = {}  # real time: kind -> (stamp, value)

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def add(self, stamp_ns: int, kind: str, value) -> dict | None:
        """Take one input; return ``{kind: value}`` for every need when a step is due."""
        if kind not in self.needs:
            raise ValueError(f'kind: expected one of {sorted(self.needs)}, got {kind!r}')
        return self._add_lockstep(stamp_ns, kind, value) if self.lockstep \
            else self._add_realtime(stamp_ns, kind, value)

    def _add_lockstep(self, stamp_ns: int, kind: str, value) -> dict | None:
        entry = self.pending.setdefault(stamp_ns, {})
        entry[kind] = value
        if self.needs <= entry.keys():
            del self.pending[stamp_ns]
            for old in [s for s in self.pending if s < stamp_ns]:   # can never complete
                del self.pending[old]
                self._count('incomplete_ticks_dropped')
            return entry
        if len(self.pending) > self.max_pending:
            del self.pending[min(self.pending)]
            self._count('incomplete_ticks_dropped')
        return None

    def _add_realtime(self, stamp_ns: int, kind: str, value) -> dict | None:
        if kind != STATE:
            held = self.held.get(kind)
            if held is None or stamp_ns >= held[0]:
                self.held[kind] = (stamp_ns, value)
            return None
        inputs = {STATE: value}
        for other in self.needs - {STATE}:
            held = self.held.get(other)
            if held is None:
                self._count('ticks_without_reference')
                return None
            if held[0] != stamp_ns:
                self._count('ticks_with_older_reference')
            inputs[other] = held[1]
        return inputs

"""bringup's respawn: a managed node that dies is restarted, the arm held meanwhile.

As nav2's lifecycle manager brings a failed node back (and ros2 launch's ``respawn``),
bringup restarts the controller or the observer when its process dies, at most
``safety.outage.max_restarts_per_minute`` times a minute (one more death within the
minute ends the session, as a death did before):

1. ``/plant/hold``: the robot side holds the arm (its command watchdog already stopped
   it within ``command_timeout_ticks``) and keeps holding whatever commands come
   (rehab_robot.outage), until a resume;
2. once the dead node has left the graph (its DDS lease expired: 4 s,
   config/fastdds.xml; before, a new one would be a second publisher on its topics),
   the new process starts (``runtime.respawned``: its tick log appends to the chunks of
   the one that died; the dead one's log is kept as ``<node>.died-<n>.log``) and is
   driven through the lifecycle: configured, then activated;
3. with ``safety.outage.auto_resume`` (simulation and tests) bringup calls
   ``/plant/resume`` itself; otherwise the arm stays held until the operator resumes
   from the console (``scripts/estop.py resume``): a stop caused by a fault does not
   end by itself (IEC 60204-1).  On the resume the controller re-enters from the held
   arm (rehab_controller.reentry), the torque ramped within the limit.

Not respawned: the robot side (losing it ends the session: nothing else may hold the
arm), the reference (its tick 0 is the first sample it sees: a new one would restart
the reference from the beginning), the recorder (a new bag would be another
recording), and nothing in lockstep (sim time waits for the dead node's answer) or in
a composed process.  ``bringup.py --no-respawn`` turns it off: a death ends the run.
"""
from __future__ import annotations

import dataclasses
import signal
import time
from collections import deque

from rehab_bringup.supervisor import NodeDied, NodeProcess, Supervisor

__all__ = ['RESPAWNED', 'Outage', 'Respawner', 'TriggerCaller', 'outage_report',
           'describe_outages']

RESPAWNED = ('controller', 'observer')
RESUME_TIMEOUT_S = 10.0    # the arm must come to rest for the resume (rehab_robot.outage)
GONE_TIMEOUT_S = 15.0      # the dead node's lease (4 s, config/fastdds.xml) and a margin


def cause_of(code: int) -> str:
    if code < 0:
        try:
            return f'killed by signal {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exited with code {code}'


class TriggerCaller:
    """std_srvs/Trigger calls from bringup's node.  The clients are made at once, so
    they are discovered long before an outage; a call is repeated every RETRY_S
    (both services here are safe to repeat), since a response sent before the
    server's writer matched our reader is lost (see rehab_bringup.lifecycle)."""

    RETRY_S = 2.0

    def __init__(self, node, spin_for, names):
        from std_srvs.srv import Trigger
        self.Trigger, self.spin_for = Trigger, spin_for
        self.clients = {name: node.create_client(Trigger, name) for name in names}

    def __call__(self, name: str, timeout_s: float) -> tuple[bool, str] | None:
        client = self.clients[name]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not client.service_is_ready():
                self.spin_for(0.05)
                continue
            future = client.call_async(self.Trigger.Request())
            retry = min(time.monotonic() + self.RETRY_S, deadline)
            while not future.done() and time.monotonic() < retry:
                self.spin_for(0.05)
            if future.done():
                result = future.result()
                return bool(result.success), result.message
        return None


@dataclasses.dataclass
class Outage:
    node: str
    cause: str
    died_s: float                 # since the run started (bringup's clock) [s]
    back_s: float | None = None   # the new process active [s]
    resumed_s: float | None = None   # the resume answered [s] (None: still held)
    resumed_by: str | None = None    # 'bringup (auto_resume)' or None: the operator


class Respawner:
    """``call``: (service name, timeout [s]) -> (success, message) or None (no answer),
    a std_srvs/Trigger call from bringup's node; ``node_names``: the node names in the
    graph now (bringup's view)."""

    def __init__(self, supervisor: Supervisor, manager, call, node_names, params, log=print):
        self.supervisor, self.manager, self.call = supervisor, manager, call
        self.node_names = node_names
        self.auto_resume = params.auto_resume
        self.limit = params.max_restarts_per_minute
        self.log = log
        self.outages: list[Outage] = []
        self._recent: deque[float] = deque()
        self._restarting: str | None = None
        self.t0 = time.monotonic()

    def takes(self, proc: NodeProcess, code: int) -> bool:
        """Whether this death is handled here (the node restarted); raises NodeDied
        when the node may not be restarted now."""
        if proc.name not in RESPAWNED:
            return False
        if self._restarting is not None:    # died again while it was brought back
            raise NodeDied(proc.name, code, f'died while being restarted; {proc.tail(3)}')
        now = time.monotonic()
        while self._recent and now - self._recent[0] > 60.0:
            self._recent.popleft()
        if len(self._recent) >= self.limit:
            raise NodeDied(proc.name, code, f'{len(self._recent)} restarts in the last '
                                            f'minute already (safety.outage.max_restarts_'
                                            f'per_minute {self.limit}); {proc.tail(3)}')
        self._recent.append(now)
        self._restart(proc, code, now)
        return True

    def _restart(self, proc: NodeProcess, code: int, now: float) -> None:
        outage = Outage(proc.name, cause_of(code), now - self.t0)
        self.outages.append(outage)
        self.log(f'bringup: node "{proc.name}" {outage.cause}; the robot side holds the arm; '
                 f'restarting it ({len(self._recent)} of {self.limit} a minute)')
        held = self.call('/plant/hold', 5.0)
        if held is None or not held[0]:
            raise NodeDied(proc.name, code, f'the robot side did not confirm the hold '
                                            f'({held}); ending the session')
        self._restarting = proc.name
        try:
            self._wait_gone(proc, code)
            self.supervisor.nodes.remove(proc)
            proc.close()
            kept = proc.stderr_path.with_name(f'{proc.name}.died-{len(self.outages)}.log')
            proc.stderr_path.rename(kept)
            spec = dataclasses.replace(proc.spec, parameters={
                **proc.spec.parameters, 'runtime.respawned': 'true'})
            self.supervisor.start(spec)
            self.manager.bring_up([proc.name])
        finally:
            self._restarting = None
        outage.back_s = time.monotonic() - self.t0
        self.log(f'bringup: node "{proc.name}" restarted and active after '
                 f'{outage.back_s - outage.died_s:.1f} s (its log before: {kept.name})')
        if self.auto_resume:
            self._resume(outage)
        else:
            self.log('bringup: the arm stays held until the operator resumes: '
                     'scripts/estop.py resume')

    def _wait_gone(self, proc: NodeProcess, code: int) -> None:
        deadline = time.monotonic() + GONE_TIMEOUT_S
        while proc.name in self.node_names():
            if time.monotonic() > deadline:
                raise NodeDied(proc.name, code, f'still in the graph {GONE_TIMEOUT_S:g} s after '
                                                f'its death: a new one would be a second '
                                                f'publisher; ending the session')
            self.manager.spin_for(0.1)

    def _resume(self, outage: Outage) -> None:
        deadline = time.monotonic() + RESUME_TIMEOUT_S
        answer = None
        while time.monotonic() < deadline:
            answer = self.call('/plant/resume', 5.0)
            if answer is not None and answer[0]:
                outage.resumed_s = time.monotonic() - self.t0
                outage.resumed_by = 'bringup (safety.outage.auto_resume)'
                self.log(f'bringup: resumed (safety.outage.auto_resume): {answer[1]}')
                return
            self.manager.spin_for(0.2)
        self.log(f'bringup: automatic resume refused for {RESUME_TIMEOUT_S:g} s ({answer}); '
                 f'the arm stays held: scripts/estop.py resume')


def outage_report(outages: list[Outage], plant_outages: list[dict] | None,
                  dt_s: float) -> list[dict]:
    """The summary's ``outages``: bringup's record of each death joined, in order, with
    the robot side's of each hold (ticks held, how far the arm moved)."""
    plant_outages = plant_outages or []
    out = []
    for i, o in enumerate(outages):
        held = plant_outages[i] if i < len(plant_outages) else {}
        ticks = held.get('ticks_held')
        out.append({'node': o.node, 'cause': o.cause, 'died_s': round(o.died_s, 3),
                    'restart_s': None if o.back_s is None else round(o.back_s - o.died_s, 3),
                    'resumed': held.get('tick_end') is not None,
                    'resumed_by': o.resumed_by or ('operator' if held.get('tick_end')
                                                   is not None else None),
                    'held_s': None if ticks is None else round(ticks * dt_s, 3),
                    'ticks_held': ticks, 'tick_start': held.get('tick_start'),
                    'tick_end': held.get('tick_end'),
                    'max_move_rad': held.get('max_move_rad')})
    return out


def describe_outages(outages: list[dict]) -> list[str]:
    lines = []
    for o in outages:
        held = (f"held {o['held_s']:.3f} s ({o['ticks_held']} ticks), resumed by "
                f"{o['resumed_by']}" if o['resumed'] else 'still held at the end')
        moved = '?' if o['max_move_rad'] is None else f"{o['max_move_rad']:.4f} rad"
        back = '?' if o['restart_s'] is None else f"{o['restart_s']:.1f} s"
        lines.append(f"outage: {o['node']} {o['cause']} at {o['died_s']:.1f} s: back in "
                     f"{back}, {held}; the arm moved {moved}")
    return lines

"""bringup's lifecycle manager, as nav2's: every managed node is driven through the
standard lifecycle services (``/<node>/change_state``, ``/<node>/get_state``), in
order: all configured, then activated in dependency order (the plant last: time
starts at its activation).  A transition that fails names the node and stops the
bringup."""
from __future__ import annotations

import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

__all__ = ['LifecycleError', 'LifecycleManager', 'activation_order']

# a node's activation waits (bounded by its runtime.ready_timeout_s, 30 s) for its
# connections, so the manager waits longer than that for the answer
CALL_TIMEOUT_S = 45.0
RETRY_S = 2.0
ORDER = ('recorder', 'reference', 'observer', 'controller', 'plant', 'live')


class LifecycleError(RuntimeError):
    pass


def activation_order(names) -> list[str]:
    """Readers before writers' starts: the recorder, then the control nodes, then
    the plant (which starts time), then the viewer."""
    names = set(names)
    return [n for n in ORDER if n in names] + sorted(names - set(ORDER))


class LifecycleManager:
    """``node``: an rclpy node of bringup's to call the services from; ``spin_for``:
    spins it for up to the given seconds (GraphMonitor.spin_for)."""

    def __init__(self, node, spin_for, check=lambda: None, call_timeout_s: float = CALL_TIMEOUT_S):
        self.node, self.spin_for, self.check = node, spin_for, check
        self.call_timeout_s = call_timeout_s
        self._clients: dict[tuple[str, str], object] = {}

    def _client(self, name: str, kind: str):
        key = (name, kind)
        if key not in self._clients:
            srv = ChangeState if kind == 'change_state' else GetState
            self._clients[key] = self.node.create_client(srv, f'/{name}/{kind}')
        return self._clients[key]

    def _ready(self, name: str, kind: str, deadline: float):
        client = self._client(name, kind)
        while not client.service_is_ready():
            self.check()
            if time.monotonic() > deadline:
                raise LifecycleError(f'{name}: no /{name}/{kind} service in time')
            self.spin_for(0.05)
        return client

    def state(self, name: str, timeout_s: float = 10.0) -> str:
        """The node's state label.  Re-asked every RETRY_S: a response sent before the
        server's response writer matched our reader is lost (Fast DDS says "failed to
        send response"), and get_state is safe to repeat."""
        deadline = time.monotonic() + timeout_s
        client = self._ready(name, 'get_state', deadline)
        while True:
            future = client.call_async(GetState.Request())
            retry = time.monotonic() + RETRY_S
            while not future.done() and time.monotonic() < min(retry, deadline):
                self.check()
                self.spin_for(0.05)
            if future.done():
                return future.result().current_state.label
            if time.monotonic() > deadline:
                raise LifecycleError(f'{name}: /{name}/get_state unanswered for {timeout_s:g} s')

    def change(self, name: str, transition: int, goal: str) -> None:
        """Ask once (a transition is not safe to repeat); if the answer is lost, the
        node's state says whether it reached ``goal``."""
        deadline = time.monotonic() + self.call_timeout_s
        client = self._ready(name, 'change_state', deadline)
        future = client.call_async(ChangeState.Request(transition=Transition(id=transition)))
        retry = time.monotonic() + RETRY_S
        while not future.done():
            self.check()
            self.spin_for(0.05)
            if time.monotonic() > retry:
                if self.state(name, max(deadline - time.monotonic(), RETRY_S)) == goal:
                    return                      # done; only its answer was lost
                retry = time.monotonic() + RETRY_S
            if time.monotonic() > deadline:
                raise LifecycleError(f'{name}: /{name}/change_state unanswered for '
                                     f'{self.call_timeout_s:g} s')
        if not future.result().success:
            raise LifecycleError(f'{name}: {goal!r} not reached, state {self.state(name)!r} '
                                 f'(see its log)')

    def bring_up(self, names, start_timeout_s: float = 60.0) -> None:
        """Configure every node, then activate them in :func:`activation_order`."""
        order = activation_order(names)
        for name in order:   # the processes may still be starting
            self.state(name, start_timeout_s)
        for name in order:
            self.change(name, Transition.TRANSITION_CONFIGURE, 'inactive')
        for name in order:
            self.change(name, Transition.TRANSITION_ACTIVATE, 'active')
            print(f'bringup: {name} active', flush=True)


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
ORDER = ('recorder', 'reference', 'observer', 'controller', 'plant', 'live')


class LifecycleError(RuntimeError):
    pass


def activation_order(names) -> list[str]:
    """Readers before writers' starts: the recorder, then the control nodes, then
    the plant (which starts time), then the viewer."""
    names = set(names)
    return [n for n in ORDER if n in names] + sorted(names - set(ORDER))


class LifecycleManager:
    """``node``: an rclpy node of bringup's to call the services from; ``spin``:
    spins it for up to the given seconds (GraphMonitor.spin_for)."""

    def __init__(self, node, spin, check=lambda: None, call_timeout_s: float = CALL_TIMEOUT_S):
        self.node, self.spin, self.check = node, spin, check
        self.call_timeout_s = call_timeout_s
        self._clients: dict[tuple[str, str], object] = {}

    def _client(self, name: str, kind: str):
        key = (name, kind)
        if key not in self._clients:
            srv = ChangeState if kind == 'change_state' else GetState
            self._clients[key] = self.node.create_client(srv, f'/{name}/{kind}')
        return self._clients[key]

    def _call(self, name: str, kind: str, request, timeout_s: float):
        client = self._client(name, kind)
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            self.check()
            if time.monotonic() > deadline:
                raise LifecycleError(f'{name}: no /{name}/{kind} service within '
                                     f'{timeout_s:g} s')
            self.spin(0.05)
        future = client.call_async(request)
        while not future.done():
            self.check()
            if time.monotonic() > deadline:
                raise LifecycleError(f'{name}: /{name}/{kind} unanswered for {timeout_s:g} s')
            self.spin(0.05)
        return future.result()

    def state(self, name: str, timeout_s: float = 10.0) -> str:
        return self._call(name, 'get_state', GetState.Request(), timeout_s).current_state.label

    def change(self, name: str, transition: int) -> None:
        request = ChangeState.Request(transition=Transition(id=transition))
        if not self._call(name, 'change_state', request, self.call_timeout_s).success:
            raise LifecycleError(f'{name}: transition {transition} failed in state '
                                 f'{self.state(name)!r} (see its log)')

    def bring_up(self, names, start_timeout_s: float = 60.0) -> None:
        """Configure every node, then activate them in :func:`activation_order`."""
        order = activation_order(names)
        for name in order:   # the processes may still be starting
            self._call(name, 'get_state', GetState.Request(), start_timeout_s)
        for name in order:
            self.change(name, Transition.TRANSITION_CONFIGURE)
        for name in order:
            self.change(name, Transition.TRANSITION_ACTIVATE)
            print(f'bringup: {name} active', flush=True)


"""The operator console: engage and reset the e-stop, and show every node's state.

These machines have no ``ros2`` command line, and an e-stop must be reachable without
writing code.  ``scripts/estop.py engage|reset|status`` talks to the running graph in
its domain, with discovery on this host as bringup keeps it:

* ``engage``: ``true`` on /rehab/estop (latched: a node that joins later still gets
  it); every node that offers ``~/reset_estop`` latches its stop.
* ``reset``: each node's ``~/reset_estop`` (allowed only at rest,
  rehab_safety.estop); each answer is printed.
* ``resume``: each ``~/resume`` (the robot side's, ``/plant/resume``): releases the arm
  held after an outage (a node died and bringup restarted it; rehab_bringup.respawn),
  allowed only at rest; the controller then re-enters from the held arm;
* ``status``: every managed node's lifecycle state and its safety level and message
  from /rehab/safety_state.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.srv import GetState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rehab_msgs_py import topics

__all__ = ['engage', 'reset', 'resume', 'status']

LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'      # rmw's name of a node not discovered yet


def _services(node, suffix: str, wait_s: float) -> list[str]:
    """Names of the services ending in ``suffix``, after discovery had ``wait_s``."""
    deadline = time.monotonic() + wait_s
    found: list[str] = []
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        found = sorted(n for n, _ in node.get_service_names_and_types() if n.endswith(suffix))
    return found


def _call(node, srv_type, name: str, timeout_s: float):
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout_s):
        return None
    future = client.call_async(srv_type.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    return future.result() if future.done() else None


def engage(node, wait_s: float = 2.0, on_sent: Callable[[], None] = lambda: None
           ) -> list[str]:
    """Send the e-stop (``on_sent`` is called at once); then the names of the nodes that
    read it (its subscribers), as discovery finds them for ``wait_s``."""
    publisher = node.create_publisher(Bool, topics.ESTOP, topics.QOS_LATCHED)
    deadline = time.monotonic() + wait_s
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    publisher.publish(Bool(data=True))
    on_sent()
    # latched: a reader discovered later still takes it, so the stop goes out at once,
    # and the list of its readers has wait_s to fill in.  Not less: the first reader
    # matched does not mean the others are known (a fresh-clone make test, quiet: the list
    # closed 0.5 s after the first match, without the controller).  A reader whose name is not
    # discovered yet is listed as _NODE_NAME_UNKNOWN_ (CI, loaded: "read by
    # _NODE_NAME_UNKNOWN_, controller"): up to wait_s more for its name.
    end, give_up = time.monotonic() + wait_s, time.monotonic() + 2 * wait_s

    def readers() -> list[str]:
        return sorted(i.node_name for i in node.get_subscriptions_info_by_topic(topics.ESTOP)
                      if i.node_name != node.get_name())
    while time.monotonic() < end or (UNKNOWN_NODE in readers()
                                     and time.monotonic() < give_up):
        rclpy.spin_once(node, timeout_sec=0.05)
    return readers()


def reset(node, wait_s: float = 2.0) -> dict[str, str]:
    """Ask every ``~/reset_estop``; {service: its answer}."""
    return _trigger_all(node, '/reset_estop', wait_s)


def resume(node, wait_s: float = 2.0) -> dict[str, str]:
    """Ask every ``~/resume`` (the robot side's outage hold); {service: its answer}."""
    return _trigger_all(node, '/resume', wait_s)


def _trigger_all(node, suffix: str, wait_s: float) -> dict[str, str]:
    answers = {}
    for name in _services(node, suffix, wait_s):
        result = _call(node, Trigger, name, 5.0)
        answers[name] = ('no answer' if result is None else
                         f'{"done" if result.success else "refused"}: {result.message}')
    return answers


def status(node, wait_s: float = 2.0) -> dict[str, dict]:
    """{node: {'state': lifecycle label, 'safety': 'LEVEL: message'}}."""
    latest: dict[str, str] = {}

    def on_safety(msg: DiagnosticArray) -> None:
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)   # a byte
            latest[s.name] = f'{LEVELS.get(level, level)}: {s.message}'
    node.create_subscription(DiagnosticArray, topics.SAFETY_STATE, on_safety,
                             topics.QOS_LATCHED)
    nodes = {}
    for name in _services(node, '/get_state', wait_s):
        owner = name.rsplit('/', 1)[0].lstrip('/')
        result = _call(node, GetState, name, 5.0)
        nodes[owner] = {'state': 'no answer' if result is None
                        else result.current_state.label}
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    for owner, info in nodes.items():
        info['safety'] = next((v for k, v in latest.items() if owner in k), 'no report')
    return nodes

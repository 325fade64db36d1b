"""/diagnostics and the latched /rehab/safety_state, in the shape of
diagnostic_updater: a status (level, message) with key/values, published once a
second (so it repeats while it lasts) and at once when the safety state changes."""
from __future__ import annotations

from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from rehab_msgs_py import topics
from rehab_node_base.counters import Counters

__all__ = ['Diagnostics', 'safety_status', 'with_rejections']

Status = tuple[bytes, str]


def safety_status(side, second_publishers: dict, events: list[dict], note: str = '') -> Status:
    """(level, message) of a node's safety, diagnostic_msgs conventions: ERROR for a
    stop (e-stop, safe stop), a second publisher or a measurement in doubt; WARN for a
    watchdog trip; else OK.  ``side``: a rehab_safety.side.SafetySide or None."""
    stop = side.stop_status() if side is not None else None
    if stop is not None:
        return DiagnosticStatus.ERROR, stop + note
    if second_publishers:
        return DiagnosticStatus.ERROR, '; '.join(
            f'second publisher on {t}: {n}' for t, n in second_publishers.items())
    doubt = [e['reason'] for e in events if e['kind'] == 'measurement_doubt']
    if doubt:
        return DiagnosticStatus.ERROR, doubt[0]
    trip = side.watchdog_status() if side is not None else None
    if trip is not None:
        return DiagnosticStatus.WARN, trip
    return DiagnosticStatus.OK, 'ok'


def with_rejections(status: Status, rejected: dict[str, int]) -> Status:
    """The /diagnostics status: the safety status, and WARN naming the rejected
    messages where that is OK or WARN."""
    level, message = status
    if level == DiagnosticStatus.ERROR or not rejected:
        return level, message
    text = 'rejected messages: ' + ', '.join(f'{t} ({n})' for t, n in sorted(rejected.items()))
    return DiagnosticStatus.WARN, text if message == 'ok' else f'{message}; {text}'


class Diagnostics:
    """``status``: the node's safety status now; ``values``: its own key/values."""

    def __init__(self, node, counters: Counters, status: Callable[[], Status],
                 values: Callable[[], dict], clock):
        self.node, self.counters = node, counters
        self.status, self.values = status, values
        self._diag_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._safety_pub = node.create_publisher(DiagnosticArray, topics.SAFETY_STATE,
                                                 topics.QOS_LATCHED)
        self._last: Status | None = None
        self._timers = [node.create_timer(1.0, self.publish, clock=clock),
                        node.create_timer(0.05, self.force_update, clock=clock)]

    def force_update(self) -> None:
        """On a change of the safety status: publish it on the latched
        /rehab/safety_state (a console that subscribes later gets it at once), and
        /diagnostics now, not at the next 1 Hz beat."""
        state = self.status()
        if state == self._last:
            return
        first = self._last is None
        self._last = state
        self._safety_pub.publish(self._array(*state, values={}))
        if not first:
            self.publish()

    def publish(self) -> None:
        rejected, counters = self.counters.snapshot()
        values = {'rejected_total': sum(rejected.values())}
        values.update({f'rejected{t}': n for t, n in rejected.items()})
        values.update(counters)
        values.update(self.values())
        self._diag_pub.publish(self._array(*with_rejections(self.status(), rejected),
                                           values=values))

    def destroy(self) -> None:
        for timer in self._timers:
            self.node.destroy_timer(timer)
        self.node.destroy_publisher(self._diag_pub)
        self.node.destroy_publisher(self._safety_pub)

    def _array(self, level: bytes, message: str, values: dict) -> DiagnosticArray:
        status = DiagnosticStatus(
            level=level, name=f'rehab/{self.node.get_name()}', hardware_id='rehab',
            message=message,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

"""Tier 3: garbage CDR bytes on every topic a node subscribes to, over DDS.

A raw publisher (``publish(bytes)``) sends bytes that are no valid CDR of the topic's
type to each subscription the node itself shows in the graph
(get_subscriber_names_and_types_by_node), with the QoS that subscription asked for.
Typed subscriptions would drop these silently (rmw_fastrtps fails the take, no
callback runs), so RehabNode deserializes them itself: every garbage message must
be counted per topic (``rejected<topic>`` on /diagnostics) and the node must live on.
"""
from __future__ import annotations

import importlib

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.qos import QoSProfile

from graphutil import RosTester, diagnostics_of, interrupt, start_node
from rehab_msgs_py import topics

pytestmark = pytest.mark.graph

# no valid CDR of any of our types (each has at least one field): an encapsulation
# header alone, truncated headers.  (A header and 4 bytes would be a valid
# std_msgs/Bool: garbage that parses is the decoders' job, tests/test_fuzz_decoders.py.)
GARBAGE = [b'\x00\x01\x00\x00', b'\x00\x01', b'\x00\x01\x00']

NODES = {
    'plant': ('rehab_robot.node', {}),
    'observer': ('rehab_observer.node', {}),
    'controller': ('rehab_controller.node', {'run.mode': 'model_based'}),
    'reference': ('rehab_controller.reference_node', {}),
    'reference_wall': ('rehab_controller.reference_node', {'runtime.clock': 'wall'}),
}


def _subscriptions(t: RosTester, node: str, expected: set[str]) -> dict[str, str]:
    """topic -> type of the node's own subscriptions, once discovery shows the expected
    ones (a count would return early: a node may subscribe to more than we expect)."""
    found: dict[str, str] = {}

    def seen() -> bool:
        try:
            found.update({name: types[0] for name, types in
                          t.node.get_subscriber_names_and_types_by_node(node, '/')})
        except Exception:  # noqa: BLE001 - the node is not discovered yet
            return False
        return expected <= set(found)
    assert t.spin_until(seen, 60.0), f'{node} subscriptions not seen: {found}'
    return found


def get_message(type_name: str):
    """'std_msgs/msg/Bool' -> the class (rosidl_runtime_py is not in the wheels)."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _publisher_like(t: RosTester, node: str, topic: str, type_name: str):
    """A publisher of ``topic`` with the QoS ``node``'s subscription asked for."""
    info = next(i for i in t.node.get_subscriptions_info_by_topic(topic)
                if i.node_name == node)
    qos = QoSProfile(depth=10, reliability=info.qos_profile.reliability,
                     durability=info.qos_profile.durability)
    return t.node.create_publisher(get_message(type_name), topic, qos)


EXPECTED_TOPICS = {
    'plant': {topics.COMMANDS, topics.ESTOP},
    'observer': {topics.JOINT_STATES},
    'controller': {topics.JOINT_STATES, topics.REFERENCE, topics.WRENCH, topics.ESTOP},
    'reference': {topics.CLOCK},
    'reference_wall': {topics.JOINT_STATES},
}


@pytest.mark.parametrize('case', sorted(NODES))
def test_garbage_cdr_on_every_subscribed_topic_is_counted_and_survived(case, domain_id):
    module, params = NODES[case]
    node = 'reference' if case.startswith('reference') else case
    proc = start_node(module, domain_id, params)
    t = RosTester(domain_id)
    try:
        diag = t.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        subs = _subscriptions(t, node, EXPECTED_TOPICS[case])
        assert EXPECTED_TOPICS[case] <= set(subs), subs
        pubs = {topic: _publisher_like(t, node, topic, type_name)
                for topic, type_name in sorted(subs.items())}
        for topic, pub in pubs.items():
            assert t.wait_for_subscribers(pub), topic
        print(f'{case}: garbage on {sorted(subs)}')
        # one variant on every topic per round, then wait until the node counted it:
        # a KEEP_LAST 1 reader (the latched topics) keeps only the newest sample
        for n, raw in enumerate(GARBAGE, start=1):
            for topic, pub in pubs.items():
                pub.publish(raw)
                assert pub.wait_for_all_acked(Duration(seconds=10.0)), topic

            def counted(n=n) -> bool:
                values = diagnostics_of(diag, node)
                return all(values.get(f'rejected{topic}') == str(n) for topic in subs)
            assert t.spin_until(counted, 20.0), (n, diagnostics_of(diag, node))
        values = diagnostics_of(diag, node)
        assert values['rejected_total'] == str(len(GARBAGE) * len(subs))
        # each with a named reason: MalformedMessageError, or ShapeError where a raw
        # command of impossible size is refused before deserializing (topics.RawDecoder)
        reasons = {k: int(v) for k, v in values.items() if k.startswith('rejected.')}
        assert set(reasons) <= {'rejected.MalformedMessageError', 'rejected.ShapeError'}
        assert sum(reasons.values()) == len(GARBAGE) * len(subs), reasons
        assert proc.poll() is None, f'{node} died of garbage'
    finally:
        t.close()
        out = interrupt(proc)
    assert 'Traceback' not in (out or ''), out

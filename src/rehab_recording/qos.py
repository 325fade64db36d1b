"""QoS for the bag: what our publishers offer (used when the graph cannot tell) and an
rclpy profile as rosbags' Qos (metadata.yaml's offered_qos_profiles)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from rehab_msgs_py import topics
from rehab_recording.topic_table import TopicSpec

__all__ = ['bag_qos', 'offered_qos']

INFINITE_NS = 2 ** 63 - 1
_DIAG_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


def offered_qos(spec: TopicSpec, clock: str) -> QoSProfile:
    """The QoS our publishers of this topic offer (used when the graph cannot tell)."""
    if spec.offered == 'clock':
        return topics.QOS_CLOCK
    if spec.offered == 'latched':
        return topics.QOS_LATCHED
    if spec.offered == 'diagnostics':
        return _DIAG_QOS
    data_qos = getattr(topics, 'data_qos', None)
    return data_qos(clock) if data_qos is not None else topics.QOS_DATA

def _qos_time(duration) -> QosTime:
    ns = int(getattr(duration, 'nanoseconds', 0))
    ns = min(max(ns, 0), INFINITE_NS)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags' Qos (what metadata.yaml calls offered_qos_profiles)."""
    def enum(target, value, default):
        try:
            return target[value.name]
        except (KeyError, AttributeError):
            return default
    return Qos(
        history=enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


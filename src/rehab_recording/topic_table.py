"""The recorder's topic table: every topic of the contract, with its type, durability,
whether it is per tick (and whose), how its tick stamp is read, and what QoS its
publishers offer."""
from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from rehab_msgs_py import topics

__all__ = ['TABLE', 'TOPIC_TABLE', 'TopicSpec']


@dataclass(frozen=True)
class TopicSpec:
    name: str
    msgtype: str              # ROS 2 type name as rosbag2 writes it
    cls: type                 # rclpy message class (for the raw subscription)
    latched: bool = False     # TRANSIENT_LOCAL
    per_tick: str = ''        # '' | 'plant' (published by the plant each tick) | 'graph'
    stamp: str = ''           # how to read the tick stamp: 'header' | 'command' | ''
    offered: str = 'data'     # what our publishers offer (the contract): see offered_qos()


TOPIC_TABLE: tuple[TopicSpec, ...] = (
    TopicSpec(topics.CLOCK, 'rosgraph_msgs/msg/Clock', Clock, per_tick='plant',
              stamp='header', offered='clock'),
    TopicSpec(topics.JOINT_STATES, 'sensor_msgs/msg/JointState', JointState, per_tick='plant',
              stamp='header'),
    TopicSpec(topics.GROUND_TRUTH, 'sensor_msgs/msg/JointState', JointState, per_tick='plant',
              stamp='header'),
    TopicSpec(topics.WRENCH, 'geometry_msgs/msg/WrenchStamped', WrenchStamped,
              per_tick='plant', stamp='header'),
    TopicSpec(topics.REFERENCE, 'trajectory_msgs/msg/JointTrajectory', JointTrajectory),
    TopicSpec(topics.OBSERVER_STATES, 'sensor_msgs/msg/JointState', JointState,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.COMMANDS, 'std_msgs/msg/Float64MultiArray', Float64MultiArray,
              per_tick='graph', stamp='command'),
    TopicSpec(topics.CONTROLLER_STATUS, 'sensor_msgs/msg/JointState', JointState,
              per_tick='graph', stamp='header'),
    TopicSpec(topics.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
              offered='diagnostics'),
    TopicSpec(topics.ESTOP, 'std_msgs/msg/Bool', Bool, latched=True, offered='latched'),
    TopicSpec(topics.RUN_INFO, 'std_msgs/msg/String', String, latched=True,
              offered='latched'),
    TopicSpec(topics.SAFETY_STATE, 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
              latched=True, offered='latched'),
)
TABLE = {spec.name: spec for spec in TOPIC_TABLE}

"""The ROS-free half of the topic contract: names, message types, time and labels.

Bag analysis and offline tools read this without importing rclpy; the nodes get it
through :mod:`rehab_msgs_py.topics`, which adds QoS and the message conversions.
"""
from __future__ import annotations

__all__ = [
    'JOINT_NAMES', 'JOINT_STATES', 'REFERENCE', 'OBSERVER_STATES', 'COMMANDS', 'WRENCH',
    'GROUND_TRUTH', 'CONTROLLER_STATUS', 'CLOCK', 'DIAGNOSTICS', 'ESTOP', 'HOLD', 'RUN_INFO',
    'SAFETY_STATE', 'ROBOT_DESCRIPTION', 'TRANSFORMS_CHANNEL', 'STATUS_FIELDS', 'STAMP_LABEL',
    'REFERENCE_HORIZON_TICKS',
    'REFERENCE_RESEND_TICKS', 'MESSAGE_TYPES', 'parse_stamp_label', 'tick_from_ns',
    'tick_time_s',
]

JOINT_NAMES = ('joint1', 'joint2')

JOINT_STATES = '/joint_states'
REFERENCE = '/reference'
OBSERVER_STATES = '/observer/joint_states'
COMMANDS = '/effort_controller/commands'
WRENCH = '/interaction_wrench'
GROUND_TRUTH = '/plant/ground_truth'
CONTROLLER_STATUS = '/controller/status'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
ESTOP = '/rehab/estop'
# the robot side holds the arm after an outage (a node of the graph died) until the
# operator resumes (``/plant/resume``): true while held, latched, sent on every change
HOLD = '/rehab/hold'
RUN_INFO = '/rehab/run_info'
# each node's safety state (a DiagnosticArray of one status, as on /diagnostics),
# latched and sent on every change: a console that subscribes late still sees a stop
SAFETY_STATE = '/rehab/safety_state'
# The live view's 3D scene: the URDF (a ROS topic, latched) and the link transforms (a
# Foxglove channel of the viewer's WebSocket, foxglove.FrameTransforms; no ROS topic).
ROBOT_DESCRIPTION = '/robot_description'
TRANSFORMS_CHANNEL = '/tf'

# ROS 2 type of every topic, as rosbag2 writes it into a bag.
MESSAGE_TYPES = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    GROUND_TRUTH: 'sensor_msgs/msg/JointState',
    WRENCH: 'geometry_msgs/msg/WrenchStamped',
    REFERENCE: 'trajectory_msgs/msg/JointTrajectory',
    OBSERVER_STATES: 'sensor_msgs/msg/JointState',
    COMMANDS: 'std_msgs/msg/Float64MultiArray',
    CONTROLLER_STATUS: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    ESTOP: 'std_msgs/msg/Bool',
    HOLD: 'std_msgs/msg/Bool',
    RUN_INFO: 'std_msgs/msg/String',
    SAFETY_STATE: 'diagnostic_msgs/msg/DiagnosticArray',
}

# /controller/status data layout (also written into the message's layout labels).
STATUS_FIELDS = ('t_s', 'z1_1', 'z1_2', 'z2_1', 'z2_2', 'weight_norm_1', 'weight_norm_2',
                 'nn_torque_1', 'nn_torque_2', 'torque_raw_1', 'torque_raw_2', 'saturated',
                 'faulted', 'velocity_used_1', 'velocity_used_2')

# /reference is a JointTrajectory horizon: the points of the next 100 ticks, re-sent
# every 50 ticks (sim clock: when /clock reaches the tick; wall clock: a timer).
REFERENCE_HORIZON_TICKS = 100
REFERENCE_RESEND_TICKS = 50

# Float64MultiArray has no header: a command carries the stamp of the sample it
# answers in layout.dim[0].label as 'stamp_ns=<int>'.
STAMP_LABEL = 'stamp_ns='


def parse_stamp_label(label: str) -> int | None:
    """The sample stamp [ns] in a command's label; None if the label carries none.

    Raises
    ------
    ValueError
        If the label starts with ``stamp_ns=`` but what follows is not a decimal
        integer in [0, 2**63) (a ROS time in ns): huge, negative or non-numeric
        labels are refused here, before any arithmetic can overflow.
    """
    if not label.startswith(STAMP_LABEL):
        return None
    digits = label[len(STAMP_LABEL):]
    if not (digits.isascii() and digits.isdigit() and len(digits) <= 19):
        raise ValueError(f'stamp_ns: expected a decimal integer, got {digits[:40]!r}')
    stamp = int(digits)
    if stamp >= 2 ** 63:
        raise ValueError(f'stamp_ns: expected < 2**63, got {digits}')
    return stamp


def tick_from_ns(ns: int, origin_ns: int, dt_ns: int) -> int:
    """Tick index of a stamp; stamps are t_k = origin + k dt (rounded to 1 ns)."""
    return int(round((ns - origin_ns) / dt_ns))


def tick_time_s(tick: int, dt_s: float) -> float:
    """t_k [s]; every component computes time from the tick index this one way."""
    return tick * dt_s

"""The robot side's outage hold over ROS: ``~/hold``, ``~/resume`` and /rehab/hold.

bringup's supervisor calls ``/plant/hold`` when a node of the graph dies; the robot
side then holds the arm (rehab_robot.robot_run.RobotRun.hold_outage) until
``/plant/resume`` (std_srvs/Trigger: the operator's ``scripts/estop.py resume``, or
bringup itself where ``safety.outage.auto_resume`` allows it), which is refused unless
the arm is at rest.  /rehab/hold (std_msgs/Bool, latched) says whether it holds, so
the controller keeps its law frozen meanwhile, a restarted one from its first step,
and re-enters from the held arm on the resume (rehab_controller.reentry).
"""
from __future__ import annotations

from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from rehab_msgs_py import topics

__all__ = ['OutageServices']

OUTAGE_REASON = 'a node of the graph died (bringup): held until resumed'


class OutageServices:
    def __init__(self, node, run):
        self.node, self.run = node, run
        self.pub = node.create_publisher(Bool, topics.HOLD, topics.QOS_LATCHED)
        self.pub.publish(Bool(data=False))
        node.create_service(Trigger, '~/hold', self._on_hold)
        node.create_service(Trigger, '~/resume', self._on_resume)

    def _on_hold(self, request, response):
        newly = self.run.hold_outage(OUTAGE_REASON)
        if newly:
            self.node.get_logger().error('outage: holding the arm until resumed from the '
                                         'console (scripts/estop.py resume)')
            self.pub.publish(Bool(data=True))
            self.node.diagnostics.force_update()
        response.success, response.message = True, 'held' if newly else 'already held'
        return response

    def _on_resume(self, request, response):
        response.success, response.message = self.run.resume()
        if response.success and response.message != 'not held':
            self.node.get_logger().warning(f'outage hold released: {response.message}')
            self.pub.publish(Bool(data=False))
            self.node.diagnostics.force_update()
        self.node.get_logger().info(f'resume: {response.message}')
        return response

"""The MuJoCo arm's driver node: the driver contract over ROS 2, for the MuJoCo plant.

Runs under the node name ``plant`` (it takes the simulated plant's place in the graph
and its parameter section: ``bringup.py --plant mujoco``).  Publishes /joint_states
(positions; velocities only with a velocity sensor, i.e. in the model-based and
state-feedback modes), the handle force sensor's /interaction_wrench and the
simulator's /plant/ground_truth (only while read), /clock with the sim clock, and
/rehab/run_info at the end; consumes /effort_controller/commands as ros2_control's
JointGroupEffortController named ``effort_controller`` would.  QoS and stamps are the
contract's (rehab_msgs_py.topics).  The run itself (clamp, own stop, watchdog, limits,
lockstep matching, the absolute wall schedule, the log) is
rehab_mujoco.driver_run; the topics, the command intake and the wall loop are the
node base's ArmSide (rehab_node_base.arm_side, shared with the simulated plant's
node), as are the e-stop topic, ``~/reset_estop`` and its latch, and the
second-publisher check.

    python -m rehab_mujoco.driver_node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

from typing import NoReturn

from rehab_mujoco.driver_run import MujocoDriverRun
from rehab_node_base.arm_side import ArmSide
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node

NODE_NAME = 'plant'       # the driver stands where the simulated plant stands


class MujocoDriverNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.started = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.run = MujocoDriverRun(cfg, self.clock_mode)
        self.safety_side = self.run
        self.arm = ArmSide(self, self.run, self.publish_sample)
        self.offer_estop()
        self.get_logger().info(
            f'MuJoCo arm, effects {cfg.plant.mujoco.effects}: {cfg.run.mode} / '
            f'{cfg.run.scenario}, {cfg.ticks} ticks, clock {self.clock_mode}')

    def activate(self) -> None:
        self.arm.activate()     # time starts (rehab_node_base.arm_side)

    def deactivate(self) -> None:
        self.run.guard.latch('driver deactivated (lifecycle)', self.run.plant.t_s)
        self.diagnostics.force_update()

    def publish_sample(self) -> None:
        """Sample tick k and publish it, stamped with its nominal sampling instant."""
        stamp, position, velocity, force = self.run.next_sample()
        plant = self.run.plant
        self.arm.publish(stamp, position, velocity, force, plant.position_rad,
                         plant.velocity_radps)

    def diagnostic_values(self) -> dict:
        return self.run.diagnostics()

    def write_results(self) -> None:
        self.arm.write_results()


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, MujocoDriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

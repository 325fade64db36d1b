"""The robot side's node: the driver contract over ROS 2, for any hardware backend.

Runs under the node name ``plant`` (where the robot stands in the graph) with the
backend of ``runtime.backend`` (``bringup.py --plant sim|mujoco|canopen|pkg.mod:Class``;
rehab_hardware.interface).  Publishes /joint_states (positions; velocities only with a
velocity sensor and in the model-based and state-feedback modes), /interaction_wrench,
a simulator's /plant/ground_truth (only while read), /clock with the sim clock, and
/rehab/run_info at the end; consumes /effort_controller/commands as ros2_control's
JointGroupEffortController named ``effort_controller`` would.  The run (guard, stop,
watchdog, limits, lockstep matching, the absolute wall schedule, the log) is
rehab_robot.robot_run; the topics, the command intake and the wall loop are
rehab_robot.arm_side; the e-stop topic, ``~/reset_estop`` and its latch, the
second-publisher check and /diagnostics are the node base's; the outage hold
(``~/hold``, ``~/resume``, /rehab/hold) is rehab_robot.outage.

A managed node (rehab_node_base.managed): time starts at its activation, once our
writers see the readers in ``runtime.expect_readers`` (``topic=count,...``, from
bringup, which knows the graph); run alone, once someone reads /joint_states.

    python -m rehab_robot.node --ros-args --params-file config/rehab.yaml \\
        -p runtime.backend:=mujoco
"""
from __future__ import annotations

from typing import NoReturn

from rehab_config.errors import ConfigError
from rehab_hardware.interface import load_backend
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node
from rehab_robot.arm_side import ArmSide
from rehab_robot.outage import OutageServices
from rehab_robot.robot_run import LOG_COLUMNS, RobotRun

NODE_NAME = 'plant'


class RobotNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.started = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        try:
            backend = load_backend(self.rt.backend)
        except ValueError as err:
            raise ConfigError(f'runtime.backend: {err}') from err
        self.run = RobotRun(cfg, self.clock_mode, backend,
                            self.run_log.tick_log(cfg.ticks, LOG_COLUMNS))
        self.safety_side = self.run
        self.arm = ArmSide(self, self.run, self.publish_sample)
        # the wall loop takes the e-stop at every tick itself (rehab_node_base.estop_input)
        self.offer_estop(polled=self.clock_mode == 'wall')
        self.outage = OutageServices(self, self.run)   # ~/hold, ~/resume, /rehab/hold
        self.get_logger().info(
            f'backend {backend.name}: {cfg.run.mode} / {cfg.run.scenario}, {cfg.ticks} '
            f'ticks, clock {self.clock_mode}, velocity sensor '
            f'{"on" if self.arm.velocity_sensor else "off"}')

    def activate(self) -> None:
        self.arm.activate()     # time starts (rehab_robot.arm_side)

    def deactivate(self) -> None:
        """The category-1 stop: the arm is braked to rest and held, to the end of the
        run, whatever commands come (docs/guides/safety.md)."""
        self.run.guard.latch_stop('plant deactivated (lifecycle)', self.run.t_s)
        self.diagnostics.force_update()

    def publish_sample(self) -> None:
        """Sample tick k and publish it."""
        stamp, r = self.run.next_sample()
        if self.run.new_watchdog_trip():                     # wall clock only
            self.get_logger().error(f'no fresh command for more than '
                                    f'{self.run.guard.timeout_ticks} ticks: the robot '
                                    f'stops the arm by itself')
        true_q = r.position_rad if r.true_position_rad is None else r.true_position_rad
        true_dq = self.run.sensed_velocity_radps if r.true_velocity_radps is None \
            else r.true_velocity_radps
        self.arm.publish(stamp, r.position_rad, r.velocity_radps, r.force_n, true_q, true_dq)

    def diagnostic_values(self) -> dict:
        return self.run.diagnostics()

    def write_results(self) -> None:
        self.arm.write_results()


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, RobotNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

"""Simulated plant node: the reference implementation of the hardware-driver contract.

Publishes /joint_states (positions; velocities only with a velocity sensor, i.e.
in the model-based and state-feedback modes), /interaction_wrench, the simulator's
/plant/ground_truth and, with the sim clock, /clock.  Consumes
/effort_controller/commands exactly as ros2_control's JointGroupEffortController
named ``effort_controller`` would.  The run itself (robot, guard, log, lockstep
matching, zero-order hold) is rehab_plant.plant_run; the wall-clock schedule is
rehab_plant.wall_schedule.  ``runtime.clock``: ``sim`` is the deterministic lockstep
(publish sample k, wait for the command answering it, apply, repeat); ``wall`` an
absolute 1 kHz schedule with the newest command held.  The topics, the command
intake and the wall loop are rehab_node_base.arm_side.

A managed node (rehab_node_base.managed): time starts at its activation, once our
writers see the readers in ``runtime.expect_readers`` (``topic=count,...``, from
bringup, which knows the graph); run alone, once someone reads /joint_states.

Run alone:  python -m rehab_plant.node --ros-args --params-file config/rehab.yaml
"""
from __future__ import annotations

from typing import NoReturn

from rehab_node_base.arm_side import ArmSide
from rehab_node_base.node import RehabNode
from rehab_node_base.process import run_node
from rehab_plant.plant_run import PlantRun

NODE_NAME = 'plant'


class PlantNode(RehabNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.started = False

    def configure(self) -> None:
        super().configure()
        cfg = self.cfg
        self.run = PlantRun(cfg, self.clock_mode)
        self.safety_side = self.run
        self.arm = ArmSide(self, self.run, self.publish_sample)
        self.offer_estop()
        self.get_logger().info(
            f'{cfg.run.mode} / {cfg.run.scenario}, {cfg.ticks} ticks, clock {self.clock_mode}, '
            f'velocity sensor {"on" if self.arm.velocity_sensor else "off"}')

    def activate(self) -> None:
        self.arm.activate()     # time starts (rehab_node_base.arm_side)

    def deactivate(self) -> None:
        """The category-1 stop: the arm is braked to rest and held, to the end of the
        run, whatever commands come (docs/guides/safety.md)."""
        self.run.guard.latch_stop('plant deactivated (lifecycle)', self.run.plant.t_s)
        self.diagnostics.force_update()

    def publish_sample(self) -> None:
        """Sample tick k and publish it."""
        stamp, m, true_q, true_dq = self.run.next_sample()
        if self.run.new_watchdog_trip():                     # wall clock only
            self.get_logger().error(f'no fresh command for more than '
                                    f'{self.run.guard.timeout_ticks} ticks: the plant stops '
                                    f'the arm by itself')
        self.arm.publish(stamp, m.position_rad, m.velocity_radps, m.force_n, true_q, true_dq)

    def diagnostic_values(self) -> dict:
        return self.run.diagnostics()

    def write_results(self) -> None:
        self.arm.write_results()


def main(args=None) -> NoReturn:
    return run_node(NODE_NAME, PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())

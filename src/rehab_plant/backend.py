"""The simulated arm as a backend of the robot side (rehab_hardware.interface).

Reads the simulated plant's sensors and integrates its dynamics (10) over each tick
it is written, with the emulated actuation latency (``run.latency_ms``).  Its own
gravity model is the nominal one (Table 1): what a real robot's vendor model is.
"""
from __future__ import annotations

import numpy as np

from rehab_hardware.interface import HardwareInterface, Reading
from rehab_plant.actuation import ActuationDelay
from rehab_plant.dynamics import TwoLinkArm
from rehab_plant.plant import SimulatedPlant, apply

__all__ = ['SimulatedArm']


class SimulatedArm(HardwareInterface, name='sim', lockstep_capable=True):
    def on_configure(self, cfg) -> None:
        self.plant = SimulatedPlant.from_config(cfg)
        self.delay = ActuationDelay.from_config(cfg)
        self.gravity = TwoLinkArm(cfg.robot).gravity

    def read(self, t_s: float) -> Reading:
        p = self.plant
        true_q, true_dq = p.position_rad, p.velocity_radps
        m = p.sample()
        return Reading(m.position_rad, m.velocity_radps, m.force_n, true_q, true_dq)

    def write(self, torque_nm: np.ndarray) -> None:
        apply(self.plant, self.delay, torque_nm)

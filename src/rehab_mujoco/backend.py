"""The MuJoCo arm as a backend of the robot side (rehab_hardware.interface).

An independent physics engine with the non-ideal effects of ``plant.mujoco``; its own
gravity model is MuJoCo's bias force of the true arm (payload and mass error
included), as a driver that knows its arm would have.
"""
from __future__ import annotations

import numpy as np

from rehab_hardware.interface import HardwareInterface, Reading
from rehab_mujoco.description_gravity import model_gravity
from rehab_mujoco.plant import MujocoPlant

__all__ = ['MujocoArm']


class MujocoArm(HardwareInterface, name='mujoco', lockstep_capable=True):
    def on_configure(self, cfg) -> None:
        self.plant = MujocoPlant.from_config(cfg)
        self.dt_s = cfg.dt_s
        self.gravity = model_gravity(self.plant.model)

    def read(self, t_s: float) -> Reading:
        p = self.plant
        true_q, true_dq = p.position_rad, p.velocity_radps
        y1, y2, f1, f2 = p.sample_values()
        return Reading(np.array((y1, y2)), true_dq, np.array((f1, f2)), true_q, true_dq)

    def write(self, torque_nm: np.ndarray) -> None:
        self.plant.step(((self.dt_s, torque_nm),))

    def report(self) -> dict:
        return {'effects': {k: np.asarray(v).tolist() for k, v in self.plant.effects}}

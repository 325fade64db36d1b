"""G(q) of the robot description, computed by MuJoCo as a library (no simulation).

The robot side's stop compensates gravity.  A backend that gives no ``gravity(q)`` of
its own gets this one: the URDF of ``robot`` (rehab_mujoco.robot_description), whose
bias force at zero velocity is G(q).  MuJoCo reads any URDF, so a user's own arm only
needs its description.
"""
from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from rehab_config.schema import RobotParams, SafetyParams
from rehab_mujoco.robot_description import urdf_from_config

__all__ = ['description_gravity', 'model_gravity']


def model_gravity(model: mujoco.MjModel) -> Callable[[np.ndarray], np.ndarray]:
    """q (2,) [rad] -> G(q) (2,) [N m] of ``model``: its bias force at rest."""
    data = mujoco.MjData(model)

    def gravity(q: np.ndarray) -> np.ndarray:
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        return data.qfrc_bias.copy()
    return gravity


def description_gravity(robot: RobotParams, safety: SafetyParams
                        ) -> Callable[[np.ndarray], np.ndarray]:
    """G(q) of the robot description of ``robot`` (the nominal arm, Table 1)."""
    return model_gravity(mujoco.MjModel.from_xml_string(urdf_from_config(robot, safety)))

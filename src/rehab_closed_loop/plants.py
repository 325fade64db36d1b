"""Which plant an offline run drives: the simulated arm or the MuJoCo arm (no rclpy)."""
from __future__ import annotations

import numpy as np

from rehab_config.schema import MujocoEffects, StackConfig
from rehab_mujoco.plant import MujocoPlant
from rehab_plant.plant import SimulatedPlant
from rehab_plant.user_force import UserForce

__all__ = ['PLANTS', 'build_plant']

PLANTS = ('sim', 'mujoco')


def build_plant(cfg: StackConfig, kind: str = 'sim', effects: MujocoEffects | None = None):
    """The plant ``kind`` of ``cfg``: ``sim`` the closed-form arm (rehab_plant), ``mujoco``
    the MuJoCo arm with ``effects`` (default: plant.mujoco's active set) and the same
    simulated patient: the user force of plant.user_force from the same seed stream, so
    both plants feel the same f(t) draw for draw."""
    if kind == 'sim':
        return SimulatedPlant.from_config(cfg)
    if kind != 'mujoco':
        raise ValueError(f'plant: expected one of {list(PLANTS)}, got {kind!r}')
    force_rng = np.random.default_rng(np.random.SeedSequence(cfg.plant.seed).spawn(1)[0])
    force = UserForce(cfg.plant.user_force, force_rng)
    return MujocoPlant.from_config(cfg, force=force.sample_values, effects=effects)

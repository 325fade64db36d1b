"""Which plant an offline run drives: the simulated arm or the MuJoCo arm (no rclpy)."""
from __future__ import annotations

from rehab_config.schema import MujocoEffects, StackConfig
from rehab_plant.plant import SimulatedPlant

__all__ = ['PLANTS', 'build_plant']

PLANTS = ('sim', 'mujoco')


def build_plant(cfg: StackConfig, kind: str = 'sim', effects: MujocoEffects | None = None):
    """The plant ``kind`` of ``cfg``: ``sim`` the closed-form arm (rehab_plant), ``mujoco``
    the MuJoCo arm with ``effects`` (default: plant.mujoco's active set).  Both feel the
    same simulated patient, draw for draw (plant.user_force, plant.seed)."""
    if kind == 'sim':
        return SimulatedPlant.from_config(cfg)
    if kind != 'mujoco':
        raise ValueError(f'plant: expected one of {list(PLANTS)}, got {kind!r}')
    # imported here: loading MuJoCo is a large part of a closed-form run's start-up
    from rehab_mujoco.plant import MujocoPlant
    return MujocoPlant.from_config(cfg, effects=effects)

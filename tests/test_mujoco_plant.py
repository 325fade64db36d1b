"""Tiers 1-2: the MuJoCo plant (rehab_mujoco.plant) and its non-ideal effects.

* Ideal, it is the simulated plant: the same closed loop on both agrees to 1e-9 rad
  (circle, and a mass change early in a short run), although MuJoCo integrates its own
  model of the URDF.
* Each effect does what its parameter says, checked on MuJoCo's compiled model or on
  the sensors: damping, friction loss, armature, payload and mass error in M(q), G(q)
  and the joint parameters; the encoder's position is a whole count; torque noise
  follows the seed.
* Deterministic: two runs with the realistic effects are equal bit for bit.
"""
from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pytest

from configutil import stack_config
from rehab_closed_loop.loop import ClosedLoop
from rehab_closed_loop.plants import build_plant
from rehab_config.errors import ConfigError
from rehab_config.schema import load_config
from rehab_mujoco.plant import MujocoPlant, build_model
from rehab_plant.dynamics import TwoLinkArm

EARLY_MASS_CHANGE = {'scenarios': {'mass_change': {'mass_change_time_s': 1.0}}}


config = functools.partial(stack_config, duration_s=3.0, settle_s=1.0)


def effects(**changes):
    return load_config().plant.mujoco.effect_sets['ideal'].replace(**changes)


def terms(model, q):
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    mass = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, mass)
    return mass, data.qfrc_bias.copy()


@pytest.mark.parametrize('mode', ['output_feedback', 'model_based'])
@pytest.mark.parametrize('scenario', ['circle', 'mass_change'])
def test_ideal_mujoco_arm_runs_the_loop_as_the_simulated_arm(mode, scenario):
    cfg = config(mode=mode, scenario=scenario, shared=EARLY_MASS_CHANGE)
    sim, _ = ClosedLoop(cfg).run()
    mj, summary = ClosedLoop(cfg, plant=build_plant(cfg, 'mujoco')).run()
    assert np.max(np.abs(sim.position_rad - mj.position_rad)) < 1e-9
    assert np.max(np.abs(sim.torque_nm - mj.torque_nm)) < 1e-6
    assert summary['stable']


def test_realistic_runs_are_deterministic_and_differ_from_ideal():
    cfg = config(plant={'mujoco': {'effects': 'realistic'}})
    a, _ = ClosedLoop(cfg, plant=build_plant(cfg, 'mujoco')).run()
    b, _ = ClosedLoop(cfg, plant=build_plant(cfg, 'mujoco')).run()
    ideal, _ = ClosedLoop(cfg, plant=build_plant(cfg, 'mujoco', effects())).run()
    assert np.array_equal(a.position_rad, b.position_rad)
    assert np.array_equal(a.torque_nm, b.torque_nm)
    assert np.max(np.abs(a.position_rad - ideal.position_rad)) > 1e-5


def test_joint_parameters_reach_the_model():
    cfg = load_config()
    model = build_model(cfg.robot, cfg.safety, cfg.plant.end_stops, effects(
        joint_damping_nms_per_rad=[0.05, 0.03], coulomb_friction_nm=[0.1, 0.2],
        armature_kgm2=[0.01, 0.02]))
    assert model.dof_damping.tolist() == [0.05, 0.03]
    assert model.dof_frictionloss.tolist() == [0.1, 0.2]
    assert model.dof_armature.tolist() == [0.01, 0.02]
    q = np.array([0.2, -0.4])
    mass, _ = terms(model, q)
    expected = TwoLinkArm(cfg.robot).mass_matrix(q) + np.diag([0.01, 0.02])
    assert np.max(np.abs(mass - expected)) < 1e-12
    # the mechanical range of plant.end_stops is MuJoCo's joint range
    assert model.jnt_range.tolist() == [[-1.5, 1.5], [-1.5, 1.5]]
    assert model.jnt_limited.tolist() == [1, 1]


def test_payload_and_mass_error_are_the_heavier_arm():
    """A payload m_p at the tip is link 2 with m_p at l_2: G gains m_p g (l1 c1 + l2 c12)
    and G_2 m_p g l2 c12; a mass error of +10/-20 % is the arm with those masses."""
    cfg = load_config()
    q = np.array([0.3, 0.5])
    g = cfg.robot.gravity_mps2
    l1, l2 = cfg.robot.link_length_m
    base = TwoLinkArm(cfg.robot).gravity(q)
    _, gravity = terms(build_model(cfg.robot, cfg.safety, cfg.plant.end_stops,
                                   effects(payload_kg=0.5)), q)
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    assert np.allclose(gravity - base, [0.5 * g * (l1 * c1 + l2 * c12), 0.5 * g * l2 * c12],
                       rtol=0, atol=1e-12)
    heavy = build_model(cfg.robot, cfg.safety, cfg.plant.end_stops,
                        effects(link_mass_error_percent=[10.0, -20.0]))
    arm = TwoLinkArm(cfg.robot.with_masses(cfg.robot.link_mass_kg * [1.1, 0.8]))
    mass, gravity = terms(heavy, q)
    assert np.max(np.abs(mass - arm.mass_matrix(q))) < 1e-12
    assert np.max(np.abs(gravity - arm.gravity(q))) < 1e-12


def test_mass_change_and_mass_error_combine():
    cfg = config(scenario='mass_change', shared=EARLY_MASS_CHANGE)
    plant = MujocoPlant.from_config(cfg, effects=effects(link_mass_error_percent=[10.0, 0.0]))
    for _ in range(1001):                   # through t = 1 s
        plant.sample_values()
        plant.step([(cfg.dt_s, (0.0, 0.0))])
    plant.sample_values()
    masses = [float(plant.model.body_mass[plant.model.body(n).id]) for n in ('link1', 'link2')]
    assert masses == pytest.approx([3.0 * 1.1, 1.5], abs=1e-12)


def test_encoder_reports_whole_counts():
    cfg = config(plant={'initial_position_rad': [0.123456, -0.0654321]})
    counts = 2 ** 12
    plant = MujocoPlant.from_config(cfg, effects=effects(encoder_counts_per_rev=counts))
    y1, y2, _, _ = plant.sample_values()
    resolution = 2 * math.pi / counts
    for measured, true in ((y1, 0.123456), (y2, -0.0654321)):
        assert measured / resolution == pytest.approx(round(measured / resolution), abs=1e-9)
        assert abs(measured - true) <= resolution / 2
        assert measured != true


def test_torque_noise_follows_the_seed():
    def final_state(seed):
        cfg = config(plant={'seed': seed})
        plant = MujocoPlant.from_config(cfg, effects=effects(torque_noise_std_nm=[0.5, 0.5]))
        for _ in range(50):
            plant.sample_values()
            plant.step([(cfg.dt_s, (7.0, 1.3))])
        return plant.state_values
    assert final_state(3) == final_state(3)
    assert final_state(3) != final_state(4)


def test_bad_effects_are_named_config_errors():
    with pytest.raises(ConfigError, match='plant.mujoco.effects: expected one of'):
        load_config(overrides={'plant': {'mujoco': {'effects': 'perfect'}}})
    with pytest.raises(ConfigError, match='coulomb_friction_nm: expected numbers >= 0'):
        load_config(overrides={'plant': {'mujoco': {'effect_sets': {'realistic': {
            'coulomb_friction_nm': [-0.1, 0.1]}}}}})

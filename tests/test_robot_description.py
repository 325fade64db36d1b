"""Tier 1: the URDF generated from config/rehab.yaml is the controller's model.

MuJoCo reads the URDF text alone (no edits of ours), and its joint-space inertia
matrix (mj_fullM) and its bias force at zero velocity (qfrc_bias = G(q)) must equal
the closed-form M(q), G(q) of rehab_plant.dynamics (Eqs. (66)-(67)) at 100 random
configurations, to 1e-9.  The same check on a config with other masses, lengths,
centre-of-mass fractions and inertia coefficients shows that the file follows the
config (not the Table 1 numbers by coincidence).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from rehab_config.schema import load_config
from rehab_mujoco.robot_description import urdf_from_config
from rehab_plant.dynamics import TwoLinkArm

OTHER_ARM = {'/**': {'robot': {'link_mass_kg': [3.1, 1.4], 'link_length_m': [0.42, 0.27],
                               'com_fraction': [0.4, 0.6], 'inertia_coefficient': [0.1, 0.3],
                               'gravity_mps2': 9.81, 'joint_names': ['shoulder', 'elbow']}}}


def model_terms(model: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M(q) (2, 2) [kg m^2], G(q) (2,) [N m]) as MuJoCo computes them."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    return mass, data.qfrc_bias.copy()


@pytest.mark.parametrize('overrides', [None, OTHER_ARM], ids=['table1', 'other_arm'])
def test_mujoco_reads_the_urdf_as_the_closed_form_model(overrides):
    cfg = load_config(overrides=overrides)
    model = mujoco.MjModel.from_xml_string(urdf_from_config(cfg.robot, cfg.safety))
    assert model.nv == 2
    assert [model.joint(j).name for j in range(2)] == list(cfg.robot.joint_names)
    arm = TwoLinkArm(cfg.robot)
    rng = np.random.default_rng(19)
    worst_m = worst_g = 0.0
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, 2)
        mass, gravity = model_terms(model, q)
        worst_m = max(worst_m, float(np.max(np.abs(mass - arm.mass_matrix(q)))))
        worst_g = max(worst_g, float(np.max(np.abs(gravity - arm.gravity(q)))))
    assert worst_m < 1e-9, worst_m
    assert worst_g < 1e-9, worst_g


def test_the_check_sees_a_wrong_inertia():
    """The comparison can fail: a URDF with link 2's inertia 1 % off disagrees."""
    cfg = load_config()
    text = urdf_from_config(cfg.robot, cfg.safety)
    wrong = text.replace('"0.020421250000000002"', '"0.0206254625"')  # iyy and izz
    assert wrong != text
    mass, _ = model_terms(mujoco.MjModel.from_xml_string(wrong), np.array([0.1, 0.2]))
    assert abs(mass[1, 1] - TwoLinkArm(cfg.robot).mass_matrix([0.1, 0.2])[1, 1]) > 1e-4


def test_urdf_carries_names_and_the_safety_limits():
    cfg = load_config(overrides={'/**': {'safety': {'plant_position_lower_rad': [-0.4, -0.9],
                                                    'plant_position_upper_rad': [1.1, 0.9],
                                                    'plant_velocity_limit_radps': [22.0, 24.0],
                                                    'torque_limit_nm': [40.0, 30.0]}}})
    root = ET.fromstring(urdf_from_config(cfg.robot, cfg.safety))
    revolute = [j for j in root.iter('joint') if j.get('type') == 'revolute']
    assert [j.get('name') for j in revolute] == list(cfg.robot.joint_names)
    limits = [j.find('limit').attrib for j in revolute]
    assert [(float(x['lower']), float(x['upper']), float(x['velocity']), float(x['effort']))
            for x in limits] == [(-0.4, 1.1, 22.0, 40.0), (-0.9, 0.9, 24.0, 30.0)]
    assert [j.find('axis').get('xyz') for j in revolute] == ['0 -1 0', '0 -1 0']


def test_link_transforms_put_the_end_effector_where_mujoco_does():
    """The frames the live view sends follow the URDF: the end effector of the
    transforms chained is MuJoCo's, and each angle reads back."""
    from rehab_mujoco.robot_description import joint_angle, link_transforms
    cfg = load_config()
    spec = mujoco.MjSpec.from_string(urdf_from_config(cfg.robot, cfg.safety))
    spec.compiler.fusestatic = False          # keep end_effector as a body
    model = spec.compile()
    data = mujoco.MjData(model)
    for q in ([0.3, -0.7], [-1.1, 2.0]):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        pose = np.eye(4)
        transforms = link_transforms(cfg.robot, q)
        for tf in transforms:
            x, y, z, w = tf.rotation_xyzw
            rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = rot, tf.translation_m
            pose = pose @ step
        assert np.allclose(pose[:3, 3], data.xpos[model.body('end_effector').id], atol=1e-12)
        assert [joint_angle(tf.rotation_xyzw) for tf in transforms[:2]] == pytest.approx(q)

"""Tier 1: the Gaussian RBF network S(Z)_k = exp(-||Z - mu_k||^2 / eta^2) on {-1, 1}^8."""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rehab_config.schema import load_config
from rehab_controller.rbf import RBFNetwork, grid_centers, hypercube_corners


def test_corners_are_the_256_unique_vertices_of_the_cube():
    c = hypercube_corners(8, 1.0)
    assert c.shape == (256, 8)
    assert len({tuple(row) for row in c}) == 256
    assert set(np.unique(c)) == {-1.0, 1.0}


def test_corner_order_starts_all_minus_and_ends_all_plus():
    c = hypercube_corners(8, 1.0)
    assert_allclose(c[0], -np.ones(8))
    assert_allclose(c[-1], np.ones(8))
    # itertools.product order: the last coordinate varies fastest
    assert_allclose(c[1], [-1, -1, -1, -1, -1, -1, -1, 1])


@pytest.mark.parametrize('dimension, magnitude', [(1, 2.0), (2, 0.5), (3, 1.0)])
def test_corners_small_dimensions(dimension, magnitude):
    c = hypercube_corners(dimension, magnitude)
    assert c.shape == (2 ** dimension, dimension)
    assert_allclose(np.abs(c), magnitude)
    if dimension == 2:
        assert_allclose(c, [[-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5], [0.5, 0.5]])


def test_basis_at_the_origin_is_exp_minus_8_for_every_node():
    # ||0 - mu||^2 = 8 * 1^2 = 8 for every corner
    net = RBFNetwork.corners()
    s = net.basis(np.zeros(8))
    assert s.shape == (256,)
    assert_allclose(s, math.exp(-8.0), rtol=1e-13)


def test_basis_at_the_first_corner():
    net = RBFNetwork.corners()
    s = net.basis(-np.ones(8))
    assert s[0] == pytest.approx(1.0, rel=1e-15)                 # ||Z - mu_0||^2 = 0
    assert s[255] == pytest.approx(math.exp(-32.0), rel=1e-12)   # 8 * (-1 - 1)^2 = 32
    # a node differing in k coordinates is at squared distance 4k: exp(-4k)
    k = np.sum(net.centers != -1.0, axis=1)
    assert_allclose(s, np.exp(-4.0 * k), rtol=1e-12)


def test_basis_hand_value_at_a_chosen_point():
    net = RBFNetwork.corners()
    z = np.array([0.5, 0.0, -0.2, 1.0, 0.0, 0.0, 0.3, -1.5])
    # node 0 = all -1: (1.5^2 + 1 + 0.8^2 + 2^2 + 1 + 1 + 1.3^2 + 0.5^2)
    #        = 2.25 + 1 + 0.64 + 4 + 1 + 1 + 1.69 + 0.25 = 11.83
    assert net.basis(z)[0] == pytest.approx(math.exp(-11.83), rel=1e-12)
    # node 255 = all +1: 0.25 + 1 + 1.44 + 0 + 1 + 1 + 0.49 + 6.25 = 11.43
    assert net.basis(z)[255] == pytest.approx(math.exp(-11.43), rel=1e-12)
    # node 1 = [-1]*7 + [1]: as node 0 but the last term is (-1.5 - 1)^2 = 6.25:
    # 11.83 - 0.25 + 6.25 = 17.83
    assert net.basis(z)[1] == pytest.approx(math.exp(-17.83), rel=1e-12)


def test_basis_matches_the_direct_distance_formula_far_from_the_centres():
    # The implementation expands ||Z||^2 - 2 mu.Z + ||mu||^2; compare with the direct
    # difference at a largish Z where cancellation would show.
    net = RBFNetwork.corners()
    z = np.array([3.0, -2.5, 1.2, 0.4, -4.0, 2.0, 0.0, 1.0])
    direct = np.exp(-np.sum((z - net.centers) ** 2, axis=1))
    assert_allclose(net.basis(z), direct, rtol=1e-12)


@pytest.mark.parametrize('eta_squared', [0.5, 2.0, 4.0])
def test_eta_squared_scales_the_exponent(eta_squared):
    # S_eta = exp(-d / eta^2) = (exp(-d))^(1/eta^2)
    z = np.array([0.1, -0.3, 0.2, 0.0, 0.5, -0.1, 0.05, 0.9])
    s1 = RBFNetwork.corners(eta_squared=1.0).basis(z)
    s = RBFNetwork.corners(eta_squared=eta_squared).basis(z)
    assert_allclose(s, s1 ** (1.0 / eta_squared), rtol=1e-12)
    # at the origin: exp(-8 / eta^2)
    assert_allclose(RBFNetwork.corners(eta_squared=eta_squared).basis(np.zeros(8)),
                    math.exp(-8.0 / eta_squared), rtol=1e-13)


def test_center_magnitude_moves_the_centres():
    # centres at {-2, 2}^8: the origin is at squared distance 8 * 4 = 32
    net = RBFNetwork.corners(magnitude=2.0)
    assert_allclose(net.basis(np.zeros(8)), math.exp(-32.0), rtol=1e-12)
    assert net.size == 256


def test_basis_leaves_its_input_alone_and_is_repeatable():
    net = RBFNetwork.corners()
    z = np.linspace(-1, 1, 8)
    z_copy = z.copy()
    a, b = net.basis(z), net.basis(z)
    assert_allclose(z, z_copy, atol=0)
    assert_allclose(a, b, atol=0)
    assert a is not b
    assert np.all((a > 0.0) & (a <= 1.0))


def test_grid_centres_spread_evenly_and_a_single_level_sits_at_zero():
    centres = grid_centers((3, 1, 2), (1.5, 0.0, 0.5))
    # product order: coordinate 0 slowest; levels -1.5, 0, 1.5 x 0 x -0.5, 0.5
    assert_allclose(centres, [[-1.5, 0, -0.5], [-1.5, 0, 0.5], [0, 0, -0.5], [0, 0, 0.5],
                              [1.5, 0, -0.5], [1.5, 0, 0.5]], atol=0)


def test_input_scale_divides_z_before_the_gaussians():
    # one centre at (1, 1), eta^2 = 0.5; Z = (0.28, 0.14) scaled by (0.14, 0.14) is (2, 1):
    # ||(2, 1) - (1, 1)||^2 / 0.5 = 2, so S = e^-2
    net = RBFNetwork(np.array([[1.0, 1.0]]), 0.5, np.array([0.14, 0.14]))
    assert net.basis(np.array([0.28, 0.14]))[0] == pytest.approx(math.exp(-2.0), rel=1e-12)
    assert RBFNetwork(np.array([[1.0, 1.0]]), 0.5, np.ones(2)).input_scale is None


def test_learning_profile_has_a_few_basis_functions_active_along_the_circle():
    nn = load_config(overrides={'/**': {'run': {'network': 'learning'}}}).controller.nn
    net = RBFNetwork.from_params(nn)
    assert net.size == 49
    for phase in np.linspace(0.0, 2.0 * math.pi, 13):
        q = 0.14 * np.array([math.sin(phase), math.cos(phase)])
        v = 0.07 * np.array([math.cos(phase), -math.sin(phase)])
        s = net.basis(np.concatenate((q, v, v, -0.5 * q)))
        active = int(np.sum(s > 0.05))
        assert 4 <= active <= 16, (phase, active)
        assert 1.0 < float(s @ s) < 2.5


@pytest.mark.parametrize('profile', ['paper', 'learning'])
def test_basis_of_rows_is_basis_of_each_row(profile):
    # one body for one input (d,) and B inputs (B, d); the (B, d) GEMM may sum in
    # another order than the (d,) GEMV, so rounding, not bits
    nn = load_config(overrides={'/**': {'run': {'network': profile}}}).controller.nn
    net = RBFNetwork.from_params(nn)
    z = np.random.default_rng(3).normal(0.0, 0.2, (5, 8))
    batch = net.basis(z)
    assert batch.shape == (5, net.size)
    for b in range(5):
        assert_allclose(batch[b], net.basis(z[b]), rtol=1e-13, atol=0)


@pytest.mark.parametrize('centres, batch', [(256, 100), (256, 1), (49, 3), (1, 4)])
def test_basis_of_rows_is_the_definition_per_row(centres, batch):
    rng = np.random.default_rng(centres + batch)
    net = RBFNetwork(rng.normal(size=(centres, 8)), 0.7)
    z = rng.normal(0.0, 0.5, size=(batch, 8))
    s = net.basis(z)
    assert s.shape == (batch, centres)
    assert_allclose(s, np.exp(-((z[:, None, :] - net.centers[None]) ** 2).sum(-1) / 0.7),
                    rtol=1e-12)

"""Tier 1: the Gaussian RBF network S(Z)_k = exp(-||Z - mu_k||^2 / eta^2) on {-1, 1}^8."""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from rehab_controller.rbf import RBFNetwork, hypercube_corners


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

"""Gaussian RBF network (1), (4): f_i(Z) ~ W_i^T S(Z)."""
from __future__ import annotations

import itertools
from operator import mul

import numpy as np

__all__ = ['RBFNetwork', 'hypercube_corners', 'grid_centers']


def hypercube_corners(dimension: int, magnitude: float) -> np.ndarray:
    """The 2^dimension corners of {-magnitude, magnitude}^dimension.

    This is our reading of the paper's "256 nodes with centers in [-1, 1]^8":
    2^8 = 256, one centre per corner.  Row order is itertools.product order.

    Parameters
    ----------
    dimension : int
        d, the size of Z.
    magnitude : float
        c, in the units of Z.

    Returns
    -------
    (2^d, d) ndarray
        One centre per row.
    """
    return np.array(list(itertools.product((-magnitude, magnitude), repeat=dimension)))


def grid_centers(levels, half_width) -> np.ndarray:
    """A grid of centres, itertools.product order.

    Parameters
    ----------
    levels : (d,) sequence of int
        Points in coordinate j; one point means the single value 0.
    half_width : (d,) array_like
        The points of coordinate j spread evenly over [-half_width[j], half_width[j]]
        (in the units of Z / input_scale).

    Returns
    -------
    (prod(levels), d) ndarray
        One centre per row.
    """
    axes = [np.linspace(-h, h, n) if n > 1 else np.zeros(1)
            for n, h in zip(levels, half_width, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=float)


class RBFNetwork:
    """S(Z)_k = exp(-||Z - mu_k||^2 / eta^2), shared by every output i.

    Z = [x1, x2, alpha1, alpha1'] is (8,) for the 2-joint arm; S is (256,).
    """

    def __init__(self, centers: np.ndarray, eta_squared: float,
                 input_scale: np.ndarray | None = None):
        """
        Parameters
        ----------
        centers : (l, d) array_like
            mu_k, one per row.
        eta_squared : float
            eta^2, the squared width of every Gaussian.
        input_scale : (d,) array_like, optional
            Z is divided by it before the Gaussians (None: unscaled).
        """
        self.centers = np.asarray(centers, dtype=float)
        self.eta_squared = float(eta_squared)
        # Z / input_scale enters the Gaussians; None (or all ones) leaves Z as it is.
        scale = None if input_scale is None else np.asarray(input_scale, dtype=float)
        self.input_scale = None if scale is None or np.all(scale == 1.0) else scale
        self._scale_values = None if self.input_scale is None else tuple(
            self.input_scale.tolist())
        # -||Z - mu_k||^2 / eta^2 = (2 mu_k.Z - ||Z||^2 - ||mu_k||^2) / eta^2 is linear in
        # the augmented input [Z, ||Z||^2, 1]: one product gives the whole exponent, with
        # no (l, d) difference array and no further pass over it (rounding ~1e-15)
        center_sq = np.einsum('ij,ij->i', self.centers, self.centers)
        rows = np.vstack((2.0 * self.centers.T, -np.ones((1, len(self.centers))),
                          -center_sq[None, :]))
        self._exponent_rows = np.ascontiguousarray(
            rows if self.eta_squared == 1.0 else rows / self.eta_squared)   # (d + 2, l)

    @classmethod
    def corners(cls, dimension: int = 8, magnitude: float = 1.0,
                eta_squared: float = 1.0) -> RBFNetwork:
        """The paper's network: centres at the corners of {-c, c}^d, width eta^2."""
        return cls(hypercube_corners(dimension, magnitude), eta_squared)

    @classmethod
    def from_params(cls, nn) -> RBFNetwork:
        """The network of a NNParams profile (corners or grid, with its input scale)."""
        if nn.centers == 'corners':
            centers = hypercube_corners(8, nn.center_magnitude)
        else:
            centers = grid_centers(nn.grid_levels, nn.grid_half_width)
        return cls(centers, nn.eta_squared, nn.input_scale)

    @property
    def size(self) -> int:
        """l, the number of basis functions."""
        return self.centers.shape[0]

    def basis(self, z, out: np.ndarray | None = None) -> np.ndarray:
        """S(Z) of one input (d,), or of B inputs (B, d) at once.

        Parameters
        ----------
        z : (d,) or (B, d) array_like
            Z = [x1, x2, alpha1, alpha1'] (rad, rad/s, rad/s, rad/s^2 per joint), one
            input per row.
        out : (l,) or (B, l) ndarray, optional
            Where to write S (C-contiguous); default a fresh array.

        Returns
        -------
        (l,) or (B, l) ndarray
            Basis values, each in (0, 1].
        """
        z = np.asarray(z, dtype=float)
        if self.input_scale is not None:
            z = z / self.input_scale                # Z / input_scale, elementwise
        zz = np.vecdot(z, z)[..., None]             # ||Z||^2, (1,) or (B, 1)
        return self._exp(np.concatenate((z, zz, np.ones_like(zz)), axis=-1), out)

    def basis_values(self, z: tuple, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`basis` of one input given as d floats (the single run's tick): the input
        is augmented in Python, which is faster than numpy at d = 8."""
        if self._scale_values is not None:
            z = tuple(x / s for x, s in zip(z, self._scale_values, strict=True))
        return self._exp(np.array((*z, sum(map(mul, z, z)), 1.0)), out)

    def _exp(self, augmented: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        """exp of [Z, ||Z||^2, 1] times the exponent rows: S, (l,) or (B, l)."""
        exponent = augmented.dot(self._exponent_rows, out=out)
        return np.exp(exponent, out=exponent)

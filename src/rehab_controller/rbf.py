"""Gaussian RBF network (1), (4): f_i(Z) ~ W_i^T S(Z)."""
from __future__ import annotations

import itertools

import numpy as np

__all__ = ['RBFNetwork', 'hypercube_corners', 'grid_centers']


def hypercube_corners(dimension: int, magnitude: float) -> np.ndarray:
    """The 2^dimension corners of {-magnitude, magnitude}^dimension, (2^d, d).

    This is our reading of the paper's "256 nodes with centers in [-1, 1]^8":
    2^8 = 256, one centre per corner.  Row order is itertools.product order.
    """
    return np.array(list(itertools.product((-magnitude, magnitude), repeat=dimension)))


def grid_centers(levels, half_width) -> np.ndarray:
    """A grid with levels[j] points evenly over [-half_width[j], half_width[j]] in
    coordinate j (one point: 0), (prod(levels), d); itertools.product order."""
    axes = [np.linspace(-h, h, n) if n > 1 else np.zeros(1)
            for n, h in zip(levels, half_width, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=float)


class RBFNetwork:
    """S(Z)_k = exp(-||Z - mu_k||^2 / eta^2), shared by every output i.

    Z = [x1, x2, alpha1, alpha1'] is (8,) for the 2-joint arm; S is (256,).
    """

    def __init__(self, centers: np.ndarray, eta_squared: float,
                 input_scale: np.ndarray | None = None):
        self.centers = np.asarray(centers, dtype=float)
        self.eta_squared = float(eta_squared)
        # Z / input_scale enters the Gaussians; None (or all ones) leaves Z as it is.
        scale = None if input_scale is None else np.asarray(input_scale, dtype=float)
        self.input_scale = None if scale is None or np.all(scale == 1.0) else scale
        # ||Z - mu||^2 = ||Z||^2 - 2 mu.Z + ||mu||^2: one mat-vec instead of a
        # (l, q) difference array; the exponent's rounding error is ~1e-15.
        self._center_sq = np.einsum('ij,ij->i', self.centers, self.centers)
        self._twice_centers = 2.0 * self.centers

    @classmethod
    def corners(cls, dimension: int = 8, magnitude: float = 1.0,
                eta_squared: float = 1.0) -> RBFNetwork:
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
        return self.centers.shape[0]

    def basis(self, z: np.ndarray) -> np.ndarray:
        """S(Z), (l,), every entry in (0, 1]."""
        if self.input_scale is not None:
            z = z / self.input_scale
        exponent = self._twice_centers @ z
        exponent -= self._center_sq + float(z @ z)
        exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

    def basis_batch(self, z: np.ndarray) -> np.ndarray:
        """S(Z) of B inputs at once, (B, l) from (B, d); row b equals basis(z[b]) bit for
        bit (stacked matmul calls the same BLAS kernels per row as basis())."""
        if self.input_scale is not None:
            z = z / self.input_scale
        exponent = np.matmul(self._twice_centers, z[:, :, None])[:, :, 0]
        exponent -= self._center_sq + np.matmul(z[:, None, :], z[:, :, None])[:, 0]
        if self.eta_squared != 1.0:          # x / 1.0 == x exactly: skipping it is exact
            exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

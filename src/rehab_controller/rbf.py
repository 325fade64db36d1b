"""Gaussian RBF network (1), (4): f_i(Z) ~ W_i^T S(Z)."""
from __future__ import annotations

import itertools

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
        # ||Z - mu||^2 = ||Z||^2 - 2 mu.Z + ||mu||^2: one product instead of a
        # (l, q) difference array; the exponent's rounding error is ~1e-15.
        self._center_sq = np.einsum('ij,ij->i', self.centers, self.centers)
        self._twice_centers = 2.0 * self.centers
        # 2 mu.Z as rows of one (M, d) @ (d, l) GEMM with M >= 2, for one input and for a
        # batch alike: OpenBLAS's GEMM gives each row the same bits whatever M >= 2 is
        # (checked for M = 2..257; tests/test_batch.py and tests/test_rbf.py hold B = 1
        # and mixed batches to the single run bit for bit), while M = 1 goes to GEMV,
        # which sums in another order.  At B = 100 one GEMM costs 9 us against 50-75 us
        # for 100 stacked GEMVs.
        self._twice_centers_t = np.ascontiguousarray(self._twice_centers.T)   # (d, l)
        first = self._center_sq[:1]
        self._center_sq_all = (float(first[0]) if len(first) and
                               np.all(self._center_sq == first[0]) else None)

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

    def basis(self, z: np.ndarray) -> np.ndarray:
        """S(Z) of one input.

        Parameters
        ----------
        z : (d,) ndarray
            Z = [x1, x2, alpha1, alpha1'] (rad, rad/s, rad/s, rad/s^2 per joint).

        Returns
        -------
        (l,) ndarray
            Basis values, each in (0, 1].
        """
        if self.input_scale is not None:
            z = z / self.input_scale
        rows = np.zeros((2, len(z)))             # a fresh pair: no state shared by calls
        rows[0] = z
        exponent = (rows @ self._twice_centers_t)[0]
        if self._center_sq_all is not None:   # every ||mu_k||^2 the same (the corners)
            exponent -= self._center_sq_all + float(z @ z)
        else:
            exponent -= self._center_sq + float(z @ z)
        if self.eta_squared != 1.0:          # x / 1.0 == x exactly: skipping it is exact
            exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

    def basis_batch(self, z: np.ndarray) -> np.ndarray:
        """S(Z) of B inputs at once; row b equals basis(z[b]) bit for bit (the rows of
        one GEMM with at least 2 rows, as basis() computes them).

        Parameters
        ----------
        z : (B, d) ndarray
            One input Z per row.

        Returns
        -------
        (B, l) ndarray
            Basis values, each in (0, 1].
        """
        if self.input_scale is not None:
            z = z / self.input_scale
        if len(z) == 1:                          # M >= 2 rows, as basis()
            exponent = (np.concatenate((z, np.zeros_like(z))) @ self._twice_centers_t)[:1]
        else:
            exponent = z @ self._twice_centers_t
        zz = np.matmul(z[:, None, :], z[:, :, None])[:, 0]              # (B, 1)
        if self._center_sq_all is not None:     # every ||mu_k||^2 the same (the corners):
            exponent -= self._center_sq_all + zz  # (B, 1), the same sums as the (B, l) ones
        else:
            exponent -= self._center_sq + zz
        if self.eta_squared != 1.0:          # x / 1.0 == x exactly: skipping it is exact
            exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

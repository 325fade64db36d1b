"""Gaussian RBF network (1), (4): f_i(Z) ~ W_i^T S(Z)."""
from __future__ import annotations

import itertools

import numpy as np

__all__ = ['RBFNetwork', 'hypercube_corners', 'grid_centers']

GEMM_ROWS = 128     # most rows per GEMM of the products 2 mu.Z (the range checked)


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
        # 2 mu.Z of one input is row 0 of a (2, d) @ (d, l) GEMM (a zero row below it; with
        # M = 1 numpy would call GEMV, which sums in another order).  A batch takes its
        # rows from (M, d) @ (d, l) GEMMs of at most gemm_rows rows: at B = 100 one GEMM
        # costs ~9 us against 50-75 us for 100 stacked GEMVs.  That equals the single
        # input's bits only where OpenBLAS computes every row of an M-row GEMM as it
        # computes row 0 of two rows; it does for the paper's and the learning network
        # here, but not for every shape (measured: l = 300 with M = 500, l = 1 with
        # M = 4), so each M is checked on random rows the first time it is used, and
        # where it fails the batch computes its rows one pair at a time.
        self._twice_centers_t = np.ascontiguousarray(self._twice_centers.T)   # (d, l)
        # basis_in_place's buffers: the (2, d) pair (row 1 zero) and its (2, l) products
        self._pair = np.zeros((2, self.centers.shape[1]))
        self._products_of_pair = np.empty((2, self.centers.shape[0]))
        self._pair_row0, self._exponent = self._pair[0], self._products_of_pair[0]
        # M l d below 65536 * 4 keeps OpenBLAS single-threaded (no partition by threads)
        self.gemm_rows = int(min(GEMM_ROWS, max(2, 262144 // max(1, self.centers.size))))
        self._rows_consistent: dict[int, bool] = {}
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

    def basis(self, z) -> np.ndarray:
        """S(Z) of one input.

        Parameters
        ----------
        z : (d,) array_like
            Z = [x1, x2, alpha1, alpha1'] (rad, rad/s, rad/s, rad/s^2 per joint); a
            tuple of floats is taken as it is (no array built first).

        Returns
        -------
        (l,) ndarray
            Basis values, each in (0, 1] (a fresh array).
        """
        return self.basis_in_place(z).copy()

    def basis_in_place(self, z) -> np.ndarray:
        """:meth:`basis` in the network's own buffer, overwritten by the next call (the
        law's per-tick path: no arrays allocated).  The same operations as basis()."""
        row = self._pair_row0
        row[:] = z                       # row 1 stays zero: 2 mu.Z is row 0 of a GEMM
        z = row
        if self.input_scale is not None:
            z /= self.input_scale                # Z / input_scale, elementwise
        np.matmul(self._pair, self._twice_centers_t, out=self._products_of_pair)
        exponent = self._exponent
        if self._center_sq_all is not None:   # every ||mu_k||^2 the same (the corners)
            exponent -= self._center_sq_all + float(z @ z)
        else:
            exponent -= self._center_sq + float(z @ z)
        if self.eta_squared != 1.0:          # x / 1.0 == x exactly: skipping it is exact
            exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

    def _alone(self, z: np.ndarray) -> np.ndarray:
        """2 mu.Z of each row of z (B, d) as basis() computes it: row 0 of a pair."""
        out = np.empty((len(z), self._twice_centers_t.shape[1]))
        pair = np.zeros((2, z.shape[1]))
        for i, row in enumerate(z):
            pair[0] = row
            out[i] = (pair @ self._twice_centers_t)[0]
        return out

    def rows_consistent(self, rows: int) -> bool:
        """Whether an (rows, d) @ (d, l) GEMM gives every row the bits of basis() (random
        inputs: another kernel or summation order shows in the last bits); cached."""
        known = self._rows_consistent.get(rows)
        if known is None:
            z = np.random.default_rng(rows).normal(0.0, 1.0, size=(rows, self.centers.shape[1]))
            known = self._rows_consistent[rows] = bool(
                np.array_equal(z @ self._twice_centers_t, self._alone(z)))
        return known

    def _products(self, z: np.ndarray) -> np.ndarray:
        """2 mu.Z of B inputs, (B, l), each row as basis() computes it."""
        n, step = len(z), self.gemm_rows
        out = np.empty((n, self._twice_centers_t.shape[1]))
        for a in range(0, n, step):
            b = min(n, a + step)
            if b - a >= 2 and self.rows_consistent(b - a):
                np.matmul(z[a:b], self._twice_centers_t, out=out[a:b])
            else:                              # one row, or a shape that sums otherwise
                out[a:b] = self._alone(z[a:b])
        return out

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
        exponent = self._products(z)
        zz = np.matmul(z[:, None, :], z[:, :, None])[:, 0]              # (B, 1)
        if self._center_sq_all is not None:     # every ||mu_k||^2 the same (the corners):
            exponent -= self._center_sq_all + zz  # (B, 1), the same sums as the (B, l) ones
        else:
            exponent -= self._center_sq + zz
        if self.eta_squared != 1.0:          # x / 1.0 == x exactly: skipping it is exact
            exponent /= self.eta_squared
        return np.exp(exponent, out=exponent)

"""The GP posterior on a fixed grid of candidates, updated in O(nN) per observation
(`apply`) or per block of observations (`apply_many`: on an empty GP, the batch build
Q = L^-1 k(X, X*) in one triangular solve)."""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from .gp import BlockUpdate, GaussianProcess, Update
from .grid import Grid


class GridPosterior:
    """Posterior mean and variance of f on every grid node.

    Keeps Q = L^-1 k(X, X*) row by row: the new row for an observation is
    q = (k(x, X*) - l^T Q) / lam; then mean += q z_new and var -= q^2.
    """

    def __init__(self, gp: GaussianProcess, grid: Grid) -> None:
        if gp.n:
            raise ValueError("attach a GridPosterior to a GP before its first observation")
        self.gp, self.grid = gp, grid
        self.mean = np.zeros(len(grid))
        self.var = np.full(len(grid), gp.kernel.variance)
        self._Q = np.empty((64, len(grid)))
        self.q = np.zeros(len(grid))

    @property
    def Q(self) -> np.ndarray:
        """(n, N) L^-1 k(X, X*)."""
        return self._Q[: self.gp.n]

    def apply(self, u: Update) -> np.ndarray:
        """Fold in the GP's newest observation; returns its row q (N,)."""
        n = self.gp.n - 1
        if n == len(self._Q):
            self._Q = np.concatenate([self._Q, np.empty_like(self._Q)])
        k = self.gp.kernel.grid(self.grid.x, self.grid.y, u.x, u.s)
        q = self._Q[n]
        if n:
            np.dot(u.l, self._Q[:n], out=q)
            np.subtract(k, q, out=q)
        else:
            q[:] = k
        q /= u.lam
        self.mean += q * u.z_new
        self.var -= q * q
        np.maximum(self.var, 0.0, out=self.var)
        self.q = q
        return q

    def apply_many(self, u: BlockUpdate) -> np.ndarray:
        """Fold in the GP's newest k observations (`GaussianProcess.add_many`) at once:
        Q_new = lam^-1 (k(X_new, X*) - l Q); returns Q_new (k, N)."""
        k = len(u.z_new)
        n0 = self.gp.n - k
        while n0 + k > len(self._Q):
            self._Q = np.concatenate([self._Q, np.empty_like(self._Q)])
        kern, gx, gy = self.gp.kernel, self.grid.x, self.grid.y
        K = np.stack([kern.grid(gx, gy, x, si) for x, si in zip(u.X, u.s)])   # separable: 2 small exps a row
        if n0:
            K -= u.l @ self._Q[:n0]
        Q = self._Q[n0:n0 + k]
        Q[:] = solve_triangular(u.lam, K, lower=True, check_finite=False)
        self.mean += Q.T @ u.z_new
        self.var -= np.einsum("ij,ij->j", Q, Q)
        np.maximum(self.var, 0.0, out=self.var)
        self.q = Q[-1]
        return Q

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(self.var)

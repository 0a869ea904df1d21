"""Zero-mean Gaussian process over the surface chart, grown one observation at a time.

The Cholesky factor L of K = k(X, X) + sn^2 I is extended by one row per
observation (O(n^2)), never refactored; z = L^-1 y. The new row's solve reads L in place
by blocks (no copy of the n x n factor: at n = 4000 a copying solve took 42 ms against
4.4 ms on a contiguous factor, benchmarks/belief_growth.py). Each `add` returns an
`Update` with the new row of L, so that posteriors on fixed candidate sets
(`GridPosterior`, `RegionPosterior`, the AAS look-ahead) update in O(nN).

`add_many` folds in k observations at once (a block of k rows of L: one Cholesky of
the k x k Schur complement) and returns a `BlockUpdate`, which the posteriors apply
with one triangular solve; on an empty GP that is the batch build (one Cholesky of
the full kernel matrix) used after the hyper-parameters change (`Belief.refit`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize

from .errors import ConfigError
from .kernel import SEKernel

# Rows per block of GaussianProcess.add's forward substitution (see _solve_lower).
_BLOCK = 512


@dataclass(frozen=True)
class Update:
    """One observation's contribution: l = L^-1 k(X, x), lam = sqrt(k(x,x) + sn^2 - l.l),
    z_new = (y - l.z) / lam; x (2,) in metres, s its position sd (m)."""

    x: np.ndarray
    s: float
    l: np.ndarray
    lam: float
    z_new: float


@dataclass(frozen=True)
class BlockUpdate:
    """k observations' contribution at once: rows n0..n0+k of L are [l, lam] with
    l (k, n0) = (L^-1 k(X, X_new))^T and lam (k, k) lower triangular; z_new (k,) the new
    entries of z; X (k, 2) m and s (k,) m their points and position sds."""

    X: np.ndarray
    s: np.ndarray
    l: np.ndarray
    lam: np.ndarray
    z_new: np.ndarray


class GaussianProcess:
    """GP regression with an SE kernel, noise sd `noise_sd` and per-observation input noise.

    Parameters: lengthscale (m, scalar or per axis), signal_sd and noise_sd in the
    units of the measured stiffness.
    """

    def __init__(self, lengthscale: float | np.ndarray, signal_sd: float = 1.0,
                 noise_sd: float = 0.01, capacity: int = 256) -> None:
        if not np.isfinite(noise_sd) or noise_sd < 0:
            raise ConfigError(f"noise_sd must be >= 0, got {noise_sd!r}")
        self.kernel = SEKernel(lengthscale, signal_sd)
        self.noise_sd = float(noise_sd)
        self.n = 0
        self._X = np.empty((capacity, 2))
        self._s = np.empty(capacity)
        self._y = np.empty(capacity)
        self._z = np.empty(capacity)
        self._L = np.zeros((capacity, capacity))

    # -- data -------------------------------------------------------------------------
    @property
    def X(self) -> np.ndarray:
        """(n, 2) observed locations (m)."""
        return self._X[: self.n]

    @property
    def y(self) -> np.ndarray:
        """(n,) observed values."""
        return self._y[: self.n]

    @property
    def position_sd(self) -> np.ndarray:
        """(n,) position sd of each observation (m)."""
        return self._s[: self.n]

    @property
    def L(self) -> np.ndarray:
        """(n, n) lower Cholesky factor of k(X, X) + sn^2 I."""
        return self._L[: self.n, : self.n]

    @property
    def z(self) -> np.ndarray:
        """(n,) whitened data L^-1 y."""
        return self._z[: self.n]

    def _grow(self) -> None:
        cap = 2 * len(self._y)
        for name in ("_X", "_s", "_y", "_z"):
            old = getattr(self, name)
            new = np.empty((cap,) + old.shape[1:])
            new[: self.n] = old[: self.n]
            setattr(self, name, new)
        L = np.zeros((cap, cap))
        L[: self.n, : self.n] = self.L
        self._L = L

    def add(self, x: np.ndarray, y: float, position_sd: float = 0.0) -> Update:
        """Condition on one observation y at x (m) taken with position sd (m)."""
        x = np.asarray(x, dtype=float).reshape(2)
        if not (np.all(np.isfinite(x)) and np.isfinite(y)):
            raise ConfigError(f"observation must be finite, got x={x}, y={y}")
        if self.n == len(self._y):
            self._grow()
        n = self.n
        k = self.kernel(self.X, x[None], self.position_sd, position_sd)[:, 0]
        l = self._solve_lower(k) if n else k
        lam2 = self.kernel.variance + self.noise_sd ** 2 - l @ l
        lam = float(np.sqrt(max(lam2, 1e-12 * self.kernel.variance)))
        z_new = float((y - l @ self.z) / lam)
        self._L[n, :n] = l
        self._L[n, n] = lam
        self._X[n], self._s[n], self._y[n], self._z[n] = x, position_sd, y, z_new
        self.n += 1
        return Update(x=x, s=float(position_sd), l=l, lam=lam, z_new=z_new)

    def _solve_lower(self, k: np.ndarray) -> np.ndarray:
        """L^-1 k (n,) by blocks of _BLOCK rows, never copying L whole: L is a view of the
        (capacity, capacity) buffer, which scipy would copy (n^2 doubles, transposed) on every
        call; here each block's diagonal part is solved (a small copy) after one
        matrix-vector product with the rows to its left, which BLAS reads in place. A single
        block (n <= _BLOCK) is exactly the plain solve."""
        n, L = self.n, self._L
        if n <= _BLOCK:
            return solve_triangular(L[:n, :n], k, lower=True, check_finite=False)
        out = np.empty(n)
        for j0 in range(0, n, _BLOCK):
            j1 = min(n, j0 + _BLOCK)
            r = k[j0:j1] - L[j0:j1, :j0] @ out[:j0] if j0 else k[j0:j1]
            out[j0:j1] = solve_triangular(L[j0:j1, j0:j1], r, lower=True, check_finite=False)
        return out

    def add_many(self, X: np.ndarray, y: np.ndarray, position_sd: np.ndarray | float = 0.0) -> BlockUpdate:
        """Condition on observations y (k,) at X (k, 2) m with position sds (k,) m at once:
        the same L and z as k calls of `add` (to rounding), with one Cholesky of the k x k
        Schur complement. Falls back to those k calls (whose pivots are floored) when the
        block is numerically singular (no noise, repeated points)."""
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        y = np.asarray(y, dtype=float).reshape(-1)
        s = np.broadcast_to(np.asarray(position_sd, dtype=float), y.shape).copy()
        if len(X) != len(y) or not (np.all(np.isfinite(X)) and np.all(np.isfinite(y)) and np.all(np.isfinite(s))):
            raise ConfigError(f"observations must be finite with one point per value, got {len(X)} points "
                              f"and {len(y)} values")
        n0, k = self.n, len(y)
        while n0 + k > len(self._y):
            self._grow()
        l = solve_triangular(self.L, self.kernel(self.X, X, self.position_sd, s), lower=True,
                             check_finite=False).T if n0 else np.empty((k, 0))
        S = self.kernel(X, X, s, s)
        S[np.diag_indices(k)] = self.kernel.variance + self.noise_sd ** 2
        S -= l @ l.T
        try:
            lam = cholesky(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            for xi, yi, si in zip(X, y, s):
                self.add(xi, yi, si)
            return self._block(n0)
        self._L[n0:n0 + k, :n0] = l
        self._L[n0:n0 + k, n0:n0 + k] = lam
        self._z[n0:n0 + k] = solve_triangular(lam, y - l @ self.z, lower=True, check_finite=False)
        self._X[n0:n0 + k], self._s[n0:n0 + k], self._y[n0:n0 + k] = X, s, y
        self.n += k
        return self._block(n0)

    def _block(self, n0: int) -> BlockUpdate:
        """The BlockUpdate of rows n0..n of L."""
        n = self.n
        return BlockUpdate(X=self._X[n0:n].copy(), s=self._s[n0:n].copy(), l=self._L[n0:n, :n0].copy(),
                           lam=self._L[n0:n, n0:n].copy(), z_new=self._z[n0:n].copy())

    # -- prediction -------------------------------------------------------------------
    def predict(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and variance of the latent f at Xs (N, 2), noise-free inputs."""
        Xs = np.atleast_2d(Xs)
        if self.n == 0:
            return np.zeros(len(Xs)), np.full(len(Xs), self.kernel.variance)
        Q = solve_triangular(self.L, self.kernel(self.X, Xs, self.position_sd, 0.0),
                             lower=True, check_finite=False)
        return Q.T @ self.z, self.kernel.variance - np.einsum("ij,ij->j", Q, Q)

    def log_marginal_likelihood(self) -> float:
        """log p(y | X, hyper-parameters)."""
        return float(-0.5 * self.z @ self.z - np.log(np.diag(self.L)).sum()
                     - 0.5 * self.n * np.log(2 * np.pi))

    def fit(self, bounds: tuple[tuple[float, float], ...] | None = None) -> GaussianProcess:
        """A new GP on the same data with (lengthscale x2, signal_sd, noise_sd) maximising
        the marginal likelihood (L-BFGS-B on log-parameters). Off by default in searches."""
        if self.n < 3:
            raise ConfigError("fit needs at least 3 observations; add data or keep fixed hyper-parameters")
        X, y, s = self.X.copy(), self.y.copy(), self.position_sd.copy()
        theta0 = np.log(np.r_[self.kernel.lengthscale, self.kernel.signal_sd, max(self.noise_sd, 1e-4)])
        res = minimize(lambda th: negative_log_likelihood(X, y, s, np.exp(th[:2]), np.exp(th[2]),
                                                          np.exp(th[3])),
                       theta0, method="L-BFGS-B", bounds=bounds and [tuple(np.log(b)) for b in bounds])
        e = np.exp(res.x)
        gp = GaussianProcess(e[:2], e[2], e[3], capacity=len(y))
        for xi, yi, si in zip(X, y, s):
            gp.add(xi, yi, si)
        return gp


def negative_log_likelihood(X: np.ndarray, y: np.ndarray, s: np.ndarray,
                            lengthscale: float | np.ndarray, signal_sd: float,
                            noise_sd: float, mean_sd: float = 0.0) -> float:
    """-log p(y | X) up to the constant n/2 log(2 pi), for a zero-mean SE GP with inputs X
    (n, 2) m taken with position sd s (n,) m, plus a constant mean of prior sd `mean_sd`
    marginalised out (mean_sd^2 added to every entry of K); 1e10 when the kernel matrix
    is not positive definite (keeps an optimiser away)."""
    sf, sn = float(signal_sd), float(noise_sd)
    K = SEKernel(lengthscale, sf)(X, X, s, s)
    K[np.diag_indices(len(y))] = sf * sf + sn * sn
    if mean_sd:
        K += float(mean_sd) ** 2
    try:
        c = cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 1e10
    return float(0.5 * y @ cho_solve((c, True), y, check_finite=False) + np.log(np.diag(c)).sum())

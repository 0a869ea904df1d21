"""Regions of the chart (a clean tiling into boxes) and the GP posterior of their averages.

f_g = (1/|g|) integral of f over box g. Its posterior is Gaussian with mean mu_g and
variance beta_g^2 (REFERENCE section 2, closed forms in `SEKernel.region_cov` and
`SEKernel.region_var`). A region is found when P(s (f_g - tau) > 0) > theta.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import ndtr

from .errors import ConfigError
from .gp import BlockUpdate, GaussianProcess, Update


@dataclass(frozen=True)
class Regions:
    """Boxes [lo_g, hi_g] (G, 2) in metres."""

    lo: np.ndarray
    hi: np.ndarray
    shape: tuple[int, int]

    @classmethod
    def tile(cls, extent: tuple[float, float], shape: tuple[int, int] = (10, 10)) -> Regions:
        """A gap-free, overlap-free tiling of [0, u_max] x [0, v_max] into nx by ny boxes,
        ordered row-major over (iy, ix)."""
        nx, ny = (int(v) for v in shape)
        if nx < 1 or ny < 1:
            raise ConfigError(f"regions must be (nx, ny) with both >= 1, got {shape!r}")
        ex = np.linspace(0.0, extent[0], nx + 1)
        ey = np.linspace(0.0, extent[1], ny + 1)
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
        ix, iy = ix.ravel(), iy.ravel()
        lo = np.column_stack([ex[ix], ey[iy]])
        hi = np.column_stack([ex[ix + 1], ey[iy + 1]])
        return cls(lo, hi, (nx, ny))

    def __len__(self) -> int:
        return len(self.lo)

    def mean_of(self, values: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Average of a map values[iy, ix] on nodes x, y over each box (nodes inside, (G,))."""
        out = np.empty(len(self))
        for g in range(len(self)):
            mx = (x >= self.lo[g, 0]) & (x <= self.hi[g, 0])
            my = (y >= self.lo[g, 1]) & (y <= self.hi[g, 1])
            out[g] = values[np.ix_(my, mx)].mean()
        return out


class RegionPosterior:
    """mu_g and beta_g^2 of every region, updated per observation in O(nG).

    Keeps W = L^-1 Omega^T row by row (Omega[g, i] = w_g(x_i)).
    """

    def __init__(self, gp: GaussianProcess, regions: Regions) -> None:
        if gp.n:
            raise ValueError("attach a RegionPosterior to a GP before its first observation")
        self.gp, self.regions = gp, regions
        self.mu = np.zeros(len(regions))
        self.beta2 = gp.kernel.region_var(regions.lo, regions.hi)
        self._W = np.empty((64, len(regions)))
        self.w = np.zeros(len(regions))

    def apply(self, u: Update) -> np.ndarray:
        """Fold in the GP's newest observation; returns its row w (G,)."""
        n = self.gp.n - 1
        if n == len(self._W):
            self._W = np.concatenate([self._W, np.empty_like(self._W)])
        k = self.gp.kernel.region_cov(self.regions.lo, self.regions.hi, u.x[None], u.s)[:, 0]
        w = (k - u.l @ self._W[:n]) / u.lam if n else k / u.lam
        self._W[n] = w
        self.mu += w * u.z_new
        self.beta2 = np.maximum(self.beta2 - w * w, 1e-300)
        self.w = w
        return w

    def apply_many(self, u: BlockUpdate) -> np.ndarray:
        """Fold in the GP's newest k observations (`GaussianProcess.add_many`) at once:
        W_new = lam^-1 (Omega_new^T - l W); returns W_new (k, G)."""
        k = len(u.z_new)
        n0 = self.gp.n - k
        while n0 + k > len(self._W):
            self._W = np.concatenate([self._W, np.empty_like(self._W)])
        K = self.gp.kernel.region_cov(self.regions.lo, self.regions.hi, u.X, u.s).T
        if n0:
            K -= u.l @ self._W[:n0]
        W = self._W[n0:n0 + k]
        W[:] = solve_triangular(u.lam, K, lower=True, check_finite=False)
        self.mu += W.T @ u.z_new
        self.beta2 = np.maximum(self.beta2 - np.einsum("ig,ig->g", W, W), 1e-300)
        self.w = W[-1]
        return W

    @property
    def W(self) -> np.ndarray:
        """(n, G) L^-1 Omega^T."""
        return self._W[: self.gp.n]

    def probability(self, tau: float, sign: float = 1.0) -> np.ndarray:
        """P(sign (f_g - tau) > 0) for every region (G,)."""
        return ndtr(sign * (self.mu - tau) / np.sqrt(self.beta2))

    def found(self, tau: float, theta: float, sign: float = 1.0) -> np.ndarray:
        """Boolean (G,): regions whose probability exceeds theta."""
        return self.probability(tau, sign) > theta

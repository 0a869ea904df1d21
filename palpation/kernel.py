"""Squared-exponential kernel on the surface chart, with Gaussian input noise.

k(x, x') = sf^2 exp(-sum_d (x_d - x'_d)^2 / (2 l_d^2)), x in metres on the chart.

Robot-position uncertainty enters as Gaussian input noise (Girard et al. 2003):
an observation taken at x_i + e_i, e_i ~ N(0, s_i^2 I), has the expected kernel

    E[k(x_i + e_i, x')] = sf^2 prod_d (l_d / l'_d) exp(-(x_id - x'_d)^2 / (2 l'_d^2)),
    l'_d^2 = l_d^2 + s_i^2 (+ s_j^2 between two noisy inputs),

and k(x_i, x_i) = sf^2 (the same realisation of the noise). With s = 0 it is the
plain kernel, so one code path serves both.
"""
from __future__ import annotations

import numpy as np
from scipy.special import erf

from .errors import ConfigError

_SQRT_HALF_PI = np.sqrt(np.pi / 2.0)


class SEKernel:
    """Squared-exponential kernel with per-axis length-scales (m) and signal sd."""

    def __init__(self, lengthscale: float | np.ndarray, signal_sd: float = 1.0) -> None:
        ls = np.broadcast_to(np.asarray(lengthscale, dtype=float), (2,)).copy()
        if not np.all(np.isfinite(ls)) or np.any(ls <= 0):
            raise ConfigError(f"lengthscale must be positive metres, got {lengthscale!r}")
        if not np.isfinite(signal_sd) or signal_sd <= 0:
            raise ConfigError(f"signal_sd must be positive, got {signal_sd!r}")
        self.lengthscale = ls
        self.signal_sd = float(signal_sd)

    @property
    def variance(self) -> float:
        """Prior variance sf^2."""
        return self.signal_sd ** 2

    def _axis(self, a: np.ndarray, b: np.ndarray, d: int, s2: np.ndarray | float) -> np.ndarray:
        l2 = self.lengthscale[d] ** 2 + s2
        return np.sqrt(self.lengthscale[d] ** 2 / l2) * np.exp(
            -0.5 * (a[:, None] - b[None, :]) ** 2 / l2)

    def __call__(self, A: np.ndarray, B: np.ndarray,
                 sa: np.ndarray | float = 0.0, sb: np.ndarray | float = 0.0) -> np.ndarray:
        """Cross-covariance (len(A), len(B)) between inputs with position sd sa, sb (m)."""
        A = np.atleast_2d(A)
        B = np.atleast_2d(B)
        s2 = np.add.outer(np.broadcast_to(np.square(sa), len(A)),
                          np.broadcast_to(np.square(sb), len(B)))
        return self.variance * self._axis(A[:, 0], B[:, 0], 0, s2) * self._axis(A[:, 1], B[:, 1], 1, s2)

    def grid(self, x: np.ndarray, y: np.ndarray, p: np.ndarray, s: float = 0.0) -> np.ndarray:
        """k(p, grid) for one point p (2,) against the grid x (nx,) by y (ny,), flattened
        row-major over (iy, ix): two exp() per axis, then an outer product."""
        kx = self._axis(np.array([p[0]]), x, 0, s * s)[0]
        ky = self._axis(np.array([p[1]]), y, 1, s * s)[0]
        return self.variance * np.outer(ky, kx).ravel()

    def region_cov(self, lo: np.ndarray, hi: np.ndarray, X: np.ndarray,
                   s: np.ndarray | float = 0.0) -> np.ndarray:
        """w_g(x) = Cov(f_g, f(x)), shape (G, n): the kernel averaged over each box
        [lo_g, hi_g] (G, 2); X (n, 2) with position sd s (m)."""
        X = np.atleast_2d(X)
        s2 = np.broadcast_to(np.square(s), len(X))
        area = np.prod(hi - lo, axis=1)
        out = np.full((len(lo), len(X)), self.variance)
        for d in range(2):
            l = self.lengthscale[d]
            lp = np.sqrt(l * l + s2)[None, :] * np.sqrt(2.0)
            out *= l * _SQRT_HALF_PI * (erf((hi[:, d, None] - X[None, :, d]) / lp)
                                        - erf((lo[:, d, None] - X[None, :, d]) / lp))
        return out / area[:, None]

    def region_var(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Z_g = Var(f_g) in closed form, shape (G,)."""
        side = hi - lo
        area = np.prod(side, axis=1)
        out = np.full(len(lo), self.variance)
        for d in range(2):
            l, L = self.lengthscale[d], side[:, d]
            out *= 2.0 * (L * l * _SQRT_HALF_PI * erf(L / (np.sqrt(2.0) * l))
                          + l * l * (np.exp(-L * L / (2.0 * l * l)) - 1.0))
        return out / area ** 2

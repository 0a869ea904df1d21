"""The stiffness belief of a search: a GP plus its posteriors on the candidate grid and
on the regions, all updated together per observation; `refit` re-conditions all three
on the same data under new hyper-parameters, in batch."""
from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from .gp import GaussianProcess, Update
from .grid import Grid
from .posterior import GridPosterior
from .regions import RegionPosterior, Regions


@dataclass(frozen=True)
class Observation:
    """One observation folded into a Belief: its row `index` in the GP (0-based), the
    point x (2,) m, value y, position sd s (m), the GP update `u`, and the new rows of
    the grid posterior `q` (N,) and of the region posterior `w` (G,)."""

    index: int
    x: np.ndarray
    y: float
    s: float
    u: Update
    q: np.ndarray
    w: np.ndarray


class Belief:
    """GP over the chart (m) with the posterior on `grid` and on `regions`."""

    def __init__(self, grid: Grid, regions: Regions, lengthscale: float | np.ndarray,
                 signal_sd: float = 1.0, noise_sd: float = 0.01) -> None:
        self.grid, self.regions = grid, regions
        self._attach(GaussianProcess(lengthscale, signal_sd, noise_sd))

    def _attach(self, gp: GaussianProcess) -> None:
        self.gp = gp
        self.post = GridPosterior(gp, self.grid)
        self.region_post = RegionPosterior(gp, self.regions)

    def refit(self, lengthscale: float | np.ndarray, signal_sd: float) -> None:
        """Condition on the same observations under a new length-scale (m) and signal sd
        (noise sd kept), in batch: one Cholesky of the kernel matrix, then Q = L^-1 k(X, X*)
        and W = L^-1 Omega^T in one triangular solve each. Equal to folding the
        observations in one by one under those hyper-parameters (to rounding). An
        acquisition on this belief must then `rebuild` its own state."""
        old = self.gp
        X, y, s = old.X.copy(), old.y.copy(), old.position_sd.copy()
        self._attach(GaussianProcess(lengthscale, signal_sd, old.noise_sd, capacity=max(256, 2 * len(y))))
        if len(y):
            u = self.gp.add_many(X, y, s)
            self.post.apply_many(u)
            self.region_post.apply_many(u)

    @property
    def kernel(self):
        return self.gp.kernel

    @property
    def noise_sd(self) -> float:
        return self.gp.noise_sd

    @property
    def n(self) -> int:
        """Number of observations folded in."""
        return self.gp.n

    def observe(self, x: np.ndarray, y: float, position_sd: float = 0.0) -> Observation:
        """Condition on y measured at x (m) with position sd (m); the returned
        Observation is what an acquisition's `observe` is told."""
        u = self.gp.add(x, y, position_sd)
        q = self.post.apply(u)
        w = self.region_post.apply(u)
        return Observation(self.gp.n - 1, u.x, float(y), u.s, u, q, w)

    def mean_map(self) -> np.ndarray:
        """Posterior mean on the grid, shape (ny, nx)."""
        return self.post.mean.reshape(self.grid.shape)

"""The stiffness belief of a search: a GP plus its posteriors on the candidate grid and
on the regions, all updated together per observation."""
from __future__ import annotations

import numpy as np

from .gp import GaussianProcess, Update
from .grid import Grid
from .posterior import GridPosterior
from .regions import RegionPosterior, Regions


class Belief:
    """GP over the chart (m) with the posterior on `grid` and on `regions`."""

    def __init__(self, grid: Grid, regions: Regions, lengthscale: float | np.ndarray,
                 signal_sd: float = 1.0, noise_sd: float = 0.01) -> None:
        self.gp = GaussianProcess(lengthscale, signal_sd, noise_sd)
        self.grid, self.regions = grid, regions
        self.post = GridPosterior(self.gp, grid)
        self.region_post = RegionPosterior(self.gp, regions)
        self.last: Update | None = None

    @property
    def kernel(self):
        return self.gp.kernel

    @property
    def noise_sd(self) -> float:
        return self.gp.noise_sd

    def observe(self, x: np.ndarray, y: float, position_sd: float = 0.0) -> Update:
        """Condition on y measured at x (m) with position sd (m)."""
        u = self.gp.add(x, y, position_sd)
        self.post.apply(u)
        self.region_post.apply(u)
        self.last = u
        return u

    def mean_map(self) -> np.ndarray:
        """Posterior mean on the grid, shape (ny, nx)."""
        return self.post.mean.reshape(self.grid.shape)

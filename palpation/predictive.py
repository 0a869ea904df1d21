"""The predictive model of the next measurement used by look-ahead acquisitions.

AAS scores a candidate by how the *reporting* GP (the protocol's fixed
hyper-parameters) would move after a measurement y*. That update is exact for any
y*; what y* is likely to be is a separate question, best answered by the model that
fits the data. `FittedPredictive` is a zero-mean GP with the same SE kernel family
whose length-scale and signal sd are refitted by marginal likelihood on a geometric
schedule of observation counts (noise sd fixed: the sensor's). Until `min_points`
observations it uses the reporting GP's hyper-parameters; after `max_fit_points` the
hyper-parameters stay fixed (they are well determined by then, and a refit is O(n^3)).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .gp import GaussianProcess, negative_log_likelihood
from .grid import Grid
from .posterior import GridPosterior


def fit_se_hyperparameters(X: np.ndarray, y: np.ndarray, s: np.ndarray, noise_sd: float,
                           init: tuple[float, float], bounds: tuple[tuple[float, float], ...]
                           ) -> tuple[float, float]:
    """(lengthscale m, signal sd) maximising log p(y | X) of a zero-mean SE GP with
    position sd s (m) and fixed noise sd; L-BFGS-B over log-parameters within bounds."""
    res = minimize(lambda th: negative_log_likelihood(X, y, s, *np.exp(th), noise_sd),
                   np.log(init), method="L-BFGS-B", bounds=[tuple(np.log(b)) for b in bounds])
    l, sf = np.exp(res.x)
    return float(l), float(sf)


class FittedPredictive:
    """Posterior predictive mean and variance of y on the grid under refitted hyper-parameters."""

    def __init__(self, grid: Grid, lengthscale: float, signal_sd: float, noise_sd: float,
                 min_points: int = 5, growth: float = 1.4, max_fit_points: int = 100,
                 lengthscale_range: tuple[float, float] = (0.5, 4.0),
                 signal_range: tuple[float, float] = (0.25, 5.0)) -> None:
        self.grid, self.noise_sd = grid, float(noise_sd)
        self.lengthscale, self.signal_sd = float(np.mean(lengthscale)), float(signal_sd)
        self._l0, self._sf0 = self.lengthscale, self.signal_sd
        self.min_points, self.growth = int(min_points), float(growth)
        self.max_fit_points = int(max_fit_points)
        self._lr, self._sr = lengthscale_range, signal_range
        self._X, self._y, self._s = [], [], []
        self._next_fit = self.min_points
        self._rebuild()

    def _rebuild(self) -> None:
        self.gp = GaussianProcess(self.lengthscale, self.signal_sd, self.noise_sd,
                                  capacity=max(64, 2 * len(self._y)))
        self.post = GridPosterior(self.gp, self.grid)
        for x, y, s in zip(self._X, self._y, self._s):
            self.post.apply(self.gp.add(x, y, s))

    def observe(self, x: np.ndarray, y: float, position_sd: float = 0.0) -> None:
        """Add one measurement; refit when the count reaches the schedule."""
        self._X.append(np.asarray(x, dtype=float))
        self._y.append(float(y))
        self._s.append(float(position_sd))
        if self.max_fit_points >= len(self._y) >= self._next_fit:
            self.lengthscale, self.signal_sd = fit_se_hyperparameters(
                np.array(self._X), np.array(self._y), np.array(self._s), self.noise_sd,
                (self.lengthscale, self.signal_sd),
                ((self._l0 * self._lr[0], self._l0 * self._lr[1]),
                 (self._sf0 * self._sr[0], self._sf0 * self._sr[1])))
            self._next_fit = max(self._next_fit + 1, int(np.ceil(self._next_fit * self.growth)))
            self._rebuild()
        else:
            self.post.apply(self.gp.add(x, y, position_sd))

    @property
    def mean(self) -> np.ndarray:
        """(N,) predictive mean of y on the grid."""
        return self.post.mean

    @property
    def var(self) -> np.ndarray:
        """(N,) predictive variance of y (noise included) on the grid."""
        return self.post.var + self.noise_sd ** 2

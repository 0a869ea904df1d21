"""The predictive model of the next measurement used by look-ahead acquisitions.

AAS scores a candidate by how the *reporting* GP (the protocol's fixed
hyper-parameters) would move after a measurement y*. That update is exact for any
y*; what y* is likely to be is a separate question, best answered by a model that
fits the data. `AveragedPredictive` averages zero-mean SE GPs over a grid of
length-scales and signal sds (multiples of the reporting GP's), each weighted by its
marginal likelihood p(y | X, l_k, sf_k) under a uniform prior on the grid (Bayesian
model averaging), and hands back the mixture's mean and variance (moment matched).

Why averaging and not a maximum-likelihood refit: with few, adaptively chosen probes
the likelihood is flat and its maximum jumps (on the paper's protocol, 8 probes gave
l from 7.5 to 60 mm); the average keeps every plausible model in play. Measured on
400 ground truths of the paper's protocol (seeds 100-499), AAS recall at 10/20/30
probes went 0.471/0.781/0.921 (ML refit) -> 0.489/0.803/0.926; a grid reaching below
the reporting hyper-parameters (l x 0.75, sf x 0.5) gave less (0.475/0.782/0.922 on
seeds 100-299).

Every model keeps its own GridPosterior (O(nN) per observation each). A model whose
weight falls below `prune` (1e-8: below anything it could add to the mixture) is
dropped for good; within a few tens of probes one or two models remain.
`observe_many` conditions on a batch (after a refit of the reporting GP): every model's
Cholesky first, then the grid posteriors of the models the new weights keep only.
"""
from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .gp import GaussianProcess
from .grid import Grid
from .posterior import GridPosterior


class AveragedPredictive:
    """Predictive mean and variance of y on the grid, averaged over SE hyper-parameters.

    The grid is ``lengthscale * lengthscale_factors`` x ``signal_sd * signal_factors``
    (m, phantom units); the noise sd (the sensor's) is shared.
    """

    def __init__(self, grid: Grid, lengthscale: float | np.ndarray, signal_sd: float, noise_sd: float,
                 lengthscale_factors: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0),
                 signal_factors: tuple[float, ...] = (1.0, 2.0, 3.0), prune: float = 1e-8) -> None:
        if min(lengthscale_factors, default=0) <= 0 or min(signal_factors, default=0) <= 0:
            raise ConfigError("lengthscale_factors and signal_factors must be non-empty and positive")
        self.grid, self.noise_sd, self.prune = grid, float(noise_sd), float(prune)
        ls = np.asarray(lengthscale, dtype=float)
        self.hyper = [(ls * a, float(signal_sd) * b) for a in lengthscale_factors for b in signal_factors]
        self.gps = [GaussianProcess(l, sf, noise_sd) for l, sf in self.hyper]
        self.posts = [GridPosterior(gp, grid) for gp in self.gps]
        self.weights = np.full(len(self.gps), 1.0 / len(self.gps))
        self._mix()

    def observe(self, x: np.ndarray, y: float, position_sd: float = 0.0) -> None:
        """Condition every model on one measurement y at x (m), then re-weight."""
        for gp, post in zip(self.gps, self.posts):
            post.apply(gp.add(x, y, position_sd))
        self._reweight()
        self._mix()

    def observe_many(self, X: np.ndarray, y: np.ndarray, position_sd: np.ndarray | float = 0.0) -> None:
        """Condition every model on measurements y (k,) at X (k, 2) m at once, then
        re-weight; the grid posteriors of models pruned by the new weights are skipped.
        Equal to k calls of `observe` when those prune nothing in between."""
        updates = [gp.add_many(X, y, position_sd) for gp in self.gps]
        keep = self._reweight()
        for post, u in zip(self.posts, [u for u, k in zip(updates, keep) if k]):
            post.apply_many(u)
        self._mix()

    def _reweight(self) -> np.ndarray:
        """Weights from the models' marginal likelihoods; drops (and returns the mask of
        kept) models below `prune`."""
        log_ml = np.array([gp.log_marginal_likelihood() for gp in self.gps])
        w = np.exp(log_ml - log_ml.max())
        w /= w.sum()
        keep = w >= self.prune
        self.hyper = [h for h, k in zip(self.hyper, keep) if k]
        self.gps = [g for g, k in zip(self.gps, keep) if k]
        self.posts = [p for p, k in zip(self.posts, keep) if k]
        self.weights = w[keep] / w[keep].sum()
        return keep

    def _mix(self) -> None:
        self._mean = sum(w * p.mean for w, p in zip(self.weights, self.posts))
        second = sum(w * (p.var + p.mean ** 2) for w, p in zip(self.weights, self.posts))
        self._var = np.maximum(second - self._mean ** 2, 0.0)

    @property
    def mean(self) -> np.ndarray:
        """(N,) predictive mean of y on the grid."""
        return self._mean

    @property
    def var(self) -> np.ndarray:
        """(N,) predictive variance of y (noise included) on the grid."""
        return self._var + self.noise_sd ** 2

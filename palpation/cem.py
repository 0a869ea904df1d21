"""Cross-entropy minimisation with a Gaussian-mixture sampling density.

The paper's formulation (Kobilarov, "Cross-entropy motion planning", IJRR 2012):
sample N plans from a K-component Gaussian mixture, score them, keep the elite
fraction rho of lowest cost, refit the mixture to the elite set by a weighted EM
step and smooth the parameters towards the previous ones.

Bounds without edge bias: the mixture lives in an unbounded space u in R^d and
every sample is mapped to the box by the smooth bijection
``z = lo + (hi - lo) * sigmoid(u)``. Nothing is clipped, so no probability mass
piles up on the bounds, and a bound can still be approached arbitrarily closely.
How much of the first samples' mass lies near the bounds is the initial spread's
choice (``CEMOptions.init_sd``).

Elite importance weights: elite sample i gets weight
``exp(-(J_i - J_min) / (T (J_gamma - J_min)))`` with J_gamma the elite threshold
and T = ``elite_temperature`` (T = inf gives the plain indicator of CE).

Infeasible samples carry cost +inf; they are never elite. If an iteration has no
feasible sample the mixture is widened and kept; if no feasible sample is ever
found :class:`~palpation.errors.InfeasiblePlanError` is raised.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import ConfigError, InfeasiblePlanError

__all__ = ["CEMOptions", "GaussianMixture", "CEMResult", "CrossEntropyOptimizer", "weighted_em_step"]

_U_MAX = 8.0  # |u| cap when mapping a bounded point back (sigmoid(8) = 0.99966)


@dataclass(frozen=True)
class CEMOptions:
    """Settings of the cross-entropy method.

    Args:
        n_samples: samples N per iteration.
        n_iterations: CE iterations.
        n_components: K Gaussians in the mixture.
        elite_fraction: rho, the fraction of samples kept as elite.
        smoothing: alpha in theta <- alpha theta_new + (1 - alpha) theta_old (0.8 as the original).
        elite_temperature: T of the elite importance weights (inf = uniform weights).
        em_steps: weighted EM steps per CE iteration.
        init_sd: standard deviation of the initial mixture in the unbounded space.
            1.5 (the default) spreads samples over the whole box through the sigmoid;
            5 puts most first samples near (never on) the bounds, where the optima of
            the paper's time-integral plan cost lie (fast plans cover more of the map):
            the "paper" planner preset uses 5 (PlannerOptions.init_sd; on
            benchmarks/plan_time.py's development maps the mean plan cost was -0.716 /
            -0.770 / -0.777 / -0.779 / -0.779 at init_sd 1.5 / 3 / 4 / 5 / 6, the paper's
            clipped CE -0.770), while an optimum inside the box is found less often.
        warm_sd: standard deviation of the warm-started component.
        reg: ridge added to each covariance (unbounded-space units squared).
    """

    n_samples: int = 1000
    n_iterations: int = 10
    n_components: int = 3
    elite_fraction: float = 0.1
    smoothing: float = 0.8
    elite_temperature: float = 1.0
    em_steps: int = 1
    init_sd: float = 1.5
    warm_sd: float = 0.5
    reg: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("n_samples", "n_iterations", "n_components", "em_steps"):
            val = getattr(self, name)
            if int(val) != val or val < 1:
                raise ConfigError(f"CEMOptions.{name} must be a positive integer, got {val!r}")
        if not 0 < self.elite_fraction <= 1:
            raise ConfigError(f"CEMOptions.elite_fraction must be in (0, 1], got {self.elite_fraction!r}")
        if not 0 < self.smoothing <= 1:
            raise ConfigError(f"CEMOptions.smoothing must be in (0, 1], got {self.smoothing!r}")
        if not self.elite_temperature > 0:
            raise ConfigError(f"CEMOptions.elite_temperature must be > 0 (inf for uniform), got {self.elite_temperature!r}")
        for name in ("init_sd", "warm_sd", "reg"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"CEMOptions.{name} must be a positive number, got {getattr(self, name)!r}")
        if self.n_components * 1 > self.n_samples:
            raise ConfigError("CEMOptions.n_components must not exceed n_samples")

    @property
    def n_elite(self) -> int:
        """Number of elite samples per iteration (at least 1)."""
        return max(1, int(np.ceil(self.elite_fraction * self.n_samples)))


@dataclass
class GaussianMixture:
    """K-component Gaussian mixture in R^d: weights (K,), means (K, d), covariances (K, d, d)."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    @property
    def n_components(self) -> int:
        return self.weights.shape[0]

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw (n, d) samples."""
        counts = rng.multinomial(n, self.weights / self.weights.sum())
        d = self.means.shape[1]
        out = np.empty((n, d))
        chol = np.linalg.cholesky(self.covs)
        start = 0
        for k, c in enumerate(counts):
            if c == 0:
                continue
            eps = rng.standard_normal((c, d))
            out[start:start + c] = self.means[k] + eps @ chol[k].T
            start += c
        return out

    def log_component_densities(self, x: np.ndarray) -> np.ndarray:
        """(n, K) log of weight_k * N(x; mean_k, cov_k)."""
        d = x.shape[1]
        chol = np.linalg.cholesky(self.covs)  # (K, d, d)
        diff = (x[None] - self.means[:, None]).transpose(0, 2, 1)  # (K, d, n)
        sol = np.linalg.solve(chol, diff)  # all K at once (one batched LAPACK call)
        maha = np.einsum("kin,kin->nk", sol, sol)
        logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        with np.errstate(divide="ignore"):
            return np.log(self.weights) - 0.5 * (maha + logdet + d * np.log(2 * np.pi))

    def copy(self) -> "GaussianMixture":
        return GaussianMixture(self.weights.copy(), self.means.copy(), self.covs.copy())


def weighted_em_step(gm: GaussianMixture, x: np.ndarray, w: np.ndarray, reg: float) -> GaussianMixture:
    """One EM step of a mixture fitted to samples x (n, d) with weights w (n,) >= 0.

    E-step: responsibilities r_ik proportional to pi_k N(x_i; mu_k, Sigma_k).
    M-step with s_ik = w_i r_ik: pi_k = sum_i s_ik / sum s, mu_k = sum_i s_ik x_i / N_k,
    Sigma_k = sum_i s_ik (x_i - mu_k)(x_i - mu_k)^T / N_k + reg I. A component that
    receives (almost) no weight keeps its previous parameters.
    """
    n, d = x.shape
    logp = gm.log_component_densities(x)
    logp -= logp.max(axis=1, keepdims=True)
    r = np.exp(logp)
    r /= r.sum(axis=1, keepdims=True)
    s = r * (w / w.sum())[:, None]  # (n, K), sums to 1
    nk = s.sum(axis=0)
    new = gm.copy()
    eye = np.eye(d)
    for k in range(gm.n_components):
        if nk[k] < 1e-8:
            continue
        mu = s[:, k] @ x / nk[k]
        diff = x - mu
        cov = (diff * s[:, k, None]).T @ diff / nk[k]
        new.means[k] = mu
        new.covs[k] = 0.5 * (cov + cov.T) + reg * eye
    new.weights = np.maximum(nk, 1e-8)
    new.weights /= new.weights.sum()
    return new


@dataclass(frozen=True)
class CEMResult:
    """Outcome of a CE minimisation.

    Attributes:
        x: (d,) best sample found (in the box).
        cost: its cost.
        n_evaluations: cost evaluations made.
        n_feasible: evaluations with finite cost.
        best_per_iteration: (n_iterations,) best cost so far after each iteration.
        mixture: final mixture (unbounded space).
    """

    x: np.ndarray
    cost: float
    n_evaluations: int
    n_feasible: int
    best_per_iteration: np.ndarray
    mixture: GaussianMixture


class CrossEntropyOptimizer:
    """Gaussian-mixture CE minimiser over the box [lower, upper] in R^d.

    Args:
        lower, upper: (d,) box bounds, lower < upper.
        options: :class:`CEMOptions`.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, options: CEMOptions | None = None) -> None:
        lo = np.asarray(lower, dtype=float).reshape(-1)
        hi = np.asarray(upper, dtype=float).reshape(-1)
        if lo.shape != hi.shape or not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(lo >= hi):
            raise ConfigError("CE bounds must be finite arrays of equal length with lower < upper")
        self.lower, self.upper = lo, hi
        self.options = options or CEMOptions()
        self.dim = lo.size

    # ------------------------------------------------------ bijection box <-> R^d
    def to_box(self, u: np.ndarray) -> np.ndarray:
        """Map unbounded u to the box: lo + (hi - lo) sigmoid(u) (1 / (1 + e^-u): half the time of tanh)."""
        with np.errstate(over="ignore"):                 # u < -709: e^-u = inf, sigmoid 0 as the limit
            return self.lower + (self.upper - self.lower) / (1.0 + np.exp(-u))

    def from_box(self, z: np.ndarray) -> np.ndarray:
        """Inverse map (points on or beyond the bounds go to |u| = 8)."""
        p = (np.asarray(z, dtype=float) - self.lower) / (self.upper - self.lower)
        p = np.clip(p, 1.0 / (1.0 + np.exp(_U_MAX)), 1.0 / (1.0 + np.exp(-_U_MAX)))
        return np.log(p) - np.log1p(-p)

    def initial_mixture(self, rng: np.random.Generator, warm_start: np.ndarray | None = None) -> GaussianMixture:
        """Broad mixture in u space; component 0 centred on ``warm_start`` if given."""
        o = self.options
        K, d = o.n_components, self.dim
        means = rng.normal(0.0, 0.5 * o.init_sd, size=(K, d)) if K > 1 else np.zeros((1, d))
        covs = np.repeat((o.init_sd ** 2 * np.eye(d))[None], K, axis=0)
        if warm_start is not None:
            means[0] = self.from_box(warm_start)
            covs[0] = o.warm_sd ** 2 * np.eye(d)
        return GaussianMixture(np.full(K, 1.0 / K), means, covs)

    def minimize(
        self,
        cost: Callable[[np.ndarray], np.ndarray],
        rng: np.random.Generator | int | None = None,
        warm_start: np.ndarray | None = None,
    ) -> CEMResult:
        """Minimise ``cost`` ((B, d) box points -> (B,) costs, +inf = infeasible).

        Args:
            cost: vectorised cost.
            rng: Generator or seed (the only source of randomness).
            warm_start: (d,) previous solution; it is scored in the first
                iteration and centres one mixture component.

        Raises:
            InfeasiblePlanError: no sample had a finite cost.
        """
        rng = np.random.default_rng(rng)
        o = self.options
        gm = self.initial_mixture(rng, warm_start)
        best_x, best_c = None, np.inf
        n_feasible = 0
        hist = np.empty(o.n_iterations)
        n_el = o.n_elite
        for it in range(o.n_iterations):
            u = gm.sample(o.n_samples, rng)
            if it == 0 and warm_start is not None:
                u[0] = self.from_box(warm_start)
            z = self.to_box(u)
            c = np.asarray(cost(z), dtype=float).reshape(-1)
            if c.shape[0] != z.shape[0]:
                raise ConfigError(f"cost must return one value per sample ({z.shape[0]}), got {c.shape}")
            c = np.where(np.isnan(c), np.inf, c)
            feas = np.isfinite(c)
            nf = int(feas.sum())
            n_feasible += nf
            if nf == 0:
                gm.covs *= 2.0  # widen and try again
                hist[it] = best_c
                continue
            k = min(n_el, nf)
            elite = np.argpartition(c, k - 1)[:k] if k < c.size else np.arange(c.size)
            elite = elite[np.isfinite(c[elite])]
            ce = c[elite]
            i_best = elite[np.argmin(ce)]
            if c[i_best] < best_c:
                best_c, best_x = float(c[i_best]), z[i_best].copy()
            hist[it] = best_c
            spread = ce.max() - ce.min()
            if np.isfinite(o.elite_temperature) and spread > 0:
                w = np.exp(-(ce - ce.min()) / (o.elite_temperature * spread))
            else:
                w = np.ones_like(ce)
            new = gm
            for _ in range(o.em_steps):
                new = weighted_em_step(new, u[elite], w, o.reg)
            a = o.smoothing
            gm = GaussianMixture(
                a * new.weights + (1 - a) * gm.weights,
                a * new.means + (1 - a) * gm.means,
                a * new.covs + (1 - a) * gm.covs,
            )
        if best_x is None:
            raise InfeasiblePlanError(
                f"cross-entropy search found no feasible sample in {o.n_iterations} x {o.n_samples} draws; "
                "free space around the start may be too small (remove restricted regions, reduce the tip radius "
                "or move the start)"
            )
        return CEMResult(best_x, best_c, o.n_iterations * o.n_samples, n_feasible, hist, gm)

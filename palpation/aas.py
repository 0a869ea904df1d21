"""Active Area Search (Ma, Garnett, Schneider, AISTATS 2014), closed form.

Utility of candidate x*_j: the expected number of regions not yet found that a
measurement y*_j would make found (REFERENCE section 2):

    V_j = sf^2 + sn^2 - ||Q[:, j]||^2              posterior predictive variance of y*_j
    C   = Omega* - W^T Q                           C[g, j] = Cov(f_g, y*_j | data)
    nu  = |C| / sqrt(V);  beta'^2 = beta^2 - nu^2
    P   = Phi((s (mu_g - tau) - beta' Phi^-1(theta)) / nu)

C is kept incrementally: C -= w q^T per observation (O(GN)); `rebuild` recomputes it
in one product, C = Omega* - W^T Q, after the belief's hyper-parameters changed
(`Belief.refit`, lengthscale="auto").

`exploration` (gamma in [0, 1]) tempers the look-ahead variance,
V_gamma = V^(1 - gamma) (sf^2 + sn^2)^gamma: gamma = 0 is the exact one-step
look-ahead; gamma = 1 is what the original code computed by accident (the prior V
cached forever), which spreads probes away from data. Measured on the paper's
randomized protocol (100 runs, benchmarks/recall_discrete.py), gamma = 0.5 raises mean
recall at 10/20/30 probes over gamma = 0 (0.44/0.71/0.90 -> 0.47/0.76/0.91): the default.

`predictive` says what y* is likely to be. "fixed": the reporting GP's own predictive
N(m*, V). "averaged" (default): SE GPs averaged over a grid of length-scales and signal
sds by marginal likelihood (`palpation.predictive.AveragedPredictive`), variance
floored at V: y* ~ N(m_p, max(V_p, V)). The reporting GP's update for a given y* is
exact either way, so P = Phi((s (mu_g + C/V (m_p - m*) - tau) - beta' Phi^-1(theta))
/ (nu sqrt(max(V_p, V) / V))). On the paper's protocol, where the inference
length-scale (15 mm) is half the truth's (30 mm), AAS reaches 0.49/0.80/0.93 at
10/20/30 probes (400 ground truths, seeds 100-499; the reporting predictive with the
original's cached prior V: 0.45/0.76/0.91).
"""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

from .acquisition import Acquisition
from .belief import Belief, Observation
from .errors import ConfigError
from .predictive import AveragedPredictive

# Below this argument Phi < 1e-9: such (region, candidate) pairs add nothing.
_ARG_FLOOR = -6.0


class ActiveAreaSearch(Acquisition):
    """AAS for regions with f_g above `tau` (sign=+1) or below it (sign=-1) with
    probability above `theta`."""

    name = "aas"

    def __init__(self, belief: Belief, tau: float = 1.0, theta: float = 0.8, sign: float = 1.0,
                 exploration: float = 0.5, predictive: str = "averaged") -> None:
        super().__init__(belief)
        if belief.gp.n:
            raise ConfigError("create the AAS acquisition before the first observation (rebuild() then "
                              "follows a refit of the belief)")
        if not 0.0 <= exploration <= 1.0:
            raise ConfigError(f"exploration must be in [0, 1], got {exploration!r}")
        self.exploration = float(exploration)
        if predictive not in ("fixed", "averaged"):
            raise ConfigError(f"predictive must be 'fixed' or 'averaged', got {predictive!r}")
        self.predictive = None if predictive == "fixed" else self._averaged()
        if not 0.5 <= theta < 1.0:
            raise ConfigError(f"theta must be in [0.5, 1), got {theta!r}")
        if sign not in (1.0, -1.0, 1, -1):
            raise ConfigError(f"sign must be +1 (find high regions) or -1, got {sign!r}")
        self.tau, self.theta, self.sign = float(tau), float(theta), float(sign)
        self._c = float(ndtri(theta))
        r = belief.regions
        self.C = belief.kernel.region_cov(r.lo, r.hi, belief.grid.points)   # (G, N), no data yet
        self.reported = np.zeros(len(r), dtype=bool)

    def _averaged(self) -> AveragedPredictive:
        """The averaged predictive anchored at the belief's hyper-parameters, conditioned
        on its data (in batch)."""
        b = self.belief
        p = AveragedPredictive(b.grid, b.kernel.lengthscale, b.kernel.signal_sd, b.noise_sd)
        if b.n:
            p.observe_many(b.gp.X, b.gp.y, b.gp.position_sd)
        return p

    def rebuild(self) -> None:
        """State from the belief as it is (after `Belief.refit`): C = Omega* - W^T Q in one
        product, the averaged predictive re-anchored at the new hyper-parameters and
        conditioned on the data in batch; regions already reported stay reported."""
        b = self.belief
        r = b.regions
        self.C = b.kernel.region_cov(r.lo, r.hi, b.grid.points) - b.region_post.W.T @ b.post.Q
        if self.predictive is not None:
            self.predictive = self._averaged()
        self.reported |= b.region_post.found(self.tau, self.theta, self.sign)

    def _update(self, obs: Observation) -> None:
        self.C -= np.outer(obs.w, obs.q)
        if self.predictive is not None:
            self.predictive.observe(obs.x, obs.y, obs.s)
        self.reported |= self.belief.region_post.found(self.tau, self.theta, self.sign)

    def found(self) -> np.ndarray:
        """(G,) regions found so far (once found, a region's reward is collected)."""
        return self.reported

    def _gain(self, a: np.ndarray, beta2: np.ndarray, nu2: np.ndarray,
              scale: np.ndarray | None = None, shift: np.ndarray | None = None) -> np.ndarray:
        """Phi((a + shift - beta' c) / (nu scale)) with beta'^2 = max(beta2 - nu2, 0), in
        float32; a, beta2 (G, 1), nu2 (G, N) (overwritten), shift (G, N), scale (N,)."""
        bp = np.subtract(beta2, nu2)
        np.maximum(bp, 0.0, out=bp)
        np.sqrt(bp, out=bp)
        bp *= np.float32(-self._c)
        bp += a
        if shift is not None:
            bp += shift
        nu = np.sqrt(nu2, out=nu2)
        if scale is not None:
            nu *= scale
        np.maximum(nu, np.float32(1e-30), out=nu)
        bp /= nu                                     # the argument of Phi
        P = np.zeros(bp.shape)
        live = bp > _ARG_FLOOR
        P[live] = ndtr(bp[live].astype(np.float64))
        return P

    def region_gain(self) -> np.ndarray:
        """(G_open, N) probability that measuring at each candidate finds each open region;
        the open regions are those not yet found, in order."""
        b = self.belief
        rp = b.region_post
        open_ = ~self.found()
        sn2 = b.noise_sd ** 2
        V = (b.post.var + sn2) ** (1 - self.exploration) * (b.kernel.variance + sn2) ** self.exploration
        a = (self.sign * (rp.mu[open_] - self.tau)).astype(np.float32)[:, None]
        beta2 = rp.beta2[open_].astype(np.float32)[:, None]
        C = self.C[open_].astype(np.float32)
        nu2 = np.square(C)
        nu2 /= V.astype(np.float32)
        if self.predictive is None:
            return self._gain(a, beta2, nu2)
        # y* ~ N(m_p, V_p): mu_g' = mu_g + C/V (y* - m*) has mean shifted by C/V (m_p - m*)
        # and sd |C|/V sqrt(V_p) = nu sqrt(V_p / V).
        p = self.predictive
        shift = np.multiply(C, (self.sign * (p.mean - b.post.mean) / V).astype(np.float32), out=C)
        return self._gain(a, beta2, nu2, np.sqrt(np.maximum(p.var / V, 1.0)).astype(np.float32), shift)

    def scores(self) -> np.ndarray:
        return self.region_gain().sum(axis=0)

"""Active Area Search (Ma, Garnett, Schneider, AISTATS 2014), closed form.

Utility of candidate x*_j: the expected number of regions not yet found that a
measurement y*_j would make found (REFERENCE section 2):

    V_j = sf^2 + sn^2 - ||Q[:, j]||^2              posterior predictive variance of y*_j
    C   = Omega* - W^T Q                           C[g, j] = Cov(f_g, y*_j | data)
    nu  = |C| / sqrt(V);  beta'^2 = beta^2 - nu^2
    P   = Phi((s (mu_g - tau) - beta' Phi^-1(theta)) / nu)

C is kept incrementally: C -= w q^T per observation (O(GN)), never recomputed.
"""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

from .acquisition import Acquisition
from .belief import Belief
from .errors import ConfigError
from .gp import Update

# Below this argument Phi < 1e-9: such (region, candidate) pairs add nothing.
_ARG_FLOOR = -6.0


class ActiveAreaSearch(Acquisition):
    """AAS for regions with f_g above `tau` (sign=+1) or below it (sign=-1) with
    probability above `theta`."""

    name = "aas"

    def __init__(self, belief: Belief, tau: float = 1.0, theta: float = 0.8, sign: float = 1.0) -> None:
        super().__init__(belief)
        if not 0.5 <= theta < 1.0:
            raise ConfigError(f"theta must be in [0.5, 1), got {theta!r}")
        if sign not in (1.0, -1.0, 1, -1):
            raise ConfigError(f"sign must be +1 (find high regions) or -1, got {sign!r}")
        self.tau, self.theta, self.sign = float(tau), float(theta), float(sign)
        self._c = float(ndtri(theta))
        r = belief.regions
        self.C = belief.kernel.region_cov(r.lo, r.hi, belief.grid.points)   # (G, N), no data yet
        for _ in range(belief.gp.n):                                          # attach mid-search
            raise ConfigError("create the AAS acquisition before the first observation")

    def observe(self, u: Update) -> None:
        w, q = self.belief.region_post.w, self.belief.post.q
        self.C -= np.outer(w, q)

    def found(self) -> np.ndarray:
        """(G,) regions already found."""
        return self.belief.region_post.found(self.tau, self.theta, self.sign)

    def region_gain(self) -> np.ndarray:
        """(G_open, N) probability that measuring at each candidate finds each open region;
        the open regions are those not yet found, in order."""
        b = self.belief
        rp = b.region_post
        open_ = ~self.found()
        V = b.post.var + b.noise_sd ** 2
        inv_sd = (1.0 / np.sqrt(np.maximum(V, 1e-300))).astype(np.float32)
        a = (self.sign * (rp.mu[open_] - self.tau)).astype(np.float32)[:, None]
        beta2 = rp.beta2[open_].astype(np.float32)[:, None]
        nu = np.abs(self.C[open_]).astype(np.float32)
        nu *= inv_sd
        bp = np.square(nu)
        np.subtract(beta2, bp, out=bp)
        np.maximum(bp, 0.0, out=bp)
        np.sqrt(bp, out=bp)
        bp *= np.float32(-self._c)
        bp += a
        np.maximum(nu, np.float32(1e-30), out=nu)
        bp /= nu                                     # bp is now the argument of Phi
        P = np.zeros(bp.shape)
        live = bp > _ARG_FLOOR
        P[live] = ndtr(bp[live].astype(np.float64))
        return P

    def scores(self) -> np.ndarray:
        return self.region_gain().sum(axis=0)

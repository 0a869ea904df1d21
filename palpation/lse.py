"""Level Set Estimation (Gotovos, Casati, Hitz, Krause, IJCAI 2013).

Confidence intervals Q_t(x) = [mu - sqrt(beta) sd, mu + sqrt(beta) sd] are intersected
over time, C_t = C_{t-1} & Q_t, so they only shrink. With an explicit level h:
high if min C_t + eps > h, low if max C_t - eps <= h, otherwise unknown; the next point
maximises the ambiguity min(max C_t - h, h - min C_t) over unknown points.
Implicit level (`omega` given): h = omega * max f, with h_opt = omega max(max C_t) and
h_pes = omega max(min C_t); the next point maximises the width max C_t - min C_t over
unknown points and possible maximisers.
If the new band misses the old interval entirely (a misspecified model) the
interval restarts from the new band rather than becoming empty. After a refit of the
belief's hyper-parameters (`rebuild`) every interval restarts from the refit posterior's
band: the old bands came from another model.
Once every point is classified (where LSE would stop) the scores are the interval widths
scaled by 1e-10, so a search with budget left probes where the intervals are widest
rather than the first candidate again and again.
"""
from __future__ import annotations

import numpy as np

from .acquisition import Acquisition
from .belief import Belief, Observation
from .errors import ConfigError


# Scale of the interval widths scored once every point is classified (LSE's own stopping
# point): the search goes on where the model is least sure instead of at candidate 0.
_DONE_SCALE = 1e-10


class LevelSetEstimation(Acquisition):
    """LSE with level `tau` (explicit) or `omega` * max f (implicit), beta = 9, eps = 0.1."""

    name = "lse"

    def __init__(self, belief: Belief, tau: float = 1.0, beta: float = 9.0, eps: float = 0.1,
                 omega: float | None = None, theta: float | None = None) -> None:
        super().__init__(belief)
        if beta <= 0:
            raise ConfigError(f"beta must be positive, got {beta!r}")
        if omega is not None and not 0 < omega < 1:
            raise ConfigError(f"omega must be in (0, 1), got {omega!r}")
        self.h, self.beta, self.eps, self.omega = float(tau), float(beta), float(eps), omega
        self.rebuild()

    def rebuild(self) -> None:
        """Intervals restarted from the belief's current posterior band."""
        N = len(self.belief.grid)
        self.lo = np.full(N, -np.inf)
        self.hi = np.full(N, np.inf)
        self._intersect()

    def _intersect(self) -> None:
        p = self.belief.post
        half = np.sqrt(self.beta) * p.sd
        lo = np.maximum(self.lo, p.mean - half)
        hi = np.minimum(self.hi, p.mean + half)
        empty = lo > hi
        lo[empty], hi[empty] = (p.mean - half)[empty], (p.mean + half)[empty]
        self.lo, self.hi = lo, hi

    def _update(self, obs: Observation) -> None:
        self._intersect()

    def level(self) -> tuple[float, float]:
        """(h_opt, h_pes); both equal tau for an explicit level."""
        if self.omega is None:
            return self.h, self.h
        return self.omega * float(self.hi.max()), self.omega * float(self.lo.max())

    def classify(self) -> np.ndarray:
        """(N,) +1 high, -1 low, 0 unknown."""
        h_opt, h_pes = self.level()
        out = np.zeros(len(self.lo), dtype=int)
        out[self.lo + self.eps > h_opt] = 1
        out[(self.hi - self.eps <= h_pes) & (out == 0)] = -1
        return out

    def scores(self) -> np.ndarray:
        unknown = self.classify() == 0
        if self.omega is None:
            s = np.minimum(self.hi - self.h, self.h - self.lo)
        else:
            unknown |= self.hi >= self.lo.max()      # possible maximisers
            s = self.hi - self.lo
        s = np.where(unknown, np.maximum(s, 0.0), 0.0)
        if not s.any():       # every point classified: the widest interval, below any real score
            s = _DONE_SCALE * (self.hi - self.lo)
        return s

"""Expected improvement over the best observation, with exploration offset xi."""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from .acquisition import Acquisition
from .belief import Belief

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


class ExpectedImprovement(Acquisition):
    """EI(x) = (mu - f+ - xi) Phi(Z) + sd phi(Z), Z = (mu - f+ - xi) / sd, f+ = max y."""

    name = "ei"

    def __init__(self, belief: Belief, xi: float = 0.01) -> None:
        super().__init__(belief)
        self.xi = float(xi)

    def scores(self) -> np.ndarray:
        p = self.belief.post
        best = self.belief.gp.y.max() if self.belief.gp.n else 0.0
        sd = np.maximum(p.sd, 1e-12)
        d = p.mean - best - self.xi
        z = d / sd
        return np.maximum(d * ndtr(z) + sd * _INV_SQRT_2PI * np.exp(-0.5 * z * z), 0.0)

"""Uncertainty sampling: measure where the posterior variance is largest."""
from __future__ import annotations

import numpy as np

from .acquisition import Acquisition


class UncertaintySampling(Acquisition):
    """Scores = posterior variance of f on the grid."""

    name = "unc"

    def scores(self) -> np.ndarray:
        return self.belief.post.var.copy()

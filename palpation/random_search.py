"""Random search: every candidate equally good, ties broken by a seeded Generator."""
from __future__ import annotations

import numpy as np

from .acquisition import Acquisition
from .belief import Belief


class RandomSearch(Acquisition):
    """Uniform random scores, drawn afresh at each call."""

    name = "random"

    def __init__(self, belief: Belief, seed: int | np.random.Generator | None = 0) -> None:
        super().__init__(belief)
        self.rng = np.random.default_rng(seed)

    def scores(self) -> np.ndarray:
        return self.rng.random(len(self.belief.grid))

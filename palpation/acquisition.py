"""The interface every acquisition implements, and its registry.

An acquisition scores every candidate of the belief's grid at once; larger is
better. `normalised()` gives the same scores as a map in [0, 1] (continuous
planning integrates it along paths).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .belief import Belief
from .errors import ConfigError
from .gp import Update


class Acquisition(ABC):
    """Scores over `belief.grid`; subclasses keep incremental state in `observe`."""

    name: str = ""

    def __init__(self, belief: Belief) -> None:
        self.belief = belief

    def observe(self, u: Update) -> None:
        """Called after the belief folded in an observation (incremental state)."""

    @abstractmethod
    def scores(self) -> np.ndarray:
        """(N,) utility of each candidate, larger is better."""

    def select(self) -> int:
        """Index of the best candidate."""
        return int(np.argmax(self.scores()))

    def normalised(self) -> np.ndarray:
        """Scores rescaled to [0, 1] as a map (ny, nx); all zeros when flat."""
        s = np.asarray(self.scores(), dtype=float)
        lo, hi = s.min(), s.max()
        out = (s - lo) / (hi - lo) if hi - lo > 1e-300 else np.zeros_like(s)
        return out.reshape(self.belief.grid.shape)


def make_acquisition(name: str, belief: Belief, **params) -> Acquisition:
    """Build the acquisition `name` ("aas", "lse", "unc", "ei", "random") on `belief`."""
    from .aas import ActiveAreaSearch
    from .ei import ExpectedImprovement
    from .lse import LevelSetEstimation
    from .random_search import RandomSearch
    from .unc import UncertaintySampling

    table = {c.name: c for c in (ActiveAreaSearch, LevelSetEstimation, UncertaintySampling,
                                 ExpectedImprovement, RandomSearch)}
    if name not in table:
        raise ConfigError(f"unknown algorithm {name!r}; choose one of {sorted(table)}")
    try:
        return table[name](belief, **params)
    except TypeError as e:
        raise ConfigError(f"bad option for algorithm {name!r}: {e}") from None


ALGORITHMS = ("aas", "lse", "unc", "ei", "random")

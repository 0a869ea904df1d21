"""The interface every acquisition implements.

An acquisition scores every candidate of the belief's grid at once; larger is
better. `normalised()` gives the same scores as a map in [0, 1] (continuous
planning integrates it along paths). It is told each observation the belief folds
in, right after, through `observe(obs)`; anything else (an observation skipped,
repeated or told late) raises ObservationOrderError, since incremental state built
from the wrong rows would be silently wrong. After the belief's hyper-parameters change
(`Belief.refit`, lengthscale="auto") the search calls `rebuild()`: an acquisition that
keeps incremental state in `_update` must override it to recompute that state from the
belief; `follows_refits()` says whether a class can. The registry of names is
`palpation.algorithms`.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .belief import Belief, Observation
from .errors import ObservationOrderError


class Acquisition(ABC):
    """Scores over `belief.grid`; subclasses keep incremental state in `observe`."""

    name: str = ""

    def __init__(self, belief: Belief) -> None:
        self.belief = belief
        self.n_seen = belief.n

    def observe(self, obs: Observation) -> None:
        """Fold in `obs`, the observation the belief has just added (its newest)."""
        if obs.index != self.n_seen or obs.index != self.belief.n - 1:
            raise ObservationOrderError(
                f"{type(self).__name__} was told observation #{obs.index}, but it has seen "
                f"{self.n_seen} and the belief holds {self.belief.n}: tell the acquisition each "
                "observation right after Belief.observe returns it")
        self._update(obs)
        self.n_seen += 1

    def _update(self, obs: Observation) -> None:
        """Incremental state of a subclass for the belief's newest observation `obs`."""

    def rebuild(self) -> None:
        """Recompute the incremental state from the belief after `Belief.refit`; nothing
        to do for an acquisition without any (no `_update`)."""

    @classmethod
    def follows_refits(cls) -> bool:
        """True when the class keeps no incremental state or rebuilds it (`rebuild`)."""
        return cls._update is Acquisition._update or cls.rebuild is not Acquisition.rebuild

    @abstractmethod
    def scores(self) -> np.ndarray:
        """(N,) utility of each candidate, larger is better; >= 0 (or -inf for a candidate
        ruled out) wherever discrete probing divides it by the probe's robot time
        (probe_choice "gain_per_second", the default under a time budget)."""

    def select(self) -> int:
        """Index of the best candidate."""
        return int(np.argmax(self.scores()))

    def normalised(self) -> np.ndarray:
        """Scores rescaled to [0, 1] as a map (ny, nx); all zeros when flat."""
        s = np.asarray(self.scores(), dtype=float)
        lo, hi = s.min(), s.max()
        out = (s - lo) / (hi - lo) if hi - lo > 1e-300 else np.zeros_like(s)
        return out.reshape(self.belief.grid.shape)

"""Prior knowledge maps (pre-operative imaging) and their decay over the search.

The planner's score density is ``xi_total = eta (xi_acq + alpha(t) xi_prior)``:
``xi_prior`` is a map on the chart grid (x = linspace(0, u_max, nx),
y = linspace(0, v_max, ny), indexed ``[iy, ix]``), ``alpha(t)`` its weight at
search time t (s since the search began).

- :class:`PriorMap` wraps a user array (finite, >= 0); it is divided by its
  maximum so that 1 means "as interesting as the best acquisition value".
- :class:`GaussianBlobs` sums ``weight_i exp(-|p - c_i|^2 / (2 width_i^2))``
  (centres and widths in metres); weights are used as given.
- :class:`ExponentialDecay` is ``alpha0 * 2^(-t / half_life)`` (the default);
  any callable ``alpha(t: ndarray) -> ndarray`` works as well.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence, Union, runtime_checkable

import numpy as np

from .errors import ConfigError

__all__ = ["Prior", "PriorMap", "GaussianBlobs", "ExponentialDecay", "Decay", "as_decay"]


@runtime_checkable
class Prior(Protocol):
    """Anything that renders a prior map on the chart grid."""

    def on_grid(self, extent: tuple[float, float], shape: tuple[int, int]) -> np.ndarray:
        """(ny, nx) map at nodes x = linspace(0, u_max, nx), y = linspace(0, v_max, ny)."""
        ...


class PriorMap:
    """A user prior map (ny, nx) on the chart grid convention; finite and >= 0.

    Args:
        values: (ny, nx) array, ``values[iy, ix]``.
        normalise: divide by the maximum (if positive) so the map spans [0, 1].

    Raises:
        ConfigError: not 2-D, NaN/inf or negative entries.
    """

    def __init__(self, values: np.ndarray, normalise: bool = True) -> None:
        a = np.asarray(values, dtype=float)
        if a.ndim != 2 or min(a.shape) < 2:
            raise ConfigError(f"prior map must be a 2-D array (ny, nx) with at least 2 x 2 nodes, got shape {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            iy, ix = np.argwhere(bad)[0]
            raise ConfigError(
                f"prior map has {int(bad.sum())} NaN/inf entries (first at [iy={iy}, ix={ix}]); "
                "fill them (e.g. with 0 for 'no prior knowledge') before passing the map"
            )
        if (a < 0).any():
            raise ConfigError("prior map must be >= 0 everywhere (it is an interest density); shift or clip it")
        if normalise and a.max() > 0:
            a = a / a.max()
        self.values = a

    def on_grid(self, extent: tuple[float, float], shape: tuple[int, int]) -> np.ndarray:
        if tuple(shape) != self.values.shape:
            raise ConfigError(
                f"prior map has shape {self.values.shape} but the acquisition map is {tuple(shape)}; "
                "resample the prior onto the same (ny, nx) grid"
            )
        return self.values


@dataclass(frozen=True)
class GaussianBlobs:
    """Sum of isotropic Gaussian bumps, e.g. suspected inclusions from pre-operative imaging.

    Args:
        centres: (n, 2) chart positions (m).
        widths: (n,) or scalar standard deviations (m).
        weights: (n,) or scalar peak heights (dimensionless, compare with the [0, 1] acquisition map).
    """

    centres: Sequence[Sequence[float]]
    widths: Union[float, Sequence[float]] = 0.01
    weights: Union[float, Sequence[float]] = 1.0

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=float).reshape(-1, 2) if np.size(self.centres) else np.zeros((0, 2))
        n = c.shape[0]
        w = np.broadcast_to(np.asarray(self.widths, dtype=float), (n,)).copy() if n else np.zeros(0)
        h = np.broadcast_to(np.asarray(self.weights, dtype=float), (n,)).copy() if n else np.zeros(0)
        if n == 0:
            raise ConfigError("GaussianBlobs needs at least one centre (x, y) in metres")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(w)) and np.all(np.isfinite(h))):
            raise ConfigError("GaussianBlobs centres, widths and weights must be finite (no NaN)")
        if np.any(w <= 0):
            raise ConfigError("GaussianBlobs widths must be > 0 metres")
        if np.any(h < 0):
            raise ConfigError("GaussianBlobs weights must be >= 0")
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_h", h)

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(...,) prior value at chart points xy (..., 2)."""
        p = np.asarray(xy, dtype=float)[..., None, :]
        d2 = np.sum((p - self._c) ** 2, axis=-1)
        return np.sum(self._h * np.exp(-0.5 * d2 / self._w ** 2), axis=-1)

    def on_grid(self, extent: tuple[float, float], shape: tuple[int, int]) -> np.ndarray:
        ny, nx = shape
        xx, yy = np.meshgrid(np.linspace(0.0, extent[0], nx), np.linspace(0.0, extent[1], ny))
        return self(np.stack([xx, yy], axis=-1))


Decay = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ExponentialDecay:
    """alpha(t) = alpha0 * 2^(-t / half_life) = alpha0 exp(-ln2 t / half_life); t in s."""

    alpha0: float = 1.0
    half_life: float = 20.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha0) and self.alpha0 >= 0):
            raise ConfigError(f"alpha0 must be >= 0, got {self.alpha0!r}")
        if not (self.half_life > 0):
            raise ConfigError(f"half_life must be > 0 seconds (inf for no decay), got {self.half_life!r}")

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self.alpha0 * np.exp2(-np.asarray(t, dtype=float) / self.half_life)


def as_decay(decay: Union[Decay, float, None]) -> Decay:
    """A decay from a callable, a constant weight (float) or None (the default ExponentialDecay())."""
    if decay is None:
        return ExponentialDecay()
    if callable(decay):
        return decay
    if isinstance(decay, (int, float)) and np.isfinite(decay) and decay >= 0:
        c = float(decay)
        return lambda t: np.full(np.shape(t), c)
    raise ConfigError(f"decay must be a callable alpha(t), a constant >= 0, or None; got {decay!r}")

"""Stiffness from palpation: force against indentation (REFERENCE section 8).

The linear model f_n = k * delta + b holds after contact; k is the least-squares slope
through the samples whose force exceeds the contact threshold.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


def stiffness_fit(indentation: np.ndarray, force: np.ndarray, threshold: float = 0.08) -> tuple[float, float]:
    """(k, se) in N/m from indentation (m) and normal force (N) samples of one press.

    k: the least-squares line through the samples with force above `threshold` (N); with
    fewer than two such samples, the zero-intercept slope of all samples with positive
    indentation (sum delta f / sum delta^2); 0 when there was no indentation at all.
    se: the slope's standard error from the residuals (inf with too few samples to tell).
    """
    d = np.asarray(indentation, dtype=float).ravel()
    f = np.asarray(force, dtype=float).ravel()
    if d.shape != f.shape:
        raise ConfigError(f"indentation and force must have the same length, got {d.size} and {f.size}")
    contact = f > threshold
    if contact.sum() >= 2 and np.ptp(d[contact]) > 0:
        dc, fc = d[contact], f[contact]
        dm = dc - dc.mean()
        sxx = dm @ dm
        k = float(dm @ (fc - fc.mean()) / sxx)
        res = fc - fc.mean() - k * dm
        dof = len(dc) - 2
        return k, float(np.sqrt(res @ res / dof / sxx)) if dof > 0 else float("inf")
    pos = d > 0
    if not pos.any():
        return 0.0, float("inf")
    dp, fp = d[pos], f[pos]
    sxx = dp @ dp
    k = float(dp @ fp / sxx)
    res = fp - k * dp
    dof = len(dp) - 1
    return k, float(np.sqrt(res @ res / dof / sxx)) if dof > 0 else float("inf")


def estimate_stiffness(indentation: np.ndarray, force: np.ndarray, threshold: float = 0.08) -> float:
    """k (N/m) of :func:`stiffness_fit`."""
    return stiffness_fit(indentation, force, threshold)[0]


@dataclass(frozen=True)
class Indenter:
    """A simulated press: the tip indents to `depth` (m) in `steps`, the sensor adds
    Gaussian noise of sd `force_noise_sd` (N). Zero noise returns k exactly."""

    depth: float = 0.003
    steps: int = 10
    force_noise_sd: float = 0.03
    threshold: float = 0.08

    def __post_init__(self) -> None:
        if self.depth <= 0 or self.steps < 2 or self.force_noise_sd < 0:
            raise ConfigError("Indenter needs depth > 0 m, steps >= 2 and force_noise_sd >= 0 N; "
                              f"got {self.depth}, {self.steps}, {self.force_noise_sd}")

    def press(self, k: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Indentations (m) and measured forces (N) of one press on stiffness k (N/m)."""
        d = np.linspace(self.depth / self.steps, self.depth, self.steps)
        return d, k * d + self.force_noise_sd * rng.standard_normal(self.steps)

    def measure(self, k: float, rng: np.random.Generator) -> float:
        """Estimated stiffness (N/m) of one press on true stiffness k (N/m)."""
        if self.force_noise_sd == 0:
            return float(k)
        return estimate_stiffness(*self.press(k, rng), threshold=self.threshold)

"""Online GP length-scale of a search (`run_search(..., lengthscale="auto")`).

Fit model (`OnlineHyper.objective`): the measurements are a constant host level (prior
sd `mean_sd`, marginalised out) plus a zero-mean SE GP of length-scale l (m) and
signal sd sf plus the sensor's noise (the configured `noise_sd`), with Girard input
noise from each measurement's position sd (`palpation.gp.negative_log_likelihood`);
X in chart coordinates (m). Priors (`HyperPrior.for_search`): l ~ log-normal, median
1/8 of the chart's shorter side (or the floor if larger), log-sd 1 (a factor e
either way is one sd), searched in [the regions' shorter side, half the chart's
shorter side]; sf ~ log-normal, median the configured signal sd, log-sd 1, in
[1/30, cap] x it, the cap 2 in discrete mode and 1 in continuous mode (`SIGNAL_SD_CAP`);
host level sd the configured signal sd. MAP over (log l, log sf): the
best of a 16 x 4 grid, polished by L-BFGS-B.

Only l is handed to the belief, which keeps the configured signal sd (with tau it
sets what "found" means). sf and the host level are nuisance parameters of the fit,
and each guards against a length-scale that makes AAS certain there is nothing left
to find:
- the host level and an sf below the configured one: a flat host (most of what a
  search measures before it finds anything) is a host level with a small texture,
  not a long length-scale of a zero-mean GP;
- sf at most the configured one in continuous mode: a path up the flank of a large
  inclusion is not a 40 mm, sf = 3 ramp, which the belief (sf = 1) would read as a map it
  already knows; discrete probes, far apart, do not trace flanks, and there a cap of 2 x
  lets a GP draw of about twice the configured amplitude keep its length-scale;
- the floor at the region side: the search reports regions, and structure finer than
  a region (an artery, an inclusion's rim) cannot decide one; dense continuous data
  fit such structure (l = 2 mm on an 8 mm marginal tumour beside an artery), and a
  belief that short finds no region it has not swept through.

Schedule (`OnlineHyper.due`): refit after observation `first` = 5, then whenever n
reaches ceil(`growth` n_last), growth 1.5 (5, 8, 12, 18, 27, 41, ...; in continuous
mode after the action that crosses the count): O(log n) refits per search. A refit
re-conditions the belief in batch (`Belief.refit`) and has the acquisition rebuild
its state from it (`Acquisition.rebuild`). Before the first fit the belief uses the
prior median.

These constants were chosen on the suite's DEVELOPMENT seeds only (palpation.suite
DEV_SEEDS; recall of AAS auto minus AAS with the family's true length-scale, paired,
at 30/60 probes, 8-10 seeds per family, and at 60/120 s of continuous palpation, 5
seeds per family): without the host level and the nuisance sf, l ran to its upper
bound on the tumour families (tumours, discrete, 60 probes: 0.19 against 0.75); with
a 2 mm floor, continuous marginal_artery lost 0.41/0.50 (4 mm: 0.41/0.40, 6 mm:
0.26/0.25, the region side: 0.06/0.05); with sf up to 10 x the configured one,
continuous edge reached the 40 mm bound by 51 measurements on 7 of 8 seeds and
stayed there on 3 (recall 0; sf <= 1: +0.32/-0.02 against the true l, 5 seeds). A prior
median of 6 mm, a first fit at 8 or a host-level sd of 0.5 changed no discrete family by
more than its standard error. The signal sd cap by mode
(2026-12-25, development seeds, 10 a family discrete and 5 continuous): 2 x against 1 x,
paired, +0.005 +- 0.004 / +0.008 +- 0.005 recall at 30 / 60 probes (gp15 at 60 -0.012 ->
+0.000 against the true l) and -0.018 +- 0.027 / +0.031 +- 0.025 at 60 / 120 s of
continuous palpation (20 seeds a family: -0.009 +- 0.013 / +0.001 +- 0.014): adopted
where it gains beyond its standard error, discrete mode.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .acquisition import Acquisition
from .belief import Belief
from .errors import ConfigError
from .gp import negative_log_likelihood

__all__ = ["LogNormal", "HyperPrior", "OnlineHyper", "SIGNAL_SD_CAP"]

SIGNAL_SD_CAP = {"discrete": 2.0, "continuous": 1.0}   # the fit's sf bound, x the configured signal sd

_GRID_L = 16                                    # length-scales of the coarse grid (log-spaced)
_GRID_SF = (1 / 27, 1 / 9, 1 / 3, 1.0)          # signal sds of the grid, x the prior median


@dataclass(frozen=True)
class LogNormal:
    """Log-normal prior on a positive parameter: `median`, `log_sd` (sd of its log) and
    the bounds [lo, hi] the fit searches, in the parameter's units."""

    median: float
    log_sd: float
    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not (0 < self.lo <= self.median <= self.hi < math.inf and self.log_sd > 0):
            raise ConfigError(f"a log-normal prior needs 0 < lo <= median <= hi < inf and log_sd > 0, got {self}")

    @property
    def log_bounds(self) -> tuple[float, float]:
        """(log lo, log hi), the bounds of the fit in log space."""
        return math.log(self.lo), math.log(self.hi)

    def neg_log_density(self, log_x: float) -> float:
        """-log N(log_x; log median, log_sd^2): the prior density of log x."""
        z = (log_x - math.log(self.median)) / self.log_sd
        return 0.5 * z * z + math.log(self.log_sd * math.sqrt(2.0 * math.pi))


@dataclass(frozen=True)
class HyperPrior:
    """Priors of the fit: `lengthscale` (m), `signal_sd` (phantom units, a nuisance)
    and the prior sd `mean_sd` of the constant host level (phantom units)."""

    lengthscale: LogNormal
    signal_sd: LogNormal
    mean_sd: float

    @classmethod
    def for_search(cls, extent: tuple[float, float], region_side: float, signal_sd: float = 1.0,
                   signal_sd_cap: float = 1.0) -> HyperPrior:
        """The default prior of a search on a chart of `extent` (m) reporting regions whose
        shorter side is `region_side` (m), configured with `signal_sd`: l ~ logN(max(chart
        side / 8, its floor), 1) on [min(region_side, chart side / 2), chart side / 2];
        sf ~ logN(signal_sd, 1) on [signal_sd / 30, signal_sd_cap x signal_sd] (cap >= 1,
        `SIGNAL_SD_CAP` per mode); host level sd signal_sd."""
        if not (math.isfinite(signal_sd_cap) and signal_sd_cap >= 1.0):
            raise ConfigError(f"signal_sd_cap must be a number >= 1 (x the configured signal sd), "
                              f"got {signal_sd_cap!r}")
        side = float(min(extent))
        lo = min(float(region_side), side / 2.0)
        return cls(LogNormal(max(side / 8.0, lo), 1.0, lo, side / 2.0),
                   LogNormal(signal_sd, 1.0, signal_sd / 30.0, signal_sd_cap * float(signal_sd)), float(signal_sd))


@dataclass
class OnlineHyper:
    """The schedule, the prior and the MAP fit of a search's length-scale (m); `fits`
    records (n, lengthscale m, fitted signal sd) at each refit."""

    prior: HyperPrior
    noise_sd: float
    first: int = 5
    growth: float = 1.5
    fits: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.first < 1 or not self.growth > 1.0:
            raise ConfigError(f"the refit schedule needs first >= 1 and growth > 1, got {self.first}, {self.growth}")
        self._next = int(self.first)

    @property
    def lengthscale(self) -> float:
        """Current length-scale (m): the last fit's, or the prior median."""
        return self.fits[-1][1] if self.fits else self.prior.lengthscale.median

    def due(self, n: int) -> bool:
        """True when n observations call for a refit (n reached the next scheduled count)."""
        return n >= self._next

    def objective(self, theta: np.ndarray, X: np.ndarray, y: np.ndarray, s: np.ndarray) -> float:
        """-log p(y | X, l, sf) - log p(log l) - log p(log sf), up to the constant
        n/2 log(2 pi); theta = (log l, log sf), X (n, 2) m, s (n,) m."""
        p = self.prior
        nll = negative_log_likelihood(X, y, s, math.exp(theta[0]), math.exp(theta[1]), self.noise_sd, p.mean_sd)
        return nll + p.lengthscale.neg_log_density(theta[0]) + p.signal_sd.neg_log_density(theta[1])

    def fit(self, X: np.ndarray, y: np.ndarray, s: np.ndarray) -> tuple[float, float]:
        """MAP (length-scale m, signal sd) on data y (n,) at chart points X (n, 2) m with
        position sd s (n,) m: the best of a log-spaced grid, polished by L-BFGS-B within the bounds."""
        p = self.prior
        bounds = [p.lengthscale.log_bounds, p.signal_sd.log_bounds]
        grid = [np.array([a, b]) for a in np.linspace(*bounds[0], _GRID_L)
                for b in np.log(p.signal_sd.median * np.array(_GRID_SF))]
        values = [self.objective(t, X, y, s) for t in grid]
        best = int(np.argmin(values))
        res = minimize(self.objective, grid[best], args=(X, y, s), method="L-BFGS-B", bounds=bounds)
        theta = res.x if res.fun < values[best] else grid[best]
        pl, ps = p.lengthscale, p.signal_sd            # exp(log) may round a bound off by an ulp
        return min(max(math.exp(theta[0]), pl.lo), pl.hi), min(max(math.exp(theta[1]), ps.lo), ps.hi)

    def update(self, belief: Belief, acquisition: Acquisition) -> bool:
        """Refit when due: fit on the belief's data, re-condition the belief in batch with
        the new length-scale (its signal sd kept) and rebuild the acquisition's state;
        schedule the next refit. True when it refit."""
        n = belief.n
        if not self.due(n):
            return False
        gp = belief.gp
        ls, sf = self.fit(gp.X, gp.y, gp.position_sd)
        self.fits.append((n, ls, sf))
        belief.refit(ls, belief.kernel.signal_sd)
        acquisition.rebuild()
        self._next = max(n + 1, math.ceil(self.growth * n))
        return True

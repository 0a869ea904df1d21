"""Active Area Search (Ma, Garnett, Schneider, AISTATS 2014), closed form.

Utility of candidate x*_j: the expected number of regions not yet found that a
measurement y*_j would make found (REFERENCE section 2):

    V_j = sf^2 + sn^2 - ||Q[:, j]||^2              posterior predictive variance of y*_j
    C   = Omega* - W^T Q                           C[g, j] = Cov(f_g, y*_j | data)
    nu  = |C| / sqrt(V);  beta'^2 = beta^2 - nu^2
    P   = Phi((s (mu_g - tau) - beta' Phi^-1(theta)) / nu)

C is kept incrementally: C -= w q^T per observation (O(GN)); `rebuild` recomputes it
in one product, C = Omega* - W^T Q, after the belief's hyper-parameters changed
(`Belief.refit`, lengthscale="auto").

`exploration` (gamma in [0, 1]) tempers the look-ahead variance,
V_gamma = V^(1 - gamma) (sf^2 + sn^2)^gamma: gamma = 0 is the exact one-step
look-ahead; gamma = 1 is what the original code computed by accident (the prior V
cached forever), which spreads probes away from data. The class default is 0.5;
`run_search` picks it per mode (`palpation.search.AAS_EXPLORATION`, chosen on the phantom
suite's development split, docs/phantoms.md): 0 for discrete probing (with the averaged
predictive and the stall ranking below, gamma 0 also does as well on the paper's protocol:
0.482 / 0.807 / 0.945 / 0.998 at 10 / 20 / 30 / 60 probes against 0.488 / 0.803 / 0.933 /
0.994, seeds 0-99) and 0.5 for continuous palpation, whose map gamma 0 made worse.

`reopen` says which regions are open. False (default, the paper's and Ma et al.'s): a
region found once is collected and leaves the open set for good, even if later data
let it go. True: the open set is what the belief does not hold found now, so a region
let go is sought again; for a search whose deliverable is the final map
(`SearchResult.final_found`; docs/continuous.md has the figures).

`predictive` says what y* is likely to be. "fixed": the reporting GP's own predictive
N(m*, V). "averaged" (default): SE GPs averaged over a grid of length-scales and signal
sds by marginal likelihood (`palpation.predictive.AveragedPredictive`), variance
floored at V: y* ~ N(m_p, max(V_p, V)). The reporting GP's update for a given y* is
exact either way, so P = Phi((s (mu_g + C/V (m_p - m*) - tau) - beta' Phi^-1(theta))
/ (nu sqrt(max(V_p, V) / V))). On the paper's protocol, where the inference
length-scale (15 mm) is half the truth's (30 mm), AAS reaches 0.49/0.80/0.93 at
10/20/30 probes (400 ground truths, seeds 100-499; the reporting predictive with the
original's cached prior V: 0.45/0.76/0.91).

Scoring skips the open regions that no candidate can find (`live_rows`: a Cauchy-Schwarz
bound on the CDF's argument below the floor at which P is taken as 0), with the same
scores; at n = 200 on 10^4 candidates that leaves a handful of the open regions and the
step drops from ~12 to ~5 ms (benchmarks/step_time.py). `look_ahead_gain` is the
scoring itself, shared with the benchmark's full-recompute anchor.

When no candidate reaches the floor (no single measurement can find any open region:
every region left is too far below tau for its uncertainty), the floored gains are 0
everywhere and their argmax would be the first candidate, probed again and again (seen
on gp30 phantoms of the suite: 40 of 60 probes at one corner). The gains are then
computed exactly, in log space (log sum_g Phi(arg_gj), `look_ahead_log_gain`), over every
open region, and returned as 1e-10 exp(log gain - its maximum): the exact gains'
order (0 for candidates more than e^700 below the best), below anything the floored
gains reach (Phi(-6) ~ 1e-9), so the search still goes where AAS's own criterion
points, to the region nearest to being found.
"""
from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr, logsumexp, ndtr, ndtri

from .acquisition import Acquisition
from .belief import Belief, Observation
from .errors import ConfigError
from .predictive import AveragedPredictive

__all__ = ["ActiveAreaSearch", "live_rows", "look_ahead_gain", "look_ahead_log_gain"]

# Below this argument Phi < 1e-9: such (region, candidate) pairs add nothing.
_ARG_FLOOR = -6.0
# A region is skipped only when its argument's bound is this far below the floor (float32 rounding).
_BOUND_SLACK = 0.01
# Scale of the exact gains returned when every floored gain is 0 (below Phi(_ARG_FLOOR) ~ 1e-9).
_STALL_SCALE = 1e-10
# Candidates per block of the exact log-space gains (bounds the (regions, block) temporaries).
_LOG_BLOCK = 4096


class ActiveAreaSearch(Acquisition):
    """AAS for regions with f_g above `tau` (sign=+1) or below it (sign=-1) with
    probability above `theta`."""

    name = "aas"

    def __init__(self, belief: Belief, tau: float = 1.0, theta: float = 0.8, sign: float = 1.0,
                 exploration: float = 0.5, predictive: str = "averaged", reopen: bool = False) -> None:
        super().__init__(belief)
        if belief.gp.n:
            raise ConfigError("create the AAS acquisition before the first observation (rebuild() then "
                              "follows a refit of the belief)")
        if not 0.0 <= exploration <= 1.0:
            raise ConfigError(f"exploration must be in [0, 1], got {exploration!r}")
        self.exploration = float(exploration)
        if predictive not in ("fixed", "averaged"):
            raise ConfigError(f"predictive must be 'fixed' or 'averaged', got {predictive!r}")
        self.predictive = None if predictive == "fixed" else self._averaged()
        if not 0.5 <= theta < 1.0:
            raise ConfigError(f"theta must be in [0.5, 1), got {theta!r}")
        if sign not in (1.0, -1.0, 1, -1):
            raise ConfigError(f"sign must be +1 (find high regions) or -1, got {sign!r}")
        self.tau, self.theta, self.sign = float(tau), float(theta), float(sign)
        self._c = float(ndtri(theta))
        r = belief.regions
        self.C = belief.kernel.region_cov(r.lo, r.hi, belief.grid.points)   # (G, N), no data yet
        self.reported = np.zeros(len(r), dtype=bool)
        if not isinstance(reopen, (bool, np.bool_)):
            raise ConfigError(f"reopen must be true or false, got {reopen!r}")
        self.reopen = bool(reopen)

    def _averaged(self) -> AveragedPredictive:
        """The averaged predictive anchored at the belief's hyper-parameters, conditioned
        on its data (in batch)."""
        b = self.belief
        p = AveragedPredictive(b.grid, b.kernel.lengthscale, b.kernel.signal_sd, b.noise_sd)
        if b.n:
            p.observe_many(b.gp.X, b.gp.y, b.gp.position_sd)
        return p

    def rebuild(self) -> None:
        """State from the belief as it is (after `Belief.refit`): C = Omega* - W^T Q in one
        product, the averaged predictive re-anchored at the new hyper-parameters and
        conditioned on the data in batch; regions already reported stay reported."""
        b = self.belief
        r = b.regions
        self.C = b.kernel.region_cov(r.lo, r.hi, b.grid.points) - b.region_post.W.T @ b.post.Q
        if self.predictive is not None:
            self.predictive = self._averaged()
        self.reported |= b.region_post.found(self.tau, self.theta, self.sign)

    def _update(self, obs: Observation) -> None:
        self.C -= np.outer(obs.w, obs.q)
        if self.predictive is not None:
            self.predictive.observe(obs.x, obs.y, obs.s)
        self.reported |= self.belief.region_post.found(self.tau, self.theta, self.sign)

    def found(self) -> np.ndarray:
        """(G,) regions out of the open set: found so far (once found, a region's reward is
        collected), or with `reopen` those the belief holds found now."""
        return self.belief.region_post.found(self.tau, self.theta, self.sign) if self.reopen else self.reported

    def _inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                               np.ndarray | None]:
        """(open region indices, their a = s (mu_g - tau), y_var (N,) = var + sn^2, the tempered
        V (N,), drift (N,) and scale (N,) of the averaged predictive (None for "fixed"))."""
        b = self.belief
        open_ = np.flatnonzero(~self.found())
        sn2 = b.noise_sd ** 2
        y_var = b.post.var + sn2
        V = y_var ** (1 - self.exploration) * (b.kernel.variance + sn2) ** self.exploration
        a = self.sign * (b.region_post.mu[open_] - self.tau)
        if self.predictive is None:
            return open_, a, y_var, V, None, None
        p = self.predictive
        return open_, a, y_var, V, self.sign * (p.mean - b.post.mean) / V, np.sqrt(np.maximum(p.var / V, 1.0))

    def _live_gain(self, inputs: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(rows, P): P (len(rows), N) of `region_gain` for the open regions `rows` (indices
        among the open ones) that `live_rows` keeps; every other row is 0. `inputs`: those of
        `_inputs()`, if the caller has them."""
        open_, a, y_var, V, drift, scale = self._inputs() if inputs is None else inputs
        beta2 = self.belief.region_post.beta2[open_]
        rows = live_rows(a, beta2, y_var, V, drift, scale)
        g = open_[rows]
        return rows, look_ahead_gain(a[rows], beta2[rows], self.C[g].astype(np.float32), V, self._c, drift, scale)

    def region_gain(self) -> np.ndarray:
        """(G_open, N) probability that measuring at each candidate finds each open region;
        the open regions are those not yet found, in order."""
        rows, P = self._live_gain()
        out = np.zeros((int((~self.found()).sum()), len(self.belief.grid)))
        out[rows] = P
        return out

    def scores(self) -> np.ndarray:
        """(N,) expected number of open regions a measurement at each candidate finds; where
        that is 0 everywhere (below the floor), the exact gains' order scaled below 1e-9
        (module docstring)."""
        inputs = self._inputs()
        rows, P = self._live_gain(inputs)
        s = P.sum(axis=0) if len(rows) else np.zeros(len(self.belief.grid))
        if s.max() > 0.0 or self.found().all():
            return s
        open_, a, _, V, drift, scale = inputs
        L = look_ahead_log_gain(a, self.belief.region_post.beta2[open_], self.C[open_], V, self._c, drift, scale)
        return _STALL_SCALE * np.exp(L - L.max())


def live_rows(a: np.ndarray, beta2: np.ndarray, y_var: np.ndarray, V: np.ndarray,
              drift: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """Indices of the regions whose look-ahead argument can exceed the floor at some candidate.

    a (k,) = s (mu_g - tau) and beta2 (k,) of the open regions; y_var (N,) = var + sn^2 and
    the tempered V (N,) per candidate; drift and scale as in `look_ahead_gain`. For a < 0,
    dropping -beta' c <= 0 and using Cauchy-Schwarz, |C_gj| <= beta_g sqrt(y_var_j), the
    argument is at most a / (beta_g t) + e with t = max_j sqrt(y_var_j / V_j) scale_j and
    e = max_j |drift_j| sqrt(V_j) / scale_j (e = 0, scale = 1 for the fixed predictive).
    A region whose bound is below the floor (by a float32 slack) has every P = 0, so
    skipping it leaves the scores unchanged; a nan bound keeps its region."""
    ratio = np.sqrt(y_var / V)
    if drift is None:
        t, e = float(np.max(ratio)), 0.0
    else:
        t, e = float(np.max(ratio * scale)), float(np.max(np.abs(drift) * np.sqrt(V) / scale))
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(a < 0, a / (np.sqrt(beta2) * t) + e, np.inf)
    return np.flatnonzero(~(bound <= _ARG_FLOOR - _BOUND_SLACK))


def _argument(a: np.ndarray, beta2: np.ndarray, C: np.ndarray, V: np.ndarray, c: float,
              drift: np.ndarray | None, scale: np.ndarray | None) -> np.ndarray:
    """(k, N) float32 argument of Phi in `look_ahead_gain` (C may be overwritten if float32)."""
    a32 = a.astype(np.float32)[:, None]
    C32 = C if C.dtype == np.float32 else C.astype(np.float32)
    nu2 = np.square(C32)
    nu2 /= V.astype(np.float32)
    bp = np.subtract(beta2.astype(np.float32)[:, None], nu2)
    np.maximum(bp, 0.0, out=bp)
    np.sqrt(bp, out=bp)
    bp *= np.float32(-c)
    bp += a32
    if drift is not None:
        bp += np.multiply(C32, drift.astype(np.float32), out=C32)
    nu = np.sqrt(nu2, out=nu2)
    if scale is not None:
        nu *= scale.astype(np.float32)
    np.maximum(nu, np.float32(1e-30), out=nu)
    bp /= nu
    return bp


def look_ahead_log_gain(a: np.ndarray, beta2: np.ndarray, C: np.ndarray, V: np.ndarray, c: float,
                        drift: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """(N,) log of the exact gain sum_g Phi(arg_gj) over the regions given (no floor), by
    blocks of candidates; arguments as `look_ahead_gain` (C is not overwritten)."""
    out = np.empty(C.shape[1])
    for j in range(0, C.shape[1], _LOG_BLOCK):
        b = slice(j, j + _LOG_BLOCK)
        arg = _argument(a, beta2, C[:, b].astype(np.float32), V[b], c,
                        None if drift is None else drift[b], None if scale is None else scale[b])
        out[b] = logsumexp(log_ndtr(arg.astype(np.float64)), axis=0)
    return out


def look_ahead_gain(a: np.ndarray, beta2: np.ndarray, C: np.ndarray, V: np.ndarray, c: float,
                    drift: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """(k, N) P(region g found after measuring y* at candidate j), in float32 arithmetic and
    the normal CDF (float64) only above the floor.

    a (k,) = s (mu_g - tau), beta2 (k,), C (k, N) = Cov(f_g, y*_j | data) (float64, or float32,
    which is then overwritten: the caller's temporary is the only big one), V (N,) the
    (tempered) look-ahead variance, c = Phi^-1(theta). With the averaged predictive,
    drift (N,) = s (m_p - m*) / V and scale (N,) = sqrt(max(V_p / V, 1)): y* ~ N(m_p, V_p)
    moves mu_g' = mu_g + C/V (y* - m*) by C drift on average, with sd nu scale."""
    bp = _argument(a, beta2, C, V, c, drift, scale)
    P = np.zeros(bp.shape)
    live = bp > _ARG_FLOOR
    P[live] = ndtr(bp[live].astype(np.float64))
    return P

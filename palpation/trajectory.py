"""Continuous palpation planner: cross-entropy over Dubins primitives on an acquisition map.

One call of :meth:`TrajectoryPlanner.plan` finds the plan z = (v1, w1, ..., vm, wm)
minimising

    J(z) = - integral_0^T eta (xi_acq(p(t)) + alpha(t_elapsed + t) xi_prior(p(t))) dt

subject to the path p(t) staying in free space (:class:`~palpation.obstacles.FreeSpace`:
tool footprint clear of every restricted region, tip inside the chart). The
integral is over time along the path (the tool measures at a constant rate), by the
rectangle rule at ``score_rate`` samples per second; the maps are read by bilinear
interpolation on the chart grid (x = linspace(0, u_max, nx), y = linspace(0, v_max, ny),
``map[iy, ix]``). Infeasible plans cost +inf and are never returned.

Sampling rates (defaults, all configurable):
- scoring and constraint checking: 10 per second (50 samples for a 5 x 1 s plan);
- measurements: 1 per second (5 per plan, at t = 1, ..., 5 s), the original's 1 s
  sampling. With a budget counted in measurements, a higher rate means a shorter path:
  at 2 per second AAS recall after 60 measurements roughly halved in our trials
  (docs/continuous.md);
- drawing (``PlannedPath.dense``): 20 per second, start included.

Coverage (``score="coverage"``, :mod:`palpation.coverage`): instead of the time
integral, the map's cells within ``coverage_radius`` of the path's scoring samples,
each counted once (a dense-sensing path gains nothing by crossing its own trace or
lingering); a prior enters as alpha(t_elapsed + T/2) x prior in the same cells.
``score="coverage_rate"``: the same per second of robot time, for a robot that runs the
path at its palpation speed (v_max), so that a slow tight turn costs its arc length, not
its plan seconds: S x (T + t0) / (L / v_max + t0), L the plan's arc length (m), T its
duration (s) and t0 = ``rate_offset`` s charged to every plan (with t0 -> 0 a plan that
barely moves over the brightest spot wins); equal to S for a plan at v_max throughout.

Receding horizon: the planner remembers its last plan and warm-starts the next CE
search from it (scored in the first iteration, centring one mixture component).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Sequence, Union

import numpy as np

from .cem import CEMOptions, CrossEntropyOptimizer
from .coverage import CoverageScore
from .dubins import UnicycleModel
from .errors import ConfigError, InfeasiblePlanError
from .obstacles import Domain, FreeSpace, Region
from .prior import Decay, Prior, as_decay

__all__ = ["PlannedPath", "TrajectoryPlanner", "MapSampler", "SCORES"]

#: what a plan is scored by (TrajectoryPlanner score=)
SCORES = ("time", "coverage", "coverage_rate")

# Score samples (plans x samples) per chunk of a cost evaluation: beyond ~64k the roll-out's
# and the look-up's temporaries (several MB each) are fresh pages from the allocator on every
# call (glibc's mmap threshold): 1000 plans x 400 samples cost 466 ms whole against 185 ms
# with the threshold raised (benchmarks/growth.py). The default 1000 x 50 is one chunk.
_CHUNK_POINTS = 65536


class MapSampler:
    """Vectorised bilinear look-up of one or more maps on the chart grid.

    Args:
        maps: (ny, nx) or (C, ny, nx) values at nodes x = linspace(0, u_max, nx),
            y = linspace(0, v_max, ny).
        extent: (u_max, v_max) in metres.

    Points outside the domain read the value of the nearest edge.
    """

    def __init__(self, maps: np.ndarray, extent: tuple[float, float]) -> None:
        a = np.asarray(maps, dtype=float)
        if a.ndim == 2:
            a = a[None]
        if a.ndim != 3 or a.shape[1] < 2 or a.shape[2] < 2:
            raise ConfigError(f"maps must be (ny, nx) or (C, ny, nx) with ny, nx >= 2, got shape {np.shape(maps)}")
        C, ny, nx = a.shape
        self.n_maps, self.shape, self.extent = C, (ny, nx), (float(extent[0]), float(extent[1]))
        # per cell: f = f00 + (f10 - f00) tx + (f01 - f00) ty + (f11 - f10 - f01 + f00) tx ty
        f00, f10 = a[:, :-1, :-1], a[:, :-1, 1:]
        f01, f11 = a[:, 1:, :-1], a[:, 1:, 1:]
        coef = np.stack([f00, f10 - f00, f01 - f00, f11 - f10 - f01 + f00], axis=-1)  # (C, ny-1, nx-1, 4)
        self._coef = [np.ascontiguousarray(c.reshape((ny - 1) * (nx - 1), 4)) for c in coef]
        self._sx = (nx - 1) / self.extent[0]
        self._sy = (ny - 1) / self.extent[1]

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(..., C) map values at chart points xy (..., 2), or (...,) for a single map."""
        p = np.asarray(xy, dtype=float)
        ny, nx = self.shape
        fx = np.clip(p[..., 0] * self._sx, 0.0, nx - 1)
        fy = np.clip(p[..., 1] * self._sy, 0.0, ny - 1)
        ix = np.minimum(fx.astype(np.intp), nx - 2)
        iy = np.minimum(fy.astype(np.intp), ny - 2)
        tx = fx - ix
        ty = fy - iy
        cell = iy * (nx - 1) + ix
        out = []
        for coef in self._coef:
            c = np.take(coef, cell, axis=0)
            out.append(c[..., 0] + c[..., 1] * tx + (c[..., 2] + c[..., 3] * tx) * ty)
        return out[0] if self.n_maps == 1 else np.stack(out, axis=-1)


@dataclass(frozen=True)
class PlannedPath:
    """A feasible plan and its samples.

    Attributes:
        z: (2m,) plan (v1, w1, ..., vm, wm) in m/s and rad/s.
        start: (3,) start pose (x, y, heading) (m, m, rad).
        times: (M,) measurement times since the plan start (s).
        samples: (M, 2) measurement positions (m).
        headings: (M,) headings at the measurements (rad).
        dense: (D, 2) path for drawing, start included (m).
        dense_times: (D,) times of ``dense`` (s).
        end_pose: (3,) pose at the last measurement time (m, m, rad).
        cost: J(z) (negative: larger |J| = more interest along the path).
        n_feasible: feasible samples seen by the CE search.
        fallback: True if CE found nothing and a slow fallback plan was used.
    """

    z: np.ndarray
    start: np.ndarray
    times: np.ndarray
    samples: np.ndarray
    headings: np.ndarray
    dense: np.ndarray
    dense_times: np.ndarray
    end_pose: np.ndarray
    cost: float
    n_feasible: int
    fallback: bool = False

    @property
    def duration(self) -> float:
        """Time (s) of the last measurement."""
        return float(self.times[-1])

    @property
    def length(self) -> float:
        """Path length (m) up to the last measurement."""
        return float(np.sum(np.linalg.norm(np.diff(self.dense, axis=0), axis=1)))

    def truncated(self, n: int) -> "PlannedPath":
        """The same plan executed only up to its n-th measurement (1 <= n <= M)."""
        M = self.times.size
        if not 1 <= n <= M:
            raise ConfigError(f"can keep 1..{M} measurements of this plan, asked for {n}")
        if n == M:
            return self
        t_end = self.times[n - 1]
        keep = self.dense_times <= t_end + 1e-12
        dense, dt = self.dense[keep], self.dense_times[keep]
        if dt[-1] < t_end - 1e-12:
            dense = np.vstack([dense, self.samples[n - 1]])
            dt = np.append(dt, t_end)
        end = np.array([*self.samples[n - 1], self.headings[n - 1]])
        return replace(self, times=self.times[:n], samples=self.samples[:n], headings=self.headings[:n],
                       dense=dense, dense_times=dt, end_pose=end)


class TrajectoryPlanner:
    """CE planner of continuous palpation paths on a normalised acquisition map.

    Args:
        extent: (u_max, v_max) of the chart domain (m).
        model: motion primitives (defaults: 5 x 1 s, v in [1e-4, 5e-3] m/s, w in [-0.3, 0.3] rad/s).
        cem: cross-entropy settings (defaults: 1000 samples x 10 iterations, K = 3).
        obstacles: restricted regions (Disc, Polygon, Mask, or anything with signed_distance).
        tip_radius: radius (m) of the tool footprint kept clear of the obstacles.
        domain_margin: distance (m) the tip centre keeps from the chart edge.
        prior: a prior map (PriorMap, GaussianBlobs, or an (ny, nx) array), or None.
        decay: alpha(t) of the prior: callable, constant, or None for ExponentialDecay().
        eta: overall positive scale of the score density.
        score_rate: scoring / constraint samples per second.
        measure_rate: measurement samples per second.
        dense_rate: drawing samples per second.
        terminal_margin: clearance (m) required at the end of every plan; None picks
            2 v_min / w_max + v_min / score_rate (+ sqrt 2 clearance_resolution with a
            clearance field), which guarantees that the slow full
            turn (v_min, +-w_max) is feasible from the end pose, so the next plan always
            exists (recursive feasibility).
        clearance_resolution: node spacing (m) of the precomputed obstacle-clearance
            field (a safe lower bound, see FreeSpace); None for exact distances per sample.
        score: "time" (the paper's time integral), "coverage" (each cell once) or
            "coverage_rate" (coverage per second of robot time at v_max, see above).
        coverage_radius: m, the radius a scoring sample covers with a coverage score.
        rate_offset: t0 (s) of ``score="coverage_rate"``, the robot time charged to every plan.
        seed: seed of the planner's own Generator, used when ``plan`` gets no rng.

    Raises:
        InfeasiblePlanError: the obstacles leave no free space in the domain.
    """

    def __init__(
        self,
        extent: tuple[float, float],
        *,
        model: Optional[UnicycleModel] = None,
        cem: Optional[CEMOptions] = None,
        obstacles: Sequence[Region] = (),
        tip_radius: float = 1e-3,
        domain_margin: float = 0.0,
        prior: Union[Prior, np.ndarray, None] = None,
        decay: Union[Decay, float, None] = None,
        eta: float = 1.0,
        score_rate: float = 10.0,
        measure_rate: float = 1.0,
        dense_rate: float = 20.0,
        terminal_margin: Optional[float] = None,
        clearance_resolution: Optional[float] = 5e-4,
        score: str = "time",
        coverage_radius: float = 3e-3,
        rate_offset: float = 5.0,
        seed: Optional[int] = None,
    ) -> None:
        ext = tuple(float(e) for e in np.asarray(extent, dtype=float).reshape(-1))
        if len(ext) != 2:
            raise ConfigError(f"extent must be (u_max, v_max) in metres, got {extent!r}")
        self.domain = Domain(*ext)
        self.extent = ext
        self.model = model or UnicycleModel()
        self.cem_options = cem or CEMOptions()
        self.free = FreeSpace(self.domain, obstacles, tip_radius, domain_margin, resolution=clearance_resolution)
        if not (np.isfinite(eta) and eta > 0):
            raise ConfigError(f"eta must be a positive number, got {eta!r}")
        self.eta = float(eta)
        if score not in SCORES:
            raise ConfigError(f"score must be one of {', '.join(map(repr, SCORES))}, got {score!r}")
        if not (np.isfinite(coverage_radius) and coverage_radius > 0):
            raise ConfigError(f"coverage_radius must be a positive number of metres, got {coverage_radius!r}")
        if not (np.isfinite(rate_offset) and rate_offset > 0):
            raise ConfigError(f"rate_offset must be a positive number of seconds, got {rate_offset!r}")
        self.score, self.coverage_radius, self.rate_offset = score, float(coverage_radius), float(rate_offset)
        self._coverage: Optional[CoverageScore] = None
        if prior is not None and not hasattr(prior, "on_grid"):
            from .prior import PriorMap
            prior = PriorMap(prior)
        self.prior = prior
        self.decay = as_decay(decay)
        self.score_times = self.model.sample_times(score_rate)
        self.measure_times = self.model.sample_times(measure_rate)
        self.dense_times = np.concatenate([[0.0], self.model.sample_times(dense_rate)])
        if self.measure_times.size == 0:
            raise ConfigError(f"measure_rate {measure_rate} gives no measurement within the {self.model.horizon} s plan")
        self.score_dt = 1.0 / float(score_rate)
        vmin, wmax = self.model.v_bounds[0], max(abs(self.model.w_bounds[0]), abs(self.model.w_bounds[1]))
        if terminal_margin is None:
            terminal_margin = 2.0 * vmin / wmax + vmin * self.score_dt
            if self.free.obstacles and clearance_resolution is not None:
                terminal_margin += np.sqrt(2.0) * clearance_resolution   # the field's look-up slack
        if not (np.isfinite(terminal_margin) and terminal_margin >= 0):
            raise ConfigError(f"terminal_margin must be >= 0 metres, got {terminal_margin!r}")
        self.terminal_margin = float(terminal_margin)
        self.optimizer = CrossEntropyOptimizer(self.model.lower, self.model.upper, self.cem_options)
        self._rng = np.random.default_rng(seed)
        self._last_z: Optional[np.ndarray] = None
        self._last_fallback: Optional[float] = None
        self._prior_cache: dict[tuple[int, int], np.ndarray] = {}
        if self.free.obstacles and self.free.free_fraction(n=100) == 0.0:
            raise InfeasiblePlanError(
                "the restricted regions (inflated by the tip radius) leave no free space in the domain; "
                "remove or shrink restricted regions or reduce tip_radius"
            )

    # ------------------------------------------------------------------ helpers
    def reset(self) -> None:
        """Forget the last plan (no warm start for the next call)."""
        self._last_z = None
        self._last_fallback = None

    @property
    def last_plan(self) -> Optional[np.ndarray]:
        """The plan vector z of the last call, or None."""
        return None if self._last_z is None else self._last_z.copy()

    def _check_map(self, acq_map: np.ndarray) -> np.ndarray:
        a = np.asarray(acq_map, dtype=float)
        if a.ndim != 2 or min(a.shape) < 2:
            raise ConfigError(f"acquisition map must be (ny, nx) with ny, nx >= 2, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ConfigError("acquisition map contains NaN/inf; normalise it to [0, 1] before planning")
        return a

    def _start(self, start_pose: Sequence[float]) -> np.ndarray:
        s = np.asarray(start_pose, dtype=float).reshape(-1)
        if s.shape != (3,) or not np.all(np.isfinite(s)):
            raise ConfigError(f"start pose must be finite (x, y, heading) in m, m, rad; got {start_pose!r}")
        c = float(self.free.clearance(s[:2]))
        if c < 0:
            raise InfeasiblePlanError(
                f"start ({s[0]:.4g}, {s[1]:.4g}) m is inside a restricted region or outside the domain "
                f"(clearance {c:.3g} m with tip radius {self.free.tip_radius:g} m); move the start into free space"
            )
        return s

    def _sampler(self, acq: np.ndarray) -> MapSampler:
        if self.prior is None:
            return MapSampler(acq, self.extent)
        key = acq.shape
        if key not in self._prior_cache:
            self._prior_cache[key] = np.asarray(self.prior.on_grid(self.extent, key), dtype=float)
        return MapSampler(np.stack([acq, self._prior_cache[key]]), self.extent)

    def prior_weight(self, t: np.ndarray) -> np.ndarray:
        """alpha(t) at search times t (s); zero without a prior."""
        if self.prior is None:
            return np.zeros(np.shape(t))
        return np.asarray(self.decay(np.asarray(t, dtype=float)), dtype=float)

    def _coverage_map(self, acq: np.ndarray, t_elapsed: float) -> np.ndarray:
        """The map the coverage score sums: acq, plus alpha(t_elapsed + T/2) x prior."""
        if self._coverage is None or self._coverage.shape != acq.shape:
            self._coverage = CoverageScore(acq.shape, self.extent, self.coverage_radius)
        if self.prior is None:
            return acq
        self._sampler(acq)                                   # fills the prior cache
        alpha = float(self.prior_weight(np.array([t_elapsed + 0.5 * self.model.horizon]))[0])
        return acq + alpha * self._prior_cache[acq.shape]

    def _cost_fn(self, sampler: MapSampler, start: np.ndarray, t_elapsed: float, terminal: bool = True,
                 acq: Optional[np.ndarray] = None):
        times = self.score_times
        alpha = self.prior_weight(t_elapsed + times) if self.prior is not None else None
        scale = self.eta * self.score_dt
        cover = None if self.score == "time" else self._coverage_map(acq, t_elapsed)
        compiled = self._compiled_cost(sampler, start, alpha, terminal) if cover is None else None
        if compiled is not None:
            return compiled

        def cost(z: np.ndarray) -> np.ndarray:
            if len(z) * times.size > _CHUNK_POINTS:      # plans are independent: score them by chunks
                k = max(1, _CHUNK_POINTS // times.size)
                return np.concatenate([cost(z[i:i + k]) for i in range(0, len(z), k)])
            r = self.model.rollout(z, start, times, headings=False)
            if cover is not None:
                j = -self.eta * self._coverage(cover, np.concatenate(
                    [np.broadcast_to(start[:2], (r.xy.shape[0], 1, 2)), r.xy], axis=1))
                if self.score == "coverage_rate":           # per robot second: L / v_max + t0
                    t0 = self.rate_offset
                    j = j * (self.model.horizon + t0) / (r.seg_length.sum(axis=1) / self.model.v_bounds[1] + t0)
            elif alpha is None:
                j = -scale * sampler(r.xy).sum(axis=1)
            else:
                vals = sampler(r.xy)
                j = -scale * (vals[..., 0].sum(axis=1) + vals[..., 1] @ alpha)
            ok = self.free.path_feasible(start[:2], r.xy, r.seg_length)
            if terminal and self.terminal_margin > 0:
                ok &= self.free.clearance(r.xy[:, -1]) >= self.terminal_margin
            return np.where(ok, j, np.inf)

        return cost

    def _compiled_cost(self, sampler: MapSampler, start: np.ndarray, alpha: Optional[np.ndarray], terminal: bool):
        """The time score by palpation.plan_kernel (one compiled pass, the same values), or None
        where it does not apply (score samples not evenly spaced per primitive, exact obstacle
        distances without a clearance field)."""
        per = self.model.samples_per_primitive(self.score_times)
        field = self.free.clearance_field
        if not per or (self.free.obstacles and field is None):
            return None
        from .plan_kernel import time_score_cost      # numba loads (~0.4 s) at the first plan, not at import
        f, res, fnx, fny = field if field is not None else (np.empty(0), 1.0, 1, 1)
        ny, nx = sampler.shape
        coef = sampler._coef[0]
        prior = sampler._coef[1] if alpha is not None else np.empty((0, 4))
        w = np.ascontiguousarray(alpha, dtype=float) if alpha is not None else np.empty(0)
        margin = self.terminal_margin if terminal and self.terminal_margin > 0 else -np.inf
        args = (per, self.model.duration / per, coef, prior, w, nx, ny, sampler._sx, sampler._sy,
                self.eta * self.score_dt, self.domain.u_max, self.domain.v_max, self.free.domain_margin,
                f, res, fnx, fny, self.free.tip_radius, margin)

        def cost(z: np.ndarray) -> np.ndarray:
            return time_score_cost(np.ascontiguousarray(z, dtype=float), start, *args)

        return cost

    def cost(self, z: np.ndarray, acq_map: np.ndarray, start_pose: Sequence[float],
             t_elapsed: float = 0.0) -> np.ndarray:
        """(B,) cost J of plans z (B, 2m) on ``acq_map`` from ``start_pose`` (+inf if infeasible)."""
        acq = self._check_map(acq_map)
        start = self._start(start_pose)
        return self._cost_fn(self._sampler(acq), start, float(t_elapsed), acq=acq)(np.atleast_2d(z))

    def _fallback_plans(self) -> np.ndarray:
        """The two slowest full turns (v_min, w = +-w_max), tried when CE found nothing feasible.

        They are checked without the terminal margin: a full turn stays on one circle of
        radius v_min / w_max, within 2 v_min / w_max of its start, and repeating it stays
        on that circle; so any start that met the terminal margin (the end of every CE
        plan) keeps a way out for ever."""
        m = self.model
        z = np.empty((2, m.dim))
        z[:, 0::2] = m.v_bounds[0]
        z[0, 1::2], z[1, 1::2] = m.w_bounds[1], m.w_bounds[0]
        return z

    # --------------------------------------------------------------------- plan
    def plan(
        self,
        acq_map: np.ndarray,
        start_pose: Sequence[float],
        t_elapsed: float = 0.0,
        rng: Union[np.random.Generator, int, None] = None,
    ) -> PlannedPath:
        """Plan the next path from ``start_pose`` on a normalised acquisition map.

        Args:
            acq_map: (ny, nx) acquisition values in [0, 1] on the chart grid.
            start_pose: (x, y, heading) in m, m, rad.
            t_elapsed: search time (s) at the start of this plan (drives alpha(t)).
            rng: Generator or seed; None uses the planner's own Generator.

        Raises:
            InfeasiblePlanError: start in a restricted region / outside the domain,
                or no feasible plan (no free space around the start).
            ConfigError: malformed map or start pose.
        """
        acq = self._check_map(acq_map)
        start = self._start(start_pose)
        if not np.isfinite(t_elapsed) or t_elapsed < 0:
            raise ConfigError(f"t_elapsed must be >= 0 seconds, got {t_elapsed!r}")
        gen = self._rng if rng is None else np.random.default_rng(rng)
        cost = self._cost_fn(self._sampler(acq), start, float(t_elapsed), acq=acq)
        fallback = False
        try:
            res = self.optimizer.minimize(cost, gen, warm_start=self._last_z)
            z, c, nf = res.x, res.cost, res.n_feasible
        except InfeasiblePlanError:
            zf = self._fallback_plans()
            cf = self._cost_fn(self._sampler(acq), start, float(t_elapsed), terminal=False, acq=acq)(zf)
            if not np.isfinite(cf).any():
                raise InfeasiblePlanError(
                    f"no feasible path from ({start[0]:.4g}, {start[1]:.4g}) m: every sampled plan and every slow "
                    "fallback turn hits a restricted region or leaves the domain; the free space around the start "
                    "is smaller than the minimum motion (v_min x horizon) - move the start or relax the regions"
                ) from None
            i = int(np.argmin(cf))
            if self._last_fallback is not None:  # keep circling the same way: stays feasible
                j = int(np.argmin(np.abs(zf[:, 1] - self._last_fallback)))
                if np.isfinite(cf[j]):
                    i = j
            z, c, nf, fallback = zf[i], float(cf[i]), int(np.isfinite(cf).sum()), True
        self._last_z = z.copy()
        self._last_fallback = float(z[1]) if fallback else None
        return self._make_path(z, start, c, nf, fallback)

    def _make_path(self, z: np.ndarray, start: np.ndarray, cost: float, n_feasible: int,
                   fallback: bool) -> PlannedPath:
        rm = self.model.rollout(z, start, self.measure_times)
        rd = self.model.rollout(z, start, self.dense_times[1:])
        dense = np.vstack([start[:2], rd.xy])
        end = np.array([rm.xy[-1, 0], rm.xy[-1, 1], rm.heading[-1]])
        return PlannedPath(z=z.copy(), start=start.copy(), times=self.measure_times.copy(), samples=rm.xy,
                           headings=rm.heading, dense=dense, dense_times=self.dense_times.copy(), end_pose=end,
                           cost=float(cost), n_feasible=int(n_feasible), fallback=fallback)

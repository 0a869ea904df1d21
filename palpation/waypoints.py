"""Palpation along given waypoints: straight legs at a constant speed, measured all along.

`WaypointPlanner` drives the continuous loop like the CE planner does, but ignores the
acquisition: each plan is the straight leg from wherever the tool is to the next
waypoint, traversed at `speed` (m/s) and measured `measure_rate` times a second. After
the last waypoint it goes back along them in reverse order, and so on. A surgeon's
path, or a benchmark's oracle tour through the true regions, runs this way:

    res = run_search(ph, "unc", mode="continuous", time_budget=60.0,
                     planner={"kind": "waypoints", "waypoints": [(0.01, 0.01), (0.07, 0.04)]},
                     start=(0.01, 0.01))

`polyline_plan` is the plan of one polyline; the raster's lines are planned with it too.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .errors import ConfigError, InfeasiblePlanError
from .obstacles import FreeSpace
from .trajectory import PlannedPath

__all__ = ["WaypointPlanner", "polyline_plan"]

_LEG_STEP = 1e-4        # m, spacing of the clearance checks along a leg: safe between them (clearance is
#                         1-Lipschitz) and at most half a step (0.05 mm) more conservative than exact


def polyline_plan(start_pose: Sequence[float], knots: np.ndarray, speed: float, measure_rate: float,
                  dense_rate: float) -> PlannedPath:
    """The plan along the polyline `knots` (K >= 2, 2) m, from knots[0] = the pose's
    point, at `speed` m/s: a measurement every 1 / measure_rate s and one at the end,
    drawing samples at dense_rate Hz; the headings are the last segment's."""
    knots = np.asarray(knots, dtype=float)
    seg = np.linalg.norm(np.diff(knots, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    T = cum[-1] / speed

    def at(t: np.ndarray) -> np.ndarray:
        s = np.clip(t * speed, 0.0, cum[-1])
        return np.column_stack([np.interp(s, cum, knots[:, j]) for j in range(2)])

    times = np.arange(1, int(np.floor(T * measure_rate + 1e-9)) + 1) / measure_rate
    if times.size == 0 or times[-1] < T - 1e-9:
        times = np.append(times, T)
    dense_t = np.union1d(np.arange(0.0, T, 1.0 / dense_rate), np.append(times, 0.0))
    d = knots[-1] - knots[-2]
    heading = float(np.arctan2(d[1], d[0])) if np.any(d) else float(start_pose[2])
    samples = at(times)
    return PlannedPath(z=np.zeros(0), start=np.array([knots[0, 0], knots[0, 1], start_pose[2]], dtype=float),
                       times=times, samples=samples, headings=np.full(len(times), heading), dense=at(dense_t),
                       dense_times=dense_t, end_pose=np.array([*samples[-1], heading]), cost=0.0, n_feasible=0)


class WaypointPlanner:
    """Plans the straight leg to the next waypoint from wherever the tool is.

    Args:
        extent: (u_max, v_max) of the chart (m).
        waypoints: (K >= 2, 2) chart points (m), consecutive ones distinct, visited in
            order, then in reverse, and so on.
        speed: tool speed along the legs (m/s), for the plan's own timing.
        measure_rate: measurements per second along a plan (Hz).
        dense_rate: drawing samples per second.
        free: the tool's free space (restricted regions and tip radius); every leg
            between consecutive waypoints must lie in it.

    Raises:
        ConfigError: fewer than two waypoints, one not finite or outside the chart, two
            consecutive ones equal, or a leg that crosses a restricted region (which one).
    """

    def __init__(self, extent: Sequence[float], waypoints, speed: float = 0.01, measure_rate: float = 5.0,
                 dense_rate: float = 20.0, free: Optional[FreeSpace] = None) -> None:
        for name, v in (("speed", speed), ("measure_rate", measure_rate), ("dense_rate", dense_rate)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"waypoint planner option {name!r} must be a positive number, got {v!r}")
        self.extent = (float(extent[0]), float(extent[1]))
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.all(np.isfinite(w)):
            raise ConfigError(f"waypoints must be a (K, 2) array of K >= 2 finite chart points (m), got shape "
                              f"{w.shape} (for one point, probe it: mode 'discrete')")
        same = np.flatnonzero(np.linalg.norm(np.diff(w, axis=0), axis=1) <= 1e-9)
        if same.size:
            raise ConfigError(f"waypoints {same[0]} and {same[0] + 1} are the same point; drop one")
        out = np.flatnonzero(np.any((w < 0) | (w > np.asarray(self.extent)), axis=1))
        if out.size:
            raise ConfigError(f"waypoint {out[0]} at ({w[out[0], 0]:.4g}, {w[out[0], 1]:.4g}) m lies outside the chart "
                              f"[0, {self.extent[0]:.4g}] x [0, {self.extent[1]:.4g}] m")
        if free is not None and free.obstacles:
            for k in range(len(w)):
                c = float(free.clearance(w[k]))
                if c < 0:
                    raise ConfigError(f"waypoint {k} at ({w[k, 0]:.4g}, {w[k, 1]:.4g}) m is inside a restricted "
                                      f"region (clearance {c:.3g} m with the tip radius); move it")
                if k and not self._leg_clear(free, w[k - 1], w[k]):
                    raise ConfigError(f"the leg from waypoint {k - 1} to waypoint {k} crosses a restricted region; "
                                      "add a waypoint around it")
        self.waypoints, self.free = w, free
        self.speed, self.measure_rate, self.dense_rate = float(speed), float(measure_rate), float(dense_rate)
        self._order = np.arange(len(w))
        self._next = 0

    @staticmethod
    def _leg_clear(free: FreeSpace, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / _LEG_STEP)))
        xy = a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)
        return bool(free.path_feasible(a, xy[None], np.full((1, n), np.linalg.norm(b - a) / n))[0])

    @property
    def first_point(self) -> np.ndarray:
        """(2,) m: the first waypoint, where the search should begin."""
        return self.waypoints[0].copy()

    def reset(self) -> None:
        """Nothing is warm-started (the loop calls this after an unreachable plan)."""

    def plan(self, acq_map: Optional[np.ndarray], start_pose: Sequence[float], t_elapsed: float = 0.0,
             rng=None) -> PlannedPath:
        """The straight leg from `start_pose` (x, y, heading) to the next waypoint, measured all along.

        Raises:
            InfeasiblePlanError: the leg from a start off the waypoints to the first one
                crosses a restricted region."""
        p0 = np.asarray(start_pose[:2], dtype=float)
        if np.linalg.norm(self.waypoints[self._order[self._next]] - p0) <= 1e-9:   # already there
            self._advance()
        target = self.waypoints[self._order[self._next]]
        if self.free is not None and self.free.obstacles and not self._leg_clear(self.free, p0, target):
            raise InfeasiblePlanError(f"the straight leg from ({p0[0]:.4g}, {p0[1]:.4g}) m to the waypoint at "
                                      f"({target[0]:.4g}, {target[1]:.4g}) m crosses a restricted region; start "
                                      "at the first waypoint")
        self._advance()
        return polyline_plan(start_pose, np.vstack([p0, target]), self.speed, self.measure_rate, self.dense_rate)

    def _advance(self) -> None:
        self._next += 1
        if self._next == len(self._order):               # back along the waypoints
            self._order = self._order[::-1]
            self._next = 1

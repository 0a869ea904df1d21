"""Raster-scan palpation: the lawnmower baseline that an active search must beat.

`RasterPlanner` drives the continuous loop like the CE planner does, but ignores the
acquisition: its plans are the lines of a boustrophedon over the chart, `line_spacing`
apart and `margin` in from the edges, each line with its turn to the next, traversed at
`speed` (m/s) and measured `measure_rate` times a second. Once every line is done it
starts again, shifted by half a spacing (so a second pass fills between the first's
lines). The raster starts at its first corner, (margin, margin), heading +u: use
`RasterPlanner.first_point` as the search's start.

    res = run_search(ph, "unc", mode="continuous", time_budget=120.0,
                     planner={"kind": "raster", "line_spacing": 0.008},
                     start=RasterPlanner(ph.extent, 0.008).first_point)
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .errors import ConfigError
from .trajectory import PlannedPath
from .waypoints import polyline_plan

__all__ = ["RasterPlanner", "raster_lines"]


def raster_lines(extent: Sequence[float], line_spacing: float, margin: float = 0.0,
                 offset: float = 0.0) -> np.ndarray:
    """(L, 2, 2) start and end points (m) of the raster's lines along u, at
    v = margin + offset + k line_spacing inside [margin, v_max - margin], alternating in
    direction (boustrophedon)."""
    u_max, v_max = float(extent[0]), float(extent[1])
    if not (line_spacing > 0 and 0 <= margin < min(u_max, v_max) / 2):
        raise ConfigError(f"raster needs line_spacing > 0 and 0 <= margin < half the chart, got "
                          f"{line_spacing!r}, {margin!r}")
    v = np.arange(margin + offset, v_max - margin + 1e-12, line_spacing)
    lo, hi = margin, u_max - margin
    lines = np.empty((len(v), 2, 2))
    for k, vk in enumerate(v):
        a, b = (lo, hi) if k % 2 == 0 else (hi, lo)
        lines[k] = [[a, vk], [b, vk]]
    return lines


class RasterPlanner:
    """Plans the raster's next line (with the turn into it) from wherever the tool is.

    Args:
        extent: (u_max, v_max) of the chart (m).
        line_spacing: distance between lines (m).
        speed: tool speed along the raster (m/s), for the plan's own timing.
        measure_rate: measurements per second along a plan (Hz).
        margin: distance of the lines from the chart's edges (m).
        dense_rate: drawing samples per second.
    """

    def __init__(self, extent: Sequence[float], line_spacing: float, speed: float = 0.01,
                 measure_rate: float = 5.0, margin: float = 0.0, dense_rate: float = 20.0) -> None:
        for name, v in (("speed", speed), ("measure_rate", measure_rate), ("dense_rate", dense_rate)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"raster option {name!r} must be a positive number, got {v!r}")
        self.extent = (float(extent[0]), float(extent[1]))
        self.line_spacing, self.margin = float(line_spacing), float(margin)
        self.speed, self.measure_rate, self.dense_rate = float(speed), float(measure_rate), float(dense_rate)
        self._passes = 0
        self._lines = raster_lines(self.extent, self.line_spacing, self.margin)
        self._next = 0

    @property
    def first_point(self) -> np.ndarray:
        """(2,) m: where the raster begins."""
        return raster_lines(self.extent, self.line_spacing, self.margin)[0, 0].copy()

    def reset(self) -> None:
        """Nothing is warm-started (the loop calls this after an unreachable plan)."""

    def plan(self, acq_map: Optional[np.ndarray], start_pose: Sequence[float], t_elapsed: float = 0.0,
             rng=None) -> PlannedPath:
        """The path from `start_pose` (x, y, heading) to the end of the next line: a
        straight move to the line's start (the turn), then the line; measured all along."""
        if self._next >= len(self._lines):
            self._passes += 1
            off = (self._passes % 2) * 0.5 * self.line_spacing
            self._lines = raster_lines(self.extent, self.line_spacing, self.margin, off)
            if len(self._lines) == 0:
                self._lines = raster_lines(self.extent, self.line_spacing, self.margin)
            self._next = 0
        a, b = self._lines[self._next]
        self._next += 1
        p0 = np.asarray(start_pose[:2], dtype=float)
        knots = np.vstack([p0, a, b]) if np.linalg.norm(a - p0) > 1e-9 else np.vstack([p0, b])
        return polyline_plan(start_pose, knots, self.speed, self.measure_rate, self.dense_rate)

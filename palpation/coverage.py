"""Coverage score of a palpation path: each place on the map counts once.

The paper's score integrates the acquisition over time along the path, so a plan that
lingers over, or circles back across, a bright spot scores for it again and again,
although the belief learns about it once. For dense sensing (a measurement every few
mm) the coverage score counts the map's cells within ``radius`` of any of the path's
samples once:

    S(path) = sum_{cells c within radius of the path} map[c] * a / w

with a the area of one cell (m^2) and w the width of the band of cells a straight path
covers ((2 floor(radius / h) + 1) h, h the node spacing, averaged over the two axes):
for a straight path far from its own trace and from the edges that is the path
integral of the map over arc length (m), the path extended by pi radius / 4 at each end,
the same units as the time score times a speed. It is submodular in the samples, so a plan that
sweeps new ground beats one that crosses its own trace.

A sample covers the cells whose node lies within ``radius`` of the sample's nearest
node (a disc stencil, precomputed): exact up to half a cell.
"""
from __future__ import annotations

import numpy as np

from .errors import ConfigError

__all__ = ["CoverageScore"]


class CoverageScore:
    """Coverage of batches of paths on a chart grid of `shape` (ny, nx) nodes over
    `extent` (u_max, v_max) m, nodes at linspace(0, u_max, nx) x linspace(0, v_max, ny);
    cells within `radius` (m) of a sample are covered."""

    def __init__(self, shape: tuple[int, int], extent: tuple[float, float], radius: float) -> None:
        if not (np.isfinite(radius) and radius > 0):
            raise ConfigError(f"coverage radius must be a positive number of metres, got {radius!r}")
        ny, nx = (int(n) for n in shape)
        if nx < 2 or ny < 2:
            raise ConfigError(f"coverage grid must have at least 2 x 2 nodes, got {shape!r}")
        self.shape, self.radius = (ny, nx), float(radius)
        self._h = np.array([extent[0] / (nx - 1), extent[1] / (ny - 1)])       # node spacing (m)
        kx, ky = (int(np.floor(radius / h)) for h in self._h)
        ox, oy = np.meshgrid(np.arange(-kx, kx + 1), np.arange(-ky, ky + 1))
        disc = (ox * self._h[0]) ** 2 + (oy * self._h[1]) ** 2 <= radius ** 2
        self._ox, self._oy = ox[disc], oy[disc]
        width = 0.5 * ((2 * kx + 1) * self._h[0] + (2 * ky + 1) * self._h[1])
        self.weight = float(np.prod(self._h) / width)

    def covered(self, xy: np.ndarray) -> np.ndarray:
        """(B, ny * nx) bool: the cells covered by each path of samples xy (B, S, 2) m."""
        xy = np.asarray(xy, dtype=float)
        ny, nx = self.shape
        B = xy.shape[0]
        ix = np.rint(xy[..., 0] / self._h[0]).astype(np.intp).reshape(B, -1, 1) + self._ox
        iy = np.rint(xy[..., 1] / self._h[1]).astype(np.intp).reshape(B, -1, 1) + self._oy
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        flat = np.where(inside, iy * nx + ix, ny * nx)         # out of the chart: a spare cell
        mask = np.zeros((B, ny * nx + 1), dtype=bool)
        mask[np.arange(B)[:, None], flat.reshape(B, -1)] = True
        return mask[:, :-1]

    def __call__(self, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(B,) S of each path xy (B, S, 2) m on the map `values` (ny, nx)."""
        v = np.asarray(values, dtype=float).reshape(-1)
        return self.covered(xy).astype(np.float64) @ v * self.weight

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
node (a disc stencil, precomputed): exact up to half a cell. The score of a batch runs
in one loop compiled by numba (`_covered_sums`), path by path, each cell stamped with
the path's number when first counted, instead of a (B, cells) mask and its nonzero
pass; ``covered`` keeps the mask.
"""
from __future__ import annotations

import numpy as np
from numba import njit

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
        width = 0.5 * ((2 * kx + 1) * self._h[0] + (2 * ky + 1) * self._h[1])
        self.weight = float(np.prod(self._h) / width)
        # Cells live on the grid padded by 2k + 1 nodes (the spare cells weigh 0): a sample is
        # clipped to k + 1 nodes off the chart, from where its stencil covers no chart cell
        # and stays on the padded grid.
        self._clip = (kx + 1, ky + 1)
        self._pad = (2 * kx + 1, 2 * ky + 1)
        self._width = nx + 2 * self._pad[0]
        self._n_padded = self._width * (ny + 2 * self._pad[1])
        self._offsets = (oy[disc] * self._width + ox[disc]).astype(np.intp)           # (D,)
        iy, ix = np.divmod(np.arange(ny * nx), nx)
        self._cells = (iy + self._pad[1]) * self._width + ix + self._pad[0]         # chart cell -> padded

    def _nodes(self, xy: np.ndarray) -> np.ndarray:
        """(B, S) padded-grid index of the node nearest each sample of xy (B, S, 2) m."""
        xy = np.asarray(xy, dtype=float)
        ny, nx = self.shape
        (cx, cy), (px, py) = self._clip, self._pad
        ix = np.clip(np.rint(xy[..., 0] / self._h[0]), -cx, nx - 1 + cx).astype(np.intp) + px
        iy = np.clip(np.rint(xy[..., 1] / self._h[1]), -cy, ny - 1 + cy).astype(np.intp) + py
        return (iy * self._width + ix).reshape(xy.shape[0], -1)

    def covered(self, xy: np.ndarray) -> np.ndarray:
        """(B, ny * nx) bool: the cells covered by each path of samples xy (B, S, 2) m."""
        node = self._nodes(xy)
        B = node.shape[0]
        marks = np.zeros((B, self._n_padded), dtype=bool)
        marks[np.arange(B)[:, None], (node[..., None] + self._offsets).reshape(B, -1)] = True
        return marks[:, self._cells]

    def __call__(self, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(B,) S of each path xy (B, S, 2) m on the map `values` (ny, nx)."""
        v = np.zeros(self._n_padded)
        v[self._cells] = np.asarray(values, dtype=float).reshape(-1)
        return _covered_sums(v, self._nodes(xy), self._offsets) * self.weight


@njit(cache=True)
def _covered_sums(v: np.ndarray, node: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(B,) sum of v over the set of cells node[b, s] + offsets[d] of each path b; a
    cell is counted once per path (stamped with the path's number)."""
    B, S = node.shape
    stamp = np.zeros(v.size, dtype=np.int32)
    out = np.zeros(B)
    for b in range(B):
        total = 0.0
        last = -1
        for s in range(S):
            base = node[b, s]
            if base == last:                     # the same node as the sample before: nothing new
                continue
            last = base
            for d in range(offsets.size):
                c = base + offsets[d]
                if stamp[c] != b + 1:
                    stamp[c] = b + 1
                    total += v[c]
        out[b] = total
    return out

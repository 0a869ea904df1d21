"""A rectangular grid of chart points (candidates, phantom cells), in metres."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """Nodes x (nx,) by y (ny,); flattened row-major over (iy, ix), so that
    `values.reshape(grid.shape)` is indexed [iy, ix]."""

    x: np.ndarray
    y: np.ndarray

    @classmethod
    def over(cls, extent: tuple[float, float], shape: tuple[int, int]) -> Grid:
        """nx by ny nodes spanning [0, u_max] x [0, v_max] (ends included); shape = (nx, ny)."""
        return cls(np.linspace(0.0, extent[0], shape[0]), np.linspace(0.0, extent[1], shape[1]))

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): the shape of a map on this grid."""
        return len(self.y), len(self.x)

    @property
    def extent(self) -> tuple[float, float]:
        return float(self.x[-1]), float(self.y[-1])

    @property
    def points(self) -> np.ndarray:
        """(ny * nx, 2) node coordinates (m), row-major over (iy, ix)."""
        xx, yy = np.meshgrid(self.x, self.y)
        return np.column_stack([xx.ravel(), yy.ravel()])

    def __len__(self) -> int:
        return len(self.x) * len(self.y)

"""Restricted regions in the surface chart and the path constraint of the planner.

Each region gives a vectorised signed distance (m) from chart points, positive
outside, negative inside: :class:`Disc` and :class:`Polygon` exactly,
:class:`Mask` as a conservative lower bound (see its docstring). All three are
1-Lipschitz lower bounds of the exact distance, which is what the path check
needs.

The constraint of the paper, F(q) = min_i prox(A(q), O_i) >= 0 with A(q) the
tool footprint (a disc of radius ``tip_radius`` around the tip), becomes
``clearance(p) = min(min_i d_i(p) - tip_radius, d_domain(p) - domain_margin) >= 0``.
The domain term keeps the tip centre inside the chart rectangle
[0, u_max] x [0, v_max] by ``domain_margin`` (default 0: the tip may palpate up to
the chart's edge; set it to ``tip_radius`` to keep the whole footprint inside).

Between samples: the clearance is 1-Lipschitz, so along an arc of length l
joining samples with clearances c_a and c_b every point has clearance at least
``(c_a + c_b - l) / 2``; :meth:`FreeSpace.path_feasible` requires that bound
>= 0 for every segment, so nothing slips between samples.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
from scipy.ndimage import distance_transform_edt

from .errors import ConfigError

__all__ = [
    "Region", "Disc", "Polygon", "Mask", "Domain", "FreeSpace",
    "restricted_fraction", "random_discs",
]


@runtime_checkable
class Region(Protocol):
    """A restricted region of the chart."""

    def signed_distance(self, xy: np.ndarray) -> np.ndarray:
        """(...,) signed distance (m) of points xy (..., 2): > 0 outside, < 0 inside."""
        ...


def _points(xy: np.ndarray) -> np.ndarray:
    p = np.asarray(xy, dtype=float)
    if p.shape[-1] != 2:
        raise ConfigError(f"points must have shape (..., 2) in metres, got {p.shape}")
    return p


@dataclass(frozen=True)
class Disc:
    """Disc of ``radius`` (m) around ``centre`` (x, y) (m)."""

    centre: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = np.asarray(self.centre, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ConfigError(f"Disc centre must be finite (x, y) in metres, got {self.centre!r}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"Disc radius must be a positive number of metres, got {self.radius!r}")

    def signed_distance(self, xy: np.ndarray) -> np.ndarray:
        p = _points(xy)
        dx, dy = p[..., 0] - self.centre[0], p[..., 1] - self.centre[1]
        return np.sqrt(dx * dx + dy * dy) - self.radius


class Polygon:
    """Simple (non self-intersecting) polygon given by its vertices (n, 2) in metres.

    Exact signed distance: distance to the nearest edge, negative inside (even-odd rule).
    """

    def __init__(self, vertices: np.ndarray) -> None:
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise ConfigError(f"Polygon vertices must be a finite (n >= 3, 2) array in metres, got shape {v.shape}")
        area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if abs(area) < 1e-14:
            raise ConfigError("Polygon has zero area: check the vertices")
        self.vertices = v
        self._a = v
        self._b = np.roll(v, -1, axis=0)

    def signed_distance(self, xy: np.ndarray) -> np.ndarray:
        p = _points(xy)
        shape = p.shape[:-1]
        q = p.reshape(-1, 2)
        px, py = q[:, 0:1], q[:, 1:2]
        ax, ay = self._a[:, 0], self._a[:, 1]
        bx, by = self._b[:, 0], self._b[:, 1]
        ex, ey = bx - ax, by - ay
        ll = ex * ex + ey * ey
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / ll, 0.0, 1.0)
        dx, dy = px - (ax + t * ex), py - (ay + t * ey)
        d = np.sqrt((dx * dx + dy * dy).min(axis=1))
        # even-odd crossing test of a ray towards +x
        cond = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = ax + (py - ay) * ex / np.where(ey == 0, 1.0, ey)
        inside = (np.sum(cond & (px < xint), axis=1) % 2) == 1
        return np.where(inside, -d, d).reshape(shape)


class Mask:
    """Restricted cells of a boolean raster.

    Args:
        mask: (ny, nx) bool, ``mask[iy, ix]`` True = restricted; the cell (iy, ix)
            is the rectangle [x0 + ix px, x0 + (ix+1) px] x [y0 + iy py, y0 + (iy+1) py].
        extent: (x0, x1, y0, y1) of the raster in the chart (m), px = (x1 - x0) / nx.
        upsample: the distance field is computed on a raster ``upsample`` times finer.

    The signed distance is a conservative lower bound of the exact distance to the
    union of restricted cells: a Euclidean distance transform between fine cell
    centres, minus 3 half-diagonals of a fine cell (nearest-centre look-up plus the
    cell's own extent plus clamping outside the raster). Points outside the raster
    are never restricted.
    """

    def __init__(self, mask: np.ndarray, extent: Sequence[float], upsample: int = 4) -> None:
        m = np.asarray(mask)
        if m.ndim != 2 or m.size == 0:
            raise ConfigError(f"Mask must be a 2-D boolean array (ny, nx), got shape {m.shape}")
        if m.dtype != bool:
            if not np.all(np.isin(m, (0, 1))):
                raise ConfigError("Mask must be boolean (or 0/1) values")
            m = m.astype(bool)
        ext = np.asarray(extent, dtype=float)
        if ext.shape != (4,) or not np.all(np.isfinite(ext)) or ext[1] <= ext[0] or ext[3] <= ext[2]:
            raise ConfigError(f"Mask extent must be (x0, x1, y0, y1) with x1 > x0 and y1 > y0, got {extent!r}")
        if int(upsample) != upsample or upsample < 1:
            raise ConfigError(f"Mask upsample must be a positive integer, got {upsample!r}")
        self.mask = m
        self.extent = tuple(ext)
        ny, nx = m.shape
        f = int(upsample)
        fine = np.repeat(np.repeat(m, f, axis=0), f, axis=1)
        self._px = (ext[1] - ext[0]) / (nx * f)
        self._py = (ext[3] - ext[2]) / (ny * f)
        hd = 0.5 * np.hypot(self._px, self._py)
        if fine.any():
            d_out = distance_transform_edt(~fine, sampling=(self._py, self._px))
        else:
            d_out = np.full(fine.shape, np.inf)
        if (~fine).any():
            d_in = distance_transform_edt(fine, sampling=(self._py, self._px))
        else:
            d_in = np.full(fine.shape, np.inf)
        self._field = np.where(fine, -(d_in - hd), d_out - 3.0 * hd)
        self._shape = fine.shape

    def signed_distance(self, xy: np.ndarray) -> np.ndarray:
        p = _points(xy)
        x0, _, y0, _ = self.extent
        ix = np.clip(np.floor((p[..., 0] - x0) / self._px).astype(np.int64), 0, self._shape[1] - 1)
        iy = np.clip(np.floor((p[..., 1] - y0) / self._py).astype(np.int64), 0, self._shape[0] - 1)
        return self._field[iy, ix]


@dataclass(frozen=True)
class Domain:
    """The chart rectangle [0, u_max] x [0, v_max] (m): signed distance > 0 inside."""

    u_max: float
    v_max: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.u_max) and np.isfinite(self.v_max) and self.u_max > 0 and self.v_max > 0):
            raise ConfigError(f"domain extent must be positive (u_max, v_max) in metres, got {(self.u_max, self.v_max)!r}")

    def inner_distance(self, xy: np.ndarray) -> np.ndarray:
        """min(x, u_max - x, y, v_max - y) (m): the exact distance to the edge inside,
        negative outside; 1-Lipschitz everywhere, which is all the path check needs."""
        p = _points(xy)
        x, y = p[..., 0], p[..., 1]
        return np.minimum(np.minimum(x, self.u_max - x), np.minimum(y, self.v_max - y))


class FreeSpace:
    """The set of tip positions whose footprint avoids every region and stays in the domain.

    Args:
        domain: the chart rectangle.
        obstacles: restricted regions.
        tip_radius: radius (m) of the tool footprint disc.
        domain_margin: required distance (m) of the tip centre from the domain edge.
        resolution: if given (m), the obstacle term is read from a field of exact
            clearances precomputed on nodes ``resolution`` apart, as the lower bound
            ``C(nearest node) - resolution / sqrt(2)`` (1-Lipschitz argument): as safe as
            the exact test, at most 0.71 x resolution more conservative, and its cost no
            longer grows with the number of regions. None: exact every time.
    """

    def __init__(self, domain: Domain, obstacles: Sequence[Region] = (), tip_radius: float = 0.0,
                 domain_margin: float = 0.0, resolution: float | None = None) -> None:
        if not (np.isfinite(tip_radius) and tip_radius >= 0):
            raise ConfigError(f"tip_radius must be >= 0 metres, got {tip_radius!r}")
        if not (np.isfinite(domain_margin) and domain_margin >= 0):
            raise ConfigError(f"domain_margin must be >= 0 metres, got {domain_margin!r}")
        obs = list(obstacles)
        for o in obs:
            if not hasattr(o, "signed_distance"):
                raise ConfigError(f"obstacle {o!r} has no signed_distance(xy): use Disc, Polygon or Mask")
        self.domain = domain
        self.obstacles = obs
        self.tip_radius = float(tip_radius)
        self.domain_margin = float(domain_margin)
        self._field = None
        if resolution is not None and obs:
            if not (np.isfinite(resolution) and resolution > 0):
                raise ConfigError(f"resolution must be > 0 metres or None, got {resolution!r}")
            nx = int(np.ceil(domain.u_max / resolution)) + 1
            ny = int(np.ceil(domain.v_max / resolution)) + 1
            g = np.stack(np.meshgrid(np.arange(nx) * resolution, np.arange(ny) * resolution), axis=-1)
            f = np.full((ny, nx), np.inf)
            for o in obs:
                f = np.minimum(f, o.signed_distance(g))
            self._field = (f - resolution / np.sqrt(2.0)).ravel()
            self._res, self._nx, self._ny = float(resolution), nx, ny

    @property
    def clearance_field(self) -> tuple[np.ndarray, float, int, int] | None:
        """(flattened field (ny * nx,), node spacing (m), nx, ny) of the obstacle term, or None
        (no regions, or exact distances)."""
        return None if self._field is None else (self._field, self._res, self._nx, self._ny)

    def obstacle_distance(self, xy: np.ndarray) -> np.ndarray:
        """(...,) lower bound (m) of the distance to the nearest region (inf without regions)."""
        p = _points(xy)
        if self._field is not None:
            ix = np.clip(np.rint(p[..., 0] / self._res), 0, self._nx - 1).astype(np.intp)
            iy = np.clip(np.rint(p[..., 1] / self._res), 0, self._ny - 1).astype(np.intp)
            return self._field[iy * self._nx + ix]
        d = np.full(p.shape[:-1], np.inf)
        for o in self.obstacles:
            d = np.minimum(d, o.signed_distance(p))
        return d

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """(...,) clearance (m) of tip positions: >= 0 means allowed; 1-Lipschitz lower bound.

        Outside the domain the value is negative (the obstacle field is not consulted there)."""
        c = self.domain.inner_distance(xy) - self.domain_margin
        if self.obstacles:
            c = np.minimum(c, self.obstacle_distance(xy) - self.tip_radius)
        return c

    def path_feasible(self, start: np.ndarray, xy: np.ndarray, seg_length: np.ndarray) -> np.ndarray:
        """(B,) True where the whole path, between samples too, is in free space.

        Args:
            start: (2,) path start (m).
            xy: (B, M, 2) samples (m).
            seg_length: (B, M) arc length (m) from the previous sample (from start for the first).
        """
        c = self.clearance(xy)
        c0 = float(self.clearance(np.asarray(start, dtype=float)[:2]))
        prev = np.concatenate([np.full((c.shape[0], 1), c0), c[:, :-1]], axis=1)
        return np.all((prev + c - seg_length) >= 0.0, axis=1) & (c0 >= 0)

    def free_fraction(self, n: int = 200) -> float:
        """Fraction of the domain (n x n cell centres) where the tip is allowed."""
        xs = (np.arange(n) + 0.5) / n * self.domain.u_max
        ys = (np.arange(n) + 0.5) / n * self.domain.v_max
        g = np.stack(np.meshgrid(xs, ys), axis=-1)
        return float(np.mean(self.clearance(g) >= 0))


def restricted_fraction(obstacles: Sequence[Region], extent: tuple[float, float], n: int = 400) -> float:
    """Fraction of the domain [0, u_max] x [0, v_max] inside the regions (no footprint), n x n cells."""
    xs = (np.arange(n) + 0.5) / n * extent[0]
    ys = (np.arange(n) + 0.5) / n * extent[1]
    g = np.stack(np.meshgrid(xs, ys), axis=-1)
    inside = np.zeros(g.shape[:2], dtype=bool)
    for o in obstacles:
        inside |= o.signed_distance(g) < 0
    return float(inside.mean())


def random_discs(extent: tuple[float, float], fraction: float, rng: np.random.Generator | int | None,
                 radius_range: tuple[float, float] = (0.008, 0.015), max_discs: int = 50) -> list[Disc]:
    """Random discs, centres inside the domain, added until ``fraction`` of it is covered.

    Args:
        extent: (u_max, v_max) of the domain (m).
        fraction: target covered fraction in (0, 1).
        rng: Generator or seed.
        radius_range: (min, max) disc radius (m).
    """
    if not 0 < fraction < 1:
        raise ConfigError(f"fraction must be in (0, 1), got {fraction!r}")
    rng = np.random.default_rng(rng)
    n = 150
    g = np.stack(np.meshgrid((np.arange(n) + 0.5) / n * extent[0], (np.arange(n) + 0.5) / n * extent[1]), axis=-1)
    covered = np.zeros((n, n), dtype=bool)
    discs: list[Disc] = []
    for _ in range(20 * max_discs):
        if len(discs) >= max_discs:
            break
        r = float(rng.uniform(*radius_range))
        d = Disc((float(rng.uniform(r, extent[0] - r)), float(rng.uniform(r, extent[1] - r))), r)
        new = covered | (d.signed_distance(g) < 0)
        if new.mean() > fraction * 1.1:
            continue
        discs.append(d)
        covered = new
        if covered.mean() >= fraction * 0.95:
            break
    return discs

"""Stiffness phantoms: measured maps, the paper's GP draws, and random inclusions.

A phantom is a map `values[iy, ix]` in relative stiffness units on a grid of the
surface chart (metres). `stiffness_at(uv)` gives N/m (values x `stiffness_scale`),
the interface simulated robots use for contact forces.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import PhantomError
from .grid import Grid

#: N/m per relative stiffness unit: host tissue (~0.2-1) gives 60-300 N/m, inclusions
#: (~4-5) 1.2-1.5 kN/m, i.e. a few newtons at a 3 mm indentation.
STIFFNESS_SCALE = 300.0

BUNDLED = ("2tumors",)


@dataclass
class Phantom:
    """A stiffness map on a grid. `lengthscale_hint` (m) is the GP length-scale that
    suits it (the paper's choice where it made one)."""

    values: np.ndarray
    grid: Grid
    name: str = "custom"
    lengthscale_hint: float = 0.007
    stiffness_scale: float = STIFFNESS_SCALE

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=float)
        if v.shape != self.grid.shape:
            raise PhantomError(f"values shape {v.shape} does not match the grid {self.grid.shape}")
        if not np.all(np.isfinite(v)):
            bad = np.argwhere(~np.isfinite(v))[0]
            raise PhantomError(f"stiffness is NaN or infinite at cell (iy, ix) = {tuple(bad)}; "
                               "fill or remove that cell")
        if np.any(v < 0):
            bad = np.argwhere(v < 0)[0]
            raise PhantomError(f"stiffness is negative ({v[tuple(bad)]:g}) at cell (iy, ix) = "
                               f"{tuple(bad)}; stiffness must be >= 0")
        self.values = v

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_array(cls, values: np.ndarray, extent: tuple[float, float], **kw) -> Phantom:
        """A map values[iy, ix] spanning [0, u_max] x [0, v_max] metres (nodes at the ends)."""
        v = np.asarray(values, dtype=float)
        if v.ndim != 2 or min(v.shape) < 2:
            raise PhantomError(f"values must be a 2-D map of at least 2 x 2, got shape {v.shape}")
        if len(extent) != 2 or min(extent) <= 0:
            raise PhantomError(f"extent must be (u_max, v_max) > 0 in metres, got {extent!r}")
        return cls(v, Grid.over(tuple(extent), (v.shape[1], v.shape[0])), **kw)

    @classmethod
    def from_csv(cls, path: str | Path, **kw) -> Phantom:
        """Columns x_mm, y_mm, stiffness on a full rectangular grid (any row order)."""
        path = Path(path)
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        except (OSError, UnicodeDecodeError) as e:
            raise PhantomError(f"cannot read phantom file {path}: {e}") from None
        need = {"x_mm", "y_mm", "stiffness"}
        if not rows or not need <= set(rows[0]):
            raise PhantomError(f"{path}: needs a header with columns {sorted(need)}")
        try:
            data = np.array([[float(r["x_mm"]), float(r["y_mm"]),
                              float(r["stiffness"]) if r["stiffness"] not in ("", None) else np.nan]
                             for r in rows])
        except (TypeError, ValueError) as e:
            raise PhantomError(f"{path}: a value is not a number ({e})") from None
        xs, ys = np.unique(data[:, 0]), np.unique(data[:, 1])
        if len(xs) * len(ys) != len(data):
            raise PhantomError(f"{path}: {len(data)} rows do not form a full grid of "
                               f"{len(xs)} x {len(ys)} distinct x, y values (missing or extra cells)")
        for name, a in (("x_mm", xs), ("y_mm", ys)):
            step = np.diff(a)
            if len(a) < 2 or np.ptp(step) > 1e-3 * step.mean() or a[0] != 0:
                raise PhantomError(f"{path}: {name} must be evenly spaced from 0 (a regular grid)")
        values = np.full((len(ys), len(xs)), np.nan)
        values[np.searchsorted(ys, data[:, 1]), np.searchsorted(xs, data[:, 0])] = data[:, 2]
        if np.isnan(values).any():
            iy, ix = np.argwhere(np.isnan(values))[0]
            raise PhantomError(f"{path}: missing or NaN stiffness at x_mm={xs[ix]:g}, y_mm={ys[iy]:g}")
        kw.setdefault("name", path.stem)
        return cls.from_array(values, (xs[-1] / 1000.0, ys[-1] / 1000.0), **kw)

    @classmethod
    def load(cls, name: str) -> Phantom:
        """A bundled phantom: "2tumors" (measured, 51 x 51 cells over ~78 x 84 mm)."""
        if name not in BUNDLED:
            raise PhantomError(f"unknown bundled phantom {name!r}; choose one of {list(BUNDLED)} "
                               "or use Phantom.from_csv(path)")
        ref = resources.files("palpation") / "data" / f"phantom_{name}" / "stiffness_map.csv"
        with resources.as_file(ref) as p:
            return cls.from_csv(p, name=name, lengthscale_hint=0.007)

    @classmethod
    def random(cls, seed: int | np.random.Generator = 0, shape: int = 50,
               extent: float = 0.15, lengthscale: float = 0.03, peak: float = 5.0) -> Phantom:
        """The paper's randomized ground truth: an SE-kernel GP draw (length-scale 30 mm)
        on a 50 x 50 grid over [0, 150 mm]^2, clipped at 0, scaled so its max is 5."""
        rng = np.random.default_rng(seed)
        g = Grid.over((extent, extent), (shape, shape))
        d, U = np.linalg.eigh(np.exp(-0.5 * np.subtract.outer(g.x, g.x) ** 2 / lengthscale ** 2))
        S = U * np.sqrt(np.clip(d, 0.0, None))             # S S^T = K on one axis
        for _ in range(100):
            f = S @ rng.standard_normal((shape, shape)) @ S.T  # Cov(vec f) = K_y (x) K_x
            f = np.clip(f, 0.0, None)
            if f.max() > 0:
                return cls((f / f.max()) * peak, g, name="random", lengthscale_hint=0.015)
        raise PhantomError("GP draw was non-positive 100 times; use another seed")  # pragma: no cover

    @classmethod
    def random_inclusions(cls, seed: int | np.random.Generator = 0, n_inclusions: int | None = None,
                          arteries: int | None = None, extent: tuple[float, float] = (0.08, 0.085),
                          shape: tuple[int, int] = (51, 51)) -> Phantom:
        """Host tissue (~0.5-1, smooth) with 1-4 elliptic or irregular inclusions of 2-10x
        contrast and 0-1 arteries (curved bands), soft-edged."""
        rng = np.random.default_rng(seed)
        g = Grid.over(extent, shape)
        X, Y = np.meshgrid(g.x, g.y)
        host = 0.5 + 0.5 * rng.random()
        base = host * (1 + 0.1 * np.sin(2 * np.pi * (X / extent[0] * rng.uniform(0.5, 1.5) + rng.random()))
                       * np.cos(2 * np.pi * (Y / extent[1] * rng.uniform(0.5, 1.5) + rng.random())))
        k = np.ones_like(X)
        n = int(rng.integers(1, 5)) if n_inclusions is None else n_inclusions
        size = min(extent)
        for _ in range(n):
            c = rng.uniform(0.15, 0.85, 2) * extent
            a, b = rng.uniform(0.05, 0.14, 2) * size
            ang = rng.uniform(0, np.pi)
            dx, dy = X - c[0], Y - c[1]
            u = (dx * np.cos(ang) + dy * np.sin(ang)) / a
            v = (-dx * np.sin(ang) + dy * np.cos(ang)) / b
            phi = np.arctan2(v, u)
            wobble = 1 + 0.25 * rng.random() * np.sin(rng.integers(2, 5) * phi + rng.uniform(0, 2 * np.pi))
            r = np.hypot(u, v) / wobble
            inside = 1.0 / (1.0 + np.exp((r - 1.0) / 0.08))          # soft edge
            k = np.maximum(k, 1 + (rng.uniform(2, 10) - 1) * inside)
        m = int(rng.integers(0, 2)) if arteries is None else arteries
        for _ in range(m):
            p0, p1, p2 = (rng.uniform(0.0, 1.0, 2) * extent for _ in range(3))
            t = np.linspace(0, 1, 200)[:, None]
            curve = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2
            d = np.min(np.hypot(X[..., None] - curve[:, 0], Y[..., None] - curve[:, 1]), axis=-1)
            width = rng.uniform(0.001, 0.002)
            k = np.maximum(k, 1 + (rng.uniform(2, 6) - 1) / (1 + np.exp((d - width) / 3e-4)))
        return cls(base * k, g, name="inclusions", lengthscale_hint=0.006)

    @classmethod
    def suite(cls, split: str = "dev", families=None, n: int | None = None) -> list[tuple[str, int, Phantom]]:
        """The seeded phantom suite (`palpation.suite`, docs/phantoms.md): (family, seed,
        phantom) for `families` (default all) over the first `n` seeds (default all) of
        `split`: "dev" (seeds 1000-1019, choose defaults here) or "val" (2000-2039,
        report here)."""
        from .suite import suite          # suite.py builds on this module

        return suite(split, families, n)

    # -- queries ----------------------------------------------------------------------
    @property
    def extent(self) -> tuple[float, float]:
        """(u_max, v_max) in metres."""
        return self.grid.extent

    def value_at(self, uv: np.ndarray) -> np.ndarray:
        """Bilinear stiffness (relative units) at chart points uv (N, 2) m, clamped to the map."""
        uv = np.atleast_2d(uv)
        x, y = self.grid.x, self.grid.y
        fx = np.clip(np.interp(uv[:, 0], x, np.arange(len(x))), 0, len(x) - 1 - 1e-9)
        fy = np.clip(np.interp(uv[:, 1], y, np.arange(len(y))), 0, len(y) - 1 - 1e-9)
        ix, iy = fx.astype(int), fy.astype(int)
        tx, ty = fx - ix, fy - iy
        v = self.values
        return ((1 - ty) * ((1 - tx) * v[iy, ix] + tx * v[iy, ix + 1])
                + ty * ((1 - tx) * v[iy + 1, ix] + tx * v[iy + 1, ix + 1]))

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        """Contact stiffness (N/m) at chart points uv (N, 2) m: the tissue-model interface."""
        return self.value_at(uv) * self.stiffness_scale

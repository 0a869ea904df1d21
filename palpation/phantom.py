"""Stiffness phantoms: measured maps, the paper's GP draws, and random inclusions.

A phantom is a map `values[iy, ix]` in relative stiffness units on a grid of the
surface chart (metres). `stiffness_at(uv)` gives N/m (values x `stiffness_scale`),
the interface simulated robots use for contact forces.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import PhantomError
from .grid import Grid

#: N/m per relative stiffness unit: host tissue (~0.2-1) gives 60-300 N/m, inclusions
#: (~4-5) 1.2-1.5 kN/m, i.e. a few newtons at a 3 mm indentation.
STIFFNESS_SCALE = 300.0

#: Plausible chart side (m) of a palpated phantom or organ patch: a map smaller than 5 mm
#: is narrower than two palpation tips (a CSV in metres read as mm, 78 mm -> 0.078 mm);
#: one larger than 1 m is no organ (a CSV in micrometres, or an extent in mm given as m).
SIDE_RANGE = (0.005, 1.0)
#: Plausible largest stiffness of a map in relative units: below 0.01 nothing is stiffer
#: than 3 N/m (a map in kN/mm or MPa); above 100 the stiffest cell would push back with
#: 90 N at the default 3 mm indentation (a map in N/m, 300 x too large, or scaled by 1e6).
MAX_STIFFNESS_RANGE = (0.01, 100.0)

BUNDLED = ("2tumors",)
_CSV_OVERRIDE = "load it with Phantom.from_csv(path, check_units=False)"


def _check_stiffness_units(values: np.ndarray, where: str, override: str) -> None:
    """PhantomError unless the largest value lies in MAX_STIFFNESS_RANGE (relative units);
    the message starts with `where` and ends with `override` (how to skip the check)."""
    lo, hi = MAX_STIFFNESS_RANGE
    top = float(values.max())
    if lo <= top <= hi:
        return
    fix = (f"a map in N/m: divide it by {STIFFNESS_SCALE:g}" if top > hi else
           "a map in kN/mm or MPa: rescale it so the host tissue is near 1")
    raise PhantomError(f"{where}the largest stiffness is {top:g}, outside the plausible {lo:g} to {hi:g} for "
                       f"relative units (host tissue ~0.2-1, inclusions ~2-10; x {STIFFNESS_SCALE:g} = N/m); "
                       f"for {fix}, or {override} for unusual tissue")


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
            iy, ix = (int(i) for i in np.argwhere(~np.isfinite(v))[0])
            what = "NaN" if np.isnan(v[iy, ix]) else "infinite"
            raise PhantomError(f"stiffness is {what} at {self._where(iy, ix)}; every cell needs a finite "
                               "stiffness: fill or remove that cell")
        if np.any(v < 0):
            iy, ix = (int(i) for i in np.argwhere(v < 0)[0])
            raise PhantomError(f"stiffness is negative ({v[iy, ix]:g}) at {self._where(iy, ix)}; "
                               "stiffness must be >= 0")
        self.values = v

    def _where(self, iy: int, ix: int) -> str:
        """A cell named by its indices and its chart position in mm."""
        return (f"cell (iy={iy}, ix={ix}), x={1000 * self.grid.x[ix]:g} mm, "
                f"y={1000 * self.grid.y[iy]:g} mm")

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_array(cls, values: np.ndarray, extent: tuple[float, float], *, check_units: bool = True,
                   **kw) -> Phantom:
        """A map values[iy, ix] (relative stiffness units) spanning [0, u_max] x [0, v_max]
        metres (nodes at the ends). `check_units` refuses a side outside SIDE_RANGE or a
        largest value outside MAX_STIFFNESS_RANGE (a unit mix-up); False for unusual tissue."""
        v = np.asarray(values, dtype=float)
        if v.ndim != 2 or min(v.shape) < 2:
            raise PhantomError(f"values must be a 2-D map of at least 2 x 2, got shape {v.shape}")
        try:
            ext = tuple(float(e) for e in extent)
        except (TypeError, ValueError):
            ext = ()
        if len(ext) != 2 or not all(math.isfinite(e) and e > 0 for e in ext):
            raise PhantomError(f"extent must be (u_max, v_max) > 0 in metres, got {extent!r}")
        ph = cls(v, Grid.over(ext, (v.shape[1], v.shape[0])), **kw)
        if check_units:
            lo, hi = SIDE_RANGE
            if not all(lo <= e <= hi for e in ext):
                raise PhantomError(f"extent {ext[0]:g} x {ext[1]:g} m is not a phantom's size (each side "
                                   f"{1000 * lo:g} mm to {hi:g} m): give it in metres (78 mm is 0.078), "
                                   "or pass check_units=False for an unusual map")
            _check_stiffness_units(ph.values, "", "pass check_units=False")
        return ph

    @classmethod
    def from_csv(cls, path: str | Path, *, check_units: bool = True, **kw) -> Phantom:
        """Columns x_mm, y_mm (mm) and stiffness (relative units: x `stiffness_scale` = N/m)
        on a full rectangular grid (any row order); a UTF-8 byte-order mark is accepted.
        `check_units` refuses a map whose sides lie outside SIDE_RANGE (coordinates in m or
        um, not mm) or whose largest stiffness lies outside MAX_STIFFNESS_RANGE (N/m, or
        scaled); False for unusual tissue. Errors name the file, the line and the cell in mm."""
        path = Path(path)
        need = ("x_mm", "y_mm", "stiffness")
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:
                reader = csv.DictReader(f)
                if reader.fieldnames is not None:
                    reader.fieldnames = [h.strip() for h in reader.fieldnames]
                if not set(need) <= set(reader.fieldnames or ()):
                    raise PhantomError(f"{path}: needs a header line with the columns {list(need)}, got "
                                       f"{reader.fieldnames}")
                cells, lines = [], []
                for r in reader:
                    cells.append([r[k] for k in need])
                    lines.append(reader.line_num)
        except (OSError, UnicodeDecodeError, csv.Error) as e:
            raise PhantomError(f"cannot read phantom file {path}: {e}") from None
        if not cells:
            raise PhantomError(f"{path}: has a header but no rows; add one row per grid cell")
        data = np.empty((len(cells), 3))
        for i, row in enumerate(cells):
            for j, c in enumerate(row):
                try:
                    data[i, j] = np.nan if c is None or not c.strip() else float(c)
                except ValueError:
                    raise PhantomError(f"{path}:{lines[i]}: {need[j]} {c!r} is not a number") from None
        bad = ~np.isfinite(data[:, :2])
        if bad.any():
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise PhantomError(f"{path}:{lines[i]}: {need[j]} is {cells[i][j]!r}; give every cell finite "
                               "x_mm, y_mm (millimetres)")
        k = data[:, 2]
        bad = ~np.isfinite(k) | (k < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = ("missing or NaN" if np.isnan(k[i]) else "infinite" if np.isinf(k[i])
                    else f"negative ({k[i]:g})")
            raise PhantomError(f"{path}:{lines[i]}: stiffness at x_mm={data[i, 0]:g}, y_mm={data[i, 1]:g} is "
                               f"{what}; every cell needs a finite stiffness >= 0")
        xs, ys = np.unique(data[:, 0]), np.unique(data[:, 1])
        if len(xs) * len(ys) != len(data):
            raise PhantomError(f"{path}: {len(data)} rows do not form a full grid of "
                               f"{len(xs)} x {len(ys)} distinct x, y values (missing or extra cells)")
        for name, a in (("x_mm", xs), ("y_mm", ys)):
            step = np.diff(a)
            if len(a) < 2 or np.ptp(step) > 1e-3 * step.mean() or a[0] != 0:
                raise PhantomError(f"{path}: {name} must be evenly spaced from 0 (a regular grid)")
        values = np.full((len(ys), len(xs)), np.nan)
        values[np.searchsorted(ys, data[:, 1]), np.searchsorted(xs, data[:, 0])] = k
        if np.isnan(values).any():
            iy, ix = np.argwhere(np.isnan(values))[0]
            raise PhantomError(f"{path}: no row for x_mm={xs[ix]:g}, y_mm={ys[iy]:g} (another cell is listed "
                               "twice); give each grid cell one row")
        if check_units:
            lo, hi = (1000 * b for b in SIDE_RANGE)
            if not (lo <= xs[-1] <= hi and lo <= ys[-1] <= hi):
                raise PhantomError(f"{path}: the map spans {xs[-1]:g} x {ys[-1]:g} mm, not a phantom's size "
                                   f"({lo:g} to {hi:g} mm a side): x_mm and y_mm are millimetres (metres x "
                                   f"1000, micrometres / 1000), or {_CSV_OVERRIDE} for an unusual map")
            i = int(np.argmax(k))
            _check_stiffness_units(values, f"{path}:{lines[i]}: ", _CSV_OVERRIDE)
        kw.setdefault("name", path.stem)
        return cls.from_array(values, (xs[-1] / 1000.0, ys[-1] / 1000.0), check_units=False, **kw)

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

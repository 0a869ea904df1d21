"""A seeded phantom suite that looks like what robot labs palpate, with a fixed split.

Every search default is to be *chosen* on the development seeds and *reported* on the
validation seeds, never the other way round:

- ``DEV_SEEDS`` = 1000, 1001, ..., 1019 (20 seeds per family),
- ``VAL_SEEDS`` = 2000, 2001, ..., 2039 (40 seeds per family),

disjoint and fixed; changing them invalidates every figure reported on them.

    import palpation as pp
    for family, seed, ph in pp.Phantom.suite("dev"):          # or suite("dev") here
        res = pp.run_search(ph, "aas", budget=30, seed=seed, **recommended_options(family, ph))

Families (``FAMILIES[name]``: ``generate(seed) -> Phantom``, a one-line
``description``, the recommended ``regions`` and ``search_lengthscale``, None but on
``artery``). All synthetic families share an
80 x 80 mm chart on an 81 x 81 grid (1 mm cells, fine enough to carry a 2 mm artery),
values in units where the region threshold tau = 1 is the tumour threshold, and
``stiffness_scale`` = 300 N/m per unit (host 55-150 N/m, the stiffest point 360-1500 N/m,
like the bundled measured map).

- ``gp8``, ``gp15``, ``gp30``: the paper's randomized ground truth (an SE-kernel GP draw,
  clipped at 0 and scaled so its max is 5) at length-scales 8, 15 and 30 mm over the
  80 mm chart (the published curves use 30 mm over 150 mm). Smooth, many-blob maps.
- ``tumours``: 1-5 compact, non-overlapping, mildly elliptic inclusions in textured host
  tissue (0.18-0.5): equivalent-circle diameter 4-20 mm, peak 1.2-5 (log-uniform, so
  marginal tumours at 1.2-1.5 x tau are common), raised-cosine edges. Silicone phantoms
  with embedded tumours 2-10x stiffer than the host (REFERENCE 8).
- ``artery``: one thin curved artery (a cubic Bezier from one side of the chart to the
  opposite one, curvature radius >= 8 mm), 2-4 mm wide above tau, stiffness 1.5-3,
  no tumour. A vessel the search should not mistake for a tumour and
  should still map.
- ``artery_tumours``: an artery as above plus 1-3 tumours clear of it.
- ``edge``: 1-3 inclusions (diameter 8-20 mm, peak 1.5-5) straddling the chart's
  boundary (the centre within -0.4 to +0.5 radii of a side), cut by it: tissue the
  robot can reach only partly.
- ``marginal_artery``: the issue's case: one marginal tumour (peak 1.3-1.5,
  diameter 16-20 mm) beside a thin curved artery; length-scale 8 mm, regions 10 x 10.
- ``bundled``: the measured map ``Phantom.load("2tumors")`` (78 x 84 mm, 51 x 51), one
  phantom whatever the seed; the suite lists it once per split (it is in both splits:
  it is not held out, report it on its own).

``lengthscale_hint`` is the family's true feature size: the draw's length-scale (GP
families); for inclusions the SE length-scale whose Gaussian has the inclusion's
diameter as its full width at half maximum (D / 2.355), the median over the tumours;
for an artery alone its width / 2.355; 8 mm for ``marginal_artery`` (the issue's
setting); 7 mm for the bundled map (the paper's).

Ground truth. A draw whose ground truth under the recommended options (the paper's
rule: the GP conditioned on the whole grid says P(f_g > 1) > 0.8, with the family's
length-scale, noise sd 0.01, signal sd 1) has no true region, or only true regions, is
redrawn from the same generator stream (recall is 1 by definition when there is
nothing to find). ``suite_layout(family, seed).attempts`` says how many draws it took.
A 2-4 mm artery seldom lifts an 8 mm box's mean above tau: with 10 x 10 regions about
half the artery-only draws have no true region at all, so the artery family's
recommended regions are 20 x 20 (4 mm boxes). Small marginal tumours (under ~10 mm,
peak under ~2) usually make no true region at 10 x 10 either: the region metric cannot
reward finding them (about 1 tumour in 5 of the ``tumours`` family).

Randomness: each (family, seed) has its own numpy Generator,
``default_rng([seed, crc32(family)])``, so families do not share draws.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple, Optional

import numpy as np
from scipy.spatial import cKDTree

from .errors import ConfigError, PhantomError
from .grid import Grid
from .metrics import true_regions
from .phantom import STIFFNESS_SCALE, Phantom
from .regions import Regions

__all__ = ["DEV_SEEDS", "VAL_SEEDS", "SPLITS", "FAMILIES", "Family", "Inclusion", "Artery", "Layout",
           "suite", "suite_phantom", "suite_layout", "recommended_options"]

#: Development seeds: choose defaults on these.
DEV_SEEDS: tuple[int, ...] = tuple(range(1000, 1020))
#: Validation seeds: report on these (never tune on them).
VAL_SEEDS: tuple[int, ...] = tuple(range(2000, 2040))
SPLITS = {"dev": DEV_SEEDS, "val": VAL_SEEDS}

EXTENT = (0.08, 0.08)          # m, the chart of every synthetic family
SHAPE = (81, 81)               # (nx, ny): 1 mm cells
TAU, THETA = 1.0, 0.8   # the ground-truth rule of the suite (its GP: metrics.true_regions' truth kernel)
FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))                  # 2.355: FWHM of a unit-sd Gaussian
MAX_ATTEMPTS = 200


@dataclass(eq=False)
class Inclusion:
    """A compact inclusion: centre (2,) m; semi-axes a >= b (m) of its half-height
    ellipse (equivalent diameter 2 sqrt(a b)); orientation angle (rad); peak value;
    edge: full width (m) of the raised-cosine rim, centred on the half-height ellipse."""

    centre: np.ndarray
    a: float
    b: float
    angle: float
    peak: float
    edge: float

    @property
    def diameter(self) -> float:
        """Equivalent-circle diameter (m) of the half-height ellipse."""
        return 2.0 * float(np.sqrt(self.a * self.b))

    @property
    def reach(self) -> float:
        """Radius (m) of a circle about the centre outside which the inclusion is host."""
        return self.a * (1.0 + self.edge / (2.0 * np.sqrt(self.a * self.b)))


@dataclass(eq=False)
class Artery:
    """A curved band: cubic Bezier control points (4, 2) m; width (m) of the band above
    tau (the flanks are placed so that the map crosses tau at |d| = width / 2 over the
    host level `host`); peak value; edge: full width (m) of each raised-cosine flank."""

    control: np.ndarray
    width: float
    peak: float
    edge: float
    host: float = 0.3

    @property
    def flank(self) -> float:
        """Distance (m) from the centreline to the middle of each flank over the mean
        host level (the rendering places it over the local host)."""
        phi = (TAU - self.host) / (self.peak - self.host)        # profile level that is tau
        return self.width / 2.0 - self.edge * float(np.arcsin(1.0 - 2.0 * phi)) / np.pi

    def curve(self, n: int = 2000) -> np.ndarray:
        """(n, 2) points of the centreline, t uniform in [0, 1]."""
        t = np.linspace(0.0, 1.0, n)[:, None]
        p0, p1, p2, p3 = self.control
        return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3

    def normals(self, n: int = 2000) -> np.ndarray:
        """(n, 2) unit normals of the centreline at the points of `curve(n)`."""
        t = np.linspace(0.0, 1.0, n)[:, None]
        p0, p1, p2, p3 = self.control
        d = 3 * (1 - t) ** 2 * (p1 - p0) + 6 * (1 - t) * t * (p2 - p1) + 3 * t ** 2 * (p3 - p2)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.column_stack([-d[:, 1], d[:, 0]])


@dataclass(eq=False)
class Layout:
    """What a draw put on the chart (for tests, figures and docs): the host level
    (the texture's mean), the inclusions and arteries, and how many draws it took."""

    family: str
    seed: int
    host: float = 0.0
    inclusions: list = field(default_factory=list)
    arteries: list = field(default_factory=list)
    attempts: int = 1


class Family(NamedTuple):
    """A phantom family: `generate(seed) -> Phantom`, a one-line description, the
    recommended region tiling (nx, ny) and belief length-scale (m; None = the phantom's
    hint, which is always the ground truth's)."""

    generate: Callable[[int], Phantom]
    description: str
    regions: tuple = (10, 10)
    search_lengthscale: Optional[float] = None


#: m, the belief length-scale recommended for the artery family (its truth keeps the hint,
#: width / 2.355 = 1.0-1.5 mm). At the hint a measurement says almost nothing 2 mm away, so
#: a 4 mm region is certain only where sampled nearly everywhere (benchmarks/oracle_recall.py:
#: even the whole map on a 3 mm grid finds 0.17 of the truth). Chosen on development seeds
#: 1000-1005 (UR5 time model, continuous AAS, dense preset, 120 s) as the widest that keeps
#: the mean precision >= 0.5: recall at 120 s 0.23 at the hint (precision 1.00), 0.50 at
#: 3 mm (0.79), 0.64 at 4 mm (0.60), 0.74 at 6 mm (0.32).
ARTERY_SEARCH_LENGTHSCALE = 0.004


# -- drawing pieces -------------------------------------------------------------------

def _grid() -> Grid:
    return Grid.over(EXTENT, SHAPE)


def _host(rng: np.random.Generator, X: np.ndarray, Y: np.ndarray) -> tuple[float, np.ndarray]:
    """Host level in [0.2, 0.45] with a mild smooth texture (+-10 %): three plane
    waves of 15-50 mm wavelength."""
    h = rng.uniform(0.2, 0.45)
    tex = np.zeros_like(X)
    for _ in range(3):
        k = 2 * np.pi / rng.uniform(0.015, 0.05)
        ang = rng.uniform(0, np.pi)
        tex += np.cos(k * (X * np.cos(ang) + Y * np.sin(ang)) + rng.uniform(0, 2 * np.pi))
    return h, h * (1.0 + 0.1 * tex / 3.0)


def _rc(z: np.ndarray) -> np.ndarray:
    """Raised-cosine step: 1 for z <= -1/2, 0 for z >= 1/2, 1/2 at 0, C1-smooth."""
    z = np.clip(z, -0.5, 0.5)
    return 0.5 * (1.0 - np.sin(np.pi * z))


def _inclusion_profile(inc: Inclusion, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Profile in [0, 1]: 1 in the core, raised-cosine rim about the half-height ellipse."""
    dx, dy = X - inc.centre[0], Y - inc.centre[1]
    c, s = np.cos(inc.angle), np.sin(inc.angle)
    rho = np.hypot((dx * c + dy * s) / inc.a, (-dx * s + dy * c) / inc.b)
    r_eq = np.sqrt(inc.a * inc.b)
    return _rc((rho - 1.0) * r_eq / inc.edge)


def _artery_profile(art: Artery, points: np.ndarray, host: np.ndarray) -> np.ndarray:
    """Profile in [0, 1] at points (N, 2) over the host map there (N,): raised-cosine
    flanks placed so that host + (peak - host) * profile crosses tau at |d| = width / 2."""
    reach = art.flank + art.edge  # generous: the flank moves a little with the local host
    d, _ = cKDTree(art.curve()).query(points, distance_upper_bound=reach)
    phi = (TAU - host) / (art.peak - host)
    flank = art.width / 2.0 - art.edge * np.arcsin(1.0 - 2.0 * phi) / np.pi
    return _rc((np.minimum(d, 2.0 * reach) - flank) / art.edge)


def _draw_inclusion(rng: np.random.Generator, diameter: tuple[float, float], peak: tuple[float, float],
                    aspect: tuple[float, float] = (0.7, 1.0)) -> Inclusion:
    """Equivalent diameter uniform in `diameter` (m), peak log-uniform in `peak`,
    axis ratio b / a uniform in `aspect`, rim 25-40 % of the diameter (at least 1.5 mm)."""
    d = rng.uniform(*diameter)
    q = rng.uniform(*aspect)
    r = d / 2.0
    return Inclusion(centre=np.zeros(2), a=r / np.sqrt(q), b=r * np.sqrt(q), angle=rng.uniform(0, np.pi),
                     peak=float(np.exp(rng.uniform(np.log(peak[0]), np.log(peak[1])))),
                     edge=max(rng.uniform(0.25, 0.4) * d, 0.0015))


def _place_inside(rng: np.random.Generator, inc: Inclusion, others: list, curve: Optional[np.ndarray],
                  margin: float = 0.001, gap: float = 0.002) -> bool:
    """Put `inc` wholly inside the chart, clear of `others` and of the artery `curve`
    (points (n, 2) with its half-reach added by the caller in `gap`). False if no
    place was found."""
    lo = inc.reach + margin
    hi = np.asarray(EXTENT) - lo
    if np.any(hi <= lo):
        return False
    tree = None if curve is None else cKDTree(curve)
    for _ in range(200):
        c = rng.uniform(lo, hi)
        if any(np.hypot(*(c - o.centre)) < inc.reach + o.reach + gap for o in others):
            continue
        if tree is not None and tree.query(c)[0] < inc.reach + gap:
            continue
        inc.centre = c
        return True
    return False


def _draw_artery(rng: np.random.Generator, host: float) -> Artery:
    """A cubic Bezier from one side of the chart to the opposite one, control points
    inside; curvature radius >= 8 mm and no near-self-contact, else redrawn. Width
    above tau 2.25-3.6 mm (2-4 mm measured on the 1 mm grid), 1.5 mm flanks, peak 1.5-3."""
    E = np.asarray(EXTENT)
    for _ in range(1000):
        s0, s1 = rng.uniform(0.1, 0.9, 2)
        if rng.random() < 0.5:          # left -> right
            p0, p3 = np.array([0.0, s0]) * E + [0, 0], np.array([1.0, s1]) * E
        else:                            # bottom -> top
            p0, p3 = np.array([s0, 0.0]) * E, np.array([s1, 1.0]) * E
        if rng.random() < 0.5:
            p0, p3 = p3, p0
        p1, p2 = rng.uniform(0.15, 0.85, (2, 2)) * E
        art = Artery(np.array([p0, p1, p2, p3]), width=rng.uniform(0.00225, 0.0036),
                     peak=rng.uniform(1.5, 3.0), edge=0.0015, host=host)
        pts = art.curve(400)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        heading = np.unwrap(np.arctan2(*np.diff(pts, axis=0).T[::-1]))
        kappa = np.abs(np.diff(heading)) / np.maximum(0.5 * (seg[1:] + seg[:-1]), 1e-12)
        if kappa.max() > 1.0 / 0.008:
            continue
        far = np.abs(s[:, None] - s[None, :]) > 0.02
        dist = np.linalg.norm(pts[:, None] - pts[None, :], axis=-1)
        if np.any(dist[far] < 0.012):
            continue
        return art
    raise PhantomError("could not draw an artery; use another seed")  # pragma: no cover


def _render(layout: Layout, host_map: np.ndarray, grid: Grid) -> np.ndarray:
    """host_map raised to each feature's peak where its profile says so (features do
    not overlap, so the maximum of the raised maps is each feature in its place)."""
    X, Y = np.meshgrid(grid.x, grid.y)
    v = host_map.copy()
    for inc in layout.inclusions:
        s = _inclusion_profile(inc, X, Y)
        v = np.maximum(v, host_map + (inc.peak - host_map) * s)
    for art in layout.arteries:
        s = _artery_profile(art, grid.points, host_map.ravel()).reshape(grid.shape)
        v = np.maximum(v, host_map + (art.peak - host_map) * s)
    return v


def _hint(layout: Layout) -> float:
    if layout.inclusions:
        return float(np.median([i.diameter for i in layout.inclusions])) / FWHM
    return float(np.median([a.width for a in layout.arteries])) / FWHM


# -- families ---------------------------------------------------------------------------

def _rng(family: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(family.encode())])


def _nondegenerate(values: np.ndarray, grid: Grid, lengthscale: float, regions: tuple) -> bool:
    truth = true_regions(values, grid, Regions.tile(grid.extent, regions), TAU, THETA, "gp",
                         lengthscale=lengthscale)
    return bool(truth.any() and not truth.all())


def _inclusion_family(family: str, draw: Callable[[np.random.Generator, Layout], bool]) -> Callable:
    """A generator from `draw(rng, layout) -> placed ok`, with host texture, rendering,
    the hint and the redraw-until-non-degenerate loop."""

    def generate(seed: int) -> Phantom:
        return _generate_inclusions(family, draw, seed)[0]

    generate.__name__ = family
    return generate


def _generate_inclusions(family: str, draw: Callable, seed: int) -> tuple[Phantom, Layout]:
    rng = _rng(family, seed)
    grid = _grid()
    X, Y = np.meshgrid(grid.x, grid.y)
    regions = FAMILIES[family].regions
    for attempt in range(1, MAX_ATTEMPTS + 1):
        layout = Layout(family, int(seed))
        layout.host, host_map = _host(rng, X, Y)
        if not draw(rng, layout):
            continue
        values = _render(layout, host_map, grid)
        hint = 0.008 if family == "marginal_artery" else _hint(layout)
        if _nondegenerate(values, grid, hint, regions):
            layout.attempts = attempt
            return Phantom(values, grid, name=f"{family}-{seed}", lengthscale_hint=hint,
                           stiffness_scale=STIFFNESS_SCALE), layout
    raise PhantomError(f"{family} seed {seed}: no draw with a non-degenerate ground truth in "
                       f"{MAX_ATTEMPTS} attempts; use another seed")  # pragma: no cover


def _tumours(rng: np.random.Generator, layout: Layout, n: tuple[int, int] = (1, 5),
             curve: Optional[np.ndarray] = None, clearance: float = 0.0) -> bool:
    """n tumours (uniform in n), diameter 4.5-19.5 mm (4-20 measured on the grid), peak
    1.2-5, inside the chart, clear of each other and of the artery curve."""
    for _ in range(int(rng.integers(n[0], n[1] + 1))):
        inc = _draw_inclusion(rng, (0.0045, 0.0195), (1.2, 5.0))
        if not _place_inside(rng, inc, layout.inclusions, curve, gap=0.002 + clearance):
            return False
        layout.inclusions.append(inc)
    return True


def _draw_tumours(rng: np.random.Generator, layout: Layout) -> bool:
    return _tumours(rng, layout)


def _draw_artery_only(rng: np.random.Generator, layout: Layout) -> bool:
    layout.arteries.append(_draw_artery(rng, layout.host))
    return True


def _draw_artery_tumours(rng: np.random.Generator, layout: Layout) -> bool:
    art = _draw_artery(rng, layout.host)
    layout.arteries.append(art)
    return _tumours(rng, layout, (1, 3), art.curve(), art.flank + art.edge / 2)


def _draw_marginal_artery(rng: np.random.Generator, layout: Layout) -> bool:
    art = _draw_artery(rng, layout.host)
    layout.arteries.append(art)
    inc = _draw_inclusion(rng, (0.016, 0.020), (1.3, 1.5), aspect=(0.8, 1.0))
    if not _place_inside(rng, inc, [], art.curve(), gap=0.002 + art.flank + art.edge / 2):
        return False
    layout.inclusions.append(inc)
    return True


def _draw_edge(rng: np.random.Generator, layout: Layout) -> bool:
    """1-3 near-circular inclusions, diameter 8-20 mm, peak 1.5-5, each centre at a
    signed distance of -0.4 to +0.5 radii inside a random side (so the boundary cuts
    its half-height disc), clear of each other."""
    E = np.asarray(EXTENT)
    for _ in range(int(rng.integers(1, 4))):
        inc = _draw_inclusion(rng, (0.008, 0.020), (1.5, 5.0), aspect=(0.8, 1.0))
        r = inc.diameter / 2
        for _ in range(200):
            side = int(rng.integers(4))
            along = rng.uniform(0.1, 0.9)
            depth = rng.uniform(-0.4, 0.5) * r
            c = {0: (depth, along * E[1]), 1: (E[0] - depth, along * E[1]),
                 2: (along * E[0], depth), 3: (along * E[0], E[1] - depth)}[side]
            c = np.asarray(c, dtype=float)
            if all(np.hypot(*(c - o.centre)) >= inc.reach + o.reach + 0.002 for o in layout.inclusions):
                inc.centre = c
                layout.inclusions.append(inc)
                break
        else:
            return False
    return True


def _gp(lengthscale: float) -> Callable[[int], Phantom]:
    """The paper's GP-draw protocol (Phantom.random) at `lengthscale` over the suite's chart."""
    family = f"gp{round(lengthscale * 1000)}"

    def generate(seed: int) -> Phantom:
        return _generate_gp(family, lengthscale, seed)[0]

    generate.__name__ = family
    return generate


def _generate_gp(family: str, lengthscale: float, seed: int) -> tuple[Phantom, Layout]:
    rng = _rng(family, seed)
    regions = FAMILIES[family].regions
    for attempt in range(1, MAX_ATTEMPTS + 1):
        ph = Phantom.random(rng, shape=SHAPE[0], extent=EXTENT[0], lengthscale=lengthscale)
        if _nondegenerate(ph.values, ph.grid, lengthscale, regions):
            return (Phantom(ph.values, ph.grid, name=f"{family}-{seed}", lengthscale_hint=lengthscale,
                            stiffness_scale=STIFFNESS_SCALE), Layout(family, int(seed), attempts=attempt))
    raise PhantomError(f"{family} seed {seed}: no draw with a non-degenerate ground truth")  # pragma: no cover


def _bundled(seed: int) -> Phantom:
    """The measured map, whatever the seed."""
    ph = Phantom.load("2tumors")
    ph.name = "bundled-2tumors"
    return ph


_INCLUSION_DRAWS = {"tumours": _draw_tumours, "artery": _draw_artery_only,
                    "artery_tumours": _draw_artery_tumours, "edge": _draw_edge,
                    "marginal_artery": _draw_marginal_artery}

FAMILIES: dict[str, Family] = {
    "gp8": Family(_gp(0.008), "the paper's GP draw (SE, clipped at 0, max 5) at length-scale 8 mm"),
    "gp15": Family(_gp(0.015), "the paper's GP draw (SE, clipped at 0, max 5) at length-scale 15 mm"),
    "gp30": Family(_gp(0.030), "the paper's GP draw (SE, clipped at 0, max 5) at length-scale 30 mm"),
    "tumours": Family(_inclusion_family("tumours", _draw_tumours),
                      "1-5 compact tumours, diameter 4-20 mm, peak 1.2-5 x tau, in host tissue 0.2-0.5"),
    "artery": Family(_inclusion_family("artery", _draw_artery_only),
                     "one thin curved artery (2-4 mm wide, 1.5-3 x tau) across the chart, no tumour",
                     regions=(20, 20), search_lengthscale=ARTERY_SEARCH_LENGTHSCALE),
    "artery_tumours": Family(_inclusion_family("artery_tumours", _draw_artery_tumours),
                             "a thin curved artery plus 1-3 tumours clear of it"),
    "edge": Family(_inclusion_family("edge", _draw_edge),
                   "1-3 inclusions (8-20 mm, 1.5-5 x tau) straddling the chart's boundary"),
    "marginal_artery": Family(_inclusion_family("marginal_artery", _draw_marginal_artery),
                              "the issue's case: one marginal tumour (peak 1.3-1.5) beside a thin "
                              "curved artery, length-scale 8 mm"),
    "bundled": Family(_bundled, "the measured 2-tumour map (78 x 84 mm), one phantom whatever the seed"),
}


# -- the API ----------------------------------------------------------------------------

def _family(name: str) -> Family:
    if name not in FAMILIES:
        raise ConfigError(f"unknown phantom family {name!r}; choose one of {list(FAMILIES)}")
    return FAMILIES[name]


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a whole number >= 0, got {seed!r}")
    return int(seed)


#: how study files and `palpate run --phantom` name a suite phantom: "suite:FAMILY[:SEED]"
NAME_PREFIX = "suite:"


def parse_name(name: str) -> tuple[str, Optional[int]]:
    """(family, seed or None) of a suite phantom's name "suite:FAMILY[:SEED]" (SEED a
    whole number); ConfigError naming the valid families or the bad seed."""
    if not name.startswith(NAME_PREFIX):
        raise ConfigError(f"a suite phantom's name starts with {NAME_PREFIX!r}, got {name!r}")
    family, _, seed = name[len(NAME_PREFIX):].partition(":")
    if family not in FAMILIES:
        raise ConfigError(f"unknown suite family {family!r} in {name!r}; valid families are "
                          f"{[NAME_PREFIX + f for f in FAMILIES]}")
    if not seed:
        return family, None
    if not seed.isdigit():
        raise ConfigError(f"the seed of {name!r} must be a whole number >= 0 (e.g. {NAME_PREFIX}{family}:2000)")
    return family, int(seed)


def suite_phantom(family: str, seed: int) -> Phantom:
    """The phantom of `family` at `seed` (deterministic)."""
    return _family(family).generate(_seed(seed))


def suite_layout(family: str, seed: int) -> Layout:
    """What the draw of `family` at `seed` put on the chart (inclusions, arteries, host
    level, attempts). GP families and the bundled map have no features listed."""
    _family(family)
    seed = _seed(seed)
    if family in _INCLUSION_DRAWS:
        return _generate_inclusions(family, _INCLUSION_DRAWS[family], seed)[1]
    if family.startswith("gp"):
        return _generate_gp(family, int(family[2:]) / 1000.0, seed)[1]
    return Layout(family, seed)


def recommended_options(family: str, phantom: Phantom) -> dict:
    """The search options a user would pass for a phantom of `family` (run_search
    keywords): the suite's ground-truth rule (tau 1, theta 0.8), the family's belief
    length-scale (the phantom's hint but on `artery`, see ARTERY_SEARCH_LENGTHSCALE) and
    its region tiling. The ground truth is the phantom's own whatever the belief's."""
    fam = _family(family)
    ls = phantom.lengthscale_hint if fam.search_lengthscale is None else fam.search_lengthscale
    return {"tau": TAU, "theta": THETA, "lengthscale": ls, "regions": fam.regions}


def suite(split: str = "dev", families: Optional[Iterable[str]] = None,
          n: Optional[int] = None) -> list[tuple[str, int, Phantom]]:
    """(family, seed, phantom) for every family (default all, in FAMILIES order) and the
    first `n` seeds (default all) of `split` ("dev": DEV_SEEDS, "val": VAL_SEEDS). The
    bundled map is listed once, with the split's first seed."""
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; choose one of {list(SPLITS)}")
    if isinstance(families, str):
        families = [families]
    names = list(FAMILIES) if families is None else list(families)
    for name in names:
        _family(name)
    seeds = SPLITS[split]
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= len(seeds):
            raise ConfigError(f"n must be a whole number in [1, {len(seeds)}] for split {split!r}, got {n!r}")
        seeds = seeds[:n]
    out = []
    for name in names:
        for seed in seeds[:1] if name == "bundled" else seeds:
            out.append((name, seed, FAMILIES[name].generate(seed)))
    return out

"""`run_search`: active search for stiff regions on a phantom (the paper's Algorithms 1, 2).

Discrete mode (Algorithm 1): start at a random point, then probe the candidate that
maximises the acquisition, update the GP, repeat until the budget of measurements is
spent. Continuous mode (Algorithm 2) plans a palpation path over the acquisition map,
measures along it, updates and re-plans (`palpation.continuous`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .acquisition import ALGORITHMS, Acquisition, make_acquisition
from .belief import Belief
from .errors import ConfigError
from .grid import Grid
from .metrics import RULES, f1_score, precision, recall, true_regions
from .phantom import Phantom
from .regions import Regions
from .sensing import Indenter

MODES = ("discrete", "continuous")

#: option name -> default; None means "chosen from the phantom or the mode".
DEFAULTS: dict[str, Any] = {
    "tau": 1.0,                # stiffness threshold (phantom units)
    "theta": 0.8,              # confidence for a region to count as found
    "lengthscale": None,       # m; default phantom.lengthscale_hint
    "signal_sd": 1.0,
    "noise_sd": 0.01,
    "regions": (10, 10),       # (nx, ny) boxes tiling the chart
    "candidates": None,        # (nx, ny) candidate grid; default the phantom's grid
    "force_noise_sd": 0.03,    # N; 0 reproduces the paper's noise-free probes
    "depth": 0.003,            # m, indentation of a press
    "position_sd": None,       # m; default 0 (discrete), 0.0005 (continuous)
    "ground_truth": "gp",      # "gp" (paper) or "mean"
    "start": None,             # (u, v) m; default uniform at random
    "obstacles": (),           # restricted regions (palpation.obstacles), continuous mode
    "prior": None,             # prior map (palpation.prior), continuous mode
    "tip_radius": 0.0025,      # m, footprint for obstacle clearance
    "planner": None,           # dict of TrajectoryPlanner options
    "acquisition": None,       # dict of extra acquisition parameters (beta, eps, omega, xi)
    "callback": None,          # called with the SearchState after each measurement
}


@dataclass
class SearchResult:
    """Outcome of a search. Lengths: one entry per measurement."""

    recall: np.ndarray
    precision: np.ndarray
    points: np.ndarray             # (n, 2) commanded measurement locations (m)
    values: np.ndarray             # (n,) measured stiffness (phantom units)
    estimate: np.ndarray           # posterior mean on the candidate grid (ny, nx)
    variance: np.ndarray           # posterior variance on the candidate grid (ny, nx)
    grid: Grid
    found: np.ndarray              # (G,) regions found at the end
    truth: np.ndarray              # (G,) ground-truth regions
    regions: Regions
    f1: float
    algorithm: str
    mode: str
    settings: dict
    path: np.ndarray | None = None  # continuous: (m, 2) executed path (m)
    extra: dict = field(default_factory=dict)


@dataclass
class SearchState:
    """What a search loop works on: the phantom, the belief, the acquisition, records."""

    phantom: Phantom
    belief: Belief
    acquisition: Acquisition
    truth: np.ndarray
    indenter: Indenter
    rng: np.random.Generator
    options: dict
    position_sd: float
    points: list = field(default_factory=list)
    values: list = field(default_factory=list)
    recall: list = field(default_factory=list)
    precision: list = field(default_factory=list)
    path: list = field(default_factory=list)
    claimed: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.values)

    def found(self) -> np.ndarray:
        """(G,) regions reported so far: once the posterior says found, a region stays
        reported (Ma et al.'s active search collects each region once)."""
        o = self.options
        now = self.belief.region_post.found(o["tau"], o["theta"])
        self.claimed = now if self.claimed is None else self.claimed | now
        return self.claimed

    def sense(self, x: np.ndarray) -> float:
        """Simulated press at commanded chart point x (m): the robot lands within
        position_sd of it and the indenter measures there. Returns the stiffness
        (phantom units); the belief is not touched (see `record`)."""
        x = np.asarray(x, dtype=float).reshape(2)
        hi = np.asarray(self.phantom.extent)
        actual = x if self.position_sd == 0 else np.clip(
            x + self.position_sd * self.rng.standard_normal(2), 0.0, hi)
        k = float(self.phantom.stiffness_at(actual[None])[0])
        return self.indenter.measure(k, self.rng) / self.phantom.stiffness_scale

    def record(self, x: np.ndarray, y: float, position_sd: float | None = None) -> None:
        """Feed one measurement y (phantom units) taken at chart point x (m) to the GP
        (input noise `position_sd` m, default the state's), the acquisition and the
        records; then the callback. Use it for values measured outside the core
        (e.g. by a robot: palpation.session)."""
        x = np.asarray(x, dtype=float).reshape(2)
        sd = self.position_sd if position_sd is None else float(position_sd)
        u = self.belief.observe(x, float(y), sd)
        self.acquisition.observe(u)
        found = self.found()
        self.points.append(x)
        self.values.append(float(y))
        self.recall.append(recall(found, self.truth))
        self.precision.append(precision(found, self.truth))
        if self.options["callback"] is not None:
            self.options["callback"](self)

    def measure(self, x: np.ndarray) -> float:
        """Press at commanded chart point x (m) (`sense`), and the GP learns it at x
        with the state's input noise (`record`). Returns the measured stiffness."""
        x = np.asarray(x, dtype=float).reshape(2)
        y = self.sense(x)
        self.record(x, y)
        return y


def _check_options(options: dict) -> dict:
    unknown = sorted(set(options) - set(DEFAULTS))
    if unknown:
        raise ConfigError(f"unknown option(s) {unknown}; valid options are {sorted(DEFAULTS)}")
    o = {**DEFAULTS, **options}
    for key in ("tau", "theta", "signal_sd", "noise_sd", "force_noise_sd", "depth", "tip_radius"):
        try:
            o[key] = float(o[key])
        except (TypeError, ValueError):
            raise ConfigError(f"option {key!r} must be a number, got {o[key]!r}") from None
    if not 0.5 <= o["theta"] < 1:
        raise ConfigError(f"option 'theta' must be in [0.5, 1), got {o['theta']!r}")
    if o["ground_truth"] not in RULES:
        raise ConfigError(f"option 'ground_truth' must be one of {RULES}, got {o['ground_truth']!r}")
    if o["force_noise_sd"] < 0 or o["depth"] <= 0:
        raise ConfigError("force_noise_sd must be >= 0 N and depth > 0 m")
    if o["position_sd"] is not None:
        try:
            o["position_sd"] = float(o["position_sd"])
        except (TypeError, ValueError):
            raise ConfigError(f"option 'position_sd' must be a number of metres, got {o['position_sd']!r}") from None
        if not o["position_sd"] >= 0:
            raise ConfigError(f"option 'position_sd' must be >= 0 m, got {o['position_sd']!r}")
    for key in ("regions", "candidates"):
        v = o[key]
        if v is None and key == "candidates":
            continue
        try:
            ok = len(v) == 2 and all(int(n) == n and n >= (1 if key == "regions" else 2) for n in v)
        except TypeError:
            ok = False
        if not ok:
            raise ConfigError(f"option {key!r} must be a pair (nx, ny) of whole numbers "
                              f"(>= {1 if key == 'regions' else 2}), got {v!r}")
    if o["start"] is not None:
        try:
            o["start"] = np.asarray(o["start"], dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"option 'start' must be a chart point (u, v) in metres, got {o['start']!r}") from None
    return o


def prepare_search(phantom: Phantom, algorithm: str = "aas", mode: str = "discrete", budget: int = 30,
                   seed: int | np.random.Generator = 0, **options) -> tuple[SearchState, np.ndarray]:
    """The validated search state of `run_search` (belief, acquisition, ground truth,
    rng) and the start point (2,) m, before any measurement; see DEFAULTS for options.
    `state.meta` holds what `search_result` needs (algorithm, mode, budget, seed, ...)."""
    if not isinstance(phantom, Phantom):
        raise ConfigError(f"phantom must be a palpation.Phantom, got {type(phantom).__name__}")
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm {algorithm!r}; choose one of {list(ALGORITHMS)}")
    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r}; choose one of {list(MODES)}")
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ConfigError(f"budget must be a positive whole number of measurements, got {budget!r}")
    o = _check_options(options)
    rng = np.random.default_rng(seed)
    extent = phantom.extent
    grid = phantom.grid if o["candidates"] is None else Grid.over(extent, tuple(o["candidates"]))
    regions = Regions.tile(extent, tuple(o["regions"]))
    ls = phantom.lengthscale_hint if o["lengthscale"] is None else o["lengthscale"]
    belief = Belief(grid, regions, ls, o["signal_sd"], o["noise_sd"])
    params = dict(o["acquisition"] or {})
    if algorithm in ("aas", "lse"):
        params.setdefault("tau", o["tau"])
    if algorithm == "aas":
        params.setdefault("theta", o["theta"])
    if algorithm == "random":
        params.setdefault("seed", rng)
    acq = make_acquisition(algorithm, belief, **params)
    truth = true_regions(phantom.values, phantom.grid, regions, o["tau"], o["theta"],
                         o["ground_truth"], belief.kernel, o["noise_sd"])
    pos_sd = o["position_sd"]
    pos_sd = (0.0 if mode == "discrete" else 0.0005) if pos_sd is None else float(pos_sd)
    state = SearchState(phantom, belief, acq, truth,
                        Indenter(depth=o["depth"], force_noise_sd=o["force_noise_sd"]),
                        rng, o, pos_sd)
    start = (rng.uniform(0, 1, 2) * np.asarray(extent)) if o["start"] is None \
        else np.asarray(o["start"], dtype=float)
    if start.shape != (2,) or not np.all(np.isfinite(start)) or np.any(start < 0) \
            or np.any(start > np.asarray(extent)):
        raise ConfigError(f"start must be a chart point inside [0, {extent[0]:.4g}] x "
                          f"[0, {extent[1]:.4g}] m, got {o['start']!r}")
    state.meta = {"algorithm": algorithm, "mode": mode, "budget": int(budget), "seed": seed,
                  "grid": grid, "regions": regions, "lengthscale": ls}
    return state, start


def search_result(state: SearchState, path: np.ndarray | None = None) -> SearchResult:
    """The SearchResult of a finished search state (built by `prepare_search`).
    `path`: the executed path (m, 2) to report, default the state's own."""
    m = state.meta
    algorithm, mode, budget, seed = m["algorithm"], m["mode"], m["budget"], m["seed"]
    grid, regions, ls = m["grid"], m["regions"], m["lengthscale"]
    belief, phantom, truth, o, pos_sd = state.belief, state.phantom, state.truth, state.options, state.position_sd
    if path is None and state.path:
        path = np.array(state.path)
    found = state.found()
    est = belief.mean_map()
    truth_map = phantom.value_at(grid.points).reshape(grid.shape)
    return SearchResult(
        recall=np.array(state.recall), precision=np.array(state.precision),
        points=np.array(state.points), values=np.array(state.values),
        estimate=est, variance=belief.post.var.reshape(grid.shape), grid=grid,
        found=found, truth=truth, regions=regions, f1=f1_score(est, truth_map, o["tau"]),
        algorithm=algorithm, mode=mode,
        settings={k: v for k, v in o.items() if k != "callback"} | {"seed": seed if isinstance(seed, int) else None,
                                                                    "budget": int(budget), "lengthscale": ls,
                                                                    "position_sd": pos_sd},
        path=path)


def run_search(phantom: Phantom, algorithm: str = "aas", mode: str = "discrete", budget: int = 30,
               seed: int | np.random.Generator = 0, **options) -> SearchResult:
    """Search `phantom` with `algorithm` for `budget` measurements; see DEFAULTS for options."""
    state, start = prepare_search(phantom, algorithm, mode, budget, seed, **options)
    acq, grid = state.acquisition, state.meta["grid"]
    if mode == "discrete":
        state.measure(start)
        while state.n < budget:
            state.measure(grid.points[acq.select()])
    else:
        from .continuous import run_continuous
        run_continuous(state, start, int(budget))
    return search_result(state)

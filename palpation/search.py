"""`run_search`: active search for stiff regions on a phantom (the paper's Algorithms 1, 2).

Builds the search state (belief, acquisition, ground truth) from the options
(:class:`~palpation.options.SearchOptions`), runs the one loop (`palpation.loop`) on
the simulated tissue (:class:`~palpation.executor.PhantomExecutor`) and reports a
:class:`SearchResult`. A robot session runs the same loop on another executor.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from typing import Any, Optional

import numpy as np

from .aas import ActiveAreaSearch
from .algorithms import ALGORITHMS, accepts, make_acquisition
from .belief import Belief
from .errors import ConfigError
from .executor import Executor, PhantomExecutor
from .grid import Grid
from .hyper import SIGNAL_SD_CAP, HyperPrior, OnlineHyper
from .loop import SearchState, check_budgets, run_loop
from .metrics import f1_score, true_regions
from .metrics import precision as precision_of, recall as recall_of
from .options import SearchOptions
from .phantom import Phantom
from .regions import Regions
from .sensing import Indenter

MODES = ("discrete", "continuous")

#: Bytes per (region, candidate) pair that AAS holds while scoring: its region covariance
#: C (G, N) in float64, kept between measurements, plus one scoring's float32 / float64
#: temporaries when every pair is live (45 B measured with a long length-scale).
LOOKAHEAD_BYTES_PER_PAIR = 50
#: Float64 numbers per region for every algorithm: 64 rows of the region posterior, plus
#: per grid line of the phantom (x and y) 4 for the ground truth's axis factors.
REGION_ROWS, TRUTH_PER_LINE = 64, 4


def estimate_memory(phantom: Phantom, algorithm: str = "aas", regions: tuple[int, int] = (10, 10),
                    candidates: Optional[tuple[int, int]] = None) -> float:
    """Bytes (at most about) that a search's regions need at its start: the AAS look-ahead
    (LOOKAHEAD_BYTES_PER_PAIR per region and candidate, `candidates` None = the phantom's
    grid) and, for every algorithm, the region posterior and the ground truth."""
    n_cand = len(phantom.grid) if candidates is None else candidates[0] * candidates[1]
    pairs = LOOKAHEAD_BYTES_PER_PAIR * n_cand if _looks_ahead(algorithm) else 0
    per_region = 8 * (REGION_ROWS + TRUTH_PER_LINE * sum(phantom.grid.shape))
    return float(regions[0] * regions[1] * (pairs + per_region))


def _looks_ahead(algorithm: str) -> bool:
    """True for AAS (and its subclasses): it keeps a covariance per region and candidate."""
    cls = ALGORITHMS.get(algorithm)
    return cls is not None and issubclass(cls, ActiveAreaSearch)


def memory_limit() -> float:
    """Bytes a search may plan to use: half the machine's physical memory (4 GiB where the
    system does not say)."""
    try:
        return 0.5 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return 4.0 * 2 ** 30


def _check_memory(phantom: Phantom, algorithm: str, o: SearchOptions) -> None:
    """ConfigError when the regions would need more memory than `memory_limit()`, before
    anything is allocated, with the largest square tiling that fits."""
    need, limit = estimate_memory(phantom, algorithm, o.regions, o.candidates), memory_limit()
    if need <= limit:
        return
    n_regions = o.regions[0] * o.regions[1]
    n_cand = len(phantom.grid) if o.candidates is None else o.candidates[0] * o.candidates[1]
    side = max(1, int((limit / (need / n_regions)) ** 0.5))
    why = (f"AAS keeps a covariance per region and candidate, ~{LOOKAHEAD_BYTES_PER_PAIR} bytes each while "
           "scoring" if _looks_ahead(algorithm) else "the region posterior and ground truth take a few kB per region")
    raise ConfigError(f"regions {o.regions} with {n_cand} candidates need about {need / 1e9:.3g} GB of memory "
                      f"({why}), over the limit of {limit / 1e9:.3g} GB (half this machine's memory); use at "
                      f"most about ({side}, {side}) regions, or fewer candidates")


@dataclass
class SearchResult:
    """Outcome of a search. Lengths: one entry per measurement."""

    recall: np.ndarray
    precision: np.ndarray
    points: np.ndarray             # (n, 2) measurement locations (m, chart)
    values: np.ndarray             # (n,) measured stiffness (phantom units)
    t: np.ndarray                  # (n,) robot time (s) of each measurement
    estimate: np.ndarray           # posterior mean on the candidate grid (ny, nx)
    variance: np.ndarray           # posterior variance on the candidate grid (ny, nx)
    grid: Grid
    found: np.ndarray              # (G,) regions found during the search (once found, kept: the paper's)
    final_found: np.ndarray        # (G,) regions the final belief holds found (P(f_g > tau) > theta at the end)
    truth: np.ndarray              # (G,) ground-truth regions
    regions: Regions
    f1: float
    algorithm: str
    mode: str
    settings: dict
    robot_time: float = 0.0        # s, robot time the whole search took
    path: Optional[np.ndarray] = None  # continuous: (m, 2) executed path (m)
    extra: dict = field(default_factory=dict)  # events: failed actions; plan_lengths: m per executed plan;
    #                                            waits: (measurements before, wall s) per action

    @property
    def final_recall(self) -> float:
        """Recall of the regions the final belief holds found (`final_found`): what the
        map says at the end, where `recall[-1]` counts every region it ever held found."""
        return recall_of(self.final_found, self.truth)

    @property
    def final_precision(self) -> float:
        """Precision of `final_found` (a region held found for a while and then not, often
        a box beside a true one, is a false alarm of `precision` but not of this)."""
        return precision_of(self.final_found, self.truth)

    def t_waiting(self) -> np.ndarray:
        """(n,) s: the robot time of each measurement had the robot waited, before each
        action, for the loop's compute between actions (folding in, choosing, planning) as
        measured on this machine (`extra["waits"]`; wall time, so it varies with load). For
        a search on a simulated clock, which leaves it out; on a robot's wall clock `t` has
        it already."""
        waits = self.extra.get("waits", [])
        if not waits:
            return self.t.copy()
        before, s = np.array(waits, dtype=float).reshape(-1, 2).T
        # the wait before an action that started with k measurements delays measurements k, k+1, ...
        return self.t + np.r_[0.0, np.cumsum(s)][np.searchsorted(before, np.arange(len(self.t)), side="right")]


#: AAS's exploration gamma (palpation.aas) when the acquisition options do not give one, per
#: mode, chosen on the suite's development split (docs/phantoms.md): discrete 0, the exact
#: one-step look-ahead (with the averaged predictive: at least as good as the textbook and
#: the original look-ahead in 29 of 36 family x rival x checkpoint cells, against 23 for
#: 0.5); continuous 0.5 (0 lost 0.13 +- 0.07 recall at 30 s of robot time and 6 +- 5 s to 0.9)
AAS_EXPLORATION = {"discrete": 0.0, "continuous": 0.5}


def prepare_search(phantom: Phantom, algorithm: str = "aas", mode: str = "discrete",
                   budget: Optional[int] = 30, seed: int | np.random.Generator = 0, *,
                   time_budget: Optional[float] = None, **options: Any) -> tuple[SearchState, np.ndarray]:
    """The validated search state of `run_search` (belief, acquisition, ground truth,
    rng, budgets) and the start point (2,) m, before any measurement; options: the
    fields of SearchOptions. `state.meta` holds what `search_result` needs."""
    if not isinstance(phantom, Phantom):
        raise ConfigError(f"phantom must be a palpation.Phantom, got {type(phantom).__name__}")
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm {algorithm!r}; choose one of {list(ALGORITHMS)}")
    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r}; choose one of {list(MODES)}")
    budget, time_budget = check_budgets(budget, time_budget)
    if options.get("planner") is None:     # a budget in robot time palpates at robot speeds
        options = {**options, "planner": "paper" if time_budget is None else "dense"}
    o = SearchOptions.from_kwargs(options)
    if mode == "continuous" and o.probe_choice is not None:
        raise ConfigError("option 'probe_choice' picks discrete probes; continuous palpation prices its plans "
                          "with planner option 'score' (e.g. 'coverage_rate'): leave probe_choice unset")
    rng = np.random.default_rng(seed)
    extent = phantom.extent
    _check_memory(phantom, algorithm, o)
    grid = phantom.grid if o.candidates is None else Grid.over(extent, o.candidates)
    regions = Regions.tile(extent, o.regions)
    hyper = None
    if o.auto_lengthscale:
        side = min(extent[0] / o.regions[0], extent[1] / o.regions[1])     # m, a region's shorter side
        hyper = OnlineHyper(HyperPrior.for_search(extent, side, o.signal_sd, SIGNAL_SD_CAP[mode]),
                            o.noise_sd)
    if hyper is None:
        ls = phantom.lengthscale_hint if o.lengthscale is None else o.lengthscale
        belief = Belief(grid, regions, ls, o.signal_sd, o.noise_sd)
    else:
        ls = "auto"
        belief = Belief(grid, regions, hyper.lengthscale, o.signal_sd, o.noise_sd)
    params = dict(o.acquisition or {})
    if algorithm == "aas":
        params.setdefault("exploration", AAS_EXPLORATION[mode])
    for key, value in (("tau", o.tau), ("theta", o.theta), ("seed", rng)):
        if accepts(algorithm, key) and not (key == "theta" and algorithm == "lse"):
            params.setdefault(key, value)
    acq = make_acquisition(algorithm, belief, **params)
    if hyper is not None and not type(acq).follows_refits():
        raise ConfigError(f"algorithm {algorithm!r} keeps incremental state without a rebuild(), so it cannot "
                          "follow lengthscale='auto'; give a numeric lengthscale (m) or implement rebuild()")
    # the ground truth is the phantom's own (its length-scale hint, the paper's signal and noise sd),
    # whatever the belief assumes or learns: a search is not scored against a truth its own kernel
    # chose. The paper's protocols give the belief these values, so there this is the paper's rule.
    truth = true_regions(phantom.values, phantom.grid, regions, o.tau, o.theta, o.ground_truth,
                         lengthscale=phantom.lengthscale_hint)
    pos_sd = (0.0 if mode == "discrete" else 0.0005) if o.position_sd is None else o.position_sd
    state = SearchState(phantom, belief, acq, truth, rng, o, pos_sd, mode, budget, time_budget, hyper=hyper)
    start = (rng.uniform(0, 1, 2) * np.asarray(extent)) if o.start is None else o.start
    if start.shape != (2,) or not np.all(np.isfinite(start)) or np.any(start < 0) \
            or np.any(start > np.asarray(extent)):
        raise ConfigError(f"start must be a chart point inside [0, {extent[0]:.4g}] x "
                          f"[0, {extent[1]:.4g}] m, got {o.start!r}")
    state.meta = {"algorithm": algorithm, "seed": seed, "grid": grid, "regions": regions, "lengthscale": ls}
    return state, start


def phantom_executor(state: SearchState) -> PhantomExecutor:
    """The simulated tissue and sensor of a search state (its options and rng)."""
    o = state.options
    return PhantomExecutor(state.phantom, Indenter(depth=o.depth, force_noise_sd=o.force_noise_sd),
                           state.rng, state.position_sd, o.time_model)


def search_result(state: SearchState, robot_time: float, path: Optional[np.ndarray] = None) -> SearchResult:
    """The SearchResult of a finished search state (built by `prepare_search`).
    `robot_time`: s the search took; `path`: the executed path (m, 2) to report,
    default the state's own (the planned paths as executed)."""
    m = state.meta
    grid, regions = m["grid"], m["regions"]
    belief, phantom, o = state.belief, state.phantom, state.options
    if path is None and state.path:
        path = np.array(state.path)
    found = state.found()
    est = belief.mean_map()
    truth_map = phantom.value_at(grid.points).reshape(grid.shape)
    seed = m["seed"]
    settings = {f.name: getattr(o, f.name) for f in fields(o) if f.name != "callback"}
    settings |= {"seed": seed if isinstance(seed, int) else None, "budget": state.budget,
                 "time_budget": state.time_budget, "lengthscale": m["lengthscale"],
                 "position_sd": state.position_sd, "probe_choice": None if state.mode != "discrete"
                 else "gain_per_second" if state.per_second else "gain"}
    return SearchResult(
        recall=np.array(state.recall), precision=np.array(state.precision),
        points=np.array(state.points).reshape(-1, 2), values=np.array(state.values), t=np.array(state.t),
        estimate=est, variance=belief.post.var.reshape(grid.shape), grid=grid,
        found=found, final_found=belief.region_post.found(o.tau, o.theta), truth=state.truth, regions=regions,
        f1=f1_score(est, truth_map, o.tau),
        algorithm=m["algorithm"], mode=state.mode, settings=settings, robot_time=float(robot_time),
        path=path, extra={"events": list(state.events), "plan_lengths": [float(p.length) for p in state.plans],
                          "waits": list(state.waits), **_hyper_extra(state.hyper)})


def _hyper_extra(hyper: Optional[OnlineHyper]) -> dict:
    """With lengthscale="auto": the fits (n, lengthscale m, fitted signal sd) and the
    length-scale (m) the search ended with."""
    if hyper is None:
        return {}
    return {"lengthscale_fits": list(hyper.fits), "lengthscale_final": hyper.lengthscale}


def run_search(phantom: Phantom, algorithm: str = "aas", mode: str = "discrete",
               budget: Optional[int] = None, seed: int | np.random.Generator = 0, *,
               time_budget: Optional[float] = None, executor: Optional[Executor] = None,
               **options: Any) -> SearchResult:
    """Search `phantom` with `algorithm` until `budget` measurements (default 30 when no
    `time_budget` is given) or `time_budget` seconds of robot time are spent.

    Options: the fields of palpation.options.SearchOptions (SI units). `executor`
    carries out the probes and paths (default: PhantomExecutor, the simulated tissue
    and sensor with the options' time model). Continuous mode plans with the "paper"
    planner preset under a measurement budget (the paper's protocols) and the "dense"
    one under a time budget (robot speeds, 5 measurements a second), unless `planner`
    says otherwise.
    """
    if budget is None and time_budget is None:
        budget = 30
    state, start = prepare_search(phantom, algorithm, mode, budget, seed, time_budget=time_budget, **options)
    ex = phantom_executor(state) if executor is None else executor
    run_loop(state, ex, start)
    return search_result(state, ex.time)

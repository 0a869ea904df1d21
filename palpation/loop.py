"""The one search loop (the paper's Algorithms 1 and 2), run against an Executor.

Discrete (Algorithm 1): probe the start point, then, until a budget is spent, probe
the candidate that maximises the acquisition (among the allowed ones: outside the
restricted regions, not yet tried in vain), fold what was measured into the belief.
`probe_choice="gain_per_second"` (the default under a time budget) maximises instead the
acquisition's score over the robot time the probe costs from the last probed point
(`TimeModel.probe_time` of the options' time model: transfer plus probe cycle), every
acquisition's score being >= 0: information per second of robot time, as TruVaR
(Bogunovic et al., NeurIPS 2016) prices its queries. Chosen on the suite's development
seeds (benchmarks/tune_defaults.py --mode discrete_time, docs/phantoms.md); under a
measurement budget every probe costs the same and "gain" stays the paper's rule.

Continuous (Algorithm 2): probe the start point, then plan a CE-optimised Dubins
path on the normalised acquisition map (:class:`~palpation.trajectory.TrajectoryPlanner`),
have the executor palpate along it, fold in every measurement, re-plan from the
plan's end pose. `planner.replan_every = k` executes only the first k measurements
of each plan (receding horizon). A plan is truncated after the measurement that
spends the measurement budget.

Budgets: `budget` measurements (the paper's protocols) and/or `time_budget` seconds
of robot time (the executor's clock). A measurement taken after the time budget ran
out is not used; no action starts once it has.

Compute: the wall time the loop spends between actions (folding in what was measured,
choosing the next probe or planning the next path) is recorded per action in
`SearchState.waits`, (measurements before the action, s). A simulated clock does not
count it; a robot waits for it (`SearchResult.t_waiting` adds it to a simulated clock).

Start: an explicit start must lie in free space (InfeasiblePlanError otherwise); a
random one is redrawn until it does. The start heading is random; when no plan exists
from a pose, 16 evenly spaced headings are tried before giving up. An action the
executor reports "unreachable" marks its probe point as tried (discrete) or resets
the planner's warm start and re-plans (continuous); after `MAX_UNREACHABLE` such
actions in a search the loop gives up with InfeasiblePlanError. An action reported
"aborted" (the executor cannot go on) ends the loop; what was measured stays.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .acquisition import Acquisition
from .belief import Belief
from .errors import ConfigError, InfeasiblePlanError
from .executor import Executor, Measurements
from .hyper import OnlineHyper
from .metrics import precision, recall
from .obstacles import Domain, FreeSpace
from .options import SearchOptions
from .phantom import Phantom
from .raster import RasterPlanner
from .trajectory import PlannedPath, TrajectoryPlanner
from .waypoints import WaypointPlanner

__all__ = ["SearchState", "run_loop", "make_planner", "MAX_UNREACHABLE"]

MAX_UNREACHABLE = 10
_MAX_START_DRAWS = 1000
_HEADINGS = 16


@dataclass
class SearchState:
    """What the loop works on: the phantom (its chart and ground truth), the belief,
    the acquisition, the budgets, the records (one entry per measurement) and, with
    lengthscale="auto", the online hyper-parameters (refit after an action when due)."""

    phantom: Phantom
    belief: Belief
    acquisition: Acquisition
    truth: np.ndarray
    rng: np.random.Generator
    options: SearchOptions
    position_sd: float
    mode: str = "discrete"
    budget: Optional[int] = None         # measurements
    time_budget: Optional[float] = None  # s of robot time
    points: list = field(default_factory=list)
    values: list = field(default_factory=list)
    t: list = field(default_factory=list)
    recall: list = field(default_factory=list)
    precision: list = field(default_factory=list)
    path: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    events: list = field(default_factory=list)   # (robot time s, status, reason) of failed actions
    claimed: Optional[np.ndarray] = None
    meta: dict = field(default_factory=dict)
    hyper: Optional[OnlineHyper] = None
    waits: list = field(default_factory=list)    # (measurements before, wall s of compute) per action
    _since: Optional[float] = field(default=None, repr=False)

    @property
    def per_second(self) -> bool:
        """True when discrete probes are picked by score per second of robot time
        (options.probe_choice; None: "gain_per_second" under a time budget)."""
        choice = self.options.probe_choice or ("gain" if self.time_budget is None else "gain_per_second")
        return self.mode == "discrete" and choice == "gain_per_second"

    @property
    def n(self) -> int:
        return len(self.values)

    def found(self) -> np.ndarray:
        """(G,) regions reported so far: once the posterior says found, a region stays
        reported (Ma et al.'s active search collects each region once)."""
        o = self.options
        now = self.belief.region_post.found(o.tau, o.theta)
        self.claimed = now if self.claimed is None else self.claimed | now
        return self.claimed

    def done(self, time: float) -> bool:
        """True once a budget is spent (`time`: the executor's robot time, s)."""
        return (self.budget is not None and self.n >= self.budget) or \
            (self.time_budget is not None and time >= self.time_budget)

    def lap(self) -> None:
        """Record the wall time since the last action returned as the wait before the next
        one (called just before an action; the first action waits for nothing)."""
        now = _time.perf_counter()
        if self._since is not None:
            self.waits.append((self.n, now - self._since))
        self._since = now

    def record(self, m: Measurements) -> int:
        """Fold the measurements of one action into the belief, the acquisition and the
        records, in order, while the budgets last; then the callback after each; then
        the hyper-parameters when a refit is due. Returns how many were used."""
        self._since = _time.perf_counter()          # the action has returned: compute starts
        used = 0
        for x, y, s, t in zip(m.points, m.values, m.position_sd, m.t):
            if (self.budget is not None and self.n >= self.budget) or \
                    (self.time_budget is not None and t > self.time_budget):
                break
            x = np.asarray(x, dtype=float).reshape(2)
            self.acquisition.observe(self.belief.observe(x, float(y), float(s)))
            found = self.found()
            self.points.append(x)
            self.values.append(float(y))
            self.t.append(float(t))
            self.recall.append(recall(found, self.truth))
            self.precision.append(precision(found, self.truth))
            used += 1
            if self.options.callback is not None:
                self.options.callback(self)
        if m.status != "ok":
            self.events.append((float(m.t[-1]) if len(m.t) else None, m.status, m.reason))
        if used and self.hyper is not None:
            self.hyper.update(self.belief, self.acquisition)
        return used


def make_planner(state: SearchState) -> TrajectoryPlanner | RasterPlanner | WaypointPlanner:
    """The planner of a search state (its phantom's extent and its options): the CE
    TrajectoryPlanner, the RasterPlanner baseline (planner kind "raster") or the
    WaypointPlanner (kind "waypoints")."""
    o = state.options
    p = o.planner
    if p.kind == "raster":
        return RasterPlanner(state.phantom.extent, p.line_spacing, speed=p.v_max, measure_rate=p.measure_rate,
                             margin=p.domain_margin, dense_rate=p.dense_rate)
    if p.kind == "waypoints":
        free = FreeSpace(Domain(*state.phantom.extent), o.obstacles, o.tip_radius, resolution=None)
        return WaypointPlanner(state.phantom.extent, p.waypoints, speed=p.v_max, measure_rate=p.measure_rate,
                               dense_rate=p.dense_rate, free=free)
    return TrajectoryPlanner(
        state.phantom.extent, model=p.unicycle(), cem=p.cem_options(), obstacles=o.obstacles,
        tip_radius=o.tip_radius, domain_margin=p.domain_margin, prior=o.prior, decay=p.decay,
        eta=p.eta, score_rate=p.score_rate, measure_rate=p.measure_rate, dense_rate=p.dense_rate,
        terminal_margin=p.terminal_margin, clearance_resolution=p.clearance_resolution,
        score=p.score, coverage_radius=p.coverage_radius, rate_offset=p.rate_offset)


def run_loop(state: SearchState, executor: Executor, start: np.ndarray,
             allowed: Optional[np.ndarray] = None) -> None:
    """Run the search of `state` (mode, budgets) on `executor` from chart point `start` (m).

    allowed: (N,) bool over the belief's candidates that may be probed (discrete) in
    addition to the restricted regions of the options; None allows all.
    Raises InfeasiblePlanError (no free start or plan, too many unreachable actions).
    """
    start = np.asarray(start, dtype=float).reshape(2)
    if state.mode == "discrete":
        _discrete(state, executor, start, allowed)
    else:
        _continuous(state, executor, start)


def _unreachable(state: SearchState, fails: int, m: Measurements) -> int:
    fails += 1
    if fails >= MAX_UNREACHABLE:
        raise InfeasiblePlanError(f"{fails} actions could not be carried out (last: {m.reason}); the "
                                  "reachable part of the organ is too small or too fragmented")
    return fails


def _discrete(state: SearchState, ex: Executor, start: np.ndarray, allowed: Optional[np.ndarray]) -> None:
    pts = state.belief.grid.points
    o = state.options
    start_clear = True
    if o.obstacles:
        free = TrajectoryPlanner(state.phantom.extent, obstacles=o.obstacles, tip_radius=o.tip_radius,
                                 clearance_resolution=None).free
        clear = free.clearance(pts) >= 0
        allowed = clear if allowed is None else allowed & clear
        start_clear = bool(free.clearance(start) >= 0)      # the start itself, not its nearest candidate
    tried = np.zeros(len(pts), dtype=bool)
    if allowed is not None:
        if not allowed.any():
            raise InfeasiblePlanError("no candidate point may be probed: the restricted regions or the "
                                      "robot's reach exclude all of them")
        if not (allowed[_nearest(pts, start)] and start_clear):
            if o.start is not None:
                raise InfeasiblePlanError(f"start ({start[0]:.4g}, {start[1]:.4g}) m lies in a restricted "
                                          "region or out of the robot's reach; choose another start")
            start = pts[state.rng.choice(np.flatnonzero(allowed))]
    per_second = state.per_second
    target, fails = start, 0
    while not state.done(ex.time):
        state.lap()
        m = ex.probe(target)
        if m.status == "unreachable":
            fails = _unreachable(state, fails, m)
        if state.record(m) == 0:
            tried[_nearest(pts, target)] = True
        if state.done(ex.time) or m.status == "aborted":
            break
        sc = state.acquisition.scores()
        if per_second:
            sc = _per_second(state, sc, o.time_model.probe_time(target, pts))
        if allowed is not None or tried.any():
            sc = np.array(sc, dtype=float)
            sc[tried if allowed is None else (~allowed | tried)] = -np.inf
            if not np.isfinite(sc).any():
                raise InfeasiblePlanError("every allowed candidate was tried without a measurement")
        target = pts[int(np.argmax(sc))]


def _per_second(state: SearchState, scores: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Scores (N,) >= 0 over the robot time (N,) s each probe costs; ConfigError for a
    negative score, which the division would rank above a larger one farther away."""
    sc = np.asarray(scores, dtype=float)
    if np.any(sc[np.isfinite(sc)] < 0):
        raise ConfigError(f"acquisition {state.meta.get('algorithm', '?')!r} returned negative scores; probe_choice "
                          "'gain_per_second' (the default under a time budget) divides scores by each probe's "
                          "robot time and needs them >= 0: shift them, or pass probe_choice='gain'")
    return sc / cost


def _nearest(pts: np.ndarray, x: np.ndarray) -> int:
    return int(np.argmin(np.sum((pts - x) ** 2, axis=1)))


def _free_start(state: SearchState, planner: TrajectoryPlanner | RasterPlanner | WaypointPlanner,
                start: np.ndarray) -> np.ndarray:
    if isinstance(planner, (RasterPlanner, WaypointPlanner)):    # begins at its first corner or waypoint
        return start if state.options.start is not None else planner.first_point
    if state.options.start is not None:
        if float(planner.free.clearance(start)) < 0:
            raise InfeasiblePlanError(
                f"start ({start[0]:.4g}, {start[1]:.4g}) m is inside a restricted region (within tip radius "
                f"{planner.free.tip_radius:g} m) or outside the domain; choose a start in free space")
        return start
    hi = np.asarray(state.phantom.extent, dtype=float)
    for _ in range(_MAX_START_DRAWS):
        if planner.free.clearance(start) >= planner.terminal_margin:
            return start
        start = state.rng.uniform(0.0, 1.0, 2) * hi
    raise InfeasiblePlanError("could not draw a start in free space: the restricted regions cover almost "
                              "the whole domain; give an explicit start or relax the regions")


def _plan(state: SearchState, planner: TrajectoryPlanner, acq_map: np.ndarray, pose: np.ndarray,
          t: float) -> PlannedPath:
    """A plan from `pose`, trying 16 headings from its own when none exists from it."""
    last: Optional[InfeasiblePlanError] = None
    for h in pose[2] + np.linspace(0.0, 2 * np.pi, _HEADINGS, endpoint=False):
        try:
            return planner.plan(acq_map, (pose[0], pose[1], h), t, state.rng)
        except InfeasiblePlanError as e:
            last = e
    assert last is not None
    raise last


def _continuous(state: SearchState, ex: Executor, start: np.ndarray) -> None:
    planner = make_planner(state)
    every = state.options.planner.replan_every
    start = _free_start(state, planner, start)
    state.path.append(start.copy())
    state.lap()
    m = ex.probe(start)
    state.record(m)
    if m.status == "aborted":
        return
    pose: Optional[np.ndarray] = None
    t, fails = 0.0, 0
    while not state.done(ex.time):
        acq_map = state.acquisition.normalised()
        if pose is None:
            pose = np.array([start[0], start[1], state.rng.uniform(-np.pi, np.pi)])
        plan = _plan(state, planner, acq_map, pose, t)
        k = plan.times.size if every is None else min(plan.times.size, every)
        if state.budget is not None:
            k = min(k, state.budget - state.n)
        plan = plan.truncated(k)
        state.lap()
        m = ex.palpate(plan)
        if m.status == "unreachable":
            fails = _unreachable(state, fails, m)
            planner.reset()
            state.record(m)
            continue
        state.record(m)
        if m.status == "aborted":
            return
        state.path.extend(plan.dense[1:])
        state.plans.append(plan)
        pose = plan.end_pose
        t += plan.duration


def check_budgets(budget: Optional[int], time_budget: Optional[float]) -> tuple[Optional[int], Optional[float]]:
    """(budget, time_budget) checked: a positive whole number of measurements and/or a
    positive number of seconds; at least one is given."""
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer))
                               or budget < 1):
        raise ConfigError(f"budget must be a positive whole number of measurements, got {budget!r}")
    if time_budget is not None:
        try:
            tb = float(time_budget)
        except (TypeError, ValueError):
            tb = float("nan")
        if not (np.isfinite(tb) and tb > 0):
            raise ConfigError(f"time_budget must be a positive number of seconds of robot time, got {time_budget!r}")
        time_budget = tb
    if budget is None and time_budget is None:
        raise ConfigError("give a budget (measurements) or a time_budget (seconds of robot time)")
    return (None if budget is None else int(budget)), time_budget

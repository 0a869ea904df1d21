"""Continuous palpation search: the paper's Algorithm 2, called by ``run_search(mode="continuous")``.

Loop: measure at the start; then, until the budget of measurements is spent,
normalise the acquisition over the candidate grid, plan a CE-optimised Dubins path
on it (:class:`~palpation.trajectory.TrajectoryPlanner`), execute it, measuring at the
planner's measurement rate (every measurement lands within ``position_sd`` of its
commanded point and enters the GP with that input noise, through
``SearchState.measure``), and re-plan from the end pose.

Budget: counted in measurements, the start one included. The last plan is
truncated after the measurement that spends the budget (its executed path ends
there). ``budget < 1`` is rejected by ``run_search``; here too.

Start: the given ``start`` option must be in free space
(:class:`~palpation.errors.InfeasiblePlanError` otherwise); a random start (option
``start=None``) is redrawn until it is. The start heading is drawn at random; if no
plan exists from it, 16 evenly spaced headings are tried before giving up.

Planner options come from the ``planner`` option (a dict of
:class:`~palpation.trajectory.TrajectoryPlanner` keyword arguments, plus ``decay``
and ``eta``); ``obstacles``, ``prior`` and ``tip_radius`` from the options of the same name.
``planner={"replan_every": k}`` executes only the first k measurements of each plan
before re-planning on the updated map (receding horizon); the default executes whole
plans, as the paper's Algorithm 2. With obstacles, re-planning from a point inside a
plan relies on the planner's fallback turn for recursive feasibility.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .errors import ConfigError, InfeasiblePlanError
from .trajectory import PlannedPath, TrajectoryPlanner

__all__ = ["run_continuous", "make_planner"]

_MAX_START_DRAWS = 1000


def make_planner(state: Any) -> TrajectoryPlanner:
    """The TrajectoryPlanner for a search state (its phantom's extent and the options)."""
    o = state.options
    if not isinstance(o.get("planner") or {}, dict):
        raise ConfigError(f"option 'planner' must be a dict of TrajectoryPlanner options, "
                          f"got {type(o['planner']).__name__}")
    kw = dict(o.get("planner") or {})
    kw.pop("replan_every", None)
    kw.setdefault("obstacles", tuple(o.get("obstacles") or ()))
    kw.setdefault("tip_radius", o.get("tip_radius", 0.0))
    if o.get("prior") is not None:
        kw.setdefault("prior", o["prior"])
    try:
        return TrajectoryPlanner(state.phantom.extent, **kw)
    except TypeError as e:
        raise ConfigError(f"bad planner option: {e}") from None


def _free_start(state: Any, planner: TrajectoryPlanner, start: np.ndarray) -> np.ndarray:
    if state.options.get("start") is not None:
        c = float(planner.free.clearance(start))
        if c < 0:
            raise InfeasiblePlanError(
                f"start ({start[0]:.4g}, {start[1]:.4g}) m is inside a restricted region (within tip radius "
                f"{planner.free.tip_radius:g} m) or outside the domain; choose a start in free space"
            )
        return start
    hi = np.asarray(state.phantom.extent, dtype=float)
    for _ in range(_MAX_START_DRAWS):
        if planner.free.clearance(start) >= planner.terminal_margin:
            return start
        start = state.rng.uniform(0.0, 1.0, 2) * hi
    raise InfeasiblePlanError("could not draw a start in free space: the restricted regions cover almost "
                              "the whole domain; give an explicit start or relax the regions")


def _first_plan(state: Any, planner: TrajectoryPlanner, start: np.ndarray, acq_map: np.ndarray) -> PlannedPath:
    h0 = float(state.rng.uniform(-np.pi, np.pi))
    last: InfeasiblePlanError | None = None
    for h in h0 + np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
        try:
            return planner.plan(acq_map, (start[0], start[1], h), 0.0, state.rng)
        except InfeasiblePlanError as e:
            last = e
    assert last is not None
    raise last


def run_continuous(state: Any, start: np.ndarray, budget: int, planner: TrajectoryPlanner | None = None) -> None:
    """Run Algorithm 2 on ``state`` (a ``palpation.search.SearchState``) for ``budget`` measurements.

    Args:
        state: the search state built by ``run_search`` (belief, acquisition, phantom,
            rng, options); measurements go through ``state.measure``.
        start: (2,) chart start point (m).
        budget: total number of measurements, >= 1.
        planner: a planner to use instead of one built from the options.

    Effects: fills ``state.points`` / ``values`` / ``recall`` / ``precision`` (one per
    measurement), ``state.path`` (the executed path, chart points in m, start first),
    and ``state.plans`` (the executed, possibly truncated, PlannedPath objects).

    Raises:
        ConfigError: budget < 1 or a bad planner option.
        InfeasiblePlanError: the start is not in free space, or no plan exists from it.
    """
    if isinstance(budget, bool) or int(budget) != budget or budget < 1:
        raise ConfigError(f"budget must be a positive whole number of measurements, got {budget!r}")
    budget = int(budget)
    planner = planner or make_planner(state)
    every = (state.options.get("planner") or {}).get("replan_every")
    if every is not None and (isinstance(every, bool) or int(every) != every or every < 1):
        raise ConfigError(f"planner option 'replan_every' must be a whole number of measurements >= 1, "
                          f"got {every!r}")
    every = int(every) if every is not None else None
    start = _free_start(state, planner, np.asarray(start, dtype=float).reshape(2))
    plans: list[PlannedPath] = []
    setattr(state, "plans", plans)
    state.path.append(start.copy())
    state.measure(start)
    t = 0.0
    pose = None
    while state.n < budget:
        acq_map = state.acquisition.normalised()
        plan = _first_plan(state, planner, start, acq_map) if pose is None \
            else planner.plan(acq_map, pose, t, state.rng)
        k = min(plan.times.size, budget - state.n, every or plan.times.size)
        plan = plan.truncated(k)
        for p in plan.samples:
            state.measure(p)
        state.path.extend(plan.dense[1:])
        plans.append(plan)
        pose = plan.end_pose
        t += plan.duration

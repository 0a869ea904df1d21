"""Palpation along given waypoints: legs in order then back, timing, and refused input."""
import numpy as np
import pytest

import palpation as pp
from palpation.errors import ConfigError, InfeasiblePlanError
from palpation.obstacles import Disc, Domain, FreeSpace
from palpation.waypoints import WaypointPlanner

WPS = [(0.01, 0.01), (0.07, 0.01), (0.07, 0.05)]


@pytest.fixture(scope="module")
def phantom():
    return pp.Phantom.random(seed=3)


def _dist_to_polyline(p: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(n,) distance of points p to the polyline through knots (brute force over segments)."""
    a, b = knots[:-1], knots[1:]
    ab = b - a
    t = np.clip(np.einsum("nkj,kj->nk", p[:, None] - a[None], ab) / np.sum(ab ** 2, axis=1), 0.0, 1.0)
    return np.min(np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=2), axis=1)


def test_the_path_goes_through_every_waypoint_in_order_then_back(phantom):
    v, rate = 0.01, 5.0
    out_and_back = 2 * (0.06 + 0.04)                          # m: to the last waypoint and back
    res = pp.run_search(phantom, "unc", "continuous", None, 0, time_budget=1.0 + out_and_back / v + 1e-6,
                        planner={"kind": "waypoints", "waypoints": WPS, "v_max": v, "measure_rate": rate},
                        start=WPS[0], time_model={"palpation_speed": v, "probe_cycle": 1.0})
    w = np.array(WPS)
    at = [np.flatnonzero(np.linalg.norm(res.path - p, axis=1) < 1e-12) for p in w]
    assert all(len(i) for i in at)                             # every waypoint is on the path
    first = [int(i[0]) for i in at]
    assert first[0] < first[1] < first[2]                      # visited in order
    back = np.linalg.norm(res.path[first[2]:] - w[1], axis=1).min()
    assert back < 1e-12                                        # then back through the middle one
    assert _dist_to_polyline(res.path, w).max() < 1e-12        # only along the legs
    assert _dist_to_polyline(res.points, w).max() < 1e-12
    steps = np.linalg.norm(np.diff(res.points[1:], axis=0), axis=1)
    assert np.median(steps) == pytest.approx(v / rate)          # one measurement every v / rate m
    assert len(res.points) == pytest.approx(1 + out_and_back / v * rate, abs=4)


def test_refused_waypoints_say_what_is_wrong():
    ext = (0.08, 0.08)
    with pytest.raises(ConfigError, match="K >= 2"):
        WaypointPlanner(ext, [(0.01, 0.01)])
    with pytest.raises(ConfigError, match="outside the chart"):
        WaypointPlanner(ext, [(0.01, 0.01), (0.09, 0.01)])
    with pytest.raises(ConfigError, match="same point"):
        WaypointPlanner(ext, [(0.01, 0.01), (0.01, 0.01), (0.02, 0.02)])
    free = FreeSpace(Domain(*ext), [Disc((0.04, 0.01), 0.005)], tip_radius=1e-3)
    with pytest.raises(ConfigError, match="leg from waypoint 0 to waypoint 1 crosses"):
        WaypointPlanner(ext, [(0.01, 0.01), (0.07, 0.01)], free=free)
    with pytest.raises(ConfigError, match="waypoint 1 .* inside a restricted region"):
        WaypointPlanner(ext, [(0.01, 0.01), (0.04, 0.012)], free=free)
    ok = WaypointPlanner(ext, [(0.025, 0.01), (0.025, 0.05)], free=free)    # clear of the disc by 9 mm
    with pytest.raises(InfeasiblePlanError, match="crosses a restricted region"):
        ok.plan(None, (0.055, 0.01, 0.0))                     # from beyond the disc to the first waypoint
    assert ok.plan(None, (0.025, 0.03, 0.0)).samples[-1].tolist() == [0.025, 0.01]
    with pytest.raises(ConfigError, match="goes with kind 'waypoints'"):
        pp.PlannerOptions(kind="cem", waypoints=WPS)
    with pytest.raises(ConfigError, match="goes with kind 'waypoints'"):
        pp.PlannerOptions(kind="waypoints")
    for kind, extra in (("waypoints", {"waypoints": WPS}), ("raster", {})):
        with pytest.raises(ConfigError, match="leave replan_every unset"):
            pp.PlannerOptions(kind=kind, replan_every=25, **extra)
    with pytest.raises(ConfigError, match="leave replan_every unset"):     # the dense preset re-plans
        pp.PlannerOptions.coerce({"preset": "dense", "kind": "waypoints", "waypoints": WPS})


def test_a_leg_that_grazes_a_region_is_refused_at_the_footprint():
    """The leg check is safe and at most 0.05 mm conservative: a leg passing the disc at
    the tip radius plus 0.1 mm is accepted, one at the tip radius less 0.1 mm refused."""
    ext, r, tip = (0.08, 0.08), 0.005, 1e-3
    free = FreeSpace(Domain(*ext), [Disc((0.04, 0.04), r)], tip_radius=tip)
    for gap, ok in ((1e-4, True), (-1e-4, False)):
        y = 0.04 + r + tip + gap
        if ok:
            WaypointPlanner(ext, [(0.01, y), (0.07, y)], free=free)
        else:
            with pytest.raises(ConfigError, match="crosses"):
                WaypointPlanner(ext, [(0.01, y), (0.07, y)], free=free)

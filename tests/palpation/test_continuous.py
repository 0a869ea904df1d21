"""run_search(mode="continuous"): Algorithm 2 end to end, budget handling, obstacles, errors."""
import numpy as np
import pytest

import palpation as pp
from palpation.cem import CEMOptions
from palpation.errors import ConfigError, InfeasiblePlanError
from palpation.obstacles import Disc, random_discs

FAST = dict(cem=CEMOptions(n_samples=200, n_iterations=5))


@pytest.fixture(scope="module")
def phantom():
    return pp.Phantom.random(seed=3)


def test_continuous_search_records_a_path_and_one_entry_per_measurement(phantom):
    res = pp.run_search(phantom, algorithm="aas", mode="continuous", budget=13, seed=0, planner=FAST)
    assert len(res.recall) == len(res.points) == len(res.values) == 13
    assert res.path is not None and res.path.shape[1] == 2
    # every measurement lies on the executed path (start, then 1 Hz samples, dense at 20 Hz)
    d = np.linalg.norm(res.points[:, None] - res.path[None], axis=2).min(axis=1)
    assert d.max() < 1e-12
    # 13 = start + 5 + 5 + 2: the last plan is truncated after its 2nd measurement
    np.testing.assert_allclose(res.path[-1], res.points[-1])
    steps = np.linalg.norm(np.diff(res.path, axis=0), axis=1)
    assert steps.max() <= 5e-3 / 20 * (1 + 1e-9)                # v_max over one 20 Hz step
    assert np.all(np.diff(res.recall) >= 0)                      # found regions stay found


def test_budget_of_one_and_bad_budget(phantom):
    res = pp.run_search(phantom, algorithm="unc", mode="continuous", budget=1, seed=0, planner=FAST)
    assert len(res.points) == 1 and res.path.shape == (1, 2)
    with pytest.raises(ConfigError):
        pp.run_search(phantom, algorithm="unc", mode="continuous", budget=0, seed=0)
    for bad in (0.0, -1.0, float("nan"), "soon"):
        with pytest.raises(ConfigError, match="time_budget"):
            pp.run_search(phantom, algorithm="unc", mode="continuous", seed=0, time_budget=bad)


def test_obstacles_are_never_violated_and_start_checked(phantom):
    obs = random_discs(phantom.extent, 0.15, 5)
    tip = 0.0025
    for seed in range(3):
        res = pp.run_search(phantom, algorithm="aas", mode="continuous", budget=16, seed=seed, obstacles=obs,
                            tip_radius=tip, planner=FAST)
        clear = np.min([o.signed_distance(res.path) for o in obs], axis=0) - tip
        assert clear.min() >= 0
        assert np.all((res.path >= 0) & (res.path <= np.asarray(phantom.extent)))
    c = obs[0].centre
    with pytest.raises(InfeasiblePlanError, match="inside a restricted region"):
        pp.run_search(phantom, algorithm="aas", mode="continuous", budget=5, seed=0, obstacles=obs,
                      start=c, planner=FAST)


def test_prior_and_bad_planner_option(phantom):
    from palpation.prior import GaussianBlobs
    res = pp.run_search(phantom, algorithm="lse", mode="continuous", budget=6, seed=1,
                        prior=GaussianBlobs([[0.07, 0.07]], 0.01), planner=FAST)
    assert len(res.points) == 6
    with pytest.raises(ConfigError, match="planner option"):
        pp.run_search(phantom, algorithm="lse", mode="continuous", budget=6, seed=1, planner=dict(bogus=1))
    with pytest.raises(ConfigError, match="NaN"):
        pp.run_search(phantom, algorithm="lse", mode="continuous", budget=6, seed=1,
                      prior=np.full((50, 50), np.nan), planner=FAST)


def test_reproducible(phantom):
    a = pp.run_search(phantom, algorithm="ei", mode="continuous", budget=8, seed=4, planner=FAST)
    b = pp.run_search(phantom, algorithm="ei", mode="continuous", budget=8, seed=4, planner=FAST)
    np.testing.assert_array_equal(a.path, b.path)


def test_benchmarks_smoke():
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "plan_time.py"), "--quick"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert '"benchmark": "plan_time"' in out.stdout.strip().splitlines()[-1]


@pytest.mark.slow
def test_recall_benchmark_quick():
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "recall_continuous.py"), "--quick"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert '"violations": 0' in out.stdout.strip().splitlines()[-1]


def test_replan_every_executes_at_most_k_measurements_per_plan():
    """Receding horizon: each executed plan holds at most `replan_every` measurements, and
    they add up to the budget (the start measurement first)."""
    seen = {}
    ph = pp.Phantom.load("2tumors")
    pp.run_search(ph, "aas", mode="continuous", budget=11, seed=3, planner={"replan_every": 2},
               callback=lambda st: seen.setdefault("state", st))
    plans = seen["state"].plans
    assert all(p.times.size <= 2 for p in plans)
    assert 1 + sum(p.times.size for p in plans) == 11
    assert len(plans) == 5


def test_replan_every_rejects_bad_values():
    with pytest.raises(ConfigError, match="replan_every"):
        pp.run_search(pp.Phantom.load("2tumors"), "aas", mode="continuous", budget=5, seed=0,
                   planner={"replan_every": 0})


def test_planner_presets_and_the_default_by_budget_kind(phantom):
    """"paper" is the field defaults (5 x 1 s, 1 Hz, time score, whole plans); "dense"
    measures 5 times a second, scores coverage and re-plans half-way; a time budget plans with "dense" unless told otherwise, a measurement budget with "paper"."""
    from palpation.options import PlannerOptions
    from palpation.search import prepare_search

    assert PlannerOptions.preset("paper") == PlannerOptions()
    dense = PlannerOptions.preset("dense", n_samples=200)
    assert dense.measure_rate == 5.0 and dense.n_samples == 200
    assert (dense.score, dense.rate_offset, dense.replan_every) == ("coverage_rate", 5.0, 25)
    assert (PlannerOptions().score, PlannerOptions().replan_every) == ("time", None)
    assert PlannerOptions.coerce({"preset": "dense", "v_max": 0.01}).v_max == 0.01
    with pytest.raises(ConfigError, match="preset"):
        PlannerOptions.coerce("fastest")
    st, _ = prepare_search(phantom, "aas", "continuous", None, 0, time_budget=30.0)
    assert st.options.planner.measure_rate == 5.0
    st, _ = prepare_search(phantom, "aas", "continuous", 10, 0)
    assert st.options.planner == PlannerOptions()


def test_time_model_plan_overhead_is_paid_once_per_plan(phantom):
    tm = {"palpation_speed": 0.01, "probe_cycle": 1.0, "plan_overhead": 2.0, "contact_overhead": 0.5}
    res = pp.run_search(phantom, "unc", mode="continuous", budget=11, seed=0, planner=FAST, time_model=tm)
    # start probe, then two whole plans of 5 samples, the first pressing in after the
    # probe, the second continuing it: 1 s + 0.5 s + 2 x (2 s + arc / v)
    arcs = np.linalg.norm(np.diff(res.path, axis=0), axis=1).sum()
    assert res.robot_time == pytest.approx(1.0 + 0.5 + 2 * 2.0 + arcs / 0.01, rel=1e-9)
    # the first measurement: after the probe, the indentation and half the plan overhead
    first = res.t[1]
    assert first > 1.0 + 0.5 + 1.0


def test_raster_baseline_covers_its_lines(phantom):
    """The raster's executed path runs along every line v = k spacing (within the margin),
    each from one side of the chart to the other, in alternating directions, and its
    measurements lie on it at the measure rate."""
    from palpation.raster import RasterPlanner, raster_lines

    sp, margin = 0.02, 0.005
    lines = raster_lines(phantom.extent, sp, margin)
    assert np.allclose(lines[:, 0, 1], margin + sp * np.arange(len(lines)))
    assert np.all(lines[::2, 0, 0] < lines[::2, 1, 0]) and np.all(lines[1::2, 0, 0] > lines[1::2, 1, 0])
    ext = np.array(phantom.extent)
    length = len(lines) * (ext[0] - 2 * margin) + (len(lines) - 1) * sp
    v = 0.01
    res = pp.run_search(phantom, "unc", mode="continuous", time_budget=1.0 + length / v + 1e-6, seed=0,
                        planner={"kind": "raster", "line_spacing": sp, "domain_margin": margin,
                                 "v_max": v, "measure_rate": 2.0},
                        time_model={"palpation_speed": v, "probe_cycle": 1.0})
    path = res.path
    assert np.allclose(path[0], [margin, margin])
    for (a, b) in lines:                       # every line is in the executed path, end to end
        on = np.abs(path[:, 1] - a[1]) < 1e-9
        assert on.any() and path[on, 0].min() <= margin + 1e-9 and path[on, 0].max() >= ext[0] - margin - 1e-9
    d = np.min(np.linalg.norm(res.points[:, None] - path[None], axis=2), axis=1)
    assert d.max() < v / 20 + 1e-9            # measurements on the path (dense drawing at 20 Hz)
    assert len(res.points) == pytest.approx(1 + length / v * 2.0, abs=len(lines) + 2)
    assert RasterPlanner(phantom.extent, sp, margin=margin).first_point.tolist() == [margin, margin]

"""run_search in discrete mode: shapes, monotone recall, reproducibility, determinism
without noise, the measurements themselves, and typed errors for bad input."""
import numpy as np

import palpation as pp
import pytest

from palpation import ConfigError, Phantom, run_search
from palpation.algorithms import ALGORITHMS
from palpation.metrics import precision, recall
from palpation.search import prepare_search

BUDGET = 6


@pytest.fixture(scope="module")
def phantom():
    return Phantom.random(0)


@pytest.fixture(scope="module")
def runs(phantom):
    return {a: run_search(phantom, a, budget=BUDGET, seed=3, candidates=(20, 15)) for a in ALGORITHMS}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_runs_and_returns_budget_long_arrays(runs, algorithm):
    r = runs[algorithm]
    assert r.algorithm == algorithm and r.mode == "discrete"
    assert r.recall.shape == r.precision.shape == r.values.shape == (BUDGET,)
    assert r.points.shape == (BUDGET, 2)
    assert r.estimate.shape == r.variance.shape == r.grid.shape == (15, 20)
    assert r.found.shape == r.truth.shape == (len(r.regions),) == (100,)
    assert np.all((r.recall >= 0) & (r.recall <= 1)) and np.all((r.precision >= 0) & (r.precision <= 1))
    assert np.all(np.diff(r.recall) >= 0), "reported regions must stay reported"
    assert r.recall[-1] == recall(r.found, r.truth)
    assert r.precision[-1] == precision(r.found, r.truth)
    assert 0.0 <= r.f1 <= 1.0
    assert r.settings["budget"] == BUDGET and r.settings["seed"] == 3
    # every probe after the random start is a candidate node
    pts = r.grid.points
    for p in r.points[1:]:
        assert np.min(np.abs(pts - p).sum(axis=1)) == 0.0
    assert np.all(r.variance >= 0) and np.all(r.variance <= 1.0 + 1e-12)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_reproducible_with_the_same_seed(phantom, algorithm):
    a = run_search(phantom, algorithm, budget=5, seed=11, candidates=(12, 12))
    b = run_search(phantom, algorithm, budget=5, seed=11, candidates=(12, 12))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.recall, b.recall)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    c = run_search(phantom, algorithm, budget=5, seed=12, candidates=(12, 12))
    assert not np.array_equal(a.points[0], c.points[0])         # another random start


@pytest.mark.parametrize("algorithm", ["aas", "lse", "unc", "ei"])
def test_noise_free_search_is_deterministic_whatever_the_seed(phantom, algorithm):
    kw = dict(budget=6, candidates=(12, 12), force_noise_sd=0.0, position_sd=0.0, start=(0.05, 0.07))
    a = run_search(phantom, algorithm, seed=1, **kw)
    b = run_search(phantom, algorithm, seed=2, **kw)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    np.testing.assert_allclose(a.points[0], [0.05, 0.07])
    # noise-free probes read the phantom itself
    np.testing.assert_allclose(a.values, phantom.value_at(a.points), rtol=1e-12)


def test_noisy_probes_scatter_around_the_phantom(phantom):
    r = run_search(phantom, "unc", budget=40, seed=5, candidates=(12, 12))
    err = r.values - phantom.value_at(r.points)
    # sd of one estimate: 0.03 N / sqrt(sum (d - mean d)^2) / 300 N/m per unit, about 0.037
    assert np.abs(err).max() < 0.2
    assert 0.015 < err.std() < 0.07


def test_position_noise_runs_and_is_reproducible(phantom):
    kw = dict(budget=5, candidates=(12, 12), position_sd=0.002, seed=4)
    a, b = run_search(phantom, "aas", **kw), run_search(phantom, "aas", **kw)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.settings["position_sd"] == 0.002


def test_mean_ground_truth_rule(phantom):
    r = run_search(phantom, "unc", budget=2, seed=0, ground_truth="mean", candidates=(8, 8))
    np.testing.assert_array_equal(r.truth, r.regions.mean_of(phantom.values, phantom.grid.x,
                                                             phantom.grid.y) > 1.0)


def test_callback_sees_every_measurement(phantom):
    seen = []
    run_search(phantom, "ei", budget=4, seed=0, candidates=(8, 8), callback=lambda s: seen.append(s.n))
    assert seen == [1, 2, 3, 4]


def test_default_candidates_are_the_phantom_grid():
    ph = Phantom.load("2tumors")
    r = run_search(ph, "unc", budget=2, seed=0)
    assert r.estimate.shape == ph.values.shape == (51, 51)


# -- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("budget", [0, -1, 2.5, True, "10"])
def test_bad_budget(phantom, budget):
    with pytest.raises(ConfigError, match="budget"):
        run_search(phantom, "aas", budget=budget)


def test_unknown_algorithm(phantom):
    with pytest.raises(ConfigError, match="unknown algorithm") as e:
        run_search(phantom, "gradient", budget=3)
    assert all(a in str(e.value) for a in ALGORITHMS)


def test_unknown_option_lists_valid_ones(phantom):
    with pytest.raises(ConfigError, match="unknown option") as e:
        run_search(phantom, "aas", budget=3, lenghtscale=0.01)
    msg = str(e.value)
    assert "lenghtscale" in msg and "valid options" in msg
    for name in ("lengthscale", "theta", "tau", "force_noise_sd", "regions"):
        assert name in msg


def test_unknown_acquisition_parameter(phantom):
    with pytest.raises(ConfigError, match="bad option"):
        run_search(phantom, "ei", budget=3, acquisition={"omega": 0.5})


def test_bad_mode(phantom):
    with pytest.raises(ConfigError, match="mode") as e:
        run_search(phantom, "aas", mode="continous", budget=3)
    assert "discrete" in str(e.value)


@pytest.mark.parametrize("theta", [0.3, 1.0, 1.2, -0.5])
def test_theta_out_of_range(phantom, theta):
    with pytest.raises(ConfigError, match="theta"):
        run_search(phantom, "aas", budget=3, theta=theta)


@pytest.mark.parametrize("start", [(-0.01, 0.05), (0.05, 0.2), (0.2, 0.0), (0.1,), (0.1, 0.1, 0.1)])
def test_start_outside_the_chart(phantom, start):
    with pytest.raises(ConfigError, match="start") as e:
        run_search(phantom, "aas", budget=3, start=start)
    assert "inside" in str(e.value)


def test_option_not_a_number(phantom):
    with pytest.raises(ConfigError, match="tau"):
        run_search(phantom, "aas", budget=3, tau="high")


def test_bad_ground_truth_rule(phantom):
    with pytest.raises(ConfigError, match="ground_truth"):
        run_search(phantom, "aas", budget=3, ground_truth="oracle")


def test_not_a_phantom():
    with pytest.raises(ConfigError, match="Phantom"):
        run_search(np.ones((5, 5)), "aas", budget=3)


def test_negative_force_noise(phantom):
    with pytest.raises(ConfigError, match="force_noise_sd"):
        run_search(phantom, "aas", budget=3, force_noise_sd=-0.1)


# -- bad input that is not yet caught with a typed error (core bugs, see reasons) ------------

def test_theta_not_a_number(phantom):
    with pytest.raises(ConfigError, match="theta"):
        run_search(phantom, "aas", budget=3, theta="high")


def test_start_nan(phantom):
    with pytest.raises(ConfigError, match="start"):
        run_search(phantom, "unc", budget=3, start=(np.nan, 0.01))


def test_empty_candidate_grid(phantom):
    with pytest.raises(ConfigError, match="candidates"):
        run_search(phantom, "unc", budget=3, candidates=(0, 5))


def test_negative_position_sd(phantom):
    with pytest.raises(ConfigError, match="position_sd"):
        run_search(phantom, "unc", budget=3, position_sd=-0.001)


def test_time_budget_stops_at_the_robot_time_and_t_is_the_time_model():
    """Discrete: each probe costs the transfer at transfer_speed plus the probe cycle;
    no measurement lies past the time budget, and the next probe would have."""
    ph = pp.Phantom.load("2tumors")
    tm = pp.TimeModel(probe_cycle=2.0, transfer_speed=0.02)
    res = run_search(ph, "aas", time_budget=40.0, seed=1, time_model=tm)
    moves = np.r_[0.0, np.linalg.norm(np.diff(res.points, axis=0), axis=1)] / 0.02 + 2.0
    np.testing.assert_allclose(res.t, np.cumsum(moves), rtol=1e-12)
    assert res.t[-1] <= 40.0 and len(res.t) >= 5
    assert res.robot_time > 40.0 or res.robot_time == res.t[-1]


def test_time_budget_continuous_uses_the_palpation_speed():
    ph = pp.Phantom.load("2tumors")
    from palpation.cem import CEMOptions
    v = 0.004
    res = run_search(ph, "unc", mode="continuous", time_budget=12.0, seed=0,
                     planner={"cem": CEMOptions(n_samples=100, n_iterations=3)},
                     time_model={"palpation_speed": v, "probe_cycle": 1.0})
    assert res.t[0] == 1.0 and np.all(np.diff(res.t) > 0) and res.t[-1] <= 12.0
    # between successive samples of a plan the tool travels at least the chord at speed v
    chord = np.linalg.norm(np.diff(res.points, axis=0), axis=1)
    assert np.all(np.diff(res.t) >= chord / v - 1e-9)


@pytest.mark.parametrize("mode", ["discrete", "continuous"])
def test_a_longer_time_budget_only_extends_the_search(mode):
    """The budget stops the search and changes nothing before it: the search to 2 T
    begins with the search to T, measurement for measurement (so time-to-find figures
    below T are the same whichever budget they were measured with)."""
    from palpation.cem import CEMOptions
    ph = pp.Phantom.load("2tumors")
    kw = {} if mode == "discrete" else {"planner": {"cem": CEMOptions(n_samples=100, n_iterations=3)}}
    tm = {"palpation_speed": 0.01, "probe_cycle": 1.5, "transfer_speed": 0.02}
    short = run_search(ph, "aas", mode, time_budget=10.0, seed=3, time_model=tm, **kw)
    long = run_search(ph, "aas", mode, time_budget=20.0, seed=3, time_model=tm, **kw)
    k = len(short.t)
    assert len(long.t) > k and long.t[k] > 10.0 - 1e-12
    np.testing.assert_array_equal(long.t[:k], short.t)
    np.testing.assert_array_equal(long.points[:k], short.points)
    np.testing.assert_array_equal(long.values[:k], short.values)
    np.testing.assert_array_equal(long.recall[:k], short.recall)


class _Scripted:
    """An executor whose k-th action has a scripted status (else the simulated tissue)."""

    def __init__(self, inner, script):
        self.inner, self.script, self.k = inner, script, 0

    @property
    def time(self):
        return self.inner.time

    def _do(self, fn, arg):
        st = self.script.get(self.k, "ok")
        self.k += 1
        if st == "ok":
            return fn(arg)
        return pp.Measurements.empty(self.time, st, f"scripted {st}")

    def probe(self, point):
        return self._do(self.inner.probe, point)

    def palpate(self, plan):
        return self._do(self.inner.palpate, plan)


@pytest.mark.parametrize("mode", ["discrete", "continuous"])
def test_failed_actions_are_kept_and_an_abort_ends_the_search_with_its_data(mode):
    from palpation.cem import CEMOptions
    from palpation.loop import run_loop
    from palpation.search import phantom_executor, prepare_search, search_result

    ph = pp.Phantom.load("2tumors")
    kw = {"planner": {"cem": CEMOptions(n_samples=100, n_iterations=3)}} if mode == "continuous" else {}
    state, start = prepare_search(ph, "aas", mode, 40, 0, **kw)
    ex = _Scripted(phantom_executor(state), {1: "stopped", 2: "unreachable", 3: "missed", 5: "aborted"})
    run_loop(state, ex, start)
    res = search_result(state, ex.time)
    n_ok = 2 if mode == "discrete" else 1 + 5        # actions 0 and 4 measured (a plan has 5 samples)
    assert len(res.values) == n_ok < 40
    assert [e[1] for e in res.extra["events"]] == ["stopped", "unreachable", "missed", "aborted"]
    if mode == "discrete":                            # a failed probe point is not asked for again
        assert len({tuple(p) for p in res.points}) == len(res.points)


# -- every numeric option finite and in range; memory; obstacles in discrete mode ------------

NON_FINITE = [float("nan"), float("inf"), -float("inf")]
NUMERIC_OPTIONS = ["tau", "theta", "lengthscale", "signal_sd", "noise_sd", "force_noise_sd", "depth",
                   "position_sd", "tip_radius"]
PLANNER_NUMBERS = ["line_spacing", "v_min", "v_max", "w_max", "n_primitives", "primitive_duration",
                   "measure_rate", "n_samples", "n_iterations", "n_components", "replan_every", "decay", "eta",
                   "score_rate", "dense_rate", "terminal_margin", "clearance_resolution", "domain_margin",
                   "coverage_radius", "rate_offset"]


@pytest.mark.parametrize("bad", NON_FINITE)
@pytest.mark.parametrize("name", NUMERIC_OPTIONS)
def test_a_non_finite_option_is_refused_by_name(phantom, name, bad):
    with pytest.raises(ConfigError, match=name):
        run_search(phantom, "aas", budget=3, **{name: bad})


@pytest.mark.parametrize("bad", NON_FINITE)
@pytest.mark.parametrize("name", PLANNER_NUMBERS)
def test_a_non_finite_planner_option_is_a_config_error(phantom, name, bad):
    with pytest.raises(ConfigError, match=name):
        run_search(phantom, "aas", mode="continuous", budget=3, planner={name: bad})


@pytest.mark.parametrize("bad", NON_FINITE)
@pytest.mark.parametrize("option", ["regions", "candidates"])
def test_a_non_finite_grid_size_is_a_config_error(phantom, option, bad):
    with pytest.raises(ConfigError, match=option):
        run_search(phantom, "aas", budget=3, **{option: (bad, 5)})


@pytest.mark.parametrize("algorithm, key", [("aas", "exploration"), ("lse", "beta"), ("lse", "eps"),
                                            ("ei", "xi")])
def test_a_non_finite_acquisition_parameter_is_refused(phantom, algorithm, key):
    with pytest.raises(ConfigError, match=key):
        run_search(phantom, algorithm, budget=3, acquisition={key: float("nan")})


def test_huge_regions_are_refused_before_anything_is_allocated():
    import tracemalloc

    ph = Phantom.load("2tumors")
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="memory") as e:
            run_search(ph, "aas", budget=3, regions=(1000, 1000))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6                                   # bytes: nothing of the ~130 GB was allocated
    msg = str(e.value)
    # 1e6 regions x 2601 candidates x 50 B, plus 1e6 x 8 x (64 + 4 x 102) B, in GB
    assert f"about {(1e6 * 2601 * 50 + 1e6 * 8 * (64 + 4 * 102)) / 1e9:.3g} GB" in msg
    assert "limit" in msg and "(1000, 1000)" in msg


def test_the_suggested_tiling_fits_the_limit_and_one_more_does_not(monkeypatch):
    import re

    import palpation.search as search

    ph = Phantom.load("2tumors")
    limit = search.estimate_memory(ph, "aas", (12, 12)) + 1.0
    monkeypatch.setattr(search, "memory_limit", lambda: limit)
    with pytest.raises(ConfigError, match=r"at most about \(12, 12\)") as e:
        run_search(ph, "aas", budget=1, regions=(13, 13))
    assert re.search(r"limit of [0-9.]+ GB", str(e.value))
    assert len(run_search(ph, "aas", budget=1, regions=(12, 12)).recall) == 1


@pytest.mark.parametrize("algorithm, small, large, per_region", [
    ("aas", (10, 10), (40, 40), False),     # the (region, candidate) look-ahead
    ("unc", (100, 100), (200, 200), True),  # a few kB per region
])
def test_memory_estimate_bounds_the_measured_growth(algorithm, small, large, per_region):
    """Peak bytes traced while building the search and scoring once grow with the regions
    at most as fast as the estimate says, and at least 2/3 as fast. A long length-scale
    keeps every AAS pair live (the worst case of the scoring temporaries)."""
    import tracemalloc

    from palpation.search import estimate_memory

    ph = Phantom.load("2tumors")
    cand = (10, 10) if per_region else None
    peaks = []
    for regions in (small, large):
        tracemalloc.start()
        try:
            state, _ = prepare_search(ph, algorithm, "discrete", 3, 0, regions=regions, candidates=cand,
                                      lengthscale=0.1)
            state.acquisition.scores()
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        del state
    measured = peaks[1] - peaks[0]
    model = estimate_memory(ph, algorithm, large, cand) - estimate_memory(ph, algorithm, small, cand)
    assert measured <= model <= 1.5 * measured


def _band_start(ph, centre, radius):
    """A chart point inside radius of centre whose nearest candidate lies outside it."""
    pts = ph.grid.points
    rng = np.random.default_rng(0)
    a, r = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(radius - 8e-4, radius - 1e-5, 4000)
    cand = centre + np.c_[r * np.cos(a), r * np.sin(a)]
    near = np.argmin(((cand[:, None, :] - pts[None]) ** 2).sum(-1), axis=1)
    ok = np.linalg.norm(pts[near] - centre, axis=1) >= radius
    return cand[np.flatnonzero(ok)[0]]


def test_discrete_probes_never_enter_an_obstacle_not_even_the_first():
    from palpation import InfeasiblePlanError
    from palpation.obstacles import Disc

    ph = Phantom.load("2tumors")
    c, rad, tip = np.array([0.04, 0.04]), 0.02, 0.002
    obstacles = [Disc(tuple(c), rad)]
    for seed in range(12):
        res = run_search(ph, "unc", budget=4, seed=seed, obstacles=obstacles, tip_radius=tip)
        assert np.all(np.linalg.norm(res.points - c, axis=1) >= rad + tip - 1e-12), seed
    start = _band_start(ph, c, rad + tip)                 # its nearest candidate is clear, it is not
    with pytest.raises(InfeasiblePlanError, match="restricted"):
        run_search(ph, "unc", budget=2, obstacles=obstacles, tip_radius=tip, start=start)
    assert run_search(ph, "unc", budget=1, tip_radius=tip, start=start).points[0] == pytest.approx(start)


def test_the_ground_truth_is_the_phantoms_whatever_length_scale_the_belief_assumes():
    """A belief with a wider length-scale than the phantom's is scored against the same
    truth: the suite's rule on the phantom's own hint (here the closed-form grid GP with
    the hint's kernel), not a truth its own kernel chose."""
    from palpation.kernel import SEKernel
    from palpation.metrics import true_regions
    from palpation.regions import Regions
    ph = Phantom.random(3)                                           # hint 15 mm
    wide = run_search(ph, "aas", budget=3, seed=0, lengthscale=0.04)
    own = run_search(ph, "aas", budget=3, seed=0)
    expect = true_regions(ph.values, ph.grid, Regions.tile(ph.extent, (10, 10)), 1.0, 0.8, "gp",
                          SEKernel(ph.lengthscale_hint, 1.0), 0.01)
    wider_truth = true_regions(ph.values, ph.grid, Regions.tile(ph.extent, (10, 10)), 1.0, 0.8, "gp",
                               SEKernel(0.04, 1.0), 0.01)
    assert not np.array_equal(expect, wider_truth)                    # the case tells them apart
    np.testing.assert_array_equal(wide.truth, expect)
    np.testing.assert_array_equal(own.truth, expect)


def test_the_ground_truth_keeps_the_papers_signal_and_noise_sd_whatever_the_beliefs():
    """A belief given signal sd 0.5 and noise sd 0.1 is scored against the truth of the
    paper's GP (signal sd 1, noise sd 0.01): on the bundled map the belief's own GP would
    make 35 true regions, the paper's 34."""
    from palpation.kernel import SEKernel
    from palpation.metrics import true_regions
    from palpation.regions import Regions
    ph = Phantom.load("2tumors")
    r = Regions.tile(ph.extent, (10, 10))
    expect = true_regions(ph.values, ph.grid, r, 1.0, 0.8, "gp", SEKernel(ph.lengthscale_hint, 1.0), 0.01)
    own = true_regions(ph.values, ph.grid, r, 1.0, 0.8, "gp", SEKernel(ph.lengthscale_hint, 0.5), 0.1)
    assert (expect.sum(), own.sum()) == (34, 35)                     # the case tells them apart
    res = run_search(ph, "unc", budget=1, seed=0, signal_sd=0.5, noise_sd=0.1)
    np.testing.assert_array_equal(res.truth, expect)


def test_final_found_is_the_final_beliefs_claim_refit_from_the_data_in_batch():
    """`final_found` is what a GP conditioned on the search's measurements in one solve
    (the kernel with each measurement's position sd, brute force) says at the end; the
    regions once held found and then not stay in `found` only (the case has two)."""
    from scipy.special import ndtr

    from palpation.kernel import SEKernel
    ph = Phantom.load("2tumors")
    r = run_search(ph, "aas", "continuous", seed=0, time_budget=20, time_model={"palpation_speed": 0.015})
    k = SEKernel(ph.lengthscale_hint, 1.0)
    s = np.full(len(r.values), r.settings["position_sd"])
    K = k(r.points, r.points, s, s)
    K[np.diag_indices_from(K)] = 1.0 + 0.01 ** 2
    omega = k.region_cov(r.regions.lo, r.regions.hi, r.points, s)                  # (G, n)
    mu = omega @ np.linalg.solve(K, r.values)
    beta2 = k.region_var(r.regions.lo, r.regions.hi) - np.einsum("gi,gi->g", omega, np.linalg.solve(K, omega.T).T)
    np.testing.assert_array_equal(r.final_found, ndtr((mu - 1.0) / np.sqrt(beta2)) > 0.8)
    assert not (r.final_found & ~r.found).any() and (r.found & ~r.final_found).sum() == 2
    assert r.final_recall == recall(r.final_found, r.truth) and r.final_precision == precision(r.final_found, r.truth)
    assert r.final_precision > r.precision[-1]


def test_waits_record_the_compute_between_actions_and_t_waiting_adds_them():
    """A callback that sleeps 20 ms per measurement is compute between actions: every wait
    of a discrete search covers it, and t_waiting delays each measurement by the waits of
    the actions up to its own (an independent running sum over the probes)."""
    import time
    ph = pp.Phantom.load("2tumors")
    res = run_search(ph, "aas", budget=6, seed=2, callback=lambda state: time.sleep(0.02))
    waits = res.extra["waits"]
    assert [n for n, _ in waits] == [1, 2, 3, 4, 5]          # one wait before each probe after the first
    assert all(s >= 0.02 for _, s in waits)
    expected = res.t + np.r_[0.0, np.cumsum([s for _, s in waits])]
    np.testing.assert_allclose(res.t_waiting(), expected, rtol=0, atol=1e-12)


def test_t_waiting_of_a_continuous_search_is_the_clock_plus_its_plan_waits():
    from palpation.cem import CEMOptions
    ph = pp.Phantom.load("2tumors")
    res = run_search(ph, "unc", mode="continuous", time_budget=12.0, seed=0,
                     planner={"cem": CEMOptions(n_samples=100, n_iterations=3)})
    before = [n for n, _ in res.extra["waits"]]
    assert before[0] == 1 and np.all(np.diff(before) > 0)       # a wait before each plan
    assert len(before) == len(res.extra["plan_lengths"]) >= 2
    lag = res.t_waiting() - res.t
    assert lag[0] == 0.0 and np.all(np.diff(lag) >= 0)
    inside = [(n, s) for n, s in res.extra["waits"] if n < len(res.t)]   # the last plan may measure nothing in time
    for n, s in inside:                                          # jumps where a plan starts, only there
        np.testing.assert_allclose(lag[n] - lag[n - 1], s, rtol=0, atol=1e-12)
    assert np.count_nonzero(np.diff(lag)) == len(inside) >= 2

"""lengthscale="auto": the MAP objective against the log-densities written here with scipy,
the fit against a brute-force grid and a known length-scale, the batch rebuild of the
belief and of the acquisitions against the one-observation-at-a-time updates, and
run_search with "auto" (deterministic, fits on the schedule, ground truth of the hint)."""
import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

import palpation as pp
from palpation.aas import ActiveAreaSearch
from palpation.acquisition import Acquisition
from palpation.algorithms import ALGORITHMS, register_acquisition
from palpation.belief import Belief
from palpation.errors import ConfigError
from palpation.executor import PhantomExecutor
from palpation.gp import GaussianProcess
from palpation.grid import Grid
from palpation.hyper import HyperPrior, OnlineHyper
from palpation.loop import run_loop
from palpation.lse import LevelSetEstimation
from palpation.predictive import AveragedPredictive
from palpation.regions import Regions
from palpation.search import prepare_search
from palpation.sensing import Indenter
from palpation.suite import recommended_options, suite_phantom

EXTENT = (0.08, 0.06)
TOL = 1e-10


def ref_K(X, s, ls, sf, sn, c=0.0):
    """Girard SE kernel matrix written here: l'^2 = l^2 + s_i^2 + s_j^2 off the diagonal,
    sf^2 + sn^2 on it, plus c^2 everywhere (a constant mean of prior sd c)."""
    lp2 = ls ** 2 + np.add.outer(s ** 2, s ** 2)
    d2 = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    K = sf ** 2 * (ls ** 2 / lp2) * np.exp(-0.5 * d2 / lp2)
    np.fill_diagonal(K, sf ** 2 + sn ** 2)
    return K + c ** 2


def gp_draw(n, ls, seed, offset=0.3, sn=0.01):
    """n points uniform on EXTENT and a draw of offset + GP(0, SE(ls, sf=1)) + noise sn."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2)) * EXTENT
    K = ref_K(X, np.zeros(n), ls, 1.0, 0.0) + 1e-10 * np.eye(n)
    y = offset + np.linalg.cholesky(K) @ rng.standard_normal(n) + sn * rng.standard_normal(n)
    return X, y


def noisy_data(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2)) * EXTENT
    y = np.sin(60 * X[:, 0]) + np.cos(80 * X[:, 1]) + 0.05 * rng.standard_normal(n)
    s = rng.uniform(0, 0.001, n) * (rng.random(n) < 0.6)
    return X, y, s


def hyper(region_side=0.002):
    return OnlineHyper(HyperPrior.for_search(EXTENT, region_side, 1.0), 0.01)


# -- the objective and the fit --------------------------------------------------------------

def test_objective_is_the_negative_log_posterior():
    X, y, s = noisy_data(40, 0)
    h = hyper()
    p = h.prior
    for ls, sf in [(0.004, 0.3), (0.01, 1.0), (0.025, 2.5)]:
        ref = -multivariate_normal(np.zeros(40), ref_K(X, s, ls, sf, 0.01, p.mean_sd)).logpdf(y) \
            - norm.logpdf(math.log(ls), math.log(p.lengthscale.median), p.lengthscale.log_sd) \
            - norm.logpdf(math.log(sf), math.log(p.signal_sd.median), p.signal_sd.log_sd)
        got = h.objective(np.log([ls, sf]), X, y, s) + 20 * math.log(2 * math.pi)
        assert got == pytest.approx(ref, rel=1e-10)


def test_map_recovers_the_length_scale_and_beats_a_brute_force_grid():
    X, y = gp_draw(200, 0.012, 1)
    h = hyper()
    s = np.zeros(len(y))
    ls, sf = h.fit(X, y, s)
    assert ls == pytest.approx(0.012, rel=0.25)
    assert sf == pytest.approx(1.0, rel=0.5)
    lg = np.linspace(*h.prior.lengthscale.log_bounds, 41)
    sg = np.linspace(math.log(0.2), math.log(3.0), 25)
    vals = np.array([[h.objective(np.array([a, b]), X, y, s) for b in sg] for a in lg])
    i, j = np.unravel_index(np.argmin(vals), vals.shape)
    assert h.objective(np.log([ls, sf]), X, y, s) <= vals[i, j] + 1e-9
    assert abs(math.log(ls) - lg[i]) <= lg[1] - lg[0]
    assert abs(math.log(sf) - sg[j]) <= sg[1] - sg[0]


def test_a_flat_host_is_not_a_long_length_scale():
    """Host level 0.4 with a small texture and no inclusion: the host level and the
    nuisance signal sd explain it; the length-scale stays at the texture's scale."""
    X, y = gp_draw(30, 0.006, 2, offset=0.4)
    y = 0.4 + 0.03 * (y - 0.4)
    ls, sf = hyper().fit(X, y, np.zeros(30))
    assert ls < 0.015 and sf < 0.2


def test_prior_bounds_and_schedule():
    p = HyperPrior.for_search((0.08, 0.08), 0.008)
    assert (p.lengthscale.lo, p.lengthscale.median, p.lengthscale.hi) == pytest.approx((0.008, 0.01, 0.04))
    p = HyperPrior.for_search((0.08, 0.08), 0.04)               # 2 x 2 regions: median at the floor
    assert p.lengthscale.lo == p.lengthscale.median == pytest.approx(0.04)
    with pytest.raises(ConfigError, match="growth"):
        OnlineHyper(p, 0.01, growth=1.0)
    p = HyperPrior.for_search((0.08, 0.08), 0.008, 0.5, signal_sd_cap=2.0)
    assert (p.signal_sd.lo, p.signal_sd.median, p.signal_sd.hi) == pytest.approx((0.5 / 30, 0.5, 1.0))
    with pytest.raises(ConfigError, match="signal_sd_cap"):
        HyperPrior.for_search((0.08, 0.08), 0.008, 1.0, signal_sd_cap=0.5)


def test_signal_sd_cap_lets_a_draw_of_twice_the_amplitude_keep_its_length_scale():
    """A draw of sf 2 at l 12 mm: capped at sf 1 the fit buys the amplitude with a shorter
    length-scale; capped at 2 it finds sf near 2 and a length-scale nearer the truth."""
    X, y = gp_draw(80, 0.012, 5)
    y = 0.3 + 2.0 * (y - 0.3)
    fits = {cap: OnlineHyper(HyperPrior.for_search(EXTENT, 0.002, 1.0, cap), 0.01).fit(X, y, np.zeros(80))
            for cap in (1.0, 2.0)}
    assert fits[1.0][1] == pytest.approx(1.0) and 1.5 < fits[2.0][1] <= 2.0
    assert abs(math.log(fits[2.0][0] / 0.012)) < abs(math.log(fits[1.0][0] / 0.012))


@pytest.mark.parametrize("mode, cap", [("discrete", 2.0), ("continuous", 1.0)])
def test_search_uses_the_signal_sd_cap_of_its_mode(tumours, mode, cap):
    ph, opts = tumours
    state, _ = prepare_search(ph, "aas", mode, 10, 0, **{**opts, "lengthscale": "auto"})
    assert state.hyper.prior.signal_sd.hi == pytest.approx(cap * state.options.signal_sd)


# -- batch builds against incremental ones ----------------------------------------------------

@pytest.mark.parametrize("n0", [0, 17])
def test_add_many_equals_one_at_a_time(n0):
    X, y, s = noisy_data(60, 3)
    one = GaussianProcess([0.012, 0.009], 1.3, 0.02, capacity=8)
    for xi, yi, si in zip(X, y, s):
        one.add(xi, yi, si)
    blk = GaussianProcess([0.012, 0.009], 1.3, 0.02, capacity=8)
    for xi, yi, si in zip(X[:n0], y[:n0], s[:n0]):
        blk.add(xi, yi, si)
    u = blk.add_many(X[n0:], y[n0:], s[n0:])
    assert blk.n == 60 and u.lam.shape == (60 - n0, 60 - n0) and u.l.shape == (60 - n0, n0)
    np.testing.assert_allclose(blk.L, one.L, atol=TOL, rtol=0)
    np.testing.assert_allclose(blk.z, one.z, atol=TOL, rtol=0)
    np.testing.assert_array_equal(blk.X, X)


def test_add_many_on_a_singular_block_falls_back_to_floored_rank_one_updates():
    X = np.array([[0.01, 0.02], [0.01, 0.02], [0.03, 0.01]])        # a repeated point, no noise
    one = GaussianProcess(0.01, 1.0, 0.0)
    for xi, yi in zip(X, [1.0, 1.0, 0.5]):
        one.add(xi, yi)
    blk = GaussianProcess(0.01, 1.0, 0.0)
    blk.add_many(X, [1.0, 1.0, 0.5])
    np.testing.assert_array_equal(blk.L, one.L)
    np.testing.assert_array_equal(blk.z, one.z)


def incremental_belief(grid, regions, ls, sf, X, y, s):
    b = Belief(grid, regions, ls, sf, 0.01)
    aas = ActiveAreaSearch(b, tau=0.8, predictive="fixed")
    for xi, yi, si in zip(X, y, s):
        aas.observe(b.observe(xi, yi, si))
    return b, aas


def test_refit_and_rebuild_equal_the_incremental_state():
    grid, regions = Grid.over(EXTENT, (17, 13)), Regions.tile(EXTENT, (4, 3))
    X, y, s = noisy_data(50, 4)
    ref, ref_aas = incremental_belief(grid, regions, 0.011, 1.4, X, y, s)
    b, aas = incremental_belief(grid, regions, 0.005, 1.0, X[:45], y[:45], s[:45])
    b.refit(0.011, 1.4)
    aas.rebuild()
    for xi, yi, si in zip(X[45:], y[45:], s[45:]):       # incremental updates go on after a refit
        aas.observe(b.observe(xi, yi, si))
    assert b.kernel.signal_sd == 1.4 and np.all(b.kernel.lengthscale == 0.011)
    for got, want in [(b.gp.L, ref.gp.L), (b.gp.z, ref.gp.z), (b.post.Q, ref.post.Q),
                      (b.post.mean, ref.post.mean), (b.post.var, ref.post.var),
                      (b.region_post.W, ref.region_post.W), (b.region_post.mu, ref.region_post.mu),
                      (b.region_post.beta2, ref.region_post.beta2), (aas.C, ref_aas.C)]:
        np.testing.assert_allclose(got, want, atol=TOL, rtol=0)
    np.testing.assert_allclose(aas.scores(), ref_aas.scores(), atol=1e-6)   # float32 look-ahead


def test_averaged_predictive_in_batch_equals_one_at_a_time():
    grid = Grid.over(EXTENT, (15, 11))
    X, y, s = noisy_data(40, 5)
    one = AveragedPredictive(grid, 0.008, 1.0, 0.02, prune=0.0)
    for xi, yi, si in zip(X, y, s):
        one.observe(xi, yi, si)
    blk = AveragedPredictive(grid, 0.008, 1.0, 0.02, prune=0.0)
    blk.observe_many(X, y, s)
    np.testing.assert_allclose(blk.weights, one.weights, atol=TOL, rtol=0)
    np.testing.assert_allclose(blk.mean, one.mean, atol=TOL, rtol=0)
    np.testing.assert_allclose(blk.var, one.var, atol=TOL, rtol=0)
    pruned = AveragedPredictive(grid, 0.008, 1.0, 0.02)          # default prune: fewer models, same mixture
    pruned.observe_many(X, y, s)
    assert len(pruned.gps) < len(one.gps)
    np.testing.assert_allclose(pruned.mean, one.mean, atol=1e-6)


def test_lse_rebuild_restarts_from_the_refit_band():
    grid, regions = Grid.over(EXTENT, (9, 7)), Regions.tile(EXTENT, (2, 2))
    X, y, s = noisy_data(12, 6)
    b = Belief(grid, regions, 0.004)
    lse = LevelSetEstimation(b)
    for xi, yi, si in zip(X, y, s):
        lse.observe(b.observe(xi, yi, si))
    b.refit(0.015, 1.0)
    lse.rebuild()
    half = 3.0 * b.post.sd
    np.testing.assert_array_equal(lse.lo, b.post.mean - half)
    np.testing.assert_array_equal(lse.hi, b.post.mean + half)


# -- run_search ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tumours():
    ph = suite_phantom("tumours", 1000)
    return ph, recommended_options("tumours", ph)


def test_run_search_auto_is_deterministic_records_fits_and_keeps_the_hint_truth(tumours):
    ph, opts = tumours
    auto = {**opts, "lengthscale": "auto"}
    a = pp.run_search(ph, "aas", budget=30, seed=4, **auto)
    b = pp.run_search(ph, "aas", budget=30, seed=4, **auto)
    hint = pp.run_search(ph, "aas", budget=5, seed=4, **{**opts, "lengthscale": None})
    for k in ("recall", "points", "values", "estimate", "variance"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.truth, hint.truth)
    fits = a.extra["lengthscale_fits"]
    assert [n for n, _, _ in fits] == [5, 8, 12, 18, 27]
    assert fits == b.extra["lengthscale_fits"]
    lo, hi = 0.008, 0.04                                       # 10 x 10 regions on 80 mm
    assert all(lo <= ls <= hi and sf > 0 for _, ls, sf in fits)
    assert a.settings["lengthscale"] == "auto"
    assert a.extra["lengthscale_final"] == fits[-1][1]
    assert "lengthscale_fits" not in hint.extra


def test_continuous_auto_search_ends_consistent_with_its_final_length_scale(tumours):
    """After the search (refits, then rank-1 updates), the belief and the AAS C equal a
    belief built one observation at a time at the final length-scale."""
    ph, opts = tumours
    state, start = prepare_search(ph, "aas", "continuous", 40, 2, **{**opts, "lengthscale": "auto",
                                                                      "candidates": (21, 21)})
    ex = PhantomExecutor(ph, Indenter(), state.rng, state.position_sd, state.options.time_model)
    run_loop(state, ex, start)
    assert len(state.hyper.fits) >= 2
    b = state.belief
    ref, ref_aas = incremental_belief(b.grid, b.regions, state.hyper.lengthscale, 1.0,
                                      b.gp.X, b.gp.y, b.gp.position_sd)
    np.testing.assert_allclose(b.post.mean, ref.post.mean, atol=1e-9, rtol=0)
    np.testing.assert_allclose(b.region_post.mu, ref.region_post.mu, atol=1e-9, rtol=0)
    np.testing.assert_allclose(state.acquisition.C, ref_aas.C, atol=1e-9, rtol=0)


@pytest.mark.parametrize("algorithm", sorted(set(ALGORITHMS) & {"aas", "lse", "unc", "ei", "random"}))
def test_every_builtin_acquisition_follows_refits(algorithm, tumours):
    ph, opts = tumours
    res = pp.run_search(ph, algorithm, budget=9, seed=1, **{**opts, "lengthscale": "auto", "candidates": (15, 15)})
    assert len(res.recall) == 9 and [n for n, _, _ in res.extra["lengthscale_fits"]] == [5, 8]


class _Stateful(Acquisition):
    name = "stateful_no_rebuild"

    def _update(self, obs):
        pass

    def scores(self):
        return np.zeros(len(self.belief.grid))


def test_an_acquisition_with_state_but_no_rebuild_is_refused_up_front(tumours):
    ph, opts = tumours
    register_acquisition(_Stateful.name, _Stateful, replace=True)
    try:
        with pytest.raises(ConfigError, match="rebuild"):
            pp.run_search(ph, _Stateful.name, budget=3, **{**opts, "lengthscale": "auto"})
    finally:
        ALGORITHMS.pop(_Stateful.name)


@pytest.mark.parametrize("bad", ["foo", -0.01, 0.0, float("nan"), True, [0.01, 0.02]])
def test_bad_lengthscale_names_the_option_and_what_it_accepts(bad, tumours):
    ph, _ = tumours
    with pytest.raises(ConfigError, match=r"'lengthscale'.*positive number of metres.*None.*'auto'"):
        pp.run_search(ph, budget=2, lengthscale=bad)

"""Gaussian-mixture cross-entropy: known optima, EM against closed forms, bounds, infeasibility."""
import numpy as np
import pytest

from palpation.cem import CEMOptions, CrossEntropyOptimizer, GaussianMixture, weighted_em_step
from palpation.errors import ConfigError, InfeasiblePlanError


def bowl(center, scale):
    return lambda z: np.sum(((z - center) / scale) ** 2, axis=1)


def test_quadratic_bowl_optimum():
    lo, hi = np.array([0.0, -1.0, 1e-4, -0.3]), np.array([1.0, 1.0, 5e-3, 0.3])
    star = np.array([0.3, -0.55, 3.1e-3, 0.12])
    opt = CrossEntropyOptimizer(lo, hi, CEMOptions(n_samples=400, n_iterations=30, n_components=1))
    res = opt.minimize(bowl(star, hi - lo), rng=0)
    np.testing.assert_allclose((res.x - star) / (hi - lo), 0.0, atol=2e-3)
    assert res.cost < 1e-4
    assert np.all(np.diff(res.best_per_iteration) <= 0)        # best-so-far never gets worse


def bimodal(z):
    # broad shallow mode at (-0.5, -0.5), value 0; narrow deeper mode at (0.6, 0.6), value -1
    a = np.sum((z - (-0.5)) ** 2, axis=1) / 0.3 ** 2
    b = -1.0 + np.sum((z - 0.6) ** 2, axis=1) / 0.1 ** 2
    return np.minimum(a, b)


def test_bimodal_two_components_find_the_better_mode():
    lo, hi = -np.ones(2), np.ones(2)
    found = {}
    for K in (1, 2):
        # plain CE indicator weights, so that only the mixture makes the difference
        opt = CrossEntropyOptimizer(lo, hi, CEMOptions(n_samples=300, n_iterations=15, n_components=K,
                                                       em_steps=3, elite_temperature=np.inf))
        res = [opt.minimize(bimodal, rng=seed) for seed in range(40)]
        good = [r for r in res if r.cost < -0.99]
        for r in good:
            np.testing.assert_allclose(r.x, [0.6, 0.6], atol=1e-2)
        found[K] = len(good)
    # the deep mode covers < 1 % of the box: one Gaussian mostly collapses on the broad mode
    assert found[2] >= 30 and found[1] <= 15, found


def test_optimum_on_the_bound_is_approached_without_samples_on_it():
    lo, hi = np.zeros(3), np.ones(3)
    opt = CrossEntropyOptimizer(lo, hi, CEMOptions(n_samples=300, n_iterations=20, n_components=2))
    seen = []

    def cost(z):
        seen.append(z.copy())
        return -z.sum(axis=1)

    res = opt.minimize(cost, rng=1)
    assert np.all(res.x > 0.95)
    allz = np.concatenate(seen)
    assert np.all((allz > lo) & (allz < hi))                   # the bijection never reaches the bound


def test_initial_samples_do_not_pile_on_the_bounds():
    opt = CrossEntropyOptimizer(np.zeros(4), np.ones(4))
    rng = np.random.default_rng(0)
    z = opt.to_box(opt.initial_mixture(rng).sample(20000, rng))
    # clipping a N(0.5, 0.5) would put ~16 % of the mass exactly on each bound
    assert np.mean(z < 1e-3) < 0.01 and np.mean(z > 1 - 1e-3) < 0.01
    inner = z[np.all((z > 1e-3) & (z < 1 - 1e-3), axis=1)]
    np.testing.assert_allclose(opt.to_box(opt.from_box(inner)), inner, atol=1e-12)


def test_weighted_em_single_component_is_weighted_mean_and_covariance():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3)) @ np.array([[1, 0.3, 0], [0, 2, 0.1], [0, 0, 0.5]])
    w = rng.uniform(0.1, 1.0, 50)
    gm = GaussianMixture(np.ones(1), np.zeros((1, 3)), np.eye(3)[None])
    new = weighted_em_step(gm, x, w, reg=1e-6)
    mu = (w[:, None] * x).sum(0) / w.sum()
    cov = ((x - mu).T * w) @ (x - mu) / w.sum()
    np.testing.assert_allclose(new.means[0], mu, atol=1e-12)
    np.testing.assert_allclose(new.covs[0], cov + 1e-6 * np.eye(3), atol=1e-12)


def weighted_loglik(gm, x, w):
    lp = gm.log_component_densities(x)
    m = lp.max(axis=1)
    return np.sum(w * (m + np.log(np.exp(lp - m[:, None]).sum(axis=1))))


def test_weighted_em_increases_the_weighted_likelihood_and_separates_clusters():
    rng = np.random.default_rng(1)
    x = np.vstack([rng.normal([-3, 0], 0.5, (60, 2)), rng.normal([3, 1], 0.3, (40, 2))])
    w = rng.uniform(0.5, 1.0, 100)
    gm = GaussianMixture(np.array([0.5, 0.5]), np.array([[-1.0, 0.0], [1.0, 0.0]]), np.repeat(np.eye(2)[None] * 4, 2, 0))
    ll = [weighted_loglik(gm, x, w)]
    for _ in range(15):
        gm = weighted_em_step(gm, x, w, reg=1e-9)
        ll.append(weighted_loglik(gm, x, w))
    assert np.all(np.diff(ll) >= -1e-9)
    np.testing.assert_allclose(gm.means[0], (w[:60, None] * x[:60]).sum(0) / w[:60].sum(), atol=1e-6)
    np.testing.assert_allclose(gm.means[1], (w[60:, None] * x[60:]).sum(0) / w[60:].sum(), atol=1e-6)
    np.testing.assert_allclose(gm.weights, [w[:60].sum() / w.sum(), w[60:].sum() / w.sum()], atol=1e-6)


def test_reproducible_with_seed():
    opt = CrossEntropyOptimizer(-np.ones(3), np.ones(3), CEMOptions(n_samples=100, n_iterations=5))
    f = bowl(np.array([0.1, 0.2, -0.3]), 1.0)
    a, b, c = opt.minimize(f, rng=7), opt.minimize(f, rng=np.random.default_rng(7)), opt.minimize(f, rng=8)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)


def test_infeasible_samples_never_returned_and_all_infeasible_raises():
    opt = CrossEntropyOptimizer(-np.ones(2), np.ones(2), CEMOptions(n_samples=200, n_iterations=8))

    def cost(z):  # the unconstrained optimum (0, 0) is infeasible: disc of radius 0.5 forbidden
        c = np.sum(z ** 2, axis=1)
        return np.where(c < 0.25, np.inf, c)

    res = opt.minimize(cost, rng=0)
    assert np.isfinite(res.cost) and np.sum(res.x ** 2) >= 0.25
    assert res.cost < 0.26
    with pytest.raises(InfeasiblePlanError, match="no feasible"):
        opt.minimize(lambda z: np.full(len(z), np.inf), rng=0)
    # NaN costs are treated as infeasible
    with pytest.raises(InfeasiblePlanError):
        opt.minimize(lambda z: np.full(len(z), np.nan), rng=0)


def test_warm_start_is_scored_first():
    opt = CrossEntropyOptimizer(-np.ones(2), np.ones(2), CEMOptions(n_samples=50, n_iterations=2))
    star = np.array([0.3, -0.4])
    res = opt.minimize(bowl(star, 1.0), rng=0, warm_start=star)
    assert res.cost <= 1e-12


@pytest.mark.parametrize("kw", [dict(n_samples=0), dict(elite_fraction=0.0), dict(elite_fraction=1.5),
                                dict(smoothing=0.0), dict(n_components=2.5), dict(init_sd=-1.0),
                                dict(elite_temperature=0.0)])
def test_bad_options(kw):
    with pytest.raises(ConfigError):
        CEMOptions(**kw)


def test_bad_bounds_and_cost_shape():
    with pytest.raises(ConfigError):
        CrossEntropyOptimizer([0, 1], [1, 1])
    opt = CrossEntropyOptimizer([0.0], [1.0], CEMOptions(n_samples=10, n_iterations=1))
    with pytest.raises(ConfigError, match="one value per sample"):
        opt.minimize(lambda z: np.zeros(3), rng=0)


def test_log_component_densities_are_scipys_weighted_log_pdfs():
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(3)
    K, d = 3, 4
    A = rng.normal(size=(K, d, d))
    gm = GaussianMixture(np.array([0.2, 0.5, 0.3]), rng.normal(size=(K, d)), A @ A.transpose(0, 2, 1) + np.eye(d))
    x = rng.normal(size=(50, d))
    ref = np.stack([np.log(gm.weights[k]) + multivariate_normal(gm.means[k], gm.covs[k]).logpdf(x)
                    for k in range(K)], axis=1)
    np.testing.assert_allclose(gm.log_component_densities(x), ref, rtol=1e-12, atol=1e-12)

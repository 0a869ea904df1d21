"""The incremental GP and its grid / region posteriors against full refits written here
with numpy / scipy (dense Girard-corrected kernel matrix, Cholesky from scratch)."""
import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.linalg import cho_factor, cho_solve
from scipy.special import erf
from scipy.stats import multivariate_normal, norm

from palpation.belief import Belief
from palpation.errors import ConfigError
from palpation.gp import GaussianProcess
from palpation.grid import Grid
from palpation.posterior import GridPosterior
from palpation.regions import RegionPosterior, Regions

LS = np.array([0.02, 0.013])
SF, SN = 1.2, 0.01


# -- independent references ---------------------------------------------------------------

def ref_cov(A, B, sa, sb, ls=LS, sf=SF):
    """Girard kernel between inputs with position sd sa (nA,), sb (nB,): l'^2 = l^2 + sa^2 + sb^2."""
    out = np.full((len(A), len(B)), sf ** 2)
    for d in range(2):
        lp2 = ls[d] ** 2 + np.add.outer(sa ** 2, sb ** 2)
        out *= np.sqrt(ls[d] ** 2 / lp2) * np.exp(-0.5 * np.subtract.outer(A[:, d], B[:, d]) ** 2 / lp2)
    return out


def ref_K(X, s, ls=LS, sf=SF, sn=SN):
    """k(X, X) + sn^2 I with the Girard correction off the diagonal and sf^2 on it."""
    K = ref_cov(X, X, s, s, ls, sf)
    np.fill_diagonal(K, sf ** 2)
    return K + sn ** 2 * np.eye(len(X))


def ref_region_cov(lo, hi, X, s, ls=LS, sf=SF):
    """(G, n) region-point covariance, erf closed form with l'^2 = l^2 + s^2 (written here)."""
    out = np.full((len(lo), len(X)), sf ** 2)
    for d in range(2):
        lp = np.sqrt(2 * (ls[d] ** 2 + s ** 2))
        out *= ls[d] * np.sqrt(np.pi / 2) * (erf((hi[:, d, None] - X[:, d]) / lp)
                                             - erf((lo[:, d, None] - X[:, d]) / lp))
    return out / np.prod(hi - lo, axis=1)[:, None]


def ref_region_var(lo, hi, ls=LS, sf=SF, n=120):
    """(G,) prior region variance, per-axis Gauss-Legendre double integrals."""
    t, w = leggauss(n)
    out = np.full(len(lo), sf ** 2)
    for g in range(len(lo)):
        for d in range(2):
            a, b = lo[g, d], hi[g, d]
            u, wu = 0.5 * (b - a) * t + 0.5 * (a + b), 0.5 * (b - a) * w
            out[g] *= wu @ np.exp(-0.5 * np.subtract.outer(u, u) ** 2 / ls[d] ** 2) @ wu / (b - a) ** 2
    return out


def test_reference_region_cov_is_the_box_average():
    """Self-check of the reference above: Gauss-Legendre average of the Girard kernel."""
    lo, hi = np.array([[0.01, 0.02]]), np.array([[0.04, 0.035]])
    X, s = np.array([[0.02, 0.03], [0.05, 0.0]]), np.array([0.0, 0.004])
    t, w = leggauss(100)
    u, wu = 0.5 * 0.03 * t + 0.025, 0.5 * 0.03 * w
    v, wv = 0.5 * 0.015 * t + 0.0275, 0.5 * 0.015 * w
    P = np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)
    W = np.outer(wv, wu).ravel()
    quad = W @ ref_cov(P, X, np.zeros(len(P)), s) / (0.03 * 0.015)
    np.testing.assert_allclose(ref_region_cov(lo, hi, X, s)[0], quad, rtol=1e-10)


def random_data(n, seed, noisy):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 0.1, (n, 2))
    y = np.sin(40 * X[:, 0]) + np.cos(55 * X[:, 1]) + 0.05 * rng.standard_normal(n)
    s = rng.uniform(0, 0.004, n) * (rng.random(n) < 0.7) if noisy else np.zeros(n)
    return X, y, s


# -- the GP ------------------------------------------------------------------------------

@pytest.mark.parametrize("noisy", [False, True])
def test_incremental_gp_matches_full_refit_after_100_updates(noisy):
    X, y, s = random_data(100, 0, noisy)
    gp = GaussianProcess(LS, SF, SN, capacity=16)        # grows its buffers three times
    for xi, yi, si in zip(X, y, s):
        gp.add(xi, yi, si)
    assert gp.n == 100
    np.testing.assert_array_equal(gp.X, X)
    np.testing.assert_array_equal(gp.y, y)
    np.testing.assert_array_equal(gp.position_sd, s)
    K = ref_K(X, s)
    L = np.linalg.cholesky(K)
    np.testing.assert_allclose(gp.L, L, atol=1e-9, rtol=0)
    np.testing.assert_allclose(gp.z, np.linalg.solve(L, y), atol=1e-9, rtol=0)
    Xs = np.random.default_rng(1).uniform(-0.01, 0.11, (300, 2))
    Ks = ref_cov(X, Xs, s, np.zeros(len(Xs)))
    mean = Ks.T @ np.linalg.solve(K, y)
    var = SF ** 2 - np.einsum("ij,ij->j", Ks, np.linalg.solve(K, Ks))
    m, v = gp.predict(Xs)
    np.testing.assert_allclose(m, mean, atol=1e-9, rtol=0)
    np.testing.assert_allclose(v, var, atol=1e-9, rtol=0)
    lml = multivariate_normal(np.zeros(100), K).logpdf(y)
    assert gp.log_marginal_likelihood() == pytest.approx(lml, abs=1e-9 * max(1.0, abs(lml)))


def test_predict_without_data_is_the_prior():
    gp = GaussianProcess(0.01, 2.0, 0.1)
    m, v = gp.predict(np.array([[0.0, 0.0], [0.3, 0.1]]))
    np.testing.assert_array_equal(m, 0.0)
    np.testing.assert_allclose(v, 4.0)
    assert gp.log_marginal_likelihood() == 0.0


def test_noise_free_interpolation_variance_vanishes_at_data():
    gp = GaussianProcess(0.02, 1.0, 0.0)
    X = np.array([[0.01, 0.01], [0.05, 0.02], [0.03, 0.07]])
    for x, y in zip(X, [0.3, -1.0, 2.0]):
        gp.add(x, y)
    m, v = gp.predict(X)
    np.testing.assert_allclose(m, [0.3, -1.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)


def test_fit_raises_marginal_likelihood():
    X, y, _ = random_data(25, 3, False)
    gp = GaussianProcess(0.05, 0.3, 0.2)                 # deliberately poor hyper-parameters
    for xi, yi in zip(X, y):
        gp.add(xi, yi)
    fitted = gp.fit()
    assert fitted.n == 25
    np.testing.assert_array_equal(fitted.X, X)
    assert fitted.log_marginal_likelihood() > gp.log_marginal_likelihood() + 1.0
    # the fitted GP is consistent with a full refit at its own hyper-parameters
    k = fitted.kernel
    K = ref_K(X, np.zeros(25), k.lengthscale, k.signal_sd, fitted.noise_sd)
    lml = multivariate_normal(np.zeros(25), K).logpdf(y)
    assert fitted.log_marginal_likelihood() == pytest.approx(lml, rel=1e-9)


def test_fit_needs_three_observations():
    gp = GaussianProcess(0.01)
    gp.add([0.0, 0.0], 1.0)
    with pytest.raises(ConfigError, match="at least 3"):
        gp.fit()


@pytest.mark.parametrize("x, y", [([np.nan, 0.0], 1.0), ([0.0, 0.0], np.inf)])
def test_add_rejects_non_finite(x, y):
    with pytest.raises(ConfigError, match="finite"):
        GaussianProcess(0.01).add(x, y)


def test_negative_noise_sd():
    with pytest.raises(ConfigError, match="noise_sd"):
        GaussianProcess(0.01, 1.0, -0.1)


# -- grid and region posteriors ------------------------------------------------------------

@pytest.mark.parametrize("noisy", [False, True])
def test_grid_and_region_posteriors_match_full_refit(noisy):
    X, y, s = random_data(100, 5, noisy)
    grid = Grid(np.linspace(0, 0.1, 17), np.linspace(0, 0.1, 13))
    regions = Regions.tile((0.1, 0.1), (4, 3))
    gp = GaussianProcess(LS, SF, SN)
    post, rpost = GridPosterior(gp, grid), RegionPosterior(gp, regions)
    Z = ref_region_var(regions.lo, regions.hi)
    np.testing.assert_allclose(rpost.beta2, Z, rtol=1e-9)
    np.testing.assert_allclose(post.var, SF ** 2)
    for n, (xi, yi, si) in enumerate(zip(X, y, s), start=1):
        u = gp.add(xi, yi, si)
        post.apply(u)
        rpost.apply(u)
        if n not in (1, 10, 50, 100):
            continue
        Xn, yn, sn = X[:n], y[:n], s[:n]
        cf = cho_factor(ref_K(Xn, sn))
        Ks = ref_cov(Xn, grid.points, sn, np.zeros(len(grid)))
        np.testing.assert_allclose(post.mean, Ks.T @ cho_solve(cf, yn), atol=1e-9, rtol=0)
        np.testing.assert_allclose(post.var, SF ** 2 - np.einsum("ij,ij->j", Ks, cho_solve(cf, Ks)),
                                   atol=1e-9, rtol=0)
        Om = ref_region_cov(regions.lo, regions.hi, Xn, sn).T          # (n, G)
        np.testing.assert_allclose(rpost.mu, Om.T @ cho_solve(cf, yn), atol=1e-9, rtol=0)
        np.testing.assert_allclose(rpost.beta2, Z - np.einsum("ig,ig->g", Om, cho_solve(cf, Om)),
                                   atol=1e-9, rtol=0)
    np.testing.assert_allclose(post.sd, np.sqrt(post.var))
    # the last rows are the newest observation's contributions
    np.testing.assert_array_equal(post.q, post.Q[-1])
    assert post.Q.shape == (100, len(grid))


def test_region_probability_and_found():
    X, y, _ = random_data(12, 7, False)
    regions = Regions.tile((0.1, 0.1), (3, 3))
    gp = GaussianProcess(LS, SF, SN)
    rpost = RegionPosterior(gp, regions)
    for xi, yi in zip(X, y):
        rpost.apply(gp.add(xi, yi))
    sd = np.sqrt(rpost.beta2)
    np.testing.assert_allclose(rpost.probability(0.5), norm.sf(0.5, rpost.mu, sd), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(rpost.probability(0.5, -1.0), norm.cdf(0.5, rpost.mu, sd),
                               rtol=1e-10, atol=1e-15)
    np.testing.assert_array_equal(rpost.found(0.5, 0.8), norm.sf(0.5, rpost.mu, sd) > 0.8)


def test_belief_keeps_all_posteriors_in_step():
    grid = Grid.over((0.1, 0.08), (11, 9))
    regions = Regions.tile((0.1, 0.08), (2, 2))
    b = Belief(grid, regions, LS, SF, SN)
    X, y, s = random_data(20, 9, True)
    for xi, yi, si in zip(X, y, s):
        u = b.observe(xi, yi, si)
        assert u.index == b.n - 1 and u.y == yi
    m, v = b.gp.predict(grid.points)
    np.testing.assert_allclose(b.post.mean, m, atol=1e-10)
    np.testing.assert_allclose(b.post.var, v, atol=1e-10)
    assert b.mean_map().shape == (9, 11)
    np.testing.assert_array_equal(b.mean_map().ravel(), b.post.mean)
    assert b.noise_sd == SN and b.kernel is b.gp.kernel


def test_posteriors_attach_before_data_only():
    gp = GaussianProcess(0.01)
    gp.add([0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="before its first observation"):
        GridPosterior(gp, Grid.over((0.1, 0.1), (3, 3)))
    with pytest.raises(ValueError, match="before its first observation"):
        RegionPosterior(gp, Regions.tile((0.1, 0.1), (2, 2)))


def test_rows_beyond_one_solve_block_match_a_full_factor():
    """Past 512 observations `add` solves for its new row of L by blocks (L read in place):
    L and z still equal a Cholesky from scratch, with noisy inputs."""
    X, y, s = random_data(1200, 3, True)
    gp = GaussianProcess(LS, SF, 0.05)
    gp.add_many(X[:1100], y[:1100], s[:1100])
    for xi, yi, si in zip(X[1100:], y[1100:], s[1100:]):
        gp.add(xi, yi, si)
    K = ref_cov(X, X, s, s)
    np.fill_diagonal(K, SF ** 2)
    L = np.linalg.cholesky(K + 0.05 ** 2 * np.eye(len(X)))
    np.testing.assert_allclose(gp.L[1100:], L[1100:], atol=1e-8, rtol=0)
    np.testing.assert_allclose(gp.z, np.linalg.solve(L, y), atol=1e-8, rtol=0)

"""Active Area Search: the closed-form expected reward against an integration over the
unseen measurement y* with exact GP refits written here (Cholesky of the full kernel
matrix with the new point, region covariances by Gauss-Legendre quadrature). The exact
one-step look-ahead is exploration = 0; the tempered variance (exploration > 0, the
default) is checked against its closed form."""
import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.linalg import cho_factor, cho_solve
from scipy.special import logsumexp
from scipy.stats import norm

from palpation.aas import ActiveAreaSearch
from palpation.belief import Belief
from palpation.errors import ConfigError
from palpation.grid import Grid
from palpation.predictive import AveragedPredictive
from palpation.regions import Regions

EXTENT = (0.1, 0.1)
LS = np.array([0.025, 0.02])
SF, SN = 1.0, 0.05


# -- independent references ---------------------------------------------------------------

def ref_cov(A, B, sa, sb, ls=LS, sf=SF):
    """Girard-corrected SE kernel: l'^2 = l^2 + sa^2 + sb^2, prefactor l / l' per axis."""
    ls = np.broadcast_to(ls, (2,))
    out = np.full((len(A), len(B)), sf ** 2)
    for d in range(2):
        lp2 = ls[d] ** 2 + np.add.outer(sa ** 2, sb ** 2)
        out *= np.sqrt(ls[d] ** 2 / lp2) * np.exp(-0.5 * np.subtract.outer(A[:, d], B[:, d]) ** 2 / lp2)
    return out


def ref_K(X, s, ls=LS, sf=SF):
    K = ref_cov(X, X, s, s, ls, sf)
    np.fill_diagonal(K, sf ** 2)
    return K + SN ** 2 * np.eye(len(X))


def quad_region_stats(lo, hi, X, s, n=80):
    """Omega (G, len(X)) = box averages of the kernel and Z (G,) = box double averages, by
    Gauss-Legendre rules; the (Girard) SE kernel is a product over axes, so each axis's
    integral is done separately and multiplied."""
    t, w = leggauss(n)
    Om, Z = np.full((len(lo), len(X)), SF ** 2), np.full(len(lo), SF ** 2)
    for d in range(2):
        lp2 = LS[d] ** 2 + s ** 2
        for g in range(len(lo)):
            a, b = lo[g, d], hi[g, d]
            u, wu = 0.5 * (b - a) * t + 0.5 * (a + b), 0.5 * w            # wu sums to 1
            kd = np.sqrt(LS[d] ** 2 / lp2) * np.exp(-0.5 * np.subtract.outer(u, X[:, d]) ** 2 / lp2)
            Om[g] *= wu @ kd
            Z[g] *= wu @ np.exp(-0.5 * np.subtract.outer(u, u) ** 2 / LS[d] ** 2) @ wu
    return Om, Z


def test_quadrature_reference_is_a_2d_box_average():
    """Self-check of the reference: the per-axis product equals a 2-D Gauss-Legendre rule."""
    lo, hi = np.array([[0.01, 0.02]]), np.array([[0.05, 0.03]])
    X, s = np.array([[0.02, 0.025], [0.07, 0.0]]), np.array([0.0, 0.004])
    Om, _ = quad_region_stats(lo, hi, X, s)
    t, w = leggauss(60)
    P = np.stack(np.meshgrid(0.02 * t + 0.03, 0.005 * t + 0.025), -1).reshape(-1, 2)
    W = np.outer(w, w).ravel() / 4.0
    np.testing.assert_allclose(Om[0], W @ ref_cov(P, X, np.zeros(len(P)), s), rtol=1e-10)


def ref_predictive(X, y, s, xstar, ls=LS, sf=SF):
    """Mean and variance (noise included) of y* at x* under a zero-mean SE GP."""
    cf = cho_factor(ref_K(X, s, ls, sf))
    kstar = ref_cov(X, xstar[None], s, np.zeros(1), ls, sf)[:, 0]
    return kstar @ cho_solve(cf, y), sf ** 2 + SN ** 2 - kstar @ cho_solve(cf, kstar)


def ref_found_probability(X, y, s, xstar, regions, tau, theta, sign, cells=60_001, ystar_model=None):
    """P(region g found after measuring y* at x*), (G,): integrate over y* on a fine
    partition; for every y* the reporting GP is refit on the data plus (x*, y*).
    y* ~ N(m*, V*) of the reporting GP, or `ystar_model` = (mean, variance) when given."""
    m, V = ref_predictive(X, y, s, xstar) if ystar_model is None else ystar_model
    edges = m + np.sqrt(V) * np.linspace(-10, 10, cells + 1)
    ystar = 0.5 * (edges[1:] + edges[:-1])
    mass = np.diff(norm.cdf(edges, m, np.sqrt(V)))
    # refit with the new point, one data column per y* value
    X1, s1 = np.vstack([X, xstar]), np.r_[s, 0.0]
    cf1 = cho_factor(ref_K(X1, s1))
    Y1 = np.vstack([np.repeat(y[:, None], cells, axis=1), ystar[None]])
    Om, Z = quad_region_stats(regions.lo, regions.hi, X1, s1)
    mu1 = Om @ cho_solve(cf1, Y1)                                         # (G, cells)
    beta1 = np.sqrt(Z - np.einsum("gi,ig->g", Om, cho_solve(cf1, Om.T)))  # (G,)
    found = norm.cdf(sign * (mu1 - tau) / beta1[:, None]) > theta
    return found @ mass


def build(seed, noisy, sign, tau, theta=0.8, n=8, exploration=0.0, predictive="fixed"):
    rng = np.random.default_rng(seed)
    grid = Grid.over(EXTENT, (15, 15))
    regions = Regions.tile(EXTENT, (3, 3))
    belief = Belief(grid, regions, LS, SF, SN)
    aas = ActiveAreaSearch(belief, tau=tau, theta=theta, sign=sign, exploration=exploration,
                           predictive=predictive)
    X = rng.uniform(0, 0.1, (n, 2))
    y = 2.2 * np.exp(-np.sum((X - [0.07, 0.03]) ** 2, axis=1) / (2 * 0.025 ** 2)) \
        + 0.05 * rng.standard_normal(n)
    s = rng.uniform(0.001, 0.005, n) if noisy else np.zeros(n)
    for xi, yi, si in zip(X, y, s):
        aas.observe(belief.observe(xi, yi, si))
    return aas, X, y, s


@pytest.mark.parametrize("seed, noisy, sign, tau", [
    (0, False, 1.0, 1.0),
    (1, True, 1.0, 1.0),
    (2, False, -1.0, 0.4),
])
def test_region_gain_matches_refit_integration(seed, noisy, sign, tau):
    aas, X, y, s = build(seed, noisy, sign, tau)
    b = aas.belief
    P = aas.region_gain()
    open_ = ~aas.found()
    assert P.shape == (open_.sum(), len(b.grid))
    assert 3 <= open_.sum()
    scores = aas.scores()
    np.testing.assert_allclose(scores, P.sum(axis=0), rtol=1e-12)
    cand = np.r_[np.argmax(scores), np.arange(0, len(b.grid), 37)]       # best + spread
    interesting = 0
    for j in cand:
        ref = ref_found_probability(X, y, s, b.grid.points[j], b.regions, tau, 0.8, sign)[open_]
        np.testing.assert_allclose(P[:, j], ref, atol=1e-3, rtol=0, err_msg=f"candidate {j}")
        assert scores[j] == pytest.approx(ref.sum(), abs=1e-3)
        interesting += np.sum((ref > 0.05) & (ref < 0.95))
    assert interesting >= 3, "the set-up should have regions with uncertain outcomes"


def ref_nll(X, y, s, ls, sf):
    K = ref_K(X, s, ls, sf)
    return 0.5 * y @ np.linalg.solve(K, y) + 0.5 * np.linalg.slogdet(K)[1]


def ref_mixture(X, y, s, xs, hyper):
    """Reference Bayesian model average of y* at xs: weights from the dense marginal
    likelihood of each (l, sf), mixture mean and variance (noise included)."""
    nll = np.array([ref_nll(X, y, s, l, sf) for l, sf in hyper])
    w = np.exp(-(nll - nll.min()))
    w /= w.sum()
    mv = np.array([ref_predictive(X, y, s, xs, l, sf) for l, sf in hyper])
    m = w @ mv[:, 0]
    return w, m, w @ (mv[:, 1] + mv[:, 0] ** 2) - m ** 2


@pytest.mark.parametrize("seed, noisy", [(0, False), (1, True)])
def test_averaged_predictive_matches_refit_integration(seed, noisy):
    """predictive="averaged": y* ~ N(m_p, max(V_p, V)) with (m_p, V_p) the moments of the
    marginal-likelihood-weighted mixture of SE GPs over the (l, sf) grid; the reporting
    GP's update for each y* is still exact. Checked against dense per-model refits and
    the integration over y* with refits of the reporting GP."""
    aas, X, y, s = build(seed, noisy, 1.0, 1.0, n=12, predictive="averaged")
    p = aas.predictive
    assert 2 <= len(p.hyper) <= 12 and not np.allclose(p.weights, p.weights[0])
    b = aas.belief
    P = aas.region_gain()
    open_ = ~aas.found()
    for j in np.r_[np.argmax(aas.scores()), np.arange(0, len(b.grid), 41)]:
        xs = b.grid.points[j]
        w, mp, Vp = ref_mixture(X, y, s, xs, p.hyper)
        np.testing.assert_allclose(p.weights, w, rtol=1e-8, atol=1e-12)
        assert p.mean[j] == pytest.approx(mp, abs=1e-9) and p.var[j] == pytest.approx(Vp, abs=1e-9)
        _, V = ref_predictive(X, y, s, xs)
        ref = ref_found_probability(X, y, s, xs, b.regions, 1.0, 0.8, 1.0,
                                    ystar_model=(mp, max(Vp, V)))[open_]
        np.testing.assert_allclose(P[:, j], ref, atol=1e-3, rtol=0, err_msg=f"candidate {j}")


def test_averaged_predictive_prunes_only_negligible_models():
    """Dropping models below `prune` leaves the mixture as it is without pruning."""
    grid = Grid.over(EXTENT, (15, 15))
    rng = np.random.default_rng(3)
    full = AveragedPredictive(grid, LS, SF, SN, prune=0.0)
    pruned = AveragedPredictive(grid, LS, SF, SN)
    for x in rng.uniform(0, 0.1, (40, 2)):
        yv = 2.0 * np.exp(-np.sum((x - [0.05, 0.05]) ** 2) / (2 * 0.03 ** 2))
        full.observe(x, yv)
        pruned.observe(x, yv)
    assert len(full.gps) == 12 and len(pruned.gps) < 12
    np.testing.assert_allclose(pruned.mean, full.mean, atol=1e-7)
    np.testing.assert_allclose(pruned.var, full.var, atol=1e-7)
    assert pruned.weights.sum() == pytest.approx(1.0)


def test_averaged_predictive_bad_grid():
    with pytest.raises(ConfigError, match="factors"):
        AveragedPredictive(Grid.over(EXTENT, (5, 5)), LS, SF, SN, lengthscale_factors=(1.0, -2.0))


def test_bad_predictive():
    b = Belief(Grid.over(EXTENT, (5, 5)), Regions.tile(EXTENT, (2, 2)), 0.02)
    with pytest.raises(ConfigError, match="predictive"):
        ActiveAreaSearch(b, predictive="oracle")


@pytest.mark.parametrize("gamma", [0.0, 0.5, 1.0])
def test_tempered_lookahead_closed_form(gamma):
    """exploration = gamma replaces V by V^(1 - gamma) (sf^2 + sn^2)^gamma in the closed
    form; C = Cov(f_g, y* | data), mu_g and beta_g from a full refit written here."""
    aas, X, y, s = build(4, True, 1.0, 1.0, exploration=gamma)      # fixed predictive
    b = aas.belief
    P = b.grid.points
    cf = cho_factor(ref_K(X, s))
    Ks = ref_cov(X, P, s, np.zeros(len(P)))
    V = SF ** 2 + SN ** 2 - np.einsum("ij,ij->j", Ks, cho_solve(cf, Ks))
    Vg = V ** (1 - gamma) * (SF ** 2 + SN ** 2) ** gamma
    Om, Z = quad_region_stats(b.regions.lo, b.regions.hi, X, s)
    Om_star, _ = quad_region_stats(b.regions.lo, b.regions.hi, P, np.zeros(len(P)))
    C = Om_star - Om @ cho_solve(cf, Ks)
    mu = Om @ cho_solve(cf, y)
    beta2 = Z - np.einsum("gi,ig->g", Om, cho_solve(cf, Om.T))
    open_ = ~aas.found()
    nu = np.abs(C[open_]) / np.sqrt(Vg)
    bp = np.sqrt(np.maximum(beta2[open_, None] - nu ** 2, 0))
    ref = norm.cdf((mu[open_, None] - 1.0 - bp * norm.ppf(0.8)) / nu)
    np.testing.assert_allclose(aas.region_gain(), ref, atol=1e-4, rtol=0)
    if gamma == 1.0:                                   # the original's cached prior V
        assert np.ptp(Vg) < 1e-12


def test_bad_exploration():
    b = Belief(Grid.over(EXTENT, (5, 5)), Regions.tile(EXTENT, (2, 2)), 0.02)
    with pytest.raises(ConfigError, match="exploration"):
        ActiveAreaSearch(b, exploration=1.5)


def test_reported_regions_stay_closed():
    """A region found once is collected: it leaves region_gain even if later data lower it."""
    grid = Grid.over(EXTENT, (11, 11))
    regions = Regions.tile(EXTENT, (2, 2))
    b = Belief(grid, regions, 0.03, 1.0, 0.05)
    aas = ActiveAreaSearch(b, tau=1.0, theta=0.8)
    assert not aas.found().any()
    assert aas.region_gain().shape == (4, len(grid))
    for _ in range(5):                                 # region 0 = [0, 0.05]^2, high
        aas.observe(b.observe([0.025, 0.025], 3.0))
    assert aas.found()[0]
    for p in ([0.01, 0.01], [0.04, 0.04], [0.01, 0.04], [0.04, 0.01]):
        for _ in range(5):                             # now contradict it
            aas.observe(b.observe(p, 0.0))
    assert not b.region_post.found(1.0, 0.8)[0]
    assert aas.found()[0]
    assert aas.region_gain().shape[0] == (~aas.found()).sum()


def test_reopen_seeks_a_region_the_belief_let_go_and_only_it():
    """reopen=True: the open set is what the belief does not hold found now, so a region
    found and then contradicted is scored again; the other regions' gains are unchanged and
    the total gain grows by exactly that region's row."""
    grid = Grid.over(EXTENT, (11, 11))
    regions = Regions.tile(EXTENT, (2, 2))
    b = Belief(grid, regions, 0.02, 1.0, 0.05)
    sticky = ActiveAreaSearch(b, tau=1.0, theta=0.8, exploration=0.0, predictive="fixed")
    reopen = ActiveAreaSearch(b, tau=1.0, theta=0.8, exploration=0.0, predictive="fixed", reopen=True)
    steps = [([0.025, 0.025], 2.0)] + [([0.075, 0.075], 3.0)] * 5          # regions 0 and 3 high
    steps += [([0.01, 0.01], 0.5)]                                           # then 0 in doubt
    for i, (x, y) in enumerate(steps):
        obs = b.observe(x, y)
        sticky.observe(obs)
        reopen.observe(obs)
        if i == 5:
            assert list(np.flatnonzero(b.region_post.found(1.0, 0.8))) == [0, 3]
    now = b.region_post.found(1.0, 0.8)
    assert not now[0] and now[3]                                            # 0 let go, 3 held
    np.testing.assert_array_equal(sticky.found(), [True, False, False, True])
    np.testing.assert_array_equal(reopen.found(), now)
    P_sticky, P_reopen = sticky.region_gain(), reopen.region_gain()
    assert P_reopen.shape[0] == P_sticky.shape[0] + 1 == 3                  # regions 0, 1, 2
    np.testing.assert_allclose(P_reopen[1:], P_sticky, rtol=1e-6, atol=1e-12)
    assert P_reopen[0].max() > 0.1                                         # one probe may re-find it
    np.testing.assert_allclose(reopen.scores() - sticky.scores(), P_reopen[0], rtol=1e-5, atol=1e-9)


def test_select_is_argmax_and_gain_is_a_probability():
    aas, *_ = build(3, False, 1.0, 1.0)
    P = aas.region_gain()
    assert np.all((P >= 0) & (P <= 1))
    assert aas.select() == int(np.argmax(aas.scores()))
    m = aas.normalised()
    assert m.shape == aas.belief.grid.shape
    assert m.min() == 0.0 and m.max() == pytest.approx(1.0)


def test_measuring_a_region_centre_beats_a_far_corner():
    """Sanity on the utility itself: with no data, the centre of the tiling informs more
    regions than a corner far from most of them."""
    grid = Grid.over(EXTENT, (15, 15))
    b = Belief(grid, Regions.tile(EXTENT, (3, 3)), LS, SF, SN)
    s = ActiveAreaSearch(b, tau=0.5, theta=0.6).scores().reshape(grid.shape)
    assert s[7, 7] > s[0, 0]


@pytest.mark.parametrize("theta", [0.4, 1.0, 1.5])
def test_theta_out_of_range(theta):
    b = Belief(Grid.over(EXTENT, (5, 5)), Regions.tile(EXTENT, (2, 2)), 0.02)
    with pytest.raises(ConfigError, match="theta"):
        ActiveAreaSearch(b, theta=theta)


def test_bad_sign():
    b = Belief(Grid.over(EXTENT, (5, 5)), Regions.tile(EXTENT, (2, 2)), 0.02)
    with pytest.raises(ConfigError, match="sign"):
        ActiveAreaSearch(b, sign=0.5)


def test_must_be_created_before_data():
    b = Belief(Grid.over(EXTENT, (5, 5)), Regions.tile(EXTENT, (2, 2)), 0.02)
    b.observe([0.01, 0.01], 1.0)
    with pytest.raises(ConfigError, match="before the first observation"):
        ActiveAreaSearch(b)


def ref_arguments(aas, X, y, tau, sign, ls=0.012, sn=0.02):
    """(open regions, N) argument of Phi in AAS's closed form, in float64 from a full refit of
    the reporting GP (the acquisition's exploration gamma; the predictive's moments from its own
    mixture, tested above; region terms from the belief, tested above)."""
    b = aas.belief
    ls = np.array([ls, ls])
    K = ref_cov(X, X, np.zeros(len(X)), np.zeros(len(X)), ls) + sn ** 2 * np.eye(len(X))
    cf = cho_factor(K)
    P = b.grid.points
    Ks = ref_cov(X, P, np.zeros(len(X)), np.zeros(len(P)), ls)
    var = SF ** 2 - np.einsum("ij,ij->j", Ks, cho_solve(cf, Ks))
    mean = Ks.T @ cho_solve(cf, y)
    g = aas.exploration
    V = (var + sn ** 2) ** (1 - g) * (SF ** 2 + sn ** 2) ** g          # the tempered look-ahead variance
    mu, beta2, C = b.region_post.mu, b.region_post.beta2, aas.C
    open_ = ~aas.found()
    shift, scale = 0.0, 1.0
    if aas.predictive is not None:
        shift = C[open_] * (sign * (aas.predictive.mean - mean) / V)
        scale = np.sqrt(np.maximum(aas.predictive.var / V, 1.0))
    nu = np.abs(C[open_]) / np.sqrt(V)
    bp = np.sqrt(np.maximum(beta2[open_, None] - nu ** 2, 0))
    return (sign * (mu[open_, None] - tau) + shift - bp * norm.ppf(0.8)) / (nu * scale)


@pytest.mark.parametrize("predictive, sign", [("averaged", 1.0), ("fixed", 1.0), ("averaged", -1.0)])
def test_skipped_regions_cannot_be_found(predictive, sign):
    """Scoring skips open regions whose bound says no candidate can find them: the scores
    equal the closed form over every open region, written here in float64 (reporting GP
    by a full refit, predictive moments from the acquisition's own mixture), and the
    skipped regions' reference probabilities are all below Phi(-6)."""
    rng = np.random.default_rng(7)
    grid, regions = Grid.over(EXTENT, (21, 21)), Regions.tile(EXTENT, (5, 5))
    b = Belief(grid, regions, 0.012, SF, 0.02)
    tau = 1.0 if sign > 0 else 0.6
    aas = ActiveAreaSearch(b, tau=tau, theta=0.8, sign=sign, predictive=predictive)
    X = rng.uniform(0, 0.1, (80, 2))
    y = 2.0 * np.exp(-np.sum((X - [0.07, 0.03]) ** 2, axis=1) / (2 * 0.015 ** 2))
    for xi, yi in zip(X, y):
        aas.observe(b.observe(xi, yi))
    open_ = ~aas.found()
    ref = norm.cdf(ref_arguments(aas, X, y, tau, sign))
    np.testing.assert_allclose(aas.scores(), ref.sum(axis=0), rtol=2e-4, atol=1e-9)
    kept, _ = aas._live_gain()
    skipped = np.setdiff1d(np.arange(open_.sum()), kept)
    assert len(skipped) and ref[kept].max() > 1e-3, "the set-up should skip some regions, keep others"
    assert ref[skipped].max() < 1e-9
    np.testing.assert_array_equal(aas.region_gain()[skipped], 0.0)


@pytest.mark.parametrize("predictive", ["averaged", "fixed"])
def test_a_stall_ranks_candidates_by_the_exact_gain_not_by_index(predictive):
    """When no single measurement can find any open region (every floored gain 0), the
    scores are the exact gains' order (log sum_g Phi of the float64 closed form, written
    here), scaled below 1e-9 (0 where more than e^700 below the best); argmax of all-zero
    scores would be candidate 0 every time."""
    grid, regions = Grid.over(EXTENT, (21, 21)), Regions.tile(EXTENT, (5, 5))
    b = Belief(grid, regions, 0.012, SF, 0.02)
    aas = ActiveAreaSearch(b, tau=1.0, theta=0.8, predictive=predictive)
    g = (np.arange(8) + 0.5) / 8 * EXTENT[0]
    X = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)                 # the whole chart, 12.5 mm apart
    y = 0.6 * np.exp(-np.sum((X - [0.07, 0.03]) ** 2, axis=1) / (2 * 0.03 ** 2))    # peak below tau
    for xi, yi in zip(X, y):
        aas.observe(b.observe(xi, yi))
    assert not aas.found().any()
    np.testing.assert_array_equal(aas.region_gain(), 0.0)            # stalled: nothing above the floor
    s = aas.scores()
    L = logsumexp(norm.logcdf(ref_arguments(aas, X, y, 1.0, 1.0)), axis=0)
    assert L.max() < np.log(1e-9)
    assert s.min() >= 0 and s.max() == pytest.approx(1e-10)
    near = L - L.max() > -700                        # the rest underflow to 0 (hopeless candidates)
    assert near.sum() >= 3
    np.testing.assert_allclose(np.log(s[near] / s.max()), (L - L.max())[near], atol=1e-3)
    assert aas.select() == int(np.argmax(L)) != 0

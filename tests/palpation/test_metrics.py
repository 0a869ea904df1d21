"""Region tiling, ground-truth regions (the Kronecker GP against a dense GP, the 'mean'
rule by hand), recall / precision / F1 on hand-made cases."""
import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import norm

from palpation.errors import ConfigError
from palpation.grid import Grid
from palpation.kernel import SEKernel
from palpation.metrics import (RULES, f1_score, gp_region_posterior, precision, recall, recall_at_time,
                               time_to_recall, true_regions)
from palpation.regions import Regions

# -- Regions.tile --------------------------------------------------------------------------


@pytest.mark.parametrize("extent, shape", [((0.15, 0.15), (10, 10)), ((0.078, 0.084), (7, 3)),
                                           ((1.0, 2.0), (1, 1))])
def test_tile_has_no_gaps_or_overlaps(extent, shape):
    r = Regions.tile(extent, shape)
    assert len(r) == shape[0] * shape[1] and r.shape == shape
    assert np.all(r.hi > r.lo)
    assert np.all(r.lo >= 0) and np.all(r.hi <= np.asarray(extent) * (1 + 1e-15))
    area = np.prod(r.hi - r.lo, axis=1)
    assert area.sum() == pytest.approx(extent[0] * extent[1], rel=1e-12)
    # pairwise overlap areas are zero
    ov = np.prod(np.clip(np.minimum(r.hi[:, None], r.hi[None]) - np.maximum(r.lo[:, None], r.lo[None]),
                         0, None), axis=-1)
    np.fill_diagonal(ov, 0.0)
    assert ov.max() <= 1e-15 * extent[0] * extent[1]
    # random points fall in exactly one half-open box
    p = np.random.default_rng(0).uniform(0, 1, (5000, 2)) * extent
    inside = np.all((p[:, None] >= r.lo[None]) & (p[:, None] < r.hi[None]), axis=-1)
    np.testing.assert_array_equal(inside.sum(axis=1), 1)


def test_tile_order_is_row_major_over_iy_ix():
    r = Regions.tile((0.3, 0.2), (3, 2))
    np.testing.assert_allclose(r.lo, [[0, 0], [0.1, 0], [0.2, 0], [0, 0.1], [0.1, 0.1], [0.2, 0.1]])
    np.testing.assert_allclose(r.hi, r.lo + [0.1, 0.1])


@pytest.mark.parametrize("shape", [(0, 3), (3, -1)])
def test_tile_bad_shape(shape):
    with pytest.raises(ConfigError, match="regions"):
        Regions.tile((0.1, 0.1), shape)


# -- recall, precision, F1 -----------------------------------------------------------------

T, F = True, False


@pytest.mark.parametrize("found, truth, r, p", [
    ([T, F, T, F], [T, T, F, F], 0.5, 0.5),
    ([T, T, T, F], [T, T, F, F], 1.0, 2 / 3),
    ([F, F, F, F], [T, F, F, T], 0.0, 1.0),      # nothing claimed: precision 1
    ([T, F, F, F], [F, F, F, F], 1.0, 0.0),      # nothing to find: recall 1
    ([F, F], [F, F], 1.0, 1.0),
    ([T, F, T, T, F], [T, F, T, F, T], 2 / 3, 2 / 3),
])
def test_recall_precision_hand_made(found, truth, r, p):
    assert recall(np.array(found), np.array(truth)) == pytest.approx(r)
    assert precision(np.array(found), np.array(truth)) == pytest.approx(p)


def test_f1_hand_made():
    truth = np.array([[2.0, 2.0, 0.0], [0.5, 3.0, 0.0]])      # mask: 3 cells
    est = np.array([[1.5, 0.0, 0.0], [1.2, 2.5, 0.9]])        # mask: 3 cells, 2 correct
    assert f1_score(est, truth, tau=1.0) == pytest.approx(2 * 2 / (3 + 3))
    assert f1_score(truth, truth) == 1.0
    assert f1_score(np.zeros((2, 2)), np.zeros((2, 2))) == 1.0
    assert f1_score(np.zeros((2, 2)), truth[:, :2]) == 0.0
    assert f1_score(est, truth, tau=2.2) == pytest.approx(2 * 1 / (1 + 1))


# -- ground truth ---------------------------------------------------------------------------

def dense_region_posterior(values, grid, regions, ls, sf, sn, n=80):
    """The GP conditioned on every grid cell, with the dense (N x N) kernel matrix and
    region covariances by per-axis Gauss-Legendre quadrature."""
    P = grid.points
    K = sf ** 2 * np.exp(-0.5 * (((P[:, None] - P[None]) / ls) ** 2).sum(-1)) + sn ** 2 * np.eye(len(P))
    t, w = leggauss(n)
    Om, Z = np.full((len(regions), len(P)), sf ** 2), np.full(len(regions), sf ** 2)
    for g in range(len(regions)):
        for d in range(2):
            a, b = regions.lo[g, d], regions.hi[g, d]
            u, wu = 0.5 * (b - a) * t + 0.5 * (a + b), 0.5 * w
            Om[g] *= wu @ np.exp(-0.5 * np.subtract.outer(u, P[:, d]) ** 2 / ls[d] ** 2)
            Z[g] *= wu @ np.exp(-0.5 * np.subtract.outer(u, u) ** 2 / ls[d] ** 2) @ wu
    cf = cho_factor(K)
    mu = Om @ cho_solve(cf, values.ravel())
    beta2 = Z - np.einsum("gi,ig->g", Om, cho_solve(cf, Om.T))
    return mu, beta2


@pytest.mark.parametrize("ls, sf, sn", [((0.012, 0.02), 1.0, 0.01), ((0.02, 0.009), 1.5, 0.1)])
def test_gp_region_posterior_kronecker_matches_dense(ls, sf, sn):
    grid = Grid(np.linspace(0, 0.11, 12), np.linspace(0, 0.09, 10))
    regions = Regions.tile((0.11, 0.09), (4, 3))
    X, Y = np.meshgrid(grid.x, grid.y)
    values = 3 * np.exp(-((X - 0.07) ** 2 + (Y - 0.03) ** 2) / (2 * 0.02 ** 2)) + 0.3 * np.sin(50 * X)
    assert values.shape == (10, 12)
    mu, beta2 = gp_region_posterior(values, grid, regions, SEKernel(ls, sf), sn)
    ref_mu, ref_beta2 = dense_region_posterior(values, grid, regions, np.array(ls), sf, sn)
    np.testing.assert_allclose(mu, ref_mu, atol=1e-8, rtol=0)
    np.testing.assert_allclose(beta2, ref_beta2, atol=1e-8, rtol=0)
    truth = true_regions(values, grid, regions, tau=1.0, theta=0.8, rule="gp",
                         kernel=SEKernel(ls, sf), noise_sd=sn)
    np.testing.assert_array_equal(truth, norm.sf(1.0, ref_mu, np.sqrt(np.maximum(ref_beta2, 1e-300))) > 0.8)
    assert 0 < truth.sum() < len(regions)


def test_mean_rule_hand_made():
    grid = Grid(np.linspace(0, 1, 4), np.linspace(0, 1, 4))      # no node on a box edge at 0.5
    regions = Regions.tile((1.0, 1.0), (2, 2))
    v = np.full((4, 4), 0.5)
    v[:2, :2] = 2.0                                            # region 0: mean 2
    v[:2, 2:] = [[3.0, 0.0], [0.5, 0.4]]                       # region 1: mean 0.975
    v[2:, 2:] = [[0.9, 1.2], [1.0, 1.3]]                       # region 3: mean 1.1
    np.testing.assert_allclose(regions.mean_of(v, grid.x, grid.y), [2.0, 0.975, 0.5, 1.1])
    np.testing.assert_array_equal(true_regions(v, grid, regions, tau=1.0, rule="mean"), [T, F, F, T])
    np.testing.assert_array_equal(true_regions(v, grid, regions, tau=0.9, rule="mean"), [T, T, F, T])


def test_ground_truth_rule_errors():
    grid = Grid.over((0.1, 0.1), (5, 5))
    regions = Regions.tile((0.1, 0.1), (2, 2))
    with pytest.raises(ConfigError, match="unknown ground-truth rule") as e:
        true_regions(np.ones((5, 5)), grid, regions, rule="median")
    assert all(r in str(e.value) for r in RULES)
    with pytest.raises(ConfigError, match="kernel"):
        true_regions(np.ones((5, 5)), grid, regions, rule="gp")


def test_noise_free_ground_truth_is_finite_or_refused():
    ph_grid = Grid.over((0.15, 0.15), (50, 50))
    regions = Regions.tile((0.15, 0.15), (10, 10))
    X, Y = np.meshgrid(ph_grid.x, ph_grid.y)
    values = 5 * np.exp(-((X - 0.05) ** 2 + (Y - 0.1) ** 2) / (2 * 0.03 ** 2))
    try:
        with np.errstate(all="ignore"):
            mu, beta2 = gp_region_posterior(values, ph_grid, regions, SEKernel(0.015), 0.0)
    except ConfigError:
        return
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(beta2))


def test_recall_against_the_clock_by_brute_force():
    """recall_at_time against a loop over the measurements; time_to_recall against the
    first index written out; ties in t and times before the first measurement."""
    t = np.array([1.0, 2.5, 2.5, 4.0, 7.0])
    r = np.array([0.0, 0.25, 0.5, 0.5, 1.0])
    at = np.array([0.0, 0.999, 1.0, 2.5, 3.9, 6.99, 7.0, 100.0])
    brute = [max([ri for ti, ri in zip(t, r) if ti <= a], default=0.0) for a in at]
    np.testing.assert_array_equal(recall_at_time(t, r, at), brute)
    assert recall_at_time(t, r, 2.5) == 0.5 and recall_at_time([], [], [5.0]).tolist() == [0.0]
    assert time_to_recall(t, r, 0.5) == 2.5 and time_to_recall(t, r, 0.9) == 7.0
    assert time_to_recall(t, r * 0.8, 0.9) is None

"""Level Set Estimation: the intersected confidence intervals only shrink and equal the
running intersection of full-refit bands; classification and selection against
brute-force loops over the candidates (explicit level and implicit h = omega max f)."""
import numpy as np
import pytest
from scipy.linalg import cho_factor, cho_solve

from palpation.belief import Belief
from palpation.errors import ConfigError
from palpation.grid import Grid
from palpation.lse import LevelSetEstimation
from palpation.regions import Regions

EXTENT = (0.1, 0.1)
LS, SF, SN = 0.02, 1.0, 0.05


def se(A, B):
    return SF ** 2 * np.exp(-0.5 * ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1) / LS ** 2)


def setup(seed, n, **params):
    """A well-specified problem: the truth is a draw from the inference GP's prior."""
    rng = np.random.default_rng(seed)
    grid = Grid.over(EXTENT, (15, 15))
    P = grid.points
    f = np.linalg.cholesky(se(P, P) + 1e-9 * np.eye(len(P))) @ rng.standard_normal(len(P))
    b = Belief(grid, Regions.tile(EXTENT, (3, 3)), LS, SF, SN)
    lse = LevelSetEstimation(b, **params)
    idx = rng.integers(0, len(P), n)
    y = f[idx] + SN * rng.standard_normal(n)
    return b, lse, P[idx], y


def observe(b, lse, x, y):
    lse.observe(b.observe(x, y))


def test_intervals_only_shrink_and_equal_running_intersection():
    b, lse, X, y = setup(0, 30, tau=0.5)
    P = b.grid.points
    ref_lo, ref_hi = -3 * SF * np.ones(len(P)), 3 * SF * np.ones(len(P))   # prior band
    np.testing.assert_allclose(lse.lo, ref_lo)
    np.testing.assert_allclose(lse.hi, ref_hi)
    for t in range(30):
        lo0, hi0 = lse.lo.copy(), lse.hi.copy()
        observe(b, lse, X[t], y[t])
        assert np.all(lse.lo >= lo0), f"a lower bound decreased at update {t}"
        assert np.all(lse.hi <= hi0), f"an upper bound increased at update {t}"
        assert np.all(lse.lo <= lse.hi)
        # full refit band and running intersection
        Xn = X[: t + 1]
        cf = cho_factor(se(Xn, Xn) + SN ** 2 * np.eye(t + 1))
        Ks = se(Xn, P)
        mu = Ks.T @ cho_solve(cf, y[: t + 1])
        sd = np.sqrt(np.maximum(SF ** 2 - np.einsum("ij,ij->j", Ks, cho_solve(cf, Ks)), 0))
        ref_lo, ref_hi = np.maximum(ref_lo, mu - 3 * sd), np.minimum(ref_hi, mu + 3 * sd)
        assert np.all(ref_lo <= ref_hi), "the reference never needs the restart here"
        np.testing.assert_allclose(lse.lo, ref_lo, atol=1e-9)
        np.testing.assert_allclose(lse.hi, ref_hi, atol=1e-9)
    assert np.mean(lse.hi - lse.lo) < 0.5 * 6 * SF          # they did shrink


def test_empty_intersection_restarts_from_new_band():
    """Contradicting data (a misspecified model) restarts the interval from the new band."""
    grid = Grid.over(EXTENT, (5, 5))
    b = Belief(grid, Regions.tile(EXTENT, (1, 1)), LS, SF, 0.01)
    lse = LevelSetEstimation(b, tau=0.5)
    x = grid.points[12]
    for _ in range(3):
        observe(b, lse, x, 0.0)
    assert lse.hi[12] < 0.1
    restarted = intersected = 0
    for _ in range(30):
        lo0, hi0 = lse.lo.copy(), lse.hi.copy()
        observe(b, lse, x, 0.9)
        band_lo, band_hi = b.post.mean - 3 * b.post.sd, b.post.mean + 3 * b.post.sd
        empty = np.maximum(lo0, band_lo) > np.minimum(hi0, band_hi)
        np.testing.assert_allclose(lse.lo, np.where(empty, band_lo, np.maximum(lo0, band_lo)), atol=1e-12)
        np.testing.assert_allclose(lse.hi, np.where(empty, band_hi, np.minimum(hi0, band_hi)), atol=1e-12)
        restarted += empty[12]
        intersected += not empty[12]
    assert restarted >= 1 and intersected >= 1
    assert lse.lo[12] > 0.5                     # it followed the new data


@pytest.mark.parametrize("n", [5, 15, 30])
def test_explicit_classification_and_selection_brute_force(n):
    h, eps = 0.3, 0.1
    b, lse, X, y = setup(1, n, tau=h, eps=eps)
    for xi, yi in zip(X, y):
        observe(b, lse, xi, yi)
    cls = lse.classify()
    s = lse.scores()
    assert lse.level() == (h, h)
    best, best_j = -np.inf, None
    for j in range(len(cls)):
        lo, hi = lse.lo[j], lse.hi[j]
        if lo + eps > h:
            assert cls[j] == 1
        elif hi - eps <= h:
            assert cls[j] == -1
        else:
            assert cls[j] == 0
        amb = min(hi - h, h - lo)
        if cls[j] == 0:
            assert s[j] == pytest.approx(max(amb, 0.0), abs=1e-15)
            if amb > best:
                best, best_j = amb, j
        else:
            assert s[j] == 0.0
    assert (cls == 0).any()
    assert lse.select() == best_j


def test_classified_points_are_consistent_with_truth_when_well_specified():
    """With 3-sigma bands, classified points almost always lie on the right side of h."""
    b, lse, X, y = setup(4, 40, tau=0.0, eps=0.0)
    rng = np.random.default_rng(4)   # rebuild the same truth as setup(4, ...)
    P = b.grid.points
    f = np.linalg.cholesky(se(P, P) + 1e-9 * np.eye(len(P))) @ rng.standard_normal(len(P))
    for xi, yi in zip(X, y):
        observe(b, lse, xi, yi)
    cls = lse.classify()
    assert (cls != 0).sum() > 50
    wrong = ((cls == 1) & (f <= 0)) | ((cls == -1) & (f > 0))
    assert wrong.sum() <= 2


@pytest.mark.parametrize("n", [3, 12, 30])
def test_implicit_level_selects_unknown_or_possible_maximisers(n):
    omega, eps = 0.7, 0.1
    b, lse, X, y = setup(2, n, omega=omega, eps=eps)
    for xi, yi in zip(X, y):
        observe(b, lse, xi, yi)
    lo, hi = lse.lo, lse.hi
    h_opt = omega * max(hi)
    h_pes = omega * max(lo)
    assert lse.level() == pytest.approx((h_opt, h_pes))
    cls = lse.classify()
    s = lse.scores()
    max_lo = max(lo)
    allowed = []
    for j in range(len(lo)):
        unknown = not (lo[j] + eps > h_opt) and not (hi[j] - eps <= h_pes)
        expect = 1 if lo[j] + eps > h_opt else (-1 if hi[j] - eps <= h_pes else 0)
        assert cls[j] == expect
        maximiser = hi[j] >= max_lo
        if unknown or maximiser:
            allowed.append(j)
            assert s[j] == pytest.approx(hi[j] - lo[j], abs=1e-15)
        else:
            assert s[j] == 0.0
    assert lse.select() in allowed
    assert lse.select() == allowed[int(np.argmax((hi - lo)[allowed]))]


def test_bad_parameters():
    b = Belief(Grid.over(EXTENT, (4, 4)), Regions.tile(EXTENT, (1, 1)), LS)
    with pytest.raises(ConfigError, match="beta"):
        LevelSetEstimation(b, beta=0.0)
    for omega in (0.0, 1.0, -0.5):
        with pytest.raises(ConfigError, match="omega"):
            LevelSetEstimation(b, omega=omega)


def test_once_everything_is_classified_the_widest_interval_is_chosen_not_candidate_0():
    """A level far below the data: every point ends classified high (LSE's stopping point);
    with budget left the search must go where the intervals are widest."""
    b, lse, X, y = setup(3, 40, tau=-10.0)
    for xi, yi in zip(X, y):
        observe(b, lse, xi, yi)
    assert (lse.classify() == 1).all()
    width = lse.hi - lse.lo
    assert np.argmax(width) != 0                         # the old argmax of all zeros
    assert lse.select() == int(np.argmax(width))
    assert 0 < lse.scores().max() < 1e-9                 # below any real ambiguity score

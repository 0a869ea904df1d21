"""Restricted regions: signed distances vs brute force, the between-samples guarantee, coverage."""
import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from palpation.errors import ConfigError
from palpation.obstacles import Disc, Domain, FreeSpace, Mask, Polygon, random_discs, restricted_fraction


def boundary_distance(poly, p, n=20000):
    """Brute force: distance to a dense sampling of the polygon's boundary."""
    v = np.vstack([poly, poly[:1]])
    t = np.linspace(0, 1, n // len(poly), endpoint=False)
    pts = np.concatenate([a + t[:, None] * (b - a) for a, b in zip(v[:-1], v[1:])])
    return np.sqrt(((p[:, None, :] - pts[None]) ** 2).sum(-1)).min(1)


def test_disc_signed_distance():
    d = Disc((0.05, 0.04), 0.01)
    p = np.array([[0.05, 0.04], [0.07, 0.04], [0.05, 0.045], [0.0, 0.0]])
    np.testing.assert_allclose(d.signed_distance(p), [-0.01, 0.01, -0.005, np.hypot(0.05, 0.04) - 0.01])


def test_polygon_signed_distance_vs_brute_force_and_matplotlib():
    rng = np.random.default_rng(0)
    poly = np.array([[0.02, 0.02], [0.08, 0.03], [0.06, 0.07], [0.045, 0.04], [0.025, 0.075]])  # non-convex
    P = Polygon(poly)
    p = rng.uniform(0, 0.1, (400, 2))
    sd = P.signed_distance(p)
    inside = MplPath(poly).contains_points(p)
    assert np.array_equal(sd < 0, inside)
    np.testing.assert_allclose(np.abs(sd), boundary_distance(poly, p), atol=2e-5)
    assert P.signed_distance(p.reshape(20, 20, 2)).shape == (20, 20)


def brute_mask_distance(mask, extent, p):
    """Exact distance of points to the union of True cells (point-to-rectangle)."""
    ny, nx = mask.shape
    x0, x1, y0, y1 = extent
    px, py = (x1 - x0) / nx, (y1 - y0) / ny
    iy, ix = np.nonzero(mask)
    lx, ly = x0 + ix * px, y0 + iy * py
    dx = np.maximum(np.maximum(lx - p[:, None, 0], p[:, None, 0] - (lx + px)), 0)
    dy = np.maximum(np.maximum(ly - p[:, None, 1], p[:, None, 1] - (ly + py)), 0)
    return np.hypot(dx, dy).min(1)


def test_mask_is_a_conservative_lower_bound():
    rng = np.random.default_rng(1)
    mask = np.zeros((12, 16), bool)
    mask[3:6, 4:9] = True
    mask[8, 12] = True
    ext = (0.01, 0.09, 0.02, 0.08)
    M = Mask(mask, ext, upsample=4)
    p = rng.uniform([0.0, 0.0], [0.1, 0.1], (3000, 2))
    exact = brute_mask_distance(mask, ext, p)
    sd = M.signed_distance(p)
    fine_half_diag = 0.5 * np.hypot(0.08 / 64, 0.06 / 48)
    out = exact > 0
    assert np.all(sd[out] <= exact[out] + 1e-12)                       # never optimistic
    on = out & (p[:, 0] > 0.01) & (p[:, 0] < 0.09) & (p[:, 1] > 0.02) & (p[:, 1] < 0.08)
    assert np.all(sd[on] >= exact[on] - 4 * fine_half_diag)            # and tight to a few fine cells
    assert np.all(sd[~out] < 0)                                        # inside a True cell: negative


@pytest.mark.parametrize("region", [Disc((0.03, 0.05), 0.012),
                                    Polygon([[0.02, 0.02], [0.08, 0.03], [0.06, 0.07], [0.045, 0.04]])])
def test_signed_distance_is_1_lipschitz(region):
    rng = np.random.default_rng(2)
    a, b = rng.uniform(0, 0.1, (2, 2000, 2))
    lhs = np.abs(region.signed_distance(a) - region.signed_distance(b))
    assert np.all(lhs <= np.linalg.norm(a - b, axis=1) + 1e-15)


def test_path_check_catches_an_obstacle_between_samples():
    free = FreeSpace(Domain(0.1, 0.1), [Disc((0.051, 0.05), 2e-4)], tip_radius=1e-4)
    start = np.array([0.05, 0.05])
    xy = np.array([[[0.052, 0.05]]])                 # one sample 2 mm ahead, both ends clear
    assert np.all(free.clearance(np.vstack([start, xy[0]])) > 0)
    assert not free.path_feasible(start, xy, np.array([[0.002]]))[0]
    clear = FreeSpace(Domain(0.1, 0.1), [Disc((0.051, 0.055), 2e-4)], tip_radius=1e-4)
    assert clear.path_feasible(start, xy, np.array([[0.002]]))[0]


def test_path_feasible_is_sound_on_random_arcs():
    from palpation.dubins import UnicycleModel
    rng = np.random.default_rng(3)
    m = UnicycleModel()
    obs = [Disc((0.03, 0.03), 0.004), Polygon([[0.04, 0.02], [0.05, 0.02], [0.045, 0.035]])]
    free = FreeSpace(Domain(0.08, 0.06), obs, tip_radius=1e-3)
    z = rng.uniform(m.lower, m.upper, (200, m.dim))
    start = np.array([0.0365, 0.028, 0.0])
    coarse = m.rollout(z, start, m.sample_times(10.0))
    ok = free.path_feasible(start[:2], coarse.xy, coarse.seg_length)
    fine = m.rollout(z, start, m.sample_times(400.0)).xy
    exact = np.minimum(np.min([o.signed_distance(fine) for o in obs], axis=0) - 1e-3,
                       free.domain.inner_distance(fine))
    assert 0 < ok.sum() < len(ok)                     # the case is not trivial
    assert np.all(exact[ok].min(axis=1) >= 0)


def test_domain_and_fractions():
    dom = Domain(0.1, 0.05)
    np.testing.assert_allclose(dom.inner_distance(np.array([[0.05, 0.025], [0.01, 0.04], [-0.01, 0.02]])),
                               [0.025, 0.01, -0.01])
    d = Disc((0.05, 0.05), 0.02)
    np.testing.assert_allclose(restricted_fraction([d], (0.1, 0.1)), np.pi * 0.02 ** 2 / 0.01, rtol=1e-2)
    discs = random_discs((0.15, 0.15), 0.15, rng=0)
    f = restricted_fraction(discs, (0.15, 0.15))
    assert 0.13 <= f <= 0.17
    free = FreeSpace(Domain(0.1, 0.1), [d], tip_radius=0.005)
    np.testing.assert_allclose(free.free_fraction(400), 1 - np.pi * 0.025 ** 2 / 0.01, rtol=1e-2)


@pytest.mark.parametrize("make", [lambda: Disc((0, 0), -1.0), lambda: Disc((np.nan, 0), 1.0),
                                  lambda: Polygon([[0, 0], [1, 1]]), lambda: Polygon([[0, 0], [1, 1], [2, 2]]),
                                  lambda: Mask(np.array([[0, 2]]), (0, 1, 0, 1)),
                                  lambda: Mask(np.zeros((2, 2), bool), (0, 0, 0, 1)),
                                  lambda: FreeSpace(Domain(1, 1), ["not a region"]),
                                  lambda: FreeSpace(Domain(1, 1), [], tip_radius=-1.0),
                                  lambda: Domain(0.0, 1.0), lambda: random_discs((1, 1), 1.5, 0)])
def test_bad_regions(make):
    with pytest.raises(ConfigError):
        make()

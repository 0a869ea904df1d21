"""SEKernel against independent references: the SE formula written out, Gauss-Hermite
quadrature over the Girard input noise, and Gauss-Legendre / scipy quadrature of the
region covariance w_g(x) and the prior region variance Z_g."""
import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss
from numpy.polynomial.legendre import leggauss
from scipy.integrate import dblquad

from palpation.errors import ConfigError
from palpation.kernel import SEKernel


def se(a, b, ls, sf):
    """Plain SE kernel between single points a, b (2,)."""
    ls = np.broadcast_to(ls, (2,))
    return sf ** 2 * np.exp(-0.5 * np.sum((np.asarray(a) - np.asarray(b)) ** 2 / ls ** 2))


def girard(a, b, ls, sf, sa, sb):
    """E over e_a ~ N(0, sa^2 I), e_b ~ N(0, sb^2 I) of k(a + e_a, b + e_b), closed form;
    a may be a stack of points (..., 2)."""
    ls = np.broadcast_to(np.asarray(ls, dtype=float), (2,))
    lp2 = ls ** 2 + sa ** 2 + sb ** 2
    d = np.asarray(a) - np.asarray(b)
    return sf ** 2 * np.prod(np.sqrt(ls ** 2 / lp2)) * np.exp(-0.5 * np.sum(d ** 2 / lp2, axis=-1))


def gl_box(lo, hi, n=80):
    """Gauss-Legendre nodes (n*n, 2) and weights (n*n,) for the box [lo, hi] (area-weighted)."""
    t, w = leggauss(n)
    xs = 0.5 * (hi[0] - lo[0]) * t + 0.5 * (hi[0] + lo[0])
    ys = 0.5 * (hi[1] - lo[1]) * t + 0.5 * (hi[1] + lo[1])
    wx = 0.5 * (hi[0] - lo[0]) * w
    wy = 0.5 * (hi[1] - lo[1]) * w
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()]), np.outer(wy, wx).ravel()


def quad_region_cov(lo, hi, x, ls, sf, s=0.0, n=80):
    """(1/|g|) integral over g of E_e[k(t, x + e)] dt by Gauss-Legendre, the inner
    expectation in closed form only for s > 0 (checked against Gauss-Hermite below)."""
    P, W = gl_box(lo, hi, n)
    area = np.prod(np.asarray(hi) - np.asarray(lo))
    vals = girard(P, x, ls, sf, 0.0, s)
    return float(W @ vals / area)


BOXES = [
    (np.array([0.0, 0.0]), np.array([0.015, 0.015])),
    (np.array([0.01, 0.02]), np.array([0.05, 0.03])),
    (np.array([0.03, 0.00]), np.array([0.034, 0.06])),
    (np.array([0.0, 0.0]), np.array([0.15, 0.15])),
]
LENGTHS = [0.015, (0.01, 0.025), (0.03, 0.006)]


# -- the kernel itself -------------------------------------------------------------------

@pytest.mark.parametrize("ls", LENGTHS)
def test_kernel_matches_se_formula(ls):
    rng = np.random.default_rng(0)
    A, B = rng.uniform(0, 0.1, (7, 2)), rng.uniform(0, 0.1, (5, 2))
    k = SEKernel(ls, signal_sd=1.7)
    ref = np.array([[se(a, b, np.asarray(ls, float), 1.7) for b in B] for a in A])
    np.testing.assert_allclose(k(A, B), ref, rtol=1e-13, atol=0)
    np.testing.assert_allclose(k(A, A), k(A, A).T, rtol=1e-14)
    assert k.variance == pytest.approx(1.7 ** 2)


@pytest.mark.parametrize("ls", LENGTHS)
@pytest.mark.parametrize("s", [0.002, 0.01])
def test_girard_one_noisy_input_vs_gauss_hermite(ls, s):
    """E over e ~ N(0, s^2 I) of k(x + e, x') by a 2-D Gauss-Hermite product rule."""
    t, w = hermegauss(60)                       # probabilists' nodes: weight exp(-t^2/2)
    w = w / w.sum()
    E = np.stack(np.meshgrid(t, t), -1).reshape(-1, 2) * s
    Wt = np.outer(w, w).ravel()
    k = SEKernel(ls, signal_sd=1.3)
    rng = np.random.default_rng(1)
    A, B = rng.uniform(0, 0.06, (4, 2)), rng.uniform(0, 0.06, (3, 2))
    sa = np.array([s, s, s, s])
    got = k(A, B, sa, 0.0)
    lsv = np.asarray(ls, float)
    for i, a in enumerate(A):
        for j, b in enumerate(B):
            vals = 1.3 ** 2 * np.exp(-0.5 * np.sum((a + E - b) ** 2 / lsv ** 2, axis=1))
            assert got[i, j] == pytest.approx(Wt @ vals, abs=1e-8)
    # the other argument order is the transpose
    np.testing.assert_allclose(k(B, A, 0.0, sa), got.T, rtol=1e-14)


def test_girard_two_noisy_inputs_vs_gauss_hermite():
    """Independent noise on both inputs (sa, sb differ per point): 4-D Gauss-Hermite."""
    t, w = hermegauss(18)
    w = w / w.sum()
    g = np.stack(np.meshgrid(t, t, t, t, indexing="ij"), -1).reshape(-1, 4)
    Wt = np.einsum("i,j,k,l->ijkl", w, w, w, w).ravel()
    ls = np.array([0.012, 0.02])
    k = SEKernel(ls, signal_sd=0.9)
    A = np.array([[0.01, 0.02], [0.03, 0.01]])
    B = np.array([[0.02, 0.025], [0.0, 0.0], [0.04, 0.03]])
    sa, sb = np.array([0.003, 0.006]), np.array([0.001, 0.004, 0.005])
    got = k(A, B, sa, sb)
    for i, a in enumerate(A):
        for j, b in enumerate(B):
            pa = a + sa[i] * g[:, :2]
            pb = b + sb[j] * g[:, 2:]
            vals = 0.81 * np.exp(-0.5 * np.sum((pa - pb) ** 2 / ls ** 2, axis=1))
            assert got[i, j] == pytest.approx(Wt @ vals, abs=1e-8)


@pytest.mark.parametrize("s", [0.0, 0.004])
def test_grid_row_matches_pointwise_kernel(s):
    k = SEKernel((0.01, 0.02), 1.1)
    x, y = np.linspace(0, 0.08, 9), np.linspace(0, 0.05, 6)
    p = np.array([0.031, 0.012])
    XX, YY = np.meshgrid(x, y)                       # row-major over (iy, ix)
    ref = girard(np.column_stack([XX.ravel(), YY.ravel()]), p, (0.01, 0.02), 1.1, 0.0, s)
    np.testing.assert_allclose(k.grid(x, y, p, s), ref, rtol=1e-13)


# -- region covariance and prior region variance ------------------------------------------

@pytest.mark.parametrize("ls", LENGTHS)
@pytest.mark.parametrize("s", [0.0, 0.003])
def test_region_cov_vs_gauss_legendre(ls, s):
    k = SEKernel(ls, signal_sd=1.4)
    rng = np.random.default_rng(2)
    lo = np.array([b[0] for b in BOXES])
    hi = np.array([b[1] for b in BOXES])
    # points inside, near and outside the boxes
    X = np.vstack([rng.uniform(0, 0.15, (4, 2)), 0.5 * (lo[:2] + hi[:2]), hi[1] + 0.004])
    got = k.region_cov(lo, hi, X, s)
    assert got.shape == (len(lo), len(X))
    for g in range(len(lo)):
        for i, x in enumerate(X):
            ref = quad_region_cov(lo[g], hi[g], x, ls, 1.4, s, n=120)
            # relative 1e-4; the erf difference loses relative accuracy only where
            # w_g < 1e-12 (points > 5 length-scales from the box)
            assert got[g, i] == pytest.approx(ref, rel=1e-4, abs=1e-12)
            if ref > 1e-6:
                assert got[g, i] == pytest.approx(ref, rel=1e-6)


def test_region_cov_per_point_position_sd_vs_dblquad():
    """Per-observation position sd, each point against scipy's adaptive dblquad."""
    ls = np.array([0.01, 0.018])
    k = SEKernel(ls, signal_sd=1.0)
    lo, hi = np.array([[0.01, 0.015]]), np.array([[0.04, 0.03]])
    X = np.array([[0.02, 0.02], [0.045, 0.01], [0.0, 0.04]])
    s = np.array([0.0, 0.002, 0.006])
    got = k.region_cov(lo, hi, X, s)
    area = np.prod(hi - lo)
    for i, x in enumerate(X):
        f = lambda v, u: girard((u, v), x, ls, 1.0, 0.0, s[i])     # noqa: E731
        val, err = dblquad(f, lo[0, 0], hi[0, 0], lo[0, 1], hi[0, 1], epsabs=0, epsrel=1e-10)
        assert got[0, i] == pytest.approx(val / area, rel=1e-4)


def test_girard_region_cov_is_average_of_plain_region_cov_over_noise():
    """w_g(x; s) = E_e[w_g(x + e; 0)]: Gauss-Hermite over the noise of the s = 0 closed form."""
    k = SEKernel((0.012, 0.02), 1.0)
    lo, hi = np.array([[0.01, 0.0], [0.03, 0.04]]), np.array([[0.03, 0.02], [0.06, 0.05]])
    x, s = np.array([0.028, 0.035]), 0.005
    t, w = hermegauss(60)
    w = w / w.sum()
    E = np.stack(np.meshgrid(t, t), -1).reshape(-1, 2) * s
    ref = k.region_cov(lo, hi, x + E, 0.0) @ np.outer(w, w).ravel()
    np.testing.assert_allclose(k.region_cov(lo, hi, x[None], s)[:, 0], ref, rtol=1e-8)


@pytest.mark.parametrize("ls", LENGTHS)
def test_region_var_vs_gauss_legendre(ls):
    """Z_g = (1/|g|^2) double integral over g x g; the SE kernel factorises per axis, so each
    axis's 2-D integral is done by a Gauss-Legendre product rule."""
    k = SEKernel(ls, signal_sd=0.8)
    lsv = np.broadcast_to(np.asarray(ls, float), (2,))
    lo = np.array([b[0] for b in BOXES])
    hi = np.array([b[1] for b in BOXES])
    got = k.region_var(lo, hi)
    t, w = leggauss(200)
    for g in range(len(lo)):
        ref = 0.64
        for d in range(2):
            a, b = lo[g, d], hi[g, d]
            u = 0.5 * (b - a) * t + 0.5 * (a + b)
            wu = 0.5 * (b - a) * w
            ref *= wu @ np.exp(-0.5 * np.subtract.outer(u, u) ** 2 / lsv[d] ** 2) @ wu / (b - a) ** 2
        assert got[g] == pytest.approx(ref, rel=1e-4)


def test_region_var_full_4d_quadrature_one_box():
    """No factorisation assumed: a 4-D Gauss-Legendre rule over g x g."""
    ls = (0.01, 0.02)
    k = SEKernel(ls, signal_sd=1.0)
    lo, hi = np.array([0.0, 0.01]), np.array([0.02, 0.04])
    P, W = gl_box(lo, hi, n=24)
    area = np.prod(hi - lo)
    d = (P[:, None, :] - P[None, :, :]) ** 2 / np.array(ls) ** 2
    ref = W @ np.exp(-0.5 * d.sum(-1)) @ W / area ** 2
    assert k.region_var(lo[None], hi[None])[0] == pytest.approx(ref, rel=1e-4)


def test_region_limits_small_box_is_point_variance():
    """A tiny box: w_g(x) -> k(c, x) and Z_g -> sf^2."""
    k = SEKernel(0.02, 1.5)
    c = np.array([0.03, 0.04])
    lo, hi = (c - 1e-6)[None], (c + 1e-6)[None]
    x = np.array([[0.035, 0.03]])
    assert k.region_cov(lo, hi, x)[0, 0] == pytest.approx(se(c, x[0], 0.02, 1.5), rel=1e-6)
    assert k.region_var(lo, hi)[0] == pytest.approx(2.25, rel=1e-6)


@pytest.mark.parametrize("bad", [0.0, -0.01, np.nan, (0.01, 0.0)])
def test_bad_lengthscale(bad):
    with pytest.raises(ConfigError, match="lengthscale"):
        SEKernel(bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf])
def test_bad_signal_sd(bad):
    with pytest.raises(ConfigError, match="signal_sd"):
        SEKernel(0.01, bad)

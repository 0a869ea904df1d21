"""The phantom suite (palpation.suite): fixed disjoint splits, deterministic draws, and each
family's claims measured from the map itself (ground truth under the paper's rule, GP
length-scale from the curvature at the maximum, artery width across the curve's normal,
tumour diameter and peak, inclusions cut by the boundary), plus a short search per family."""
from functools import lru_cache

import numpy as np
import pytest
from scipy import ndimage

import palpation as pp
from palpation import suite as S
from palpation.errors import ConfigError
from palpation.kernel import SEKernel
from palpation.metrics import true_regions
from palpation.regions import Regions

FAMILIES = list(S.FAMILIES)
SYNTHETIC = [f for f in FAMILIES if f != "bundled"]
INCLUSION_FAMILIES = ["tumours", "artery", "artery_tumours", "edge", "marginal_artery"]
ARTERY_FAMILIES = ["artery", "artery_tumours", "marginal_artery"]


@lru_cache(maxsize=None)
def draw(family, seed):
    return S.suite_phantom(family, seed)


@lru_cache(maxsize=None)
def layout(family, seed):
    return S.suite_layout(family, seed)


def truth(family, ph):
    """Ground-truth regions as prepare_search builds them: the family's tiling, the GP
    with the family's length-scale (signal sd 1), noise sd 0.01, tau 1, theta 0.8."""
    o = S.recommended_options(family, ph)
    return true_regions(ph.values, ph.grid, Regions.tile(ph.extent, o["regions"]), 1.0, 0.8, "gp",
                        SEKernel(o["lengthscale"], 1.0), 0.01)


def fine(ph, lo, hi, step=1e-4):
    """The map bilinearly resampled at `step` m over the box [lo, hi] (clipped to the chart)."""
    lo, hi = np.clip(lo, 0, ph.extent), np.clip(hi, 0, ph.extent)
    x, y = np.arange(lo[0], hi[0] + 1e-12, step), np.arange(lo[1], hi[1] + 1e-12, step)
    X, Y = np.meshgrid(x, y)
    return ph.value_at(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)


# -- splits and the API ------------------------------------------------------------------

def test_splits_are_fixed_and_disjoint():
    assert S.DEV_SEEDS == tuple(range(1000, 1020))
    assert S.VAL_SEEDS == tuple(range(2000, 2040))
    assert not set(S.DEV_SEEDS) & set(S.VAL_SEEDS)
    assert S.SPLITS == {"dev": S.DEV_SEEDS, "val": S.VAL_SEEDS}


def test_families_have_generator_description_regions():
    assert set(FAMILIES) == {"gp8", "gp15", "gp30", "tumours", "artery", "artery_tumours", "edge",
                             "marginal_artery", "bundled"}
    for name, fam in S.FAMILIES.items():
        generate, description, regions, search_ls = fam       # a NamedTuple: unpacks too
        assert callable(generate) and isinstance(description, str) and 20 < len(description) < 120
        assert len(regions) == 2 and (search_ls is None or search_ls > 0)


@pytest.mark.parametrize("family", FAMILIES)
def test_deterministic_per_seed_and_different_across_seeds(family):
    a, b = S.FAMILIES[family].generate(1000), S.suite_phantom(family, 1000)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.lengthscale_hint == b.lengthscale_hint and a.name == b.name
    c = S.suite_phantom(family, 1001)
    if family == "bundled":
        np.testing.assert_array_equal(c.values, pp.Phantom.load("2tumors").values)
        assert c.name == "bundled-2tumors"
    else:
        assert not np.allclose(a.values, c.values)
        assert a.name == f"{family}-1000" and c.name == f"{family}-1001"


def test_families_do_not_share_draws():
    # the same seed gives unrelated host levels and layouts in different families
    hosts = {f: layout(f, 1000).host for f in INCLUSION_FAMILIES}
    assert len(set(np.round(list(hosts.values()), 9))) == len(hosts)


def test_phantom_suite_lists_family_seed_phantom():
    out = pp.Phantom.suite("val", families=["tumours", "bundled"], n=3)
    assert [(f, s) for f, s, _ in out] == [("tumours", 2000), ("tumours", 2001), ("tumours", 2002),
                                            ("bundled", 2000)]          # the bundled map once
    for f, s, ph in out:
        np.testing.assert_array_equal(ph.values, S.suite_phantom(f, s).values)
    dev = S.suite("dev", n=1)
    assert [f for f, _, _ in dev] == FAMILIES and {s for _, s, _ in dev} == {1000}
    assert len(S.suite("dev", "gp8")) == len(S.DEV_SEEDS)


@pytest.mark.parametrize("call, key", [
    (lambda: S.suite("test"), "split"),
    (lambda: S.suite("dev", ["tumors"]), "family"),
    (lambda: S.suite("dev", n=0), "n must"),
    (lambda: S.suite("dev", n=21), "n must"),
    (lambda: S.suite_phantom("gp8", -1), "seed"),
    (lambda: S.suite_phantom("gp8", 1.5), "seed"),
    (lambda: S.recommended_options("nope", draw("gp8", 1000)), "family"),
])
def test_bad_input_raises_config_error(call, key):
    with pytest.raises(ConfigError, match=key):
        call()


def test_recommended_options():
    ph = draw("tumours", 1000)
    assert S.recommended_options("tumours", ph) == {"tau": 1.0, "theta": 0.8,
                                                     "lengthscale": ph.lengthscale_hint, "regions": (10, 10)}
    art = draw("artery", 1000)
    assert S.recommended_options("artery", art)["regions"] == (20, 20)
    # a belief wider than the artery's own 1-1.5 mm (the truth keeps the hint)
    assert S.recommended_options("artery", art)["lengthscale"] == 0.004 > 2 * art.lengthscale_hint
    ma = draw("marginal_artery", 1000)
    assert S.recommended_options("marginal_artery", ma)["lengthscale"] == 0.008     # the issue's case
    assert S.recommended_options("marginal_artery", ma)["regions"] == (10, 10)


# -- what every family promises ----------------------------------------------------------

@pytest.mark.parametrize("family", FAMILIES)
def test_chart_values_and_scale(family):
    for seed in (1000, 2000):
        ph = draw(family, seed)
        assert np.all(np.isfinite(ph.values)) and ph.values.min() >= 0
        assert 300 <= ph.values.max() * ph.stiffness_scale <= 2000            # N/m, like the lab's
        assert 0.001 <= ph.lengthscale_hint <= 0.03
        if family == "bundled":
            assert ph.extent == pytest.approx((0.0782, 0.0842), abs=1e-4)
            continue
        assert ph.extent == (0.08, 0.08) and ph.values.shape == (81, 81)
        if family.startswith("gp"):
            assert ph.values.max() == pytest.approx(5.0) and (ph.values == 0).mean() > 0.05   # clipped
            assert ph.lengthscale_hint == int(family[2:]) / 1000
        else:
            host = np.median(ph.values)                                    # most of the chart is host
            assert 0.18 <= host <= 0.5
            assert np.percentile(ph.values, 25) > 0.15 and np.ptp(ph.values[ph.values < 0.6]) > 0.01


@pytest.mark.parametrize("family", FAMILIES)
def test_ground_truth_has_true_regions_but_not_all(family):
    for seed in (S.DEV_SEEDS[:3] + S.VAL_SEEDS[:2] if family != "bundled" else (1000,)):
        t = truth(family, draw(family, seed))
        assert 0 < t.sum() < len(t), (family, seed, int(t.sum()))


def test_gp_families_lengthscale_from_the_map():
    """For an SE GP, at a maximum E[f'' | f] = -f / l^2, so sqrt(f / -f'') (a quadratic
    fit about the global maximum) estimates l; the median over dev seeds is within
    0.6-1.3 l for each family and orders 8 < 15 < 30 mm."""
    est = {}
    for family in ("gp8", "gp15", "gp30"):
        l = int(family[2:]) / 1000
        r = []
        for seed in S.DEV_SEEDS[:8]:
            ph = draw(family, seed)
            v, h = ph.values, ph.grid.x[1]
            w = max(2, int(0.25 * l / h))
            iy, ix = np.unravel_index(v.argmax(), v.shape)
            iy, ix = np.clip(iy, w, v.shape[0] - 1 - w), np.clip(ix, w, v.shape[1] - 1 - w)
            Y, X = (np.mgrid[-w:w + 1, -w:w + 1] * h).reshape(2, -1)
            A = np.column_stack([np.ones_like(X), X, Y, X ** 2, Y ** 2, X * Y])
            c = np.linalg.lstsq(A, v[iy - w:iy + w + 1, ix - w:ix + w + 1].ravel(), rcond=None)[0]
            lam = -np.linalg.eigvalsh([[2 * c[3], c[5]], [c[5], 2 * c[4]]])
            r.append(np.sqrt(c[0] / np.sqrt(np.prod(np.clip(lam, 1e-9, None)))))
        est[family] = np.median(r)
        assert 0.6 * l < est[family] < 1.3 * l, (family, est[family])
    assert est["gp8"] < est["gp15"] < est["gp30"]


def _artery_widths(ph, art, n=60):
    """Width (m) of the above-tau run through the centreline along the normal, at n
    points of the curve (its ends and points whose normal leaves the chart skipped)."""
    s = np.arange(-0.006, 0.006 + 1e-12, 5e-5)
    out = []
    for p, q in zip(art.curve(n)[3:-3], art.normals(n)[3:-3]):
        line = p + s[:, None] * q
        if np.any(line < 0) or np.any(line > 0.08):
            continue
        above = ph.value_at(line) > 1.0
        i = len(s) // 2
        lo = i - np.argmin(above[i::-1]) if not above[i::-1].all() else 0
        hi = i + np.argmin(above[i:]) if not above[i:].all() else len(s)
        out.append((hi - lo) * 5e-5)
    return np.array(out)


@pytest.mark.parametrize("family", ARTERY_FAMILIES)
def test_artery_width_across_the_normal(family):
    for seed in S.DEV_SEEDS[:4]:
        ph, lay = draw(family, seed), layout(family, seed)
        assert len(lay.arteries) == 1
        art = lay.arteries[0]
        w = _artery_widths(ph, art)
        assert len(w) > 20
        assert 0.002 <= np.median(w) <= 0.004, (family, seed, np.median(w))
        assert np.mean((w >= 0.00175) & (w <= 0.00425)) > 0.9
        assert np.median(w) == pytest.approx(art.width, abs=3e-4)                  # as drawn
        ridge = ph.value_at(art.curve(200)[5:-5])
        assert 1.4 < np.median(ridge) <= 3.0 and ridge.max() <= 3.0 + 1e-9          # 1.5-3 x tau


def test_artery_family_has_no_tumour():
    """All of the above-tau set lies within the band: within 2.5 mm of the centreline."""
    for seed in S.DEV_SEEDS[:4]:
        ph, art = draw("artery", seed), layout("artery", seed).arteries[0]
        pts = ph.grid.points[ph.values.ravel() > 1.0]
        curve = art.curve(4000)
        d = np.min(np.linalg.norm(pts[:, None] - curve[None, ::4], axis=-1), axis=1)
        assert len(pts) > 0 and d.max() < 0.0025


def _components(ph, level=1.0):
    lab, n = ndimage.label(ph.values > level, structure=np.ones((3, 3)))
    return lab, n


def _half_height_diameter(ph, mask, host):
    """Equivalent-circle diameter (m) of the connected set above (host + peak) / 2 that
    holds the component's peak, on a 0.1 mm resampling of the map."""
    iy, ix = np.nonzero(mask)
    peak = ph.values[mask].max()
    lo = np.array([ph.grid.x[ix.min()], ph.grid.y[iy.min()]]) - 0.002
    hi = np.array([ph.grid.x[ix.max()], ph.grid.y[iy.max()]]) + 0.002
    f = fine(ph, lo, hi)
    lab, _ = ndimage.label(f > 0.5 * (host + peak))
    core = lab == lab.flat[np.argmax(f)]
    return 2 * np.sqrt(core.sum() * 1e-8 / np.pi), peak


def test_tumour_diameters_and_peaks_from_the_map():
    peaks, counts = [], []
    for seed in S.DEV_SEEDS:
        ph, lay = draw("tumours", seed), layout("tumours", seed)
        lab, n = _components(ph)
        counts.append(n)
        assert n == len(lay.inclusions)                # non-overlapping: one above-tau set each
        host = np.median(ph.values[~ndimage.binary_dilation(lab > 0, iterations=6)])
        assert 0.18 <= host <= 0.5
        drawn = sorted(i.diameter for i in lay.inclusions)
        measured = []
        for k in range(1, n + 1):
            d, peak = _half_height_diameter(ph, lab == k, host)
            assert 0.004 <= d <= 0.020, (seed, d)
            assert 1.2 <= peak <= 5.0
            measured.append(d)
            peaks.append(peak)
        np.testing.assert_allclose(sorted(measured), drawn, atol=6e-4)
    assert min(counts) >= 1 and max(counts) <= 5 and len(set(counts)) >= 3
    assert min(peaks) < 1.5 and max(peaks) > 3.5          # marginal to 5 x tau across the family


@pytest.mark.parametrize("family, n_max, peak_range", [("edge", 3, (1.5, 5.0)),
                                                        ("artery_tumours", 3, (1.2, 5.0))])
def test_inclusion_counts_and_peaks(family, n_max, peak_range):
    for seed in S.DEV_SEEDS[:6]:
        lay = layout(family, seed)
        assert 1 <= len(lay.inclusions) <= n_max
        ph = draw(family, seed)
        for inc in lay.inclusions:
            c = np.clip(inc.centre, 0, 0.08)
            window = fine(ph, c - inc.diameter / 2, c + inc.diameter / 2, step=5e-4)
            assert peak_range[0] <= window.max() <= peak_range[1] + 1e-9


def test_edge_inclusions_touch_the_boundary():
    for seed in S.DEV_SEEDS[:8]:
        ph, lay = draw("edge", seed), layout("edge", seed)
        lab, n = _components(ph)
        assert n == len(lay.inclusions) and 1 <= n <= 3
        border = np.zeros_like(lab, bool)
        border[[0, -1], :] = border[:, [0, -1]] = True
        for k in range(1, n + 1):
            assert (border & (lab == k)).any(), (seed, k)      # cut by the chart's edge
            assert (lab == k).sum() >= 6                        # and partly inside it


def test_marginal_artery_is_the_issues_case():
    for seed in S.DEV_SEEDS[:5]:
        ph, lay = draw("marginal_artery", seed), layout("marginal_artery", seed)
        assert len(lay.inclusions) == 1 and len(lay.arteries) == 1
        assert ph.lengthscale_hint == 0.008
        inc = lay.inclusions[0]
        disc = np.linalg.norm(ph.grid.points - inc.centre, axis=1) < inc.diameter / 2
        assert 1.3 <= ph.values.ravel()[disc].max() <= 1.5           # marginal: ~1.4 x tau
        # the tumour alone yields true regions (10 x 10, l = 8 mm): there is something to find
        o = S.recommended_options("marginal_artery", ph)
        regions = Regions.tile(ph.extent, o["regions"])
        t = truth("marginal_artery", ph)
        centres = (regions.lo + regions.hi) / 2
        art_d = np.min(np.linalg.norm(centres[:, None] - lay.arteries[0].curve(400)[None], axis=-1), axis=1)
        near_tumour = np.linalg.norm(centres - inc.centre, axis=1) < inc.diameter / 2 + 0.004
        assert (t & near_tumour & (art_d > 0.0085)).any(), seed


@pytest.mark.parametrize("family", FAMILIES)
def test_run_search_smoke(family):
    ph = draw(family, 1000)
    res = pp.run_search(ph, algorithm="aas", budget=10, seed=0, **S.recommended_options(family, ph))
    assert len(res.recall) == 10 and np.all((res.recall >= 0) & (res.recall <= 1))
    assert res.truth.any() and res.points.shape == (10, 2)
    np.testing.assert_array_equal(res.truth, truth(family, ph))

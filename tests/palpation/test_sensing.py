"""Stiffness from force-indentation samples: exactness without noise, unbiasedness and the
least-squares standard error with noise, the contact threshold and the fall-backs."""
import numpy as np
import pytest

from palpation.errors import ConfigError
from palpation.sensing import Indenter, estimate_stiffness


@pytest.mark.parametrize("k", [0.0, 60.0, 300.0, 1500.0])
def test_zero_noise_indenter_returns_k_exactly(k):
    ind = Indenter(force_noise_sd=0.0)
    assert ind.measure(k, np.random.default_rng(0)) == k
    d, f = ind.press(k, np.random.default_rng(0))
    np.testing.assert_array_equal(f, k * d)


def test_press_samples():
    ind = Indenter(depth=0.004, steps=8, force_noise_sd=0.0)
    d, f = ind.press(250.0, np.random.default_rng(0))
    np.testing.assert_allclose(d, 0.0005 * np.arange(1, 9))
    assert estimate_stiffness(d, f) == pytest.approx(250.0, rel=1e-12)


def test_noiseless_line_with_intercept():
    d = np.linspace(0.0005, 0.003, 12)
    f = 420.0 * d + 0.3
    assert estimate_stiffness(d, f) == pytest.approx(420.0, rel=1e-12)


def test_noisy_line_is_least_squares_slope_and_unbiased():
    rng = np.random.default_rng(1)
    k, b, sd = 500.0, 0.2, 0.03
    d = np.linspace(0.0003, 0.003, 10)
    se = sd / np.sqrt(np.sum((d - d.mean()) ** 2))            # sd of the OLS slope
    est = []
    for t in range(3000):
        f = k * d + b + sd * rng.standard_normal(d.size)   # every sample far above 0.08 N
        e = estimate_stiffness(d, f)
        if t < 100:
            assert e == pytest.approx(np.polyfit(d, f, 1)[0], rel=1e-9)
        est.append(e)
    est = np.array(est)
    assert abs(est.mean() - k) < 3 * se / np.sqrt(len(est))
    assert est.std(ddof=1) == pytest.approx(se, rel=0.06)


def test_indenter_measure_is_unbiased_with_noise():
    ind = Indenter(depth=0.003, steps=10, force_noise_sd=0.03)
    rng = np.random.default_rng(2)
    k = 900.0                                               # 0.27 N at the first step
    est = np.array([ind.measure(k, rng) for _ in range(3000)])
    d = np.linspace(0.0003, 0.003, 10)
    se = 0.03 / np.sqrt(np.sum((d - d.mean()) ** 2))
    assert abs(est.mean() - k) < 3 * se / np.sqrt(len(est))
    assert est.std(ddof=1) == pytest.approx(se, rel=0.06)


def test_samples_before_contact_are_ignored():
    """Force is zero until contact at 1 mm, then linear: the slope after contact is k."""
    d = np.linspace(0.0, 0.003, 31)
    f = np.where(d > 0.001, 700.0 * (d - 0.001), 0.0)
    assert estimate_stiffness(d, f, threshold=0.08) == pytest.approx(700.0, rel=1e-12)
    # the zero-intercept slope through all samples would be wrong
    assert d @ f / (d @ d) < 650.0


def test_fallback_zero_intercept_slope():
    d = np.array([0.0, 0.001, 0.002])
    f = np.array([0.0, 0.05, 0.09])                          # only one sample above 0.08 N
    ref = (0.001 * 0.05 + 0.002 * 0.09) / (0.001 ** 2 + 0.002 ** 2)
    assert estimate_stiffness(d, f) == pytest.approx(ref)


def test_no_indentation_gives_zero():
    assert estimate_stiffness(np.zeros(4), np.zeros(4)) == 0.0


def test_mismatched_lengths():
    with pytest.raises(ConfigError, match="same length"):
        estimate_stiffness(np.ones(3), np.ones(4))


@pytest.mark.parametrize("kw", [{"depth": 0.0}, {"depth": -0.001}, {"steps": 1}, {"force_noise_sd": -0.1}])
def test_bad_indenter(kw):
    with pytest.raises(ConfigError, match="Indenter needs"):
        Indenter(**kw)


def test_stiffness_fit_standard_error_matches_the_spread_over_repeated_presses():
    """se of the slope against the sd of k over 2000 noisy presses (same design)."""
    from palpation.sensing import stiffness_fit

    rng = np.random.default_rng(5)
    d = np.linspace(2e-4, 3e-3, 12)
    fits = np.array([stiffness_fit(d, 800.0 * d + 0.05 + 0.03 * rng.standard_normal(d.size), 0.0)
                     for _ in range(2000)])
    assert abs(fits[:, 0].mean() - 800.0) < 3 * fits[:, 0].std() / np.sqrt(2000)
    assert fits[:, 1].mean() == pytest.approx(fits[:, 0].std(), rel=0.05)
    k, se = stiffness_fit(d, 800.0 * d, 0.0)           # exact data: no spread
    assert k == pytest.approx(800.0) and se < 1e-9

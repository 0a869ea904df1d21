"""Prior maps and their decay."""
import numpy as np
import pytest

from palpation.errors import ConfigError
from palpation.prior import ExponentialDecay, GaussianBlobs, PriorMap, as_decay


def test_blobs_on_grid_follow_the_map_convention():
    b = GaussianBlobs([[0.02, 0.05], [0.07, 0.01]], widths=[0.01, 0.005], weights=[1.0, 0.5])
    ext, shape = (0.08, 0.06), (7, 9)                       # ny = 7, nx = 9: transposition would fail
    g = b.on_grid(ext, shape)
    assert g.shape == shape
    x, y = np.linspace(0, 0.08, 9), np.linspace(0, 0.06, 7)
    iy, ix = 5, 2
    ref = (np.exp(-((x[ix] - 0.02) ** 2 + (y[iy] - 0.05) ** 2) / (2 * 0.01 ** 2))
           + 0.5 * np.exp(-((x[ix] - 0.07) ** 2 + (y[iy] - 0.01) ** 2) / (2 * 0.005 ** 2)))
    np.testing.assert_allclose(g[iy, ix], ref, rtol=1e-14)
    np.testing.assert_allclose(b(np.array([0.02, 0.05])), 1.0 + 0.5 * np.exp(-(0.05 ** 2 + 0.04 ** 2) / 5e-5))


def test_prior_map_is_normalised_and_checked():
    a = np.arange(12.0).reshape(3, 4)
    p = PriorMap(a)
    np.testing.assert_allclose(p.values, a / 11.0)
    np.testing.assert_allclose(PriorMap(a, normalise=False).values, a)
    with pytest.raises(ConfigError, match="shape"):
        p.on_grid((1.0, 1.0), (4, 3))


@pytest.mark.parametrize("bad, msg", [(np.array([[0.0, np.nan], [1.0, 1.0]]), "NaN"),
                                      (np.array([[0.0, np.inf], [1.0, 1.0]]), "NaN"),
                                      (np.array([[0.0, -1.0], [1.0, 1.0]]), ">= 0"),
                                      (np.zeros(4), "2-D")])
def test_prior_map_bad_values(bad, msg):
    with pytest.raises(ConfigError, match=msg):
        PriorMap(bad)


@pytest.mark.parametrize("kw", [dict(centres=[]), dict(centres=[[0, np.nan]]), dict(centres=[[0, 0]], widths=0.0),
                                dict(centres=[[0, 0]], weights=-1.0)])
def test_blobs_bad_values(kw):
    with pytest.raises(ConfigError):
        GaussianBlobs(**kw)


def test_exponential_decay_halves_every_half_life():
    d = ExponentialDecay(alpha0=2.0, half_life=7.0)
    np.testing.assert_allclose(d(np.array([0.0, 7.0, 14.0, 3.5])), [2.0, 1.0, 0.5, 2.0 / np.sqrt(2)], rtol=1e-14)
    np.testing.assert_allclose(d(10.0), 2.0 * np.exp(-np.log(2) * 10 / 7))
    with pytest.raises(ConfigError):
        ExponentialDecay(half_life=0.0)
    with pytest.raises(ConfigError):
        ExponentialDecay(alpha0=-1.0)


def test_as_decay():
    np.testing.assert_allclose(as_decay(0.3)(np.array([0.0, 100.0])), [0.3, 0.3])
    f = lambda t: 1.0 / (1.0 + np.asarray(t))
    assert as_decay(f) is f
    assert isinstance(as_decay(None), ExponentialDecay)
    with pytest.raises(ConfigError):
        as_decay("fast")

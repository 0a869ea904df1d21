"""Unicycle primitives: closed-form roll-out vs a fine explicit Euler integration."""
import numpy as np
import pytest

from palpation.dubins import UnicycleModel, sinc_terms
from palpation.errors import ConfigError


def euler(z, start, tau, dt=1e-6):
    """Explicit Euler of x' = v cos th, y' = v sin th, th' = w; returns (times, x, y, th) on the fine grid."""
    v = np.repeat(z[0::2], int(round(tau / dt)))
    w = np.repeat(z[1::2], int(round(tau / dt)))
    th = start[2] + np.concatenate([[0.0], np.cumsum(w * dt)])
    x = start[0] + np.concatenate([[0.0], np.cumsum(v * np.cos(th[:-1]) * dt)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(v * np.sin(th[:-1]) * dt)])
    return x, y, th


@pytest.mark.parametrize("rate_times", ["regular", "irregular"])
def test_rollout_matches_fine_euler(rate_times):
    m = UnicycleModel()
    dt = 1e-6
    rng = np.random.default_rng(3)
    z = rng.uniform(m.lower, m.upper, size=(4, m.dim))
    z[1, 1::2] = 0.0                      # straight primitives
    z[2, 1::2] = [1e-13, -1e-13, 0.3, -0.3, 0.0]
    start = np.array([0.05, 0.07, 1.1])
    times = m.sample_times(10.0) if rate_times == "regular" else np.unique(np.round(rng.uniform(0.01, 5.0, 37) / dt) * dt)
    r = m.rollout(z, start, times)
    idx = np.round(times / dt).astype(int)
    for b in range(z.shape[0]):
        x, y, th = euler(z[b], start, m.duration, dt)
        # Euler's own error is O(v w dt T) ~ 1e-11 m; 1e-6 of the path scale (mm) = 1e-9 m
        np.testing.assert_allclose(r.xy[b, :, 0], x[idx], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.xy[b, :, 1], y[idx], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.heading[b], th[idx], rtol=0, atol=1e-9)


def test_straight_line_limit_is_smooth():
    m = UnicycleModel(n_primitives=1, duration=2.0)
    start = np.array([0.01, 0.02, 0.4])
    t = m.sample_times(5.0)
    line = m.rollout(np.array([3e-3, 0.0]), start, t).xy
    exact = start[:2] + 3e-3 * t[:, None] * np.array([np.cos(0.4), np.sin(0.4)])
    np.testing.assert_allclose(line, exact, atol=1e-15)
    for w in (1e-15, -1e-12, 1e-9):
        near = m.rollout(np.array([3e-3, w]), start, t).xy
        assert np.all(np.isfinite(near))
        # first-order deviation from the line: v t^2 w / 2
        assert np.abs(near - line).max() <= 3e-3 * 2.0 ** 2 * abs(w) / 2 * 1.01 + 1e-18


def test_sinc_terms_series_near_zero():
    a = np.array([0.0, 1e-8, -1e-5, 1e-3, 0.5, -1.2])
    s, c = sinc_terms(a)
    ref_s = np.where(a == 0, 1.0, np.sin(a) / np.where(a == 0, 1, a))
    ref_c = np.where(np.abs(a) < 1e-4, a / 2 - a ** 3 / 24, (1 - np.cos(a)) / np.where(a == 0, 1, a))
    np.testing.assert_allclose(s, ref_s, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(c, ref_c, rtol=1e-9, atol=1e-16)


def test_batch_equals_single_and_segment_lengths():
    m = UnicycleModel()
    rng = np.random.default_rng(0)
    z = rng.uniform(m.lower, m.upper, size=(6, m.dim))
    start = np.array([0.02, 0.03, -0.5])
    for times in (m.sample_times(10.0), np.array([0.3, 0.9, 1.0, 2.45, 4.99, 5.0])):
        batch = m.rollout(z, start, times)
        for b in range(6):
            one = m.rollout(z[b], start, times)
            np.testing.assert_allclose(one.xy, batch.xy[b], atol=1e-15)
            np.testing.assert_allclose(one.heading, batch.heading[b], atol=1e-15)
            # arc length from the plan: v times the time in each primitive
            t0 = np.concatenate([[0.0], times[:-1]])
            tt = np.linspace(t0, times, 2001)            # fine polyline along each segment
            fine = m.rollout(z[b], start, np.unique(np.clip(tt.ravel(), 1e-9, None)))
            poly = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine.xy, axis=0), axis=1))])
            tf = fine.times
            at = np.interp(times, tf, poly) - np.interp(t0, tf, poly, left=0.0)
            np.testing.assert_allclose(one.seg_length, at, rtol=1e-5, atol=1e-9)
        fast = m.rollout(z, start, times, headings=False)            # what the planner's cost reads
        assert fast.heading is None
        np.testing.assert_array_equal(fast.xy, batch.xy)
        np.testing.assert_array_equal(fast.seg_length, batch.seg_length)


def test_end_pose_and_bounds():
    m = UnicycleModel()
    assert m.dim == 10 and m.horizon == 5.0
    np.testing.assert_allclose(m.lower, np.tile([1e-4, -0.3], 5))
    np.testing.assert_allclose(m.upper, np.tile([5e-3, 0.3], 5))
    z = np.tile([2e-3, 0.1], 5)
    r = m.rollout(z, [0, 0, 0], m.sample_times(1.0))
    np.testing.assert_allclose(m.end_pose(z, [0, 0, 0]), [*r.xy[-1], r.heading[-1]], atol=1e-15)
    # a constant-turn plan lies on a circle of radius v / w
    R = 2e-3 / 0.1
    d = np.linalg.norm(r.xy - np.array([0.0, R]), axis=1)
    np.testing.assert_allclose(d, R, rtol=1e-12)


@pytest.mark.parametrize("kw", [dict(n_primitives=0), dict(duration=-1.0), dict(v_bounds=(2e-3, 1e-3)),
                                dict(w_bounds=(0.3, 0.3)), dict(v_bounds=(-1e-3, 1e-3)),
                                dict(v_bounds=(0.0, np.nan))])
def test_bad_model_settings(kw):
    with pytest.raises(ConfigError):
        UnicycleModel(**kw)


def test_bad_rollout_input():
    m = UnicycleModel()
    with pytest.raises(ConfigError, match="2m"):
        m.rollout(np.zeros((3, 7)), [0, 0, 0], [1.0])
    with pytest.raises(ConfigError, match="start"):
        m.rollout(np.zeros(10), [0, np.nan, 0], [1.0])
    with pytest.raises(ConfigError, match="times"):
        m.rollout(np.zeros(10), [0, 0, 0], [0.0, 1.0])
    with pytest.raises(ConfigError, match="times"):
        m.rollout(np.zeros(10), [0, 0, 0], [6.0])
    with pytest.raises(ConfigError, match="rate"):
        m.sample_times(0.0)

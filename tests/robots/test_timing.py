"""Timing: every sample within v/a/j limits, finite-difference consistency of q/qd/qdd,
the executed path on the spline through the waypoints, rest at stops, slow-down when the
first profile would break a limit."""
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from robots.errors import JointLimitError, PathError
from robots.timing import time_waypoints

N_J = 6
V = np.full(N_J, 1.0)
A = np.full(N_J, 3.0)
JK = np.full(N_J, 30.0)
RATE = 500.0
DT = 1 / RATE


def _assert_within_limits(tp):
    assert np.all(np.abs(tp.qd) <= V * (1 + 1e-9))
    assert np.all(np.abs(tp.qdd) <= A * (1 + 1e-9))
    jerk = np.diff(tp.qdd, axis=0) / DT            # mean jerk over each tick
    assert np.all(np.abs(jerk) <= JK * (1 + 1e-6))


def _path(n=120, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 0.12, n)
    w = rng.uniform(20, 60, N_J)
    Q = 0.2 * np.sin(np.outer(s, w) + rng.uniform(0, 6, N_J))
    return s, Q


@pytest.mark.parametrize("speed", [0.01, 0.5])
def test_samples_within_limits_and_consistent(speed):
    s, Q = _path()
    tp = time_waypoints(Q, V, A, JK, RATE, s=s, speed=speed, stops=(60,))
    _assert_within_limits(tp)
    # q, qd, qdd are one consistent jerk-limited motion (trapezoid rule errors O(j dt^2)).
    np.testing.assert_allclose(np.diff(tp.q, axis=0) / DT, 0.5 * (tp.qd[1:] + tp.qd[:-1]),
                               atol=JK.max() * DT ** 2)
    np.testing.assert_allclose(np.diff(tp.qd, axis=0) / DT, 0.5 * (tp.qdd[1:] + tp.qdd[:-1]),
                               atol=JK.max() * DT)
    np.testing.assert_allclose(tp.t, np.arange(len(tp.t)) * DT)


def test_path_follows_the_waypoint_spline():
    s, Q = _path()
    tp = time_waypoints(Q, V, A, JK, RATE, s=s, speed=0.05)
    spline = CubicSpline(s, Q)      # independent evaluation at the sampled path parameter
    np.testing.assert_allclose(tp.q, spline(tp.s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(tp.qd, spline(tp.s, 1) * np.gradient(tp.s, DT)[:, None], rtol=0,
                               atol=JK.max() * DT ** 2)
    # every waypoint is passed: the nearest sample to each is within one tick of motion
    for k in range(0, len(Q), 10):
        d = np.min(np.max(np.abs(tp.q - Q[k]), axis=1))
        assert d <= np.max(V) * DT


def test_slows_down_when_the_first_profile_breaks_a_limit():
    # limit_fraction 1 lets the path-speed envelope reach the limits, where the cross
    # terms of the jerk (3 q'' s_dot s_ddot + q' s_dddot) push the samples beyond them.
    s, Q = _path()
    tp = time_waypoints(Q, V, A, JK, RATE, s=s, speed=0.01, limit_fraction=1.0)
    assert tp.speed_scale < 1
    _assert_within_limits(tp)
    with pytest.raises(JointLimitError, match="within the velocity, acceleration and jerk limits"):
        time_waypoints(Q, V, A, JK, RATE, s=s, speed=0.01, limit_fraction=1.0, max_retries=0)


def test_rest_at_ends_and_stops_and_speed_cap():
    s, Q = _path()
    tp = time_waypoints(Q, V, A, JK, RATE, s=s, speed=0.02, stops=(40, 80))
    for arr in (tp.qd, tp.qdd):
        assert np.allclose(arr[0], 0) and np.allclose(arr[-1], 0, atol=1e-9)
    np.testing.assert_allclose(tp.q[0], Q[0], atol=1e-12)
    np.testing.assert_allclose(tp.q[-1], Q[-1], atol=1e-9)
    for stop in (40, 80):
        k = np.argmin(np.abs(tp.s - s[stop]))
        assert np.max(np.abs(tp.qd[k])) < 1e-6
    assert np.max(np.diff(tp.s)) / DT <= 0.02 * (1 + 1e-6)
    assert set(np.unique(tp.section)) == {0, 1, 2}


def test_two_waypoints_rest_to_rest():
    Q = np.array([np.zeros(N_J), np.linspace(0.1, 0.6, N_J)])
    tp = time_waypoints(Q, V, A, JK, RATE)
    np.testing.assert_allclose(tp.q[-1], Q[1], atol=1e-9)
    assert np.all(np.abs(tp.qd) <= V * (1 + 1e-9))


def test_bad_input_is_a_path_error():
    s, Q = _path(10)
    Qn = Q.copy()
    Qn[3, 2] = np.nan
    with pytest.raises(PathError, match="waypoint 3"):
        time_waypoints(Qn, V, A, JK, RATE, s=s)
    s2 = s.copy()
    s2[5] = s2[4]
    with pytest.raises(PathError, match="increase"):
        time_waypoints(Q, V, A, JK, RATE, s=s2)
    with pytest.raises(PathError):
        time_waypoints(Q[:1], V, A, JK, RATE)


def _u_turn(radius=1e-3, leg=0.04):
    """A planar 2-link arm (links 0.3 m) whose tip runs up a straight leg, round a U-turn
    of `radius` and back down a parallel leg (waypoints 1 mm apart on the legs, 0.05 mm in
    the turn, as a chart path of a slow tight Dubins turn has them); four more joints are
    smooth functions of the first two. s is the tip's arc length (m)."""
    y = np.arange(0.0, leg, 1e-3)
    a = np.linspace(np.pi, 0.0, int(np.ceil(np.pi * radius / 5e-5)) + 1)
    P = np.vstack([np.c_[np.zeros_like(y), y],
                   np.c_[radius + radius * np.cos(a), leg + radius * np.sin(a)][1:],
                   np.c_[np.full_like(y, 2 * radius), y[::-1]]]) + [0.35, -0.02]
    P = P[np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-9]]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    c2 = ((P ** 2).sum(1) - 2 * 0.3 ** 2) / (2 * 0.3 ** 2)
    q2 = np.arccos(c2)
    q1 = np.arctan2(P[:, 1], P[:, 0]) - np.arctan2(np.sin(q2), 1 + c2)
    Q = np.c_[q1, q2, -(q1 + q2), 0.5 * q1, 0.3 * q2, np.zeros_like(q1)]
    return s, Q, leg


def test_one_tight_turn_slows_the_path_only_near_it():
    # A 1 mm U-turn between two 40 mm straight legs at 15 mm/s: the turn needs a slower
    # tip, the legs do not. Away from the turn and from the ends (10 mm) the tip runs
    # at >= 90 % of the requested speed; the old global slow-down held it at 22 % there.
    s, Q, leg = _u_turn()
    speed = 0.015
    tp = time_waypoints(Q, V, A, JK, RATE, s=s, speed=speed)
    _assert_within_limits(tp)
    spline = CubicSpline(s, Q)
    np.testing.assert_allclose(tp.q, spline(tp.s), rtol=0, atol=1e-12)
    v = np.diff(tp.s) / DT
    sm = 0.5 * (tp.s[1:] + tp.s[:-1])
    turn = (leg, s[-1] - leg)                                    # s range of the U-turn
    legs = ((sm > 0.01) & (sm < turn[0] - 0.01)) | ((sm > turn[1] + 0.01) & (sm < s[-1] - 0.01))
    near = (sm > turn[0] - 1e-3) & (sm < turn[1] + 1e-3)
    assert legs.sum() > 1000
    assert v[legs].min() >= 0.9 * speed
    assert v[near].min() < 0.6 * speed                           # the turn itself is slower
    assert tp.t[-1] < 1.3 * s[-1] / speed

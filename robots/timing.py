"""Time-parameterise a joint waypoint path within velocity, acceleration and jerk limits.

The community ruckig (0.19) has no offline intermediate waypoints (REFERENCE section
9), so the path is timed in three stages:

1. The waypoints ``Q (N, nq)`` at path parameters ``s (N,)`` (for palpation: the
   tip's arc length in metres) are interpolated by a cubic spline ``q(s)`` per
   section (sections end where the robot must come to rest).
2. A path-speed profile ``s(t)``: the speed is capped by ``speed`` and, along the
   path, by the joint limits (``|q'| s_dot <= k v_max``, ``|q''| s_dot^2 <= k a_max``,
   ``|q'''| s_dot^3 <= k j_max``, k = ``limit_fraction``); a backward pass makes each
   slow-down reachable, and a 1-DOF ruckig online generator follows that envelope
   with jerk-limited ``s`` at the servo rate. The joint samples are ``q = q(s(t))``,
   ``qd = q' s_dot`` and ``qdd = q'' s_dot^2 + q' s_ddot``.
3. Every sample is checked against the limits (vectorised): ``|qd| <= v_max`` and
   ``|qdd| <= a_max`` at each sample, ``|qdd[k+1] - qdd[k]| <= j_max dt`` over each
   tick (the mean jerk a servo-rate controller executes). If any sample is beyond
   them, the path speed and ``limit_fraction`` are lowered and the timing repeated;
   JointLimitError after ``max_retries`` slow-downs.

Stated tolerance: the samples lie on the cubic spline through the waypoints (to
rounding); the spline passes through every waypoint.

Why not ruckig over all joints: the timing used to run ruckig as the online generator
over all joints at the servo rate, each tick targeting the state of stage 2 one tick
ahead. With ``limit_fraction`` 0.5 that state is within the limits, so ruckig reached
it (to ~1e-10) and only reproduced it, at ~50 us a tick from Python: 3.3 s for the
70,000 ticks of a 70 s IREP trajectory. Where the state was beyond the limits the
generator fell behind and did not rejoin (0.04 rad behind for a 0.1 % jerk excess),
so the timing slowed down and retried, as it does now. Checking the samples gives the
same guarantee at every sample in ~10 ms.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig
from scipy.interpolate import CubicSpline

from .errors import JointLimitError, PathError

__all__ = ["TimedPath", "time_waypoints"]

_OK = (ruckig.Result.Working, ruckig.Result.Finished)


@dataclass
class TimedPath:
    """Joint samples at the servo rate: t (M,) s, q/qd/qdd (M, nq), s (M,) path parameter,
    section (M,) index of the rest-to-rest section, speed_scale (1 unless the timing had
    to slow the path down to keep the samples within the limits)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    s: np.ndarray
    section: np.ndarray
    speed_scale: float


def time_waypoints(Q: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray,
                   rate: float, s: np.ndarray | None = None, speed=None,
                   stops: tuple[int, ...] = (), limit_fraction: float = 0.5,
                   max_retries: int = 5) -> TimedPath:
    """Time the joint path through ``Q (N, nq)`` at ``rate`` Hz, rest at both ends and at ``stops``.

    ``s`` (N,) strictly increasing path parameter (default: cumulative joint distance
    scaled by 1/v_max); ``speed`` cap on ds/dt (units of s per second; a number, or one
    per section between stops; default: no cap beyond the joint limits);
    ``limit_fraction`` share of each joint limit the path-speed envelope may use.
    Raises PathError for NaN or a non-increasing ``s``, JointLimitError when samples
    are still beyond the limits after ``max_retries`` slow-downs.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[0] < 2:
        raise PathError(f"need at least 2 joint waypoints as an (N, nq) array, got shape {Q.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(Q), axis=1))
    if bad.size:
        raise PathError(f"joint waypoint {bad[0]} is not finite: {Q[bad[0]]}")
    v_max, a_max, j_max = (np.asarray(x, float) for x in (v_max, a_max, j_max))
    if s is None:
        step = np.max(np.abs(np.diff(Q, axis=0)) / v_max, axis=1)
        s = np.concatenate([[0.0], np.cumsum(step)])
    s = np.asarray(s, dtype=float)
    if s.shape != (Q.shape[0],) or not np.all(np.isfinite(s)):
        raise PathError(f"path parameter s must be {Q.shape[0]} finite values, got shape {s.shape}")
    ds = np.diff(s)
    if np.any(ds <= 0):
        k = int(np.flatnonzero(ds <= 0)[0])
        raise PathError(f"path parameter must increase strictly: waypoint {k + 1} (s={s[k + 1]}) "
                        f"does not follow waypoint {k} (s={s[k]}); remove repeated waypoints")
    bounds = sorted({0, Q.shape[0] - 1, *[int(i) for i in stops if 0 < int(i) < Q.shape[0] - 1]})
    sections = [(bounds[i], bounds[i + 1]) for i in range(len(bounds) - 1)]
    caps = np.broadcast_to(np.asarray(np.inf if speed is None else speed, dtype=float),
                           (len(sections),)).copy()
    if not np.all(caps > 0):
        raise PathError(f"speed must be positive, got {speed}")
    scale = 1.0
    dt = 1.0 / float(rate)
    for _ in range(max_retries + 1):
        ref_q, ref_qd, ref_qdd, ref_s, ref_sec = [], [], [], [], []
        for k, (i0, i1) in enumerate(sections):
            q, qd, qdd, ss = _section_reference(Q[i0:i1 + 1], s[i0:i1 + 1], v_max, a_max, j_max, dt,
                                                caps[k] * scale, limit_fraction)
            if k > 0:       # the section starts where the previous one rests
                q, qd, qdd, ss = q[1:], qd[1:], qdd[1:], ss[1:]
            ref_q.append(q)
            ref_qd.append(qd)
            ref_qdd.append(qdd)
            ref_s.append(ss + s[i0])
            ref_sec.append(np.full(len(ss), k))
        q, qd, qdd = np.vstack(ref_q), np.vstack(ref_qd), np.vstack(ref_qdd)
        bad = _beyond_limits(qd, qdd, v_max, a_max, j_max, dt)
        if not bad.any():
            break
        scale *= 0.6
        caps = np.minimum(caps, [_max_speed(x, dt) for x in ref_s])
        limit_fraction *= 0.7
    else:
        k = int(np.flatnonzero(bad)[0])
        raise JointLimitError(f"timing could not keep the samples within the velocity, acceleration and "
                              f"jerk limits ({int(bad.sum())} beyond them, the first at t={k * dt:.3f} s) "
                              f"after {max_retries} slow-downs: the waypoints are too far apart or too "
                              f"irregular for the limits; sample them densely")
    t = np.arange(len(q)) * dt
    return TimedPath(t, q, qd, qdd, np.concatenate(ref_s), np.concatenate(ref_sec), scale)


def _max_speed(s: np.ndarray, dt: float) -> float:
    return float(np.max(np.abs(np.diff(s))) / dt) if len(s) > 1 else np.inf


def _section_reference(Q, s, v_max, a_max, j_max, dt, cap, kappa):
    """Samples q, qd, qdd (M, nq) and s (M,) of one rest-to-rest section every dt s."""
    s = s - s[0]
    S = s[-1]
    if len(s) == 2:
        spline = CubicSpline(s, Q, bc_type="clamped")      # straight segment, zero end slopes
    else:
        spline = CubicSpline(s, Q, bc_type="not-a-knot")
    d1, d2, d3 = spline.derivative(1), spline.derivative(2), spline.derivative(3)
    n_grid = int(min(20000, max(64, 8 * len(s))))
    sg = np.linspace(0.0, S, n_grid)
    a1 = np.abs(d1(sg))
    a2 = np.abs(d2(sg))
    a3 = np.abs(d3(sg))
    tiny = 1e-12
    lim = np.minimum.reduce([
        np.full(n_grid, cap),
        np.min(kappa * v_max / np.maximum(a1, tiny), axis=1),
        np.min(np.sqrt(kappa * a_max / np.maximum(a2, tiny)), axis=1),
        np.min(np.cbrt(kappa * j_max / np.maximum(a3, tiny)), axis=1),
    ])
    m1 = max(float(a1.max()), tiny)
    acc = float(np.min(kappa * a_max) / m1)
    jerk = float(np.min(kappa * j_max) / m1)
    # Backward pass: every slow-down reachable with half the path acceleration.
    dsg = sg[1] - sg[0]
    env = lim.copy()      # the final stop itself is ruckig's (target velocity 0)
    two_a_ds = acc * dsg
    for i in range(n_grid - 2, -1, -1):
        v = (env[i + 1] * env[i + 1] + two_a_ds) ** 0.5
        if v < env[i]:
            env[i] = v
    vfloor = max(1e-6 * S, 1e-9)
    otg = ruckig.Ruckig(1, dt)
    inp = ruckig.InputParameter(1)
    out = ruckig.OutputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [S]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_acceleration = [acc]
    inp.max_jerk = [jerk]
    # Speed cap at grid cell i: the envelope at both ends of the cell (i >= 1), as floats
    # for the per-tick loop below (~3 us a tick from Python, one tick per servo period).
    cap_at = np.maximum(np.minimum(env, np.concatenate([env[:1], env[:-1]])), vfloor).tolist()
    last = n_grid - 1
    lead = acc / jerk          # seconds to build up full deceleration at the jerk limit
    inv_dsg = 1.0 / dsg
    working = ruckig.Result.Working
    update, pass_to_input = otg.update, out.pass_to_input
    ss, sd, sdd = [0.0], [0.0], [0.0]
    pos = vel = 0.0
    cap = None
    max_ticks = int(50 * S / max(float(np.median(env)), vfloor) / dt) + 100000
    for _ in range(max_ticks):
        # Envelope at the braking point ahead (a little look-ahead for the jerk-limited brake).
        i = int((pos + vel * lead) * inv_dsg) + 1
        c = cap_at[i if i < last else last]
        if c != cap:
            inp.max_velocity = [c]
            cap = c
        res = update(inp, out)
        (pos,), (vel,), (a,) = out.new_position, out.new_velocity, out.new_acceleration
        ss.append(pos)
        sd.append(vel)
        sdd.append(a)
        if res != working:
            if res not in _OK:
                raise PathError(f"path-speed profile failed (ruckig {res}); check the waypoints")
            break
        pass_to_input(inp)
    ss = np.clip(np.array(ss), 0.0, S)
    sd = np.array(sd)
    sdd = np.array(sdd)
    ss[-1], sd[-1], sdd[-1] = S, 0.0, 0.0
    q = spline(ss)
    q1 = d1(ss)
    qd = q1 * sd[:, None]
    qdd = d2(ss) * (sd * sd)[:, None] + q1 * sdd[:, None]
    return q, qd, qdd, ss + 0.0


def _beyond_limits(qd: np.ndarray, qdd: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                   j_max: np.ndarray, dt: float) -> np.ndarray:
    """(M,) True where sample k has |qd| > v_max or |qdd| > a_max, or the tick into it
    (from sample k - 1, ``dt`` s) changes qdd by more than j_max dt."""
    bad = np.any(np.abs(qd) > v_max, axis=1) | np.any(np.abs(qdd) > a_max, axis=1)
    bad[1:] |= np.any(np.abs(np.diff(qdd, axis=0)) > j_max * dt, axis=1)
    return bad

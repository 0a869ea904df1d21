"""Time-parameterise a joint waypoint path within velocity, acceleration and jerk limits.

The community ruckig (0.19) has no offline intermediate waypoints (REFERENCE section
9), so the path is timed in three stages:

1. The waypoints ``Q (N, nq)`` at path parameters ``s (N,)`` (for palpation: the
   tip's arc length in metres) are interpolated by a cubic spline ``q(s)`` per
   section (sections end where the robot must come to rest). |q'|, |q''|, |q'''| are
   taken on a grid in s and at the knots (so that closely spaced waypoints are seen).
2. A path-speed profile ``s(t)`` from limits that vary along the path, per grid cell
   (k = ``limit_fraction``): the speed is capped by ``speed`` and by the joint limits
   there (``|q'| s_dot <= k v_max``, ``|q''| s_dot^2 <= k a_max``,
   ``|q'''| s_dot^3 <= k j_max``); the path acceleration by ``|q'| s_ddot <= k a_max``
   and, for the cross term of the jerk, ``3 |q''| s_dot s_ddot <= k j_max`` at that
   speed cap; the path jerk by ``|q'| s_dddot <= k j_max``. Each tick takes the
   acceleration and jerk limits as the smallest over the cells it reaches before it
   could bring its acceleration down to them (speed x acc / jerk ahead), so a place
   with a large ``|q'|`` or ``|q''|`` slows the speed-up and slow-down there, not along
   the whole section. A backward pass makes each slow-down of that speed envelope
   reachable with half those path accelerations, or, at speeds below acc^2 / jerk
   where the jerk limit keeps the generator from building them up, with sqrt(jerk v).
   A 1-DOF ruckig generator follows the envelope with jerk-limited ``s`` at the servo
   rate: its velocity interface targets, each tick, the smallest envelope from the
   tick's cell to the braking point ahead (a range-minimum look-up, so that a narrow
   dip is not stepped over), landing on each new cap with zero acceleration; within
   its jerk-limited stopping distance of the section end (with margin) its position
   interface stops at the end with the smallest limits of the rest of the section.
   The joint samples are ``q = q(s(t))``, ``qd = q' s_dot`` and
   ``qdd = q'' s_dot^2 + q' s_ddot``.
3. Every sample is checked against the limits (vectorised): ``|qd| <= v_max`` and
   ``|qdd| <= a_max`` at each sample, ``|qdd[k+1] - qdd[k]| <= j_max dt`` over each
   tick (the mean jerk a servo-rate controller executes); a sample beyond the section
   end or moving backwards counts as beyond them too. If any sample is, the section
   is slowed down around those samples only, as a local time dilation: each run of
   bad samples, widened by ``_WINDOW_TIME`` s of travel either side (doubled each time
   the same place fails again), gets its speed envelope scaled by a factor f
   (``_LOCAL_FACTOR``, or the first time 0.95 / how far beyond the limits the samples
   were, down to ``_MIN_FACTOR``), its path acceleration by f^2 and its path jerk by
   f^3; only sections with bad samples are timed again. After ``_MAX_LOCAL`` local
   slow-downs, or ``_STALL`` in a row that do not lower the worst excess, a section
   that still fails falls back to the timing's old global slow-down, from its
   envelope without the local factors: the section's speed cap x0.6 and
   ``limit_fraction`` x0.7 per retry. JointLimitError after ``max_retries``
   slow-downs of either kind.

Stated tolerance: the samples lie on the cubic spline through the waypoints (to
rounding); the spline passes through every waypoint.

Why local: on curvy palpation paths (CE-optimised Dubins plans with turns down to
~1 mm radius) the first profile broke the jerk limit at a few ticks near the tight
turns (mostly the cross term ``3 q'' s_dot s_ddot``). Slowing the whole section by 0.6
for those, with the path acceleration and jerk taken from the largest ``|q'|`` of the
section, had a UR5 plan of 27.8 mm at 15 mm/s take 10.6 s with the tip below 5 mm/s
on every sample. On 20 such plans (benchmarks/lift_path.py) the trajectory took
2.1-5.6 x the arc at the requested speed before and 1.2-1.9 x now on the UR5.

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
from scipy.ndimage import minimum_filter1d

from .errors import JointLimitError, PathError

__all__ = ["TimedPath", "time_waypoints"]

_OK = (ruckig.Result.Working, ruckig.Result.Finished)
_WINDOW_TIME = 0.1      # s of travel either side of a bad sample that a local retry slows down
_LOCAL_FACTOR = 0.7     # envelope factor per local slow-down (at most) ...
_MIN_FACTOR = 0.2       # ... and at least, however far beyond the limits the samples were
_MAX_LOCAL = 8          # local slow-downs before the global fall-back
_STALL = 3              # local slow-downs in a row without fewer bad samples -> global


@dataclass
class TimedPath:
    """Joint samples at the servo rate: t (M,) s, q/qd/qdd (M, nq), s (M,) path parameter,
    section (M,) index of the rest-to-rest section, speed_scale (1 unless the timing had
    to slow the path down to keep the samples within the limits; then the smallest factor
    it applied to the path-speed envelope anywhere, locally or globally)."""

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
                   max_retries: int = 13) -> TimedPath:
    """Time the joint path through ``Q (N, nq)`` at ``rate`` Hz, rest at both ends and at ``stops``.

    ``s`` (N,) strictly increasing path parameter (default: cumulative joint distance
    scaled by 1/v_max); ``speed`` cap on ds/dt (units of s per second; a number, or one
    per section between stops; default: no cap beyond the joint limits);
    ``limit_fraction`` share of each joint limit the path-speed envelope may use.
    Raises PathError for NaN or a non-increasing ``s``, JointLimitError when samples
    are still beyond the limits after ``max_retries`` slow-downs (local or global, see
    the module docstring).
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
    dt = 1.0 / float(rate)
    secs = [_Section(Q[i0:i1 + 1], s[i0:i1 + 1]) for i0, i1 in sections]
    refs: list = [None] * len(secs)     # (q, qd, qdd, s, s_dot, overshoot) per section, kept until it changes
    scale = np.ones(len(secs))
    kappa = np.full(len(secs), float(limit_fraction))
    globally = [False] * len(secs)
    local, n_local, stalled, fewest = True, 0, 0, np.inf
    for attempt in range(max_retries + 1):
        for k, sec in enumerate(secs):
            if refs[k] is None:
                refs[k] = sec.profile(v_max, a_max, j_max, dt, caps[k] * scale[k], kappa[k])
        if attempt == 0:
            first_speed = [_max_speed(r[3], dt) for r in refs]
        # each section after the first starts where the previous one rests
        parts = [r if k == 0 else tuple(x[1:] for x in r) for k, r in enumerate(refs)]
        q, qd, qdd = (np.vstack([p[c] for p in parts]) for c in range(3))
        over = np.concatenate([p[5] for p in parts])
        bad = _beyond_limits(qd, qdd, v_max, a_max, j_max, dt) | over
        if not bad.any() or attempt == max_retries:
            break
        # how far beyond (as a time dilation: speed x1/r, acceleration x1/r^2, jerk x1/r^3)
        excess = _excess(qd, qdd, v_max, a_max, j_max, dt)
        excess[over] = np.maximum(excess[over], 1.0 / _LOCAL_FACTOR)
        worst = float(excess[bad].max())
        stalled = 0 if worst < fewest else stalled + 1
        fewest = min(fewest, worst)
        local = local and n_local < _MAX_LOCAL and stalled < _STALL
        n_local += local
        at = 0
        for k, p in enumerate(parts):
            n = len(p[3])
            b = np.flatnonzero(bad[at:at + n])
            if b.size and local:        # slow down around the bad samples only
                secs[k].slow_down(b, p[3], p[4], excess[at:at + n], dt, _WINDOW_TIME)
                refs[k] = None
            elif b.size:                # fall back: the whole section slower than it went
                if not globally[k]:     # from the envelope without the local slow-downs
                    globally[k] = True
                    secs[k].mult[:] = 1.0
                    caps[k] = min(caps[k], first_speed[k])
                else:
                    caps[k] = min(caps[k], _max_speed(p[3], dt) / scale[k])
                scale[k] *= 0.6
                kappa[k] *= 0.7
                refs[k] = None
            at += n
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise JointLimitError(f"timing could not keep the samples within the velocity, acceleration and "
                              f"jerk limits ({int(bad.sum())} beyond them, the first at t={k * dt:.3f} s) "
                              f"after {max_retries} slow-downs: the waypoints are too far apart or too "
                              f"irregular for the limits; sample them densely")
    t = np.arange(len(q)) * dt
    ref_s = np.concatenate([p[3] + s[i0] for p, (i0, _) in zip(parts, sections)])
    ref_sec = np.concatenate([np.full(len(p[3]), k) for k, p in enumerate(parts)])
    speed_scale = min(float(sc * sec.mult.min()) for sc, sec in zip(scale, secs))
    return TimedPath(t, q, qd, qdd, ref_s, ref_sec, speed_scale)


def _max_speed(s: np.ndarray, dt: float) -> float:
    return float(np.max(np.abs(np.diff(s))) / dt) if len(s) > 1 else np.inf


def _stop_distance(v: float, a0: float, acc: float, jerk: float) -> float:
    """Path length to rest from speed v and acceleration a0 >= -acc within acc and jerk:
    the acceleration brought down to 0 first (the speed rises to v1 meanwhile), then the
    jerk-limited stop from v1 (at full deceleration only when v1 >= acc^2 / jerk)."""
    up = a0 / jerk if a0 > 0.0 else 0.0
    v1 = v + 0.5 * a0 * up
    t_stop = v1 / acc + acc / jerk if v1 * jerk >= acc * acc else 2.0 * (v1 / jerk) ** 0.5
    return (v + a0 * up / 3.0) * up + 0.5 * v1 * t_stop


def _window_min(x: np.ndarray, back: int, ahead: int) -> np.ndarray:
    """y[i] = min(x[i - back : i + ahead + 1]), the window clipped at the ends."""
    size = back + ahead + 1
    return minimum_filter1d(x, size, mode="nearest", origin=back - size // 2)


class _Section:
    """One rest-to-rest section: the spline q(s), |q'|, |q''|, |q'''| on a grid in s, and
    the local slow-down factor of each grid cell (1 until a retry lowers it)."""

    def __init__(self, Q: np.ndarray, s: np.ndarray) -> None:
        s = s - s[0]
        self.S = S = float(s[-1])
        if len(s) == 2:
            spline = CubicSpline(s, Q, bc_type="clamped")      # straight segment, zero end slopes
        else:
            spline = CubicSpline(s, Q, bc_type="not-a-knot")
        self.spline = spline
        self.d1, self.d2 = spline.derivative(1), spline.derivative(2)
        n_grid = int(min(20000, max(64, 8 * len(s))))
        self.sg = sg = np.linspace(0.0, S, n_grid)
        self.dsg = dsg = float(sg[1] - sg[0])
        self.a1 = np.abs(self.d1(sg))
        self.a2 = np.abs(self.d2(sg))
        self.a3 = np.abs(spline.derivative(3)(sg))
        # Waypoints closer together than the grid: |q'| and |q''| at each knot (|q''| is
        # linear between knots, so its peaks are there) and the constant |q'''| of each
        # spline interval count at the grid points on both sides of them.
        c = spline.c                                     # (4, N - 1, nq), local powers 3..0
        lo = np.minimum((s[:-1] / dsg).astype(int), n_grid - 1)
        hi = np.minimum(np.ceil(s[1:] / dsg).astype(int), n_grid - 1)
        for a, knot_vals in ((self.a1, np.abs(c[2])), (self.a2, np.abs(2.0 * c[1]))):
            np.maximum.at(a, lo, knot_vals)
            np.maximum.at(a, np.minimum(lo + 1, n_grid - 1), knot_vals)
        np.maximum.at(self.a3, lo, np.abs(6.0 * c[0]))
        np.maximum.at(self.a3, hi, np.abs(6.0 * c[0]))
        self.mult = np.ones(n_grid)
        self.hits = np.zeros(n_grid, dtype=int)
        self.duration = 0.0

    def slow_down(self, bad: np.ndarray, s: np.ndarray, sd: np.ndarray, excess: np.ndarray, dt: float,
                  t_window: float) -> None:
        """Lower the envelope around the samples ``bad`` (indices into the section's samples
        s, sd, excess): each run of bad samples (apart by less than t_window) is widened by
        t_window s of travel either side (at its top speed or the section's mean speed, the
        larger; at least two cells), doubled for each earlier slow-down of that place, and
        the cells in it are scaled by _LOCAL_FACTOR, or, the first time at that place, by
        less where the samples were further beyond the limits (0.95 / excess, down to
        _MIN_FACTOR)."""
        sg, dsg = self.sg, self.dsg
        mean_speed = self.S / max(self.duration, 1e-12)
        gap = max(1, int(t_window / dt))
        cuts = np.flatnonzero(np.diff(bad) > gap) + 1
        factor = np.ones(len(sg))
        for run in np.split(bad, cuts):
            lo_s, hi_s = s[run[0]], s[run[-1]]
            i = min(int((0.5 * (lo_s + hi_s)) / dsg), len(sg) - 1)
            h = max(max(float(np.max(np.abs(sd[run]))), mean_speed) * t_window, 2 * dsg) * 2.0 ** self.hits[i]
            f = _LOCAL_FACTOR
            if self.hits[i] == 0:       # the first time here: by how far beyond
                f = min(f, max(_MIN_FACTOR, 0.95 / float(np.max(excess[run]))))
            a, b = np.searchsorted(sg, lo_s - h), np.searchsorted(sg, hi_s + h, side="right")
            factor[a:b] = np.minimum(factor[a:b], f)
        hit = factor < 1.0
        self.mult *= factor
        self.hits[hit] += 1

    def profile(self, v_max, a_max, j_max, dt, cap, kappa):
        """Samples q, qd, qdd (M, nq), s (M,) and s_dot (M,) of the section every dt s, and
        (M,) True where the generator overshot the section end."""
        S, sg, dsg = self.S, self.sg, self.dsg
        a1, a2, a3 = self.a1, self.a2, self.a3
        n_grid = len(sg)
        tiny = 1e-12
        inv1 = 1.0 / np.maximum(a1, tiny)
        inv2 = 1.0 / np.maximum(a2, tiny)
        lim0 = np.minimum.reduce([
            np.full(n_grid, cap),
            np.min(kappa * v_max * inv1, axis=1),
            np.min(np.sqrt(kappa * a_max * inv2), axis=1),
            np.min(np.cbrt(kappa * j_max / np.maximum(a3, tiny)), axis=1),
        ])
        # Path acceleration and jerk per cell: q' s_ddot and q' s_dddot within k of the
        # limits there, and the cross term 3 q'' s_dot s_ddot of the jerk at the speed cap.
        acc0 = np.minimum(np.min(kappa * a_max * inv1, axis=1),
                          np.min(kappa * j_max * inv2, axis=1) / (3.0 * lim0))
        jerk0 = np.min(kappa * j_max * inv1, axis=1)
        m = self.mult
        lim = lim0 * m
        acc = acc0 * (m * m)
        jerk = jerk0 * (m * m * m)
        # Acceleration and jerk limits of a tick in cell i: the smallest over the cell behind
        # and the cells ahead that the generator reaches before it has brought its
        # acceleration down to a lower limit (speed x acc / jerk, plus a tick).
        ahead = min(int(np.ceil(float(np.max(lim * (acc / jerk + dt))) / dsg)) + 1, n_grid)
        acc_at = _window_min(acc, 1, ahead)
        jerk_at = _window_min(jerk, 1, ahead)
        # The final stop, ruckig's own, is planned with the smallest limits of the rest of
        # the section (these only grow as it proceeds, so its plan stays feasible).
        acc_rest = np.minimum.accumulate(acc[::-1])[::-1].tolist()
        jerk_rest = np.minimum.accumulate(jerk[::-1])[::-1].tolist()
        # Backward pass: every slow-down reachable with half the path acceleration the
        # generator will be given there, or, at speeds where its jerk limit J keeps it from
        # building that up (v < A^2 / J), with sqrt(J v): then d(v^2)/ds = sqrt(J v) stops
        # from v in 4/3 of the distance v^1.5 / sqrt(J) of the jerk-limited stop.
        e = lim.tolist()      # the final stop itself is ruckig's (target velocity 0)
        a_ds = (np.minimum(acc_at[:-1], acc_at[1:]) * dsg).tolist()
        j_ds2 = (np.minimum(jerk_at[:-1], jerk_at[1:]) * dsg * dsg).tolist()
        for i in range(n_grid - 2, -1, -1):
            w = e[i + 1] * e[i + 1]
            v = (w + a_ds[i]) ** 0.5
            if v < e[i]:
                vj = (w + (j_ds2[i] * v) ** 0.5) ** 0.5
                e[i] = vj if vj < v else v
        env = np.array(e)
        vfloor = max(1e-6 * S, 1e-9)
        lead_at = (acc_at / jerk_at).tolist()  # s to build up full deceleration at the jerk limit
        # The jerk of the cells a tick can reach (the look-ahead above is only conservative):
        # while the generator ramps its acceleration down to reach the speed cap, a lower jerk
        # limit would make it overshoot the cap, so the jerk is kept up to what the ramp
        # needs (a^2 / 2 (cap - v)) but never above this.
        jerk_near = _window_min(jerk, 1, int(np.ceil(float(np.max(env)) * dt / dsg)) + 1).tolist()
        acc_at, jerk_at = acc_at.tolist(), jerk_at.tolist()
        # The generator: ruckig's velocity interface follows the speed cap (a jerk-limited
        # change to each new cap, landing on it with zero acceleration), then, within
        # braking distance of the section end, its position interface stops at the end.
        otg = ruckig.Ruckig(1, dt)
        inp = ruckig.InputParameter(1)
        out = ruckig.OutputParameter(1)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = [0.0]
        inp.current_velocity = [0.0]
        inp.current_acceleration = [0.0]
        inp.target_position = [S]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [float(np.max(env)) + 1.0]
        # Speed cap of a tick: the envelope at both ends of each cell (i >= 1), its smallest
        # value from the tick's cell to the braking point ahead (so that a narrow dip is not
        # stepped over), by a range-minimum look-up: tables[k][i] = min(cap[i : i + 2^k]).
        # As floats for the per-tick loop below (~4 us a tick from Python).
        cap = np.maximum(np.minimum(env, np.concatenate([env[:1], env[:-1]])), vfloor)
        tables = [cap]
        span = 1
        while 2 * span <= min(ahead + 1, n_grid):
            tables.append(np.minimum(tables[-1][:-span], tables[-1][span:]))
            span *= 2
        tables = [t.tolist() for t in tables]
        top = len(tables) - 1
        cap_at = tables[0]
        last = n_grid - 1
        inv_dsg = 1.0 / dsg
        working = ruckig.Result.Working
        update, pass_to_input = otg.update, out.pass_to_input
        ss, sd, sdd = [0.0], [0.0], [0.0]
        pos = vel = acc_t = 0.0
        c = a = j = None
        final = False
        far = 0.05 * S + 10.0 * dsg
        # a bound on the loop: 10 times the time at the envelope's speed, plus 100 s
        max_ticks = int(10.0 * dsg * float(np.sum(1.0 / np.maximum(env, vfloor))) / dt) + int(100.0 / dt)
        for _ in range(max_ticks):
            i = int(pos * inv_dsg)
            if i > last:
                i = last
            elif i < 0:         # moving backwards (reported as beyond the limits below)
                i = 0
            ai = acc_rest[i] if final else acc_at[i]
            if ai != a:
                a = ai
                inp.max_acceleration = [a]
            # Envelope up to the braking point ahead (a little look-ahead for the jerk-limited brake).
            ib = int((pos + vel * lead_at[i]) * inv_dsg) + 1
            if ib > last:
                ib = last
            if ib <= i:
                ci = cap_at[i]
            else:
                k = (ib - i + 1).bit_length() - 1
                if k > top:
                    ci = min(cap_at[i:ib + 1])
                else:
                    row = tables[k]
                    ci = row[i]
                    cj = row[ib - (1 << k) + 1]
                    if cj < ci:
                        ci = cj
            if final:
                ji = jerk_rest[i]
            else:
                ji = jerk_at[i]
                if j is not None and ji < j and acc_t > 0.0 and vel < ci:    # ramping up to the cap
                    ji = min(jerk_near[i], max(ji, acc_t * acc_t / (2.0 * (ci - vel))))
            if ji != j:
                j = ji
                inp.max_jerk = [j]
            if not final:
                # The final stop begins within its distance of the end (with margin): the
                # distance at the tick's limits, and once within three times that, at the
                # final stop's (the rest of the section is then close by).
                d_stop = _stop_distance(vel, acc_t, a, j)
                ar, jr = acc_rest[i], jerk_rest[i]
                if (ar < a or jr < j) and S - pos <= 3.0 * d_stop + 2.0 * vel * dt + 2.0 * dsg:
                    d_stop = _stop_distance(vel, acc_t, ar, jr)
                if S - pos <= 1.3 * d_stop + 2.0 * vel * dt + 2.0 * dsg:
                    final = True
                    inp.control_interface = ruckig.ControlInterface.Position
                    inp.target_velocity = [0.0]
                    a, j = ar, jr
                    inp.max_acceleration = [a]
                    inp.max_jerk = [j]
                    c = None
                elif ci != c:
                    inp.target_velocity = [ci]
                    c = ci
            if final:
                # never below the speed it has: beyond its limits ruckig would brake first,
                # heedless of the target, and overshoot the end (the stop slows it anyway)
                if ci < vel:
                    ci = vel
                if ci != c:
                    inp.max_velocity = [ci]
                    c = ci
            res = update(inp, out)
            (pos,), (vel,), (acc_t,) = out.new_position, out.new_velocity, out.new_acceleration
            ss.append(pos)
            sd.append(vel)
            sdd.append(acc_t)
            if res != working:
                if res not in _OK:
                    raise PathError(f"path-speed profile failed (ruckig {res}); check the waypoints")
                if final:
                    break
            if pos > S + far or pos < -far:    # well off the section: a bad attempt, end it
                break
            pass_to_input(inp)
        else:
            raise JointLimitError(f"path-speed profile did not reach the end of a {S:.4g} long section in "
                                  f"{max_ticks * dt:.0f} s: the joint limits leave it almost no speed "
                                  f"there; sample the waypoints densely and smoothly")
        ss = np.array(ss)
        sd = np.array(sd)
        sdd = np.array(sdd)
        # samples beyond the section end (an overshoot of the final stop) are not on the
        # spline: reported as beyond the limits, so that a retry slows the end down
        over = (ss > S + 1e-9 * max(S, 1e-12)) | (sd < -1e-12)
        over[-1] |= res != ruckig.Result.Finished
        ss = np.clip(ss, 0.0, S)
        ss[-1], sd[-1], sdd[-1] = S, 0.0, 0.0
        self.duration = (len(ss) - 1) * dt
        q = self.spline(ss)
        q1 = self.d1(ss)
        qd = q1 * sd[:, None]
        qdd = self.d2(ss) * (sd * sd)[:, None] + q1 * sdd[:, None]
        return q, qd, qdd, ss + 0.0, sd, over


def _excess(qd: np.ndarray, qdd: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
            j_max: np.ndarray, dt: float) -> np.ndarray:
    """(M,) the factor r by which the path would have to be slowed down at sample k to
    be within the limits if all of it scaled as a time dilation: the largest of
    |qd| / v_max, sqrt(|qdd| / a_max) and cbrt(|dqdd| / (j_max dt)) (> 1 beyond them)."""
    r = np.max(np.abs(qd) / v_max, axis=1)
    r = np.maximum(r, np.sqrt(np.max(np.abs(qdd) / a_max, axis=1)))
    rj = np.zeros(len(qd))
    rj[1:] = np.cbrt(np.max(np.abs(np.diff(qdd, axis=0)) / (j_max * dt), axis=1))
    return np.maximum(r, rj)


def _beyond_limits(qd: np.ndarray, qdd: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                   j_max: np.ndarray, dt: float) -> np.ndarray:
    """(M,) True where sample k has |qd| > v_max or |qdd| > a_max, or the tick into it
    (from sample k - 1, ``dt`` s) changes qdd by more than j_max dt."""
    bad = np.any(np.abs(qd) > v_max, axis=1) | np.any(np.abs(qdd) > a_max, axis=1)
    bad[1:] |= np.any(np.abs(np.diff(qdd, axis=0)) > j_max * dt, axis=1)
    return bad

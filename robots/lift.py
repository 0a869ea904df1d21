"""Lift a surface path (chart coordinates) to a timed joint trajectory.

chart path (N, 2) m -> dense chart polyline (``spacing``) -> tip targets in the base
frame (tip centre at point(uv) + normal (r - depth), tool z along -normal) ->
approach from ``approach_height`` above the first point, palpation along the path,
retract above the last point -> joint waypoints by the IK (warm-started along the
path, collision dampers with the scene, one more step once within tolerance) -> timed
by ``robots.timing`` at the robot's servo rate, at rest at the start, at the bottom of
the approach, at the end of the palpation and at the end.

Contact convention (shared with the sim backends): the tip sphere of radius
r = robot.tip_radius touches the surface when its centre is at height r; lifting at
``depth`` puts the centre at height r - depth.

Errors name the waypoint and the cause: PathError (NaN, outside the chart, bad
shape), UnreachableError (IK residual), CollisionError (an obstacle within the
margin), JointLimitError (timing).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .collision import DistanceModel
from .errors import CollisionError, JointLimitError, PathError, UnreachableError
from .ik import DiffIK, solve_ik
from .robot import Robot
from .timing import TimedPath, time_waypoints

__all__ = ["JointTrajectory", "lift_path", "lift_retract", "PHASES"]

PHASES = ("approach", "palpate", "retract")


@dataclass
class JointTrajectory:
    """A timed joint trajectory sampled at ``1 / dt`` Hz (all in the robot base frame).

    t (M,) s; q, qd, qdd (M, nq) joint position / velocity / acceleration; tip (M, 3)
    planned tip-centre positions (m); uv (M, 2) planned chart point (the path point
    the tip is over); phase (M,) int index into ``phases``; waypoints (K, nq) the IK
    joint waypoints (the samples lie on the cubic spline through them, see
    ``robots.timing``).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tip: np.ndarray
    uv: np.ndarray
    phase: np.ndarray
    robot_name: str
    dt: float
    depth: float
    waypoints: np.ndarray
    phases: tuple[str, ...] = field(default=PHASES)

    @property
    def duration(self) -> float:
        """Duration (s)."""
        return float(self.t[-1] - self.t[0])

    def mask(self, phase: str) -> np.ndarray:
        """Boolean (M,) of the samples in ``phase`` ("approach", "palpate" or "retract")."""
        if phase not in self.phases:
            raise ValueError(f"unknown phase {phase!r}: one of {self.phases}")
        return self.phase == self.phases.index(phase)

    def __len__(self) -> int:
        return len(self.t)


def _densify(uv: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Chart polyline resampled at <= spacing; returns (dense uv, index of the source segment)."""
    if len(uv) == 1:
        return uv.copy(), np.zeros(1, dtype=int)
    seg = np.diff(uv, axis=0)
    L = np.linalg.norm(seg, axis=1)
    n = np.maximum(1, np.ceil(L / spacing).astype(int))
    pts, src = [uv[:1]], [np.zeros(1, dtype=int)]
    for i in range(len(seg)):
        if L[i] == 0.0:
            continue
        f = np.arange(1, n[i] + 1)[:, None] / n[i]
        pts.append(uv[i] + f * seg[i])
        src.append(np.full(n[i], i + 1))
    return np.vstack(pts), np.concatenate(src)


def lift_path(robot: Robot, scene, path_uv: np.ndarray, depth: float = 0.003,
              approach_height: float = 0.01, speed: float = 0.01, approach_speed: float | None = None,
              q0: np.ndarray | None = None, spacing: float = 0.001, tol_pos: float = 2e-5,
              tol_ang: float = float(np.deg2rad(0.5)), clearance: float = 0.0005,
              check_spacing: float = 2e-4, approach: bool = True, retract: bool = True) -> JointTrajectory:
    """Timed joint trajectory that presses the tip ``depth`` (m) into the surface along ``path_uv``.

    path_uv (N, 2) chart points (m, the scene surface's chart), visited in order at
    ``speed`` (m/s of the tip); approach and retract along the normal from
    ``approach_height`` (m, sphere above the surface) at ``approach_speed``
    (default ``speed``). ``q0``: IK seed for the first point (default robot.q_home).
    The IK keeps pairs ``scene.margin + clearance`` apart so that the samples between
    waypoints stay above the margin. The samples lie on the joint spline through the
    waypoints, a function of the tip's path length s, so they are verified (collision
    margin, configuration limits) wherever s has advanced by ``check_spacing`` (m), and
    at the first and last sample; the box joint limits are checked at every sample.
    ``approach=False`` starts at rest already pressed in at the first point (a path that
    continues the previous one in contact); ``retract=False`` ends at rest there, pressed
    in at the last point; either needs a path of at least two distinct points.
    """
    uv = np.asarray(path_uv, dtype=float)
    if uv.ndim == 1 and uv.shape == (2,):
        uv = uv[None, :]
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] < 1:
        raise PathError(f"path_uv must be an (N, 2) array of chart points in metres, got shape {uv.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(uv), axis=1))
    if bad.size:
        raise PathError(f"path waypoint {bad[0]} is not finite ({uv[bad[0]]}): remove NaN/inf from the path")
    surf = scene.surface
    inside = np.asarray(surf.contains(uv, tol=1e-9))
    if not np.all(inside):
        k = int(np.flatnonzero(~inside)[0])
        raise PathError(f"path waypoint {k} at uv={uv[k]} m is outside the chart [0, {surf.extent[0]}] x "
                        f"[0, {surf.extent[1]}] m: clip the path to the organ surface")
    for name, val in (("depth", depth), ("approach_height", approach_height), ("speed", speed),
                      ("spacing", spacing)):
        if not np.isfinite(val) or val < 0 or (name in ("speed", "spacing") and val == 0):
            raise PathError(f"{name} must be a positive finite number (SI units), got {val}")
    r = robot.tip_radius
    a_speed = speed if approach_speed is None else float(approach_speed)

    # --- tip targets: approach (down the normal), palpation, retract (up the normal)
    duv, src = _densify(uv, spacing)
    if not (approach and retract) and len(duv) < 2:
        raise PathError("a path without its approach or its retraction needs at least two distinct "
                        "chart points; give the whole press (approach=True, retract=True) for one point")
    P = surf.point(duv) + surf.normal(duv) * (r - depth)
    Z = -surf.normal(duv)
    rise = approach_height + depth
    n_ap = max(2, int(np.ceil(rise / spacing)) + 1)
    h = np.linspace(rise, 0.0, n_ap)[:, None]
    n_in = n_ap if approach else 1            # waypoints down to the first palpation one
    n_out = n_ap - 1 if retract else 0        # waypoints after the last palpation one
    ap = P[0] - Z[0] * h[n_ap - n_in:]
    re = (P[-1] - Z[-1] * h[::-1])[1:1 + n_out]
    tips = np.vstack([ap, P[1:], re]) if len(P) > 1 else np.vstack([ap, re])
    axes = np.vstack([np.repeat(Z[:1], n_in, 0), Z[1:], np.repeat(Z[-1:], n_out, 0)])
    chart = np.vstack([np.repeat(duv[:1], n_in, 0), duv[1:], np.repeat(duv[-1:], n_out, 0)])
    i_bottom = n_in - 1                       # first palpation waypoint
    i_top = i_bottom + len(P) - 1             # last palpation waypoint
    phase_of = np.zeros(len(tips), dtype=int)
    phase_of[i_bottom:i_top + 1] = 1
    phase_of[i_top + 1:] = 2

    def where(i: int) -> str:
        if phase_of[i] == 1:
            return (f"palpation waypoint {i - i_bottom} (path waypoint {int(src[i - i_bottom])}, "
                    f"uv={np.round(chart[i], 5)} m)")
        return f"{PHASES[phase_of[i]]} waypoint {i if phase_of[i] == 0 else i - i_top}"

    # the timing's sections, between rests: the approach, the palpation, the retraction
    kept = [(approach, i_bottom, a_speed, 0), (i_top > i_bottom, i_top, speed, 1), (retract, None, a_speed, 2)]
    kept = [k for k in kept if k[0]]
    stops = tuple(k[1] for k in kept[:-1])
    caps = [k[2] for k in kept]
    section_phase = np.array([k[3] for k in kept])

    def phases(section: np.ndarray) -> np.ndarray:     # sections of the timing are the phases
        return section_phase[section]

    return _lift_tips(robot, scene, tips, axes, chart, where, q0, stops, caps, phases, float(depth),
                      tol_pos, tol_ang, clearance, check_spacing)


def lift_retract(robot: Robot, scene, q0: np.ndarray, height: float = 0.005, speed: float = 0.005,
                 spacing: float = 0.001, tol_pos: float = 2e-5, tol_ang: float = float(np.deg2rad(0.5)),
                 clearance: float = 0.0005, check_spacing: float = 2e-4) -> JointTrajectory:
    """Timed trajectory that moves the tip ``height`` (m) back along its tool axis from ``q0``.

    The arm is at rest at ``q0`` (after a stop, held); the tip centre moves along -z of
    the tool frame (away from the tissue the tool points at) at ``speed`` (m/s), tool
    axis kept, joint waypoints by the IK with the collision dampers, timed from rest to
    rest and verified like :func:`lift_path` (joint and configuration limits at every
    sample, the scene margin along the path). All samples are in phase "retract".
    Raises UnreachableError / CollisionError / JointLimitError naming the waypoint.
    """
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (robot.nq,) or not np.all(np.isfinite(q0)):
        raise PathError(f"q0 must be {robot.nq} finite joint values, got {q0}")
    for name, val in (("height", height), ("speed", speed), ("spacing", spacing)):
        if not (np.isfinite(val) and val > 0):
            raise PathError(f"{name} must be a positive finite number (SI units), got {val}")
    T = robot.fk(q0)
    z = T[:3, 2].copy()
    h = np.linspace(0.0, height, max(2, int(np.ceil(height / spacing)) + 1))[:, None]
    tips = T[:3, 3] - z * h
    axes = np.repeat(z[None], len(tips), 0)
    surf = scene.surface
    chart = np.clip(surf.project(tips)[0], 0.0, surf.extent)

    def where(i: int) -> str:
        return f"retract waypoint {i} ({float(h[i, 0]) * 1e3:.1f} mm up the tool axis)"

    return _lift_tips(robot, scene, tips, axes, chart, where, q0, (), [speed],
                      lambda section: np.full(len(section), 2), 0.0, tol_pos, tol_ang, clearance, check_spacing)


def _lift_tips(robot: Robot, scene, tips: np.ndarray, axes: np.ndarray, chart: np.ndarray, where,
               q0: np.ndarray | None, stops: tuple[int, ...], caps: list[float], phases, depth: float,
               tol_pos: float, tol_ang: float, clearance: float, check_spacing: float) -> JointTrajectory:
    """Tip centres (K, 3) and tool axes (K, 3) (base frame) over chart points (K, 2) ->
    IK waypoints, timed through `stops` at the speed `caps` per section, verified."""
    # --- joint waypoints by the IK
    margin = scene.margin
    dm = DistanceModel.from_scene(robot, scene)
    seed_ik = DiffIK(robot, scene, dt=0.2, margin=margin + clearance, distance_model=dm)
    # Along the path the seed is the previous waypoint, so the posture term only has to
    # keep the redundancy in hand: at the default 1e-6 its pull moved the IREP's fixed
    # point ~25 um off the target (beyond tol_pos), and every waypoint stalled for 10
    # steps before solve_ik's posture-free polish; 1e-8 biases it by < 1 um.
    track_ik = DiffIK(robot, scene, dt=0.05, margin=margin + clearance, distance_model=dm,
                      limit_margin=1e-4, posture_weight=1e-8)
    Q = np.empty((len(tips), robot.nq))
    q = np.array(robot.q_home if q0 is None else q0, dtype=float)
    for i in range(len(tips)):
        target = (tips[i], axes[i])
        ik_i = seed_ik if i == 0 else track_ik
        try:
            q_seed = q
            q = solve_ik(robot, None, target, q, tol_pos=tol_pos, tol_ang=tol_ang,
                         ik=ik_i, max_iters=300 if i == 0 else 60, check_collision=False)
            if not (i == 0 and q0 is not None and np.array_equal(q, q_seed)):
                q = _polish(ik_i, q, tol_pos, tol_ang)   # a move from where the arm is starts there
        except UnreachableError as exc:
            d = dm.distances(q)
            k = int(np.argmin(d)) if d.size else -1
            if d.size and d[k] < margin + clearance + 1e-3:
                a, b = dm.pair_names[k]
                raise CollisionError(f"{where(i)}: the target is blocked by {b!r} ({a!r} is "
                                     f"{d[k] * 1e3:.2f} mm away, margin {margin * 1e3:.2f} mm); move the "
                                     f"path away from the obstacle") from exc
            raise UnreachableError(f"{where(i)} cannot be reached: {exc}") from exc
        Q[i] = q
    d_min = _min_distance(dm, Q)
    if d_min[0] < margin:
        i = d_min[1]
        raise CollisionError(f"{where(i)}: distance {d_min[0] * 1e3:.2f} mm below the margin "
                             f"{margin * 1e3:.2f} mm ({dm.pair_names[d_min[2]]})")

    # --- timing: rest at the start, at the stops and at the end
    seg = np.linalg.norm(np.diff(tips, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    tp = time_waypoints(Q, robot.v_max, robot.a_max, robot.j_max, robot.servo_rate, s=s,
                        speed=caps, stops=stops)
    # Planned tip / chart point at each sample (interpolated along the tip polyline by s).
    tip = np.column_stack([np.interp(tp.s, s, tips[:, c]) for c in range(3)])
    uv_t = np.column_stack([np.interp(tp.s, s, chart[:, c]) for c in range(2)])
    phase = phases(tp.section)

    verify_samples(robot, dm, tp, margin, check_spacing, "trajectory",
                   "increase `clearance` or move the path away from the obstacle")
    return JointTrajectory(t=tp.t, q=tp.q, qd=tp.qd, qdd=tp.qdd, tip=tip, uv=uv_t, phase=phase,
                           robot_name=robot.name, dt=1.0 / robot.servo_rate, depth=depth,
                           waypoints=Q)


def verify_samples(robot: Robot, dm: DistanceModel, tp: TimedPath, margin: float, check_spacing: float,
                   what: str, remedy: str) -> np.ndarray:
    """Joint limits at every sample of `tp`; the robot's configuration limits and the collision
    margin (m) where the arc s has advanced `check_spacing` (m) and at both ends. Raises
    JointLimitError / CollisionError naming `what` and, for a collision, `remedy`; returns
    the indices of the checked samples."""
    lo, hi = robot.q_min - 1e-9, robot.q_max + 1e-9
    out = np.flatnonzero(np.any((tp.q < lo) | (tp.q > hi), axis=1))
    if out.size:
        raise JointLimitError(f"{what} sample {out[0]} (t={tp.t[out[0]]:.3f} s) leaves the joint limits: "
                              f"q={tp.q[out[0]]}")
    cell = np.floor(tp.s / check_spacing)
    idx = np.unique(np.concatenate([[0], np.flatnonzero(np.diff(cell)) + 1, [len(tp.q) - 1]]))
    if type(robot).within_limits is not Robot.within_limits:
        for k in idx:
            if not robot.within_limits(tp.q[k], tol=1e-6):
                raise JointLimitError(f"{what} sample {k} (t={tp.t[k]:.3f} s) violates "
                                      f"{robot.name}'s configuration limits")
    d, i, pair = _min_distance(dm, tp.q[idx])
    if d < margin:
        k = int(idx[i])
        raise CollisionError(f"{what} sample {k} (t={tp.t[k]:.3f} s): distance {d * 1e3:.2f} mm below the "
                             f"margin {margin * 1e3:.2f} mm ({dm.pair_names[pair]}); {remedy}")
    return idx


def _polish(ik: DiffIK, q: np.ndarray, tol_pos: float, tol_ang: float) -> np.ndarray:
    """q after one more IK step towards the target set in ``ik`` if that step stays within
    the tolerances (else q).

    solve_ik returns its seed unchanged when the seed is already within the tolerances,
    which it is wherever the path's waypoints are closer together than ``tol_pos`` (a
    planner's dense path has points 0.05 mm apart in slow tight turns, 0.01 mm once
    scaled onto the IREP's patch; tol_pos is 0.02 mm): the joint path then stands still
    for some waypoints and jumps at the next (1,120 of 4,060 IREP waypoints of the 20
    plans of benchmarks/lift_path.py), and the spline through it has |q''| ~100 and
    |q'''| ~150 times larger, which the timing can only meet by crawling (trajectories
    8.8 instead of 2.6 times the arc at the palpation speed). One more Gauss-Newton
    step lands each waypoint much closer to its own target, at ~50 us a waypoint."""
    try:
        q2 = q + ik.step(q)
    except CollisionError:
        return q
    e_p, e_a = ik.errors(q2)
    return q2 if e_p <= tol_pos and e_a <= tol_ang else q


def _min_distance(dm: DistanceModel, Q: np.ndarray) -> tuple[float, int, int]:
    """(smallest distance, row of Q, pair index) over the joint vectors Q."""
    if dm.n_pairs == 0:
        return np.inf, 0, 0
    best = (np.inf, 0, 0)
    for i, q in enumerate(Q):
        d = dm.distances(q)
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), i, k)
    return best

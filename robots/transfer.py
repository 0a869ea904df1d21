"""Transfers: planned moves between configurations, checked like any lifted path.

- `lift_hover`: between two discrete probes, the tip hovering above the organ. A
  joint-space move between two probe tops does not keep the tip above the tissue: on
  the dVRK PSM, whose tip moves on a sphere about the remote centre of motion when
  only the angles change, a straight joint line between two points 3 mm above a flat
  organ dips ~L^2 / (8 R) below their height (1.3 mm for L = 40 mm at R = 0.15 m, 5 mm
  for 80 mm): it ploughs through the tissue and the force cap stops it. The hover has
  the tip centre follow the chart path at `height` above the surface (point(uv) +
  normal (r + height), tool axis along -normal).
- `lift_transfer`: from one configuration to another (home to the first probe top,
  between continuous plans, homing): the tip pose on the straight line between the two
  poses, joint waypoints by the IK on the full pose (the roll about the tool axis is
  tracked, so the move ends on the given configuration itself).
- `joint_transfer`: the straight joint line between two configurations, for a start the
  tip line cannot be tracked from (homing from anywhere); checked the same way.

Each is timed from rest to rest by `robots.timing` and verified: the joint limits at
every sample, the configuration limits and the scene margin wherever the tip has moved
`check_spacing`, and, for `lift_transfer` and `joint_transfer`, the tip's height over
the organ, never more than `dip` below the lower of the move's two ends (a transfer
does not plough the tissue). All samples are in phase "approach" (a move to the next
action). Errors name the waypoint or sample: PathError, UnreachableError,
CollisionError, JointLimitError.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .collision import DistanceModel
from .errors import CollisionError, PathError, UnreachableError
from .ik import DiffIK, solve_ik
from .lift import JointTrajectory, _densify, _lift_tips, _polish, verify_samples
from .robot import Robot
from .timing import TimedPath, time_waypoints

__all__ = ["lift_hover", "lift_transfer", "joint_transfer"]


def lift_hover(robot: Robot, scene, path_uv: np.ndarray, height: float, speed: float,
               q0: np.ndarray | None = None, spacing: float = 0.002, tol_pos: float = 2e-5,
               tol_ang: float = float(np.deg2rad(0.5)), clearance: float = 0.0005,
               check_spacing: float = 2e-4) -> JointTrajectory:
    """Timed trajectory of the tip hovering `height` (m, sphere above the surface) along
    the chart path `path_uv` (N >= 2, m) at `speed` (m/s); `q0` seeds the IK of the first
    point (the arm's configuration there). All samples are in phase "approach" (the
    move to the next probe). Raises PathError / UnreachableError / CollisionError /
    JointLimitError naming the waypoint."""
    uv = np.asarray(path_uv, dtype=float)
    if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) < 2 or not np.all(np.isfinite(uv)):
        raise PathError(f"path_uv must be a finite (N >= 2, 2) array of chart points in metres, got {uv.shape}")
    for name, val in (("height", height), ("speed", speed), ("spacing", spacing)):
        if not (np.isfinite(val) and val > 0):
            raise PathError(f"{name} must be a positive finite number (SI units), got {val}")
    surf = scene.surface
    uv = np.clip(uv, 0.0, surf.extent)
    duv, _ = _densify(uv, spacing)
    n = surf.normal(duv)
    tips = surf.point(duv) + n * (robot.tip_radius + height)

    def where(i: int) -> str:
        return f"hover waypoint {i} (uv={np.round(duv[i], 5)} m, {height * 1e3:.1f} mm above the surface)"

    return _lift_tips(robot, scene, tips, -n, duv, where, q0, (), [speed],
                      lambda section: np.zeros(len(section), dtype=int), -float(height), tol_pos, tol_ang,
                      clearance, check_spacing)


def lift_transfer(robot: Robot, scene, q0: np.ndarray, q1: np.ndarray, speed: float | None,
                  spacing: float = 0.002, max_turn: float = float(np.deg2rad(2.0)),
                  rot_length: float = 0.01, tol_pos: float = 2e-5,
                  tol_ang: float = float(np.deg2rad(0.5)), clearance: float = 0.0005,
                  check_spacing: float = 2e-4, dip: float = 2e-5,
                  join_tol: float = 0.01) -> JointTrajectory:
    """Timed trajectory from configuration `q0` to `q1` (at rest at both): the tip pose on
    the straight line from fk(q0) to fk(q1) (position linear, rotation about one axis;
    base frame) at up to `speed` (m/s; a radian of tool rotation counts as `rot_length`
    m; None: as fast as half the joint limits allow, for a move away from the organ),
    waypoints every `spacing` m and `max_turn` rad, joint waypoints by the IK on the full
    pose with the collision dampers (`scene.margin + clearance` apart), the first
    waypoint q0 and the last q1 itself (the IK's must be within `join_tol` of it, else
    UnreachableError). Verified as the module docstring says."""
    q0, q1 = _configuration(robot, q0, "q0"), _configuration(robot, q1, "q1")
    _positive(spacing=spacing, max_turn=max_turn, rot_length=rot_length)
    _positive(**({} if speed is None else {"speed": speed}))
    T0, T1 = robot.fk(q0).copy(), robot.fk(q1).copy()
    dp = T1[:3, 3] - T0[:3, 3]
    w = pin.log3(T0[:3, :3].T @ T1[:3, :3])          # rotation vector, tool frame of q0
    n = max(1, int(np.ceil(max(np.linalg.norm(dp) / spacing, np.linalg.norm(w) / max_turn))))
    f = np.linspace(0.0, 1.0, n + 1)
    margin = scene.margin
    dm = DistanceModel.from_scene(robot, scene)
    ik = DiffIK(robot, scene, dt=0.05, margin=margin + clearance, distance_model=dm,
                limit_margin=1e-4, posture_weight=1e-8, roll_weight=0.01)
    Q = np.empty((n + 1, robot.nq))
    Q[0] = q = q0
    for i in range(1, n + 1):
        target = np.eye(4)
        target[:3, :3] = T0[:3, :3] @ pin.exp3(f[i] * w)
        target[:3, 3] = T0[:3, 3] + f[i] * dp
        try:
            q = solve_ik(robot, None, target, q, tol_pos=tol_pos, tol_ang=tol_ang, ik=ik, max_iters=60,
                         check_collision=False)
            q = _polish(ik, q, tol_pos, tol_ang)
        except UnreachableError as exc:
            raise UnreachableError(f"transfer waypoint {i} of {n} (tip at {np.round(target[:3, 3], 4)} m) "
                                   f"cannot be reached: {exc}") from exc
        Q[i] = q
    gap = float(np.max(np.abs(Q[-1] - q1)))
    if gap > join_tol:
        raise UnreachableError(f"the transfer's IK ends {gap:.3g} (rad or m) from the goal configuration "
                               f"(allowed {join_tol:g}): another IK branch; plan the move in joint space")
    Q[-1] = q1
    return _timed_and_verified(robot, scene, dm, Q, speed, rot_length, check_spacing, dip, "transfer")


def joint_transfer(robot: Robot, scene, q0: np.ndarray, q1: np.ndarray, speed: float | None,
                   spacing: float = 0.002, rot_length: float = 0.01, check_spacing: float = 2e-4,
                   dip: float = 2e-5) -> JointTrajectory:
    """Timed trajectory along the straight joint line from `q0` to `q1` (at rest at both),
    the tip at up to `speed` (m/s, or None, as `lift_transfer`; a radian of tool rotation
    counts as `rot_length` m), waypoints about every `spacing` m of the tip. Verified as
    the module docstring says (the joint line is not IK: the checks are what keep it off
    the scene and the tissue)."""
    q0, q1 = _configuration(robot, q0, "q0"), _configuration(robot, q1, "q1")
    _positive(spacing=spacing, rot_length=rot_length)
    _positive(**({} if speed is None else {"speed": speed}))
    f = np.linspace(0.0, 1.0, 33)
    coarse = _path_length(robot, q0 + f[:, None] * (q1 - q0), rot_length)[-1]
    n = max(1, int(np.ceil(coarse / spacing)))
    Q = q0 + np.linspace(0.0, 1.0, n + 1)[:, None] * (q1 - q0)
    dm = DistanceModel.from_scene(robot, scene)
    return _timed_and_verified(robot, scene, dm, Q, speed, rot_length, check_spacing, dip, "joint transfer")


# --------------------------------------------------------------------------- helpers
def _configuration(robot: Robot, q: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise PathError(f"{name} must be {robot.nq} finite joint values of {robot.name}, got {q}")
    return q.copy()


def _positive(**values: float) -> None:
    for name, val in values.items():
        if not (np.isfinite(val) and val > 0):
            raise PathError(f"{name} must be a positive finite number (SI units), got {val}")


def _path_length(robot: Robot, Q: np.ndarray, rot_length: float) -> np.ndarray:
    """Cumulative tip travel (m) over the joint waypoints Q, a radian of tool rotation
    counting `rot_length` m, plus 1e-9 m per unit joint step so that it increases
    strictly even where only the joints move."""
    T = [robot.fk(q).copy() for q in Q]
    step = [np.linalg.norm(b[:3, 3] - a[:3, 3]) + rot_length * np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3]))
            + 1e-9 * float(np.max(np.abs(qb - qa)))
            for a, b, qa, qb in zip(T[:-1], T[1:], Q[:-1], Q[1:])]
    return np.concatenate([[0.0], np.cumsum(step)])


def _timed_and_verified(robot: Robot, scene, dm: DistanceModel, Q: np.ndarray, speed: float | None,
                        rot_length: float, check_spacing: float, dip: float, what: str) -> JointTrajectory:
    """Joint waypoints Q -> timed (rest to rest) -> verified (module docstring)."""
    margin = scene.margin
    s = _path_length(robot, Q, rot_length)
    try:
        tp = time_waypoints(Q, robot.v_max, robot.a_max, robot.j_max, robot.servo_rate, s=s,
                            speed=None if speed is None else [speed])
    except PathError as exc:
        raise PathError(f"{what}: {exc}") from exc
    _verify(robot, scene, dm, tp, margin, check_spacing, dip, what)
    tips = np.array([robot.fk(q)[:3, 3] for q in Q])
    tip = np.column_stack([np.interp(tp.s, s, tips[:, c]) for c in range(3)])
    surf = scene.surface
    uv = np.clip(surf.project(tip)[0], 0.0, surf.extent)
    return JointTrajectory(t=tp.t, q=tp.q, qd=tp.qd, qdd=tp.qdd, tip=tip, uv=uv,
                           phase=np.zeros(len(tp.t), dtype=int), robot_name=robot.name,
                           dt=1.0 / robot.servo_rate, depth=0.0, waypoints=Q)


def _verify(robot: Robot, scene, dm: DistanceModel, tp: TimedPath, margin: float,
            check_spacing: float, dip: float, what: str) -> None:
    """Joint limits at every sample; configuration limits, the margin and the tip's height
    over the organ where s has advanced `check_spacing` (and at both ends)."""
    idx = verify_samples(robot, dm, tp, margin, check_spacing, what,
                         "move the start or the goal away from the obstacle")
    surf = scene.surface
    uv, h = surf.project(np.array([robot.fk(q)[:3, 3] for q in tp.q[idx]]))
    floor = min(float(h[0]), float(h[-1])) - dip
    over = np.asarray(surf.contains(uv, tol=0.0)) & (h < floor)
    if over.any():
        j = int(np.flatnonzero(over)[0])
        k = int(idx[j])
        raise CollisionError(f"{what} sample {k} (t={tp.t[k]:.3f} s) takes the tip {(floor + dip - h[j]) * 1e3:.2f} "
                             f"mm below the lower of its ends over the organ (allowed {dip * 1e3:.2f} mm): it "
                             "would plough the tissue; rise from it first or hover (robots.transfer.lift_hover)")

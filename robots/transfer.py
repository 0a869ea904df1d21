"""Transfers between discrete probes: a planned hover above the organ, not a joint move.

A joint-space move between two probe tops does not keep the tip above the tissue: on
the dVRK PSM, whose tip moves on a sphere about the remote centre of motion when only
the angles change, a straight joint line between two points 3 mm above a flat organ
dips ~L^2 / (8 R) below their height (1.3 mm for L = 40 mm at R = 0.15 m, 5 mm for
80 mm): it ploughs through the tissue and the force cap stops it. `lift_hover` plans
the transfer instead: the tip centre follows the chart path at `height` above the
surface (point(uv) + normal (r + height), tool axis along -normal), joint waypoints by
the IK with the collision dampers, timed from rest to rest and verified like
:func:`robots.lift.lift_path` (limits at every sample, the scene margin along the path).
"""
from __future__ import annotations

import numpy as np

from .errors import PathError
from .lift import JointTrajectory, _densify, _lift_tips
from .robot import Robot

__all__ = ["lift_hover"]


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

"""Press-reachability of the organ chart: which cells of a grid can the robot press?

Before a search plans anything, the robot's IK is asked to press the tip `depth` into
the surface at the centres of an (nu x nv) grid of cells over the scene chart (tool
axis along -normal, collision dampers on, the solution checked against the scene
margin). A cell whose centre cannot be pressed (no IK solution, or only through a
collision) is marked unreachable, with the reason. The application layer turns the
unreachable cells into a restricted region of the planner's chart.

Frames and units: chart (u, v) in metres (the scene surface's chart); joint vectors in
the robot's joint units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import RobotError
from robots.ik import DiffIK, solve_ik
from robots.robot import Robot
from robots.scene import Scene

__all__ = ["Reachability", "probe_reachability"]


@dataclass
class Reachability:
    """Result of the reachability probe.

    ok: (nv, nu) bool, True where the cell centre can be pressed, ``ok[iv, iu]``.
    q: (nv, nu, nq) IK solutions (NaN where unreachable).
    extent: (u_max, v_max) of the probed (scene) chart, m.
    reasons: {(iv, iu): message} of the failures.
    """

    ok: np.ndarray
    q: np.ndarray
    extent: tuple[float, float]
    reasons: dict[tuple[int, int], str]

    @property
    def fraction(self) -> float:
        """Fraction of the cells that can be pressed."""
        return float(self.ok.mean())

    def cell_centres(self) -> np.ndarray:
        """(nv, nu, 2) chart centres of the cells (m, scene chart)."""
        nv, nu = self.ok.shape
        u = (np.arange(nu) + 0.5) / nu * self.extent[0]
        v = (np.arange(nv) + 0.5) / nv * self.extent[1]
        return np.stack(np.meshgrid(u, v), axis=-1)


def probe_reachability(robot: Robot, scene: Scene, depth: float,
                       shape: tuple[int, int] = (13, 13)) -> Reachability:
    """Press-reachability of the scene chart on an (nu, nv) = `shape` grid of cells, the tip
    pressed `depth` (m) into the surface.

    Warm-starts each IK from the previous cell's solution (boustrophedon order), and
    retries a failure from `robot.q_home`.
    """
    nu, nv = int(shape[0]), int(shape[1])
    surf = scene.surface
    ext = surf.extent
    u = (np.arange(nu) + 0.5) / nu * ext[0]
    v = (np.arange(nv) + 0.5) / nv * ext[1]
    ok = np.zeros((nv, nu), dtype=bool)
    Q = np.full((nv, nu, robot.nq), np.nan)
    reasons: dict[tuple[int, int], str] = {}
    ik = DiffIK(robot, scene, dt=0.2)
    q = np.array(robot.q_home, dtype=float)
    r = robot.tip_radius
    for iv in range(nv):
        cols = range(nu) if iv % 2 == 0 else range(nu - 1, -1, -1)
        for iu in cols:
            uv = np.array([[u[iu], v[iv]]])
            n = surf.normal(uv)[0]
            target = (surf.point(uv)[0] + n * (r - depth), -n)
            for seed in (q, robot.q_home):
                try:
                    q_sol = solve_ik(robot, scene, target, seed, tol_pos=5e-5, ik=ik, max_iters=300)
                except (RobotError, ValueError) as e:
                    reasons[(iv, iu)] = str(e)
                    continue
                ok[iv, iu] = True
                Q[iv, iu] = q_sol
                q = q_sol
                reasons.pop((iv, iu), None)
                break
    return Reachability(ok, Q, (float(ext[0]), float(ext[1])), reasons)

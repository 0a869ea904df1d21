"""Brute-force reference for robot-scene distances (tests only).

`SceneCollision` evaluates the pairs of `scene.collision_pairs(robot)` on its own
combined Pinocchio GeometryModel, with coal's GJK/EPA run to GJK_TOLERANCE (1e-9 m;
`robots.collision.DistanceModel`, the package's one engine, uses 1e-6 m). It reads both
witness points and forms d(distance)/dq from the witness difference and the world joint
Jacobians (DistanceModel uses coal's normal instead), so the two share only coal and
Pinocchio's kinematics. Frames: the robot's base frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from robots.robot import Robot
from robots.scene import CollisionPair, Scene

GJK_TOLERANCE = 1e-9   # m, coal's GJK/EPA stopping tolerance for non-analytic pairs


@dataclass
class Distances:
    """Signed distances of the collision pairs and their witness points, all in the base frame.

    d (P,) m (negative = penetration); p_robot, p_obstacle (P, 3) nearest points;
    normal (P, 3) unit, from the obstacle towards the robot (moving the robot
    point along +normal increases d).
    """

    pairs: list[CollisionPair]
    d: np.ndarray
    p_robot: np.ndarray
    p_obstacle: np.ndarray
    normal: np.ndarray
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))   # rows of SceneCollision.pairs kept


class SceneCollision:
    """Robot-vs-scene distances with coal, on a combined Pinocchio GeometryModel kept alive.

    The robot's collision geometries keep their indices; scene bodies are appended as
    geometries fixed to the universe; the pairs are `scene.collision_pairs(robot)`.
    """

    def __init__(self, scene: Scene, robot: Robot) -> None:
        self.scene = scene
        self.robot = robot
        self.pairs = scene.collision_pairs(robot)
        self.n_robot = len(robot.collision_model.geometryObjects)
        gm = pin.GeometryModel()
        for g in robot.collision_model.geometryObjects:
            gm.addGeometryObject(pin.GeometryObject(g))
        for body in scene.bodies:
            gm.addGeometryObject(pin.GeometryObject(f"scene/{body.name}", 0, 0, pin.SE3(body.pose), body.geometry))
        for p in self.pairs:
            gm.addCollisionPair(pin.CollisionPair(p.geometry, self.n_robot + p.body))
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        for req in self.geometry_data.distanceRequests:   # GJK to 1e-9 m (default 1e-6): smooth gradients
            req.gjk_tolerance = GJK_TOLERANCE
            req.epa_tolerance = GJK_TOLERANCE
        self.data = robot.model.createData()
        self._results = list(self.geometry_data.distanceResults)   # references, refreshed in place
        self._all = np.arange(len(self.pairs))
        model = robot.model
        # mask[k, c] = 1 when velocity column c moves pair k's robot geometry (c supports its joint).
        self._mask = np.zeros((len(self.pairs), model.nv))
        for k, p in enumerate(self.pairs):
            j = robot.collision_model.geometryObjects[p.geometry].parentJoint
            for s_ in model.supports[j]:
                if s_ > 0:
                    self._mask[k, model.idx_vs[s_]:model.idx_vs[s_] + model.nvs[s_]] = 1.0

    def distances(self, q: np.ndarray, influence: float = np.inf) -> Distances:
        """Distances of the pairs closer than `influence` (m) at q, with witness points (base frame).

        All pairs are evaluated (one coal call each, in C++); witness points are
        read only for the pairs kept, so a finite `influence` (the damper's
        activation distance) makes this cheaper.
        """
        qp = self.robot.pin_q(q)
        pin.computeDistances(self.robot.model, self.data, self.geometry_model, self.geometry_data, qp)
        res_all = self._results
        d_all = np.array([r.min_distance for r in res_all])
        if np.isfinite(influence):
            keep = np.flatnonzero(d_all < influence)
            sel = [res_all[k] for k in keep.tolist()]
        else:
            keep, sel = self._all, res_all
        P = len(sel)
        d = d_all[keep]
        if P:
            w = np.array([(r.getNearestPoint1(), r.getNearestPoint2()) for r in sel])
            p1, p2 = w[:, 0], w[:, 1]
        else:
            p1 = p2 = np.zeros((0, 3))
        if P and d.min() > 1e-6:
            n = (p1 - p2) / d[:, None]
        else:
            # coal's normal points from object 1 (robot) to object 2 (body): flip it.
            n = -np.array([r.normal for r in sel]).reshape(P, 3)
        return Distances([self.pairs[k] for k in keep], d, p1, p2, n, keep)

    def distance_jacobian(self, q: np.ndarray, influence: float = np.inf) -> tuple[Distances, np.ndarray]:
        """Distances (pairs closer than `influence`) and J (P, nq) = d(d)/dq.

        dd/dq = normal . (velocity Jacobian of the robot witness point); valid
        where d > 0 and the witness points are unique.
        """
        dist = self.distances(q, influence)
        robot = self.robot
        Jw = pin.computeJointJacobians(robot.model, self.data, robot.pin_q(q))   # (6, nv), WORLD frame
        n, p = dist.normal, dist.p_robot
        pxn = np.column_stack([p[:, 1] * n[:, 2] - p[:, 2] * n[:, 1],
                               p[:, 2] * n[:, 0] - p[:, 0] * n[:, 2],
                               p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]])
        # point velocity v_p = v + w x p (spatial velocity at the world origin): n.v_p = n.v + (p x n).w
        J = (n @ Jw[:3] + pxn @ Jw[3:]) * self._mask[dist.index]
        return dist, J @ robot.pin_q_jacobian(q)

"""The palpation scene: an organ surface, its tissue body and obstacles, and robot-scene distances.

Frames: everything is in the robot's base frame (obstacle poses, witness points,
normals). `Scene.default(robot)` places the organ inside that robot's reachable
workspace with the tool pointing down at it.

Collision bodies (`scene.bodies`): index 0 is the organ's tissue body (from
`surface.body()`), then the obstacles in the order given. `collision_pairs(robot)`
lists (robot collision-geometry index, body index) pairs, excluding
- robot geometries whose name starts with a prefix in the body's `ignore`
  (the organ ignores CONTACT_PREFIXES "tip", "stub": the palpation sphere and what
  holds it touch the tissue on purpose; the rest of the tool is checked), and
- robot geometries fixed to the robot base (joint 0): their distance is constant.

`scene.distances(robot, q)` evaluates every pair with coal through one
`pinocchio.computeDistances` call on a kept-alive combined geometry model;
`scene.distance_jacobian(robot, q)` adds d(distance)/dq for collision dampers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import coal
import numpy as np
import pinocchio as pin

from robots.errors import ModelError
from robots.robot import Robot
from robots.surface import DEFAULT_EXTENT, DomeSurface, FlatSurface, Surface


#: Robot geometries named with these prefixes are the palpation contact part (the
#: sphere and what holds it: UR5 tip_sphere/tip_stylus, PSM tip_sphere/tip_jaw,
#: IREP tip_sphere/stub): they touch the organ on purpose and are not checked against it.
CONTACT_PREFIXES: tuple[str, ...] = ("tip", "stub")
GJK_TOLERANCE = 1e-9   # m, coal's GJK/EPA stopping tolerance for non-analytic pairs


@dataclass
class Obstacle:
    """A static collision body: coal geometry at `pose` (4x4, base frame).

    `ignore`: robot collision-geometry name prefixes not checked against this body.
    """

    name: str
    geometry: coal.CollisionGeometry
    pose: np.ndarray
    ignore: tuple[str, ...] = ()
    color: tuple[float, float, float, float] = (0.6, 0.45, 0.3, 0.6)

    def __post_init__(self) -> None:
        self.pose = np.asarray(self.pose, dtype=float)
        if self.pose.shape != (4, 4) or not np.all(np.isfinite(self.pose)):
            raise ModelError(f"obstacle {self.name!r}: pose must be a finite 4x4 matrix")
        if not isinstance(self.geometry, coal.CollisionGeometry):
            raise ModelError(f"obstacle {self.name!r}: geometry must be a coal.CollisionGeometry, "
                             f"got {type(self.geometry).__name__}")
        self.ignore = tuple(self.ignore)


class CollisionPair(NamedTuple):
    """A robot collision geometry (index into robot.collision_model) vs a scene body (index into scene.bodies)."""

    geometry: int
    body: int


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
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))   # rows of checker.pairs kept


def _segment_obstacle(name: str, a: np.ndarray, b: np.ndarray, radius: float, **kw) -> Obstacle:
    """A capsule obstacle whose axis runs from a to b (base frame)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    z = (b - a) / np.linalg.norm(b - a)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = 0.5 * (a + b)
    return Obstacle(name, coal.Capsule(radius, float(np.linalg.norm(b - a))), T, **kw)


class Scene:
    """An organ surface plus obstacles, with a safety `margin` (m) for collision avoidance."""

    def __init__(self, surface: Surface, obstacles: Sequence[Obstacle] = (), margin: float = 0.005,
                 organ_ignore: tuple[str, ...] = CONTACT_PREFIXES) -> None:
        if not isinstance(surface, Surface):
            raise ModelError(f"Scene needs a robots.surface.Surface, got {type(surface).__name__}")
        if not (np.isfinite(margin) and margin >= 0):
            raise ModelError(f"Scene margin must be a non-negative length (m), got {margin}")
        self.surface = surface
        self.obstacles: list[Obstacle] = list(obstacles)
        for ob in self.obstacles:
            if not isinstance(ob, Obstacle):
                raise ModelError(f"Scene obstacles must be robots.scene.Obstacle, got {type(ob).__name__}")
        self.margin = float(margin)
        geom, pose = surface.body()
        self.organ = Obstacle("organ", geom, pose, ignore=organ_ignore, color=(0.85, 0.55, 0.55, 1.0))
        self._checkers: dict[int, SceneCollision] = {}

    @property
    def bodies(self) -> list[Obstacle]:
        """Collision bodies: [organ, *obstacles] (the index space of CollisionPair.body)."""
        return [self.organ, *self.obstacles]

    # ------------------------------------------------------------------ defaults
    @classmethod
    def default(cls, robot: Robot, curved: bool = False, extent: tuple[float, float] | None = None,
                margin: float | None = None, dome_height: float | None = None) -> "Scene":
        """The organ placed in `robot`'s reachable workspace, tool pointing down at it.

        margin (m): default 0.005 for the rigid arms; 0.002 for the IREP, whose distal
        segment ends ~6 mm behind the tip (3 mm arm radius), so a 5 mm margin would
        forbid any indentation.

        ur5: organ on a table (top z = 0, the robot's mounting plane), chart centre
        0.45 m in front of the base along -x, surface 0.02 m above the table.
        ur5 dome: the rim 0.02 m above the table, the top dome_height higher.
        dvrk_psm: chart centre 0.13 m below the RCM (along the q = 0 insertion direction
        -z; for a dome its top), another instrument (capsule r 4.2 mm) entering through
        a port 0.10 m away.
        irep (or any other robot): a small patch (default 0.02 x 0.02 m), its centre
        (a dome's top) 0.015 m in front of the tip at q_home, normal facing the tip.
        `curved` selects a DomeSurface (height `dome_height`, default 0.15 x the smaller
        extent) instead of a FlatSurface.
        """
        name = robot.name
        if margin is None:
            margin = 0.005 if name in ("ur5", "dvrk_psm") else 0.002
        if name == "ur5":
            ext = DEFAULT_EXTENT if extent is None else extent
            # organ plane (the phantom's base / the dome's rim) 0.02 m above the table
            surf = cls._make_surface(np.array([-0.45, 0.0, 0.02]), np.eye(3), ext, curved, dome_height)
            table = Obstacle("table", coal.Box(1.2, 1.2, 0.05), _pose(np.eye(3), [-0.3, 0.0, -0.025]),
                             color=(0.55, 0.4, 0.25, 1.0))
            return cls(surf, [table], margin=margin)
        if name == "dvrk_psm":
            ext = DEFAULT_EXTENT if extent is None else extent
            depth = 0.13
            # the chart centre (the dome's top when curved) `depth` below the RCM
            h = cls._dome_height(ext, curved, dome_height)
            surf = cls._make_surface(np.array([0.0, 0.0, -depth - h]), np.eye(3), ext, curved, dome_height)
            port = np.array([0.10, 0.0, 0.0])
            tip = np.array([ext[0] / 2 + 0.025, 0.0, -depth + 0.03])
            back = port + 0.15 * (port - tip) / np.linalg.norm(port - tip)
            other = _segment_obstacle("other_instrument", tip, back, 0.0042, color=(0.3, 0.3, 0.35, 1.0))
            return cls(surf, [other], margin=margin)
        # Generic: a small patch in front of the tip at home.
        ext = (0.02, 0.02) if extent is None else extent
        T = robot.fk(robot.q_home)
        z_tool = T[:3, 2]
        centre = T[:3, 3] + (0.015 + cls._dome_height(ext, curved, dome_height)) * z_tool
        ez = -z_tool
        helper = np.array([1.0, 0, 0]) if abs(ez[0]) < 0.9 else np.array([0, 1.0, 0])
        ex = np.cross(helper, ez)
        ex /= np.linalg.norm(ex)
        R = np.column_stack([ex, np.cross(ez, ex), ez])
        return cls(cls._make_surface(centre, R, ext, curved, dome_height), [], margin=margin)

    @staticmethod
    def _dome_height(ext: tuple[float, float], curved: bool, dome_height: float | None) -> float:
        """Dome height (m): 0 when flat, else `dome_height` or 0.15 x the smaller extent."""
        if not curved:
            return 0.0
        return 0.15 * min(ext) if dome_height is None else float(dome_height)

    @classmethod
    def _make_surface(cls, plane_centre: np.ndarray, R: np.ndarray, ext: tuple[float, float], curved: bool,
                      dome_height: float | None) -> Surface:
        """Surface whose organ plane (z = 0 of the organ frame) is centred at `plane_centre` (base frame).

        R: organ axes in the base frame (z = outward normal). A dome rises above the plane.
        """
        ext = (float(ext[0]), float(ext[1]))
        origin = _pose(R, plane_centre - R @ np.array([ext[0] / 2, ext[1] / 2, 0.0]))
        if curved:
            return DomeSurface(origin, ext, height=cls._dome_height(ext, curved, dome_height))
        return FlatSurface(origin, ext)

    # ------------------------------------------------------------------ collision
    def collision_pairs(self, robot: Robot) -> list[CollisionPair]:
        """(robot geometry index, body index) pairs to keep apart by `margin` (see module docstring)."""
        pairs = []
        for i, g in enumerate(robot.collision_model.geometryObjects):
            if g.parentJoint == 0:
                continue
            for j, body in enumerate(self.bodies):
                if any(g.name.startswith(pfx) for pfx in body.ignore):
                    continue
                pairs.append(CollisionPair(i, j))
        return pairs

    def checker(self, robot: Robot) -> "SceneCollision":
        """The kept-alive distance evaluator for `robot` in this scene (built once per robot)."""
        key = id(robot)
        chk = self._checkers.get(key)
        if chk is None or chk.robot is not robot:
            chk = SceneCollision(self, robot)
            self._checkers[key] = chk
        return chk

    def distances(self, robot: Robot, q: np.ndarray, influence: float = np.inf) -> Distances:
        """Distances and witness points of the collision pairs closer than `influence` (m) at q (base frame)."""
        return self.checker(robot).distances(q, influence)

    def distance_jacobian(self, robot: Robot, q: np.ndarray,
                          influence: float = np.inf) -> tuple[Distances, np.ndarray]:
        """Distances at q and J (P, nq) = d(d)/dq (valid where d > 0 and the witness points are unique)."""
        return self.checker(robot).distance_jacobian(q, influence)

    def min_distance(self, robot: Robot, q: np.ndarray) -> float:
        """The smallest pair distance at q (m); +inf when there are no pairs."""
        d = self.distances(robot, q).d
        return float(d.min()) if d.size else float("inf")

    def __repr__(self) -> str:
        names = ", ".join(b.name for b in self.bodies)
        return f"Scene({self.surface!r}, bodies=[{names}], margin={self.margin})"


def _pose(R: np.ndarray, t: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


class SceneCollision:
    """Robot-vs-scene distances with coal, on a combined Pinocchio GeometryModel kept alive.

    Build through `scene.checker(robot)`. The robot's collision geometries keep
    their indices; scene bodies are appended as geometries fixed to the universe.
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

"""The palpation scene: an organ surface, its tissue body and obstacles, and robot-scene distances.

Frames: everything is in the robot's base frame (obstacle poses, distances).
`Scene.default(robot)` places the organ inside that robot's reachable workspace with
the tool pointing down at it.

Collision bodies (`scene.bodies`): index 0 is the organ's tissue body (from
`surface.body()`), then the obstacles in the order given. `collision_pairs(robot)`
lists (robot collision-geometry index, body index) pairs, excluding
- robot geometries whose name starts with a prefix in the body's `ignore`
  (the organ ignores CONTACT_PREFIXES "tip", "stub": the palpation sphere and what
  holds it touch the tissue on purpose; the rest of the tool is checked), and
- robot geometries fixed to the robot base (joint 0): their distance is constant.

`scene.distance_model(robot)` is a `robots.collision.DistanceModel` on those pairs,
kept alive per robot: the same engine the IK constrains and `lift_path` checks, so
`scene.min_distance(robot, q)` (the session's violation report) measures what they do.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import coal
import numpy as np

from robots.collision import DistanceModel
from robots.errors import ModelError
from robots.robot import Robot
from robots.surface import DEFAULT_EXTENT, DomeSurface, FlatSurface, Surface


#: Robot geometries named with these prefixes are the palpation contact part (the
#: sphere and what holds it: UR5 tip_sphere/tip_stylus, PSM tip_sphere/tip_jaw,
#: IREP tip_sphere/stub): they touch the organ on purpose and are not checked against it.
CONTACT_PREFIXES: tuple[str, ...] = ("tip", "stub")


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
        self._distance_models: dict[int, DistanceModel] = {}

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

    def distance_model(self, robot: Robot) -> DistanceModel:
        """The kept-alive distance engine for `robot` in this scene (built once per robot)."""
        dm = self._distance_models.get(id(robot))
        if dm is None or dm.robot is not robot:
            dm = DistanceModel.from_scene(robot, self)
            self._distance_models[id(robot)] = dm
        return dm

    def min_distance(self, robot: Robot, q: np.ndarray) -> float:
        """The smallest signed pair distance at q (m, negative = penetration); +inf without pairs."""
        d = self.distance_model(robot).distances(q)
        return float(d.min()) if d.size else float("inf")

    def __repr__(self) -> str:
        names = ", ".join(b.name for b in self.bodies)
        return f"Scene({self.surface!r}, bodies=[{names}], margin={self.margin})"


def _pose(R: np.ndarray, t: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T

"""Meshcat helpers: a robot at q, the palpation scene (organ coloured by a scalar field), paths,
and a self-contained static HTML page of it all.

Two kinds of visualizer, with the same meshcat API (`vis["a/b"].set_object(...)`):
- `recorder()` (default, offline): a meshcat `Visualizer` over an in-process
  `RecordingWindow` that keeps the scene tree the way meshcat's server does; no
  server process, sockets or network. `save_html(vis, path)` writes the page.
- `live()`: meshcat's own `Visualizer()`, which starts a local zmq/web server
  (open `vis.url()` in a browser); `save_html` works on it too (it asks the server).

The page embeds meshcat's bundled viewer (meshcat/viewer/dist/main.min.js) and the
scene as base64 msgpack commands, exactly like `Visualizer.static_html()`.

Scene paths: "<prefix>/<geometry name>" for robot geometries (prefix "robot"),
"scene/organ", "scene/obstacles/<name>", "paths/<name>". All poses in the robot's
base frame (metres).
"""
from __future__ import annotations

import base64
from pathlib import Path
from typing import Callable

import warnings

import coal
import numpy as np
import pinocchio as pin
import umsgpack

with warnings.catch_warnings():   # meshcat's server module imports a deprecated zmq.eventloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    from meshcat.servers.tree import SceneTree, find_node, walk

from robots.errors import RobotError
from robots.robot import Robot
from robots.scene import Scene

VIEWER_JS = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])  # Rx(pi/2): meshcat y -> z


class RecordingWindow:
    """Stands in for meshcat's ViewerWindow: records commands into a scene tree, no server."""

    web_url = "about:blank"

    def __init__(self) -> None:
        self.tree = SceneTree()

    def send(self, command) -> None:
        data = command.lower()
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        if cmd == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif cmd == "set_transform":
            find_node(self.tree, path).transform = packed
        elif cmd == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif cmd == "set_animation":
            find_node(self.tree, path).animation = packed
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()

    def commands(self) -> list[bytes]:
        """The recorded msgpack commands in scene-tree order (objects, properties, transforms)."""
        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out

    def get_scene(self) -> str:
        """The static HTML page (same layout as meshcat's server produces)."""
        return static_page(self.commands())

    def open(self):  # pragma: no cover - nothing to open offline
        return self

    def wait(self) -> str:  # pragma: no cover
        return ""


def static_page(commands: list[bytes]) -> str:
    """Self-contained HTML: meshcat's viewer JS inline plus the commands as data: URIs."""
    js = VIEWER_JS.read_text()
    cmds = "".join(
        'fetch("data:application/octet-binary;base64,{}").then(r => r.arrayBuffer())'
        ".then(b => viewer.handle_command_bytearray(new Uint8Array(b)));\n".format(base64.b64encode(c).decode())
        for c in commands)
    return ("<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>Palpation scene</title>\n"
            "<style>body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}</style>\n"
            "</head>\n<body>\n<div id=\"meshcat-pane\"></div>\n<script>\n" + js + "\n</script>\n<script>\n"
            "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n" + cmds +
            "</script>\n</body>\n</html>\n")


def recorder() -> meshcat.Visualizer:
    """An offline meshcat Visualizer (no server); save it with `save_html`."""
    return meshcat.Visualizer(window=RecordingWindow())


def live(zmq_url: str | None = None) -> meshcat.Visualizer:
    """meshcat's live Visualizer (starts a local server unless `zmq_url` is given)."""
    return meshcat.Visualizer(zmq_url=zmq_url)


# ----------------------------------------------------------------------------- geometry conversion
def _rgb_int(color) -> int:
    c = np.clip(np.asarray(color, float)[:3], 0, 1)
    return int(round(c[0] * 255)) << 16 | int(round(c[1] * 255)) << 8 | int(round(c[2] * 255))


def _material(color) -> mg.MeshPhongMaterial:
    alpha = float(color[3]) if len(color) > 3 else 1.0
    return mg.MeshPhongMaterial(color=_rgb_int(color), opacity=alpha, transparent=alpha < 1.0)


def _set_coal(vis: meshcat.Visualizer, geom: coal.CollisionGeometry, color, mesh_path: str = "",
              mesh_scale: np.ndarray | None = None) -> None:
    """Set meshcat objects under `vis` drawing the coal primitive `geom` (or an STL/DAE mesh file)."""
    mat = _material(color)
    if mesh_path and Path(mesh_path).suffix.lower() in (".stl", ".dae", ".obj") and Path(mesh_path).is_file():
        cls = {".stl": mg.StlMeshGeometry, ".dae": mg.DaeMeshGeometry, ".obj": mg.ObjMeshGeometry}
        vis.set_object(cls[Path(mesh_path).suffix.lower()].from_file(mesh_path), mat)
        S = np.eye(4)
        if mesh_scale is not None:
            S[:3, :3] = np.diag(np.asarray(mesh_scale, float))
        vis.set_transform(S)
    elif isinstance(geom, coal.Capsule):
        L = 2 * geom.halfLength
        vis["body"].set_object(mg.Cylinder(L, geom.radius), mat)
        vis["body"].set_transform(_Y_TO_Z)
        for name, z in (("end_a", -L / 2), ("end_b", L / 2)):
            vis[name].set_object(mg.Sphere(geom.radius), mat)
            vis[name].set_transform(pin.SE3(np.eye(3), np.array([0, 0, z])).homogeneous)
    elif isinstance(geom, coal.Cylinder):
        vis.set_object(mg.Cylinder(2 * geom.halfLength, geom.radius), mat)
        vis.set_transform(_Y_TO_Z)
    elif isinstance(geom, coal.Sphere):
        vis.set_object(mg.Sphere(geom.radius), mat)
    elif isinstance(geom, coal.Box):
        vis.set_object(mg.Box(2 * np.asarray(geom.halfSide)), mat)
    elif isinstance(geom, coal.ConvexBase):
        from scipy.spatial import ConvexHull
        pts = np.asarray(geom.points())
        vis.set_object(mg.TriangularMeshGeometry(pts, ConvexHull(pts).simplices), mat)
    else:
        raise RobotError(f"cannot draw coal geometry {type(geom).__name__}: use capsules, spheres, boxes")


# ----------------------------------------------------------------------------- robot
def show_robot(vis: meshcat.Visualizer, robot: Robot, q: np.ndarray, prefix: str = "robot",
               collision: bool = False) -> None:
    """Draw `robot` at joint vector q under `prefix` (its visual model, or collision if asked)."""
    gm = robot.collision_model if collision else robot.visual_model
    for g in gm.geometryObjects:
        node = vis[f"{prefix}/{g.name}"]
        _set_coal(node["shape"]["mesh"], g.geometry, g.meshColor, g.meshPath, g.meshScale)
        node["shape"].set_transform(g.placement.homogeneous)
    set_robot_configuration(vis, robot, q, prefix, collision)


def set_robot_configuration(vis: meshcat.Visualizer, robot: Robot, q: np.ndarray, prefix: str = "robot",
                            collision: bool = False) -> None:
    """Move an already drawn robot to q (transforms only: cheap, for animation)."""
    gm = robot.collision_model if collision else robot.visual_model
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.pin_q(q))
    for g in gm.geometryObjects:
        vis[f"{prefix}/{g.name}"].set_transform(data.oMi[g.parentJoint].homogeneous)


# ----------------------------------------------------------------------------- scene
def colormap(values: np.ndarray, cmap: str = "viridis", vmin: float | None = None,
             vmax: float | None = None) -> np.ndarray:
    """(N, 3) RGB in [0, 1] for scalar values through a matplotlib colormap."""
    import matplotlib
    v = np.asarray(values, float)
    lo = np.nanmin(v) if vmin is None else vmin
    hi = np.nanmax(v) if vmax is None else vmax
    t = np.zeros_like(v) if hi <= lo else np.clip((v - lo) / (hi - lo), 0, 1)
    return np.asarray(matplotlib.colormaps[cmap](t))[:, :3]


def show_scene(vis: meshcat.Visualizer, scene: Scene,
               field: Callable[[np.ndarray], np.ndarray] | np.ndarray | None = None,
               cmap: str = "viridis", resolution: tuple[int, int] = (41, 43), prefix: str = "scene",
               show_body: bool = False) -> None:
    """Draw the organ surface (coloured by `field` over the chart) and the obstacles.

    field: a function uv (N, 2) m -> (N,) values (e.g. a stiffness map's
    `stiffness_at`), or an array of per-vertex values on `scene.surface.grid(*resolution)`,
    or None (plain tissue colour). show_body also draws the organ's collision body.
    """
    verts, faces, uv = scene.surface.mesh(*resolution)
    if field is None:
        colors = np.tile([0.85, 0.55, 0.55], (len(verts), 1))
    else:
        vals = field(uv) if callable(field) else np.asarray(field, float).ravel()
        if vals.shape != (len(verts),):
            raise RobotError(f"field has {vals.shape} values, expected {len(verts)} (one per chart vertex)")
        colors = colormap(vals, cmap)
    vis[f"{prefix}/organ"].set_object(mg.TriangularMeshGeometry(verts, faces, color=colors),
                                      mg.MeshLambertMaterial(vertexColors=True))
    if show_body:
        _set_coal(vis[f"{prefix}/organ_body/shape"], scene.organ.geometry, (0.85, 0.55, 0.55, 0.3))
        vis[f"{prefix}/organ_body"].set_transform(scene.organ.pose)
    for ob in scene.obstacles:
        node = vis[f"{prefix}/obstacles/{ob.name}"]
        _set_coal(node["shape"], ob.geometry, ob.color)
        node.set_transform(ob.pose)


def show_path(vis: meshcat.Visualizer, points: np.ndarray, name: str = "path",
              color: tuple[float, float, float] = (0.1, 0.3, 0.9)) -> None:
    """Draw a polyline through points (N, 3) in the base frame under "paths/<name>"."""
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.all(np.isfinite(p)):
        raise RobotError(f"path points must be a finite (N >= 2, 3) array, got shape {p.shape}")
    vis[f"paths/{name}"].set_object(mg.Line(mg.PointsGeometry(p.T.astype(np.float32)),
                                            mg.LineBasicMaterial(color=_rgb_int(color), linewidth=2.0)))


def show_points(vis: meshcat.Visualizer, points: np.ndarray, name: str = "points",
                color: tuple[float, float, float] = (1.0, 0.2, 0.1), size: float = 0.003) -> None:
    """Draw points (N, 3) (e.g. measurement locations) under "points/<name>"."""
    p = np.asarray(points, float).reshape(-1, 3)
    colors = np.tile(np.asarray(color, np.float32), (len(p), 1)).T
    vis[f"points/{name}"].set_object(mg.PointsGeometry(p.T.astype(np.float32), colors),
                                     mg.PointsMaterial(size=size))


def save_html(vis: meshcat.Visualizer, path: str | Path) -> Path:
    """Write the scene as a self-contained static HTML page (no network needed to view it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(vis.static_html())
    return path


def scene_html(robot: Robot, scene: Scene, q: np.ndarray | None = None, path_points: np.ndarray | None = None,
               field: Callable[[np.ndarray], np.ndarray] | np.ndarray | None = None,
               out: str | Path | None = None) -> str:
    """One call: robot at q (default q_home), the scene, an optional path; returns (and saves) the HTML."""
    vis = recorder()
    show_scene(vis, scene, field)
    show_robot(vis, robot, robot.q_home if q is None else q)
    if path_points is not None:
        show_path(vis, path_points)
    html = vis.static_html()
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(html)
    return html

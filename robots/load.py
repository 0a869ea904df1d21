"""Loading robots by name, and the small builders the model files share.

`load_robot("ur5" | "dvrk_psm" | "irep")` returns a `Robot` (robots/robot.py).
The builders below add capsule / sphere / cylinder collision geometry to a
Pinocchio `GeometryModel` and fixed frames to a `Model`; every model file uses
them so that all collision geometry is primitive (no raw meshes, for speed).
"""
from __future__ import annotations

from pathlib import Path
import coal
import numpy as np
import pinocchio as pin

from robots.errors import ModelError
from robots.robot import Robot

KNOWN_ROBOTS: tuple[str, ...] = ("ur5", "dvrk_psm", "irep")


def load_robot(name: str, **options) -> Robot:
    """The robot model called `name` ("ur5", "dvrk_psm" or "irep").

    `options` go to the model's loader (load_ur5(tool=, mesh_visuals=),
    load_dvrk_psm(tip_radius=), load_irep(params=)); none gives the defaults.
    Raises ModelError for an unknown name (the message lists the known names).
    """
    key = str(name).strip().lower()
    if key == "ur5":
        from robots.ur5 import load_ur5
        return load_ur5(**options)
    if key == "dvrk_psm":
        from robots.dvrk_psm import load_dvrk_psm
        return load_dvrk_psm(**options)
    if key == "irep":
        try:
            from robots.irep import load_irep
        except ImportError as exc:  # pragma: no cover - depends on robots/irep.py being present
            raise ModelError(f"robot 'irep' is not available: robots/irep.py could not be imported ({exc})") from exc
        return load_irep(**options)
    raise ModelError(f"unknown robot {name!r}: known robots are {', '.join(KNOWN_ROBOTS)}")


# ----------------------------------------------------------------------------- URDF
def build_model_from_urdf(path: str | Path) -> pin.Model:
    """Pinocchio kinematic model of the URDF at `path`; ModelError naming the file and cause."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"URDF file {path} does not exist: check the path or reinstall the package")
    text = path.read_text(errors="replace")
    _check_urdf_text(path, text)
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"URDF file {path} could not be parsed by Pinocchio: {exc}") from exc
    if model.nq == 0:
        raise ModelError(f"URDF file {path} has no movable joints: expected a serial arm")
    return model


def _check_urdf_text(path: Path, text: str) -> None:
    """Parse `text` as XML and check the elements Pinocchio needs (clear messages instead of a C++ abort)."""
    import xml.etree.ElementTree as ET
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"URDF file {path} is not well-formed XML: {exc}; fix the file") from exc
    if root.tag != "robot":
        raise ModelError(f"URDF file {path}: root element is <{root.tag}>, expected <robot>")
    links = {ln.get("name") for ln in root.findall("link")}
    for j in root.findall("joint"):
        jname = j.get("name")
        for tag in ("parent", "child"):
            el = j.find(tag)
            if el is None or el.get("link") not in links:
                raise ModelError(f"URDF file {path}: joint {jname!r} has a missing or unknown <{tag}> link")
        if j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise ModelError(f"URDF file {path}: joint {jname!r} has no <limit lower= upper=>")
            try:
                lo, hi = float(lim.get("lower")), float(lim.get("upper"))
            except ValueError as exc:
                raise ModelError(f"URDF file {path}: joint {jname!r} has a non-numeric limit ({exc})") from exc
            if not lo < hi:
                raise ModelError(f"URDF file {path}: joint {jname!r} has lower limit {lo} >= upper {hi}")
        for org in j.findall("origin"):
            for attr in ("xyz", "rpy"):
                val = org.get(attr)
                if val is None:
                    continue
                try:
                    nums = [float(s) for s in val.split()]
                except ValueError as exc:
                    raise ModelError(f"URDF file {path}: joint {jname!r} origin {attr}={val!r} is not numeric") from exc
                if len(nums) != 3 or not np.all(np.isfinite(nums)):
                    raise ModelError(f"URDF file {path}: joint {jname!r} origin {attr}={val!r} needs 3 finite numbers")


# ----------------------------------------------------------------------------- geometry builders
def segment_placement(a: np.ndarray, b: np.ndarray) -> pin.SE3:
    """Placement whose z axis runs from point `a` to point `b` (both in the parent frame), origin at the midpoint."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    axis = b - a
    n = np.linalg.norm(axis)
    z = axis / n if n > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), 0.5 * (a + b))


def add_capsule(geom: pin.GeometryModel, name: str, joint: int, frame: int,
                a: np.ndarray, b: np.ndarray, radius: float,
                color: tuple[float, float, float, float] = (0.7, 0.7, 0.75, 1.0)) -> int:
    """Add a capsule of `radius` (m) whose segment runs a -> b in joint frame `joint`; returns its index."""
    length = float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))
    obj = pin.GeometryObject(name, joint, frame, segment_placement(a, b), coal.Capsule(radius, length))
    obj.meshColor = np.array(color, float)
    return geom.addGeometryObject(obj)


def add_cylinder(geom: pin.GeometryModel, name: str, joint: int, frame: int,
                 a: np.ndarray, b: np.ndarray, radius: float,
                 color: tuple[float, float, float, float] = (0.3, 0.3, 0.35, 1.0)) -> int:
    """Add a cylinder of `radius` (m) from point a to point b (flat ends) in joint frame `joint`."""
    length = float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))
    obj = pin.GeometryObject(name, joint, frame, segment_placement(a, b), coal.Cylinder(radius, length))
    obj.meshColor = np.array(color, float)
    return geom.addGeometryObject(obj)


def add_prism(geom: pin.GeometryModel, name: str, joint: int, frame: int,
              a: np.ndarray, b: np.ndarray, radius: float, sides: int = 24,
              color: tuple[float, float, float, float] = (0.3, 0.3, 0.35, 1.0)) -> int:
    """Add a regular `sides`-gon prism circumscribing the cylinder of `radius` from a to b (a coal.Convex).

    Used instead of coal.Cylinder for collision: GJK on polytopes converges
    exactly, so distances and witness points (hence distance gradients) are
    accurate to ~1e-12 m, where a curved cylinder leaves ~1e-6 m witness errors.
    """
    length = float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))
    ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    rc = radius / np.cos(np.pi / sides)
    pts = coal.StdVec_Vec3s()
    pts.extend([np.array([rc * np.cos(t), rc * np.sin(t), z]) for z in (-length / 2, length / 2) for t in ang])
    obj = pin.GeometryObject(name, joint, frame, segment_placement(a, b), coal.Convex.convexHull(pts, False, ""))
    obj.meshColor = np.array(color, float)
    return geom.addGeometryObject(obj)


def add_sphere(geom: pin.GeometryModel, name: str, joint: int, frame: int,
               centre: np.ndarray, radius: float,
               color: tuple[float, float, float, float] = (0.9, 0.2, 0.2, 1.0)) -> int:
    """Add a sphere of `radius` (m) centred at `centre` in joint frame `joint`."""
    obj = pin.GeometryObject(name, joint, frame, pin.SE3(np.eye(3), np.asarray(centre, float)),
                             coal.Sphere(radius))
    obj.meshColor = np.array(color, float)
    return geom.addGeometryObject(obj)


def add_fixed_frame(model: pin.Model, name: str, parent_frame: str, placement: pin.SE3) -> int:
    """Add an OP frame `name` rigidly attached at `placement` relative to frame `parent_frame`."""
    pid = model.getFrameId(parent_frame)
    if pid >= model.nframes:
        raise ModelError(f"frame {parent_frame!r} not in model {model.name!r}")
    parent = model.frames[pid]
    frame = pin.Frame(name, parent.parentJoint, pid, parent.placement * placement, pin.FrameType.OP_FRAME)
    return model.addFrame(frame)


def copy_geometry(geom: pin.GeometryModel) -> pin.GeometryModel:
    """An independent copy of `geom` (used as the visual model of the capsule models)."""
    out = pin.GeometryModel()
    for obj in geom.geometryObjects:
        out.addGeometryObject(pin.GeometryObject(obj))
    return out


def check_robot(robot: Robot) -> Robot:
    """Return `robot` after checking its limits are consistent (ModelError naming the field if not)."""
    n = robot.nq
    for fld in ("q_min", "q_max", "v_max", "a_max", "j_max", "q_home"):
        arr = getattr(robot, fld)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ModelError(f"robot {robot.name}: {fld} must be {n} finite numbers, got {arr}")
    if np.any(robot.q_min >= robot.q_max):
        raise ModelError(f"robot {robot.name}: q_min must be < q_max")
    if np.any(robot.v_max <= 0) or np.any(robot.a_max <= 0) or np.any(robot.j_max <= 0):
        raise ModelError(f"robot {robot.name}: v_max, a_max, j_max must be positive")
    for fld, unit in (("servo_rate", "Hz"), ("tip_radius", "m"), ("force_cap", "N"),
                      ("palpation_speed", "m/s"), ("probe_speed", "m/s"), ("max_depth", "m")):
        val = getattr(robot, fld)
        if not (np.isfinite(val) and val > 0):
            raise ModelError(f"robot {robot.name}: {fld} must be a positive number of {unit}, got {val}")
    if not robot.within_limits(robot.q_home):
        raise ModelError(f"robot {robot.name}: q_home {robot.q_home} is outside the joint limits")
    if robot.tip_id >= robot.model.nframes:
        raise ModelError(f"robot {robot.name}: tip frame {robot.tip_frame!r} is not in the model")
    return robot

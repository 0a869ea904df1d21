"""UR5 with our palpation tool, from the example-robot-data URDF.

Frames
------
- `base` (the model's world): the UR controller's base frame, i.e. the standard-DH
  frame 0 (z up along the shoulder-pan axis). The URDF's root link `base_link` is
  rotated by Rz(pi) from it (URDF joint `base_link-base_fixed_joint`); we re-root
  the model so that `fk` reports poses in `base`, the frame ur_rtde's
  getActualTCPPose uses.
- `tool0`: the flange, identical to the standard-DH frame 6 (checked in
  tests/robots/test_ur5.py, no fixed rotation needed with this re-rooting).
- palpation tool on `tool0` (built in code, see `PalpationTool`): an F/T sensor
  (collision: a 24-gon prism circumscribing the cylinder, exact GJK), a rod, a thin
  stylus and the sphere; frame `tip` at the sphere centre,
  axes parallel to tool0 (z along the rod, out of the tool).

Collision geometry: one capsule per link sized from the UR5 DH numbers
(d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823) and
the tool primitives. Tool geometries named `tip_*` are the contact part (the
sphere and the stylus holding it): the scene does not check them against the
organ, which palpation touches on purpose.

Limits (documented choices)
---------------------------
- position: shoulder pan [-pi, pi], shoulder lift [-pi, 0] (upper arm above the
  shoulder's horizontal), elbow [-pi, pi], wrists [-2pi, 2pi]; tighter than the
  hardware's +-2pi so the IK cannot wander into wrapped solutions.
- velocity: 1.0 rad/s for every joint (a conservative palpation cap; the hardware
  allows 3.15 rad/s).
- acceleration 3.0 rad/s^2, jerk 30 rad/s^3 (full acceleration in 0.1 s).
- servo rate 500 Hz (ur_rtde servoJ), force cap 10 N.
- palpation: tip 15 mm/s along the organ, probes approached and retracted at
  10 mm/s, indentation at most 3 mm.
"""
from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from robots.errors import ModelError
from robots.load import (add_capsule, add_fixed_frame, add_prism, add_sphere, build_model_from_urdf,
                         check_robot, copy_geometry)
from robots.robot import Robot
from robots.ur_ik import URClosedFormIK

UR5_URDF_TAIL = "share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
# UR5 standard DH (REFERENCE section 6), metres / radians.
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
#: Fixed transform from the DH base (`base`) to the URDF root `base_link`: Rz(pi).
T_BASE_BASELINK = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])

Q_MIN = np.array([-np.pi, -np.pi, -np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi])
Q_MAX = np.array([np.pi, 0.0, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
V_MAX = np.full(6, 1.0)     # rad/s (hardware 3.15)
A_MAX = np.full(6, 3.0)     # rad/s^2
J_MAX = np.full(6, 30.0)    # rad/s^3
#: Home: elbow up, tool pointing straight down, tip 0.10 m above the default
#: organ's centre (0.45 m in front of the base along -x, see Scene.default).
Q_HOME = np.array([-0.24499921, -1.18939268, 1.50384118, 1.25634783, 1.57079633, -1.81579553])


@dataclass(frozen=True)
class PalpationTool:
    """Our palpation tool on tool0 (metres), stacked along tool0's z axis.

    F/T sensor cylinder [0, sensor_length]; rod capsule from the sensor face over
    rod_length - stylus_length; a thin stylus over the last stylus_length; the
    sphere (tip_radius) centred at the rod's end, sensor_length + rod_length from tool0.
    """

    sensor_length: float = 0.04
    sensor_radius: float = 0.04
    rod_length: float = 0.12
    rod_radius: float = 0.006
    stylus_length: float = 0.025
    stylus_radius: float = 0.002
    tip_radius: float = 0.003

    def __post_init__(self) -> None:
        vals = {k: getattr(self, k) for k in self.__dataclass_fields__}
        bad = [k for k, v in vals.items() if not (np.isfinite(v) and v > 0)]
        if bad:
            raise ModelError(f"PalpationTool: {', '.join(bad)} must be positive finite lengths (m)")
        if self.stylus_length >= self.rod_length:
            raise ModelError("PalpationTool: stylus_length must be shorter than rod_length")
        if self.stylus_radius > self.tip_radius + self.rod_radius:
            raise ModelError("PalpationTool: stylus_radius is implausibly large")

    @property
    def tip_offset(self) -> float:
        """Distance (m) from tool0 to the sphere centre along tool0's z."""
        return self.sensor_length + self.rod_length


def ur5_urdf_path() -> Path:
    """Path of ur5_robot.urdf inside the installed example-robot-data (found via package metadata)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ModelError("example-robot-data is not installed: pip install example-robot-data") from exc
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(UR5_URDF_TAIL):
            return Path(dist.locate_file(f))
    raise ModelError(f"example-robot-data {dist.version} ships no {UR5_URDF_TAIL}: reinstall it (6.x expected)")


def _reroot(model: pin.Model, T_new_old: np.ndarray) -> None:
    """Express the model in a new world frame: world_new <- world_old is `T_new_old`."""
    M = pin.SE3(T_new_old)
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = M * model.jointPlacements[j]
    for i, fr in enumerate(model.frames):
        if fr.parentJoint == 0:
            fr.placement = M * fr.placement
            model.frames[i] = fr


def _mesh_visuals(model: pin.Model, urdf: Path, primitives: pin.GeometryModel) -> pin.GeometryModel:
    """Visual model: the URDF's STL link meshes (the <collision> meshes, 280 kB) plus our tool primitives."""
    share = next(p for p in urdf.parents if p.name == "share")
    try:
        meshes = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(share)])
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"URDF file {urdf}: link meshes could not be loaded ({exc})") from exc
    out = pin.GeometryModel()
    for g in meshes.geometryObjects:
        g = pin.GeometryObject(g)
        g.meshColor = np.array([0.75, 0.75, 0.78, 1.0])
        out.addGeometryObject(g)
    for g in primitives.geometryObjects:
        if not g.name.endswith("_link"):
            out.addGeometryObject(pin.GeometryObject(g))
    return out


def load_ur5(tool: PalpationTool | None = None, urdf_path: str | Path | None = None,
             mesh_visuals: bool = False) -> Robot:
    """The UR5 with our palpation tool; `tool` sets the tool dimensions (default PalpationTool()).

    mesh_visuals: draw the arm with example-robot-data's (light, STL) link meshes
    instead of the collision capsules (visual model only; collision stays primitive).
    """
    tool = PalpationTool() if tool is None else tool
    path = ur5_urdf_path() if urdf_path is None else Path(urdf_path)
    model = build_model_from_urdf(path)
    names = tuple(model.names[1:])
    if names != JOINT_NAMES:
        raise ModelError(f"URDF file {path}: joints {names}, expected the UR5 chain {JOINT_NAMES}")
    _reroot(model, T_BASE_BASELINK)
    model.name = "ur5"

    # Tool frames on tool0 (z out of the flange).
    t = tool
    add_fixed_frame(model, "ft_sensor", "tool0", pin.SE3(np.eye(3), np.array([0, 0, t.sensor_length / 2])))
    add_fixed_frame(model, "tip", "tool0", pin.SE3(np.eye(3), np.array([0.0, 0.0, t.tip_offset])))

    geom = pin.GeometryModel()
    fid = model.getFrameId

    def jf(link: str) -> tuple[int, int]:
        f = fid(link)
        return model.frames[f].parentJoint, f

    # Link capsules in the URDF link (= Pinocchio joint) frames.
    grey, blue = (0.75, 0.75, 0.78, 1.0), (0.35, 0.5, 0.8, 1.0)
    z = np.array([0.0, 0.0, 1.0])
    y = np.array([0.0, 1.0, 0.0])
    j, f = jf("base_link")
    add_capsule(geom, "base_link", j, f, model.frames[f].placement.act(0.03 * z),
                model.frames[f].placement.act(0.06 * z), 0.06, grey)
    j, f = jf("shoulder_link")
    add_capsule(geom, "shoulder_link", j, f, -0.01 * y, 0.145 * y, 0.06, blue)
    j, f = jf("upper_arm_link")
    add_capsule(geom, "upper_arm_link", j, f, 0.0 * z, 0.425 * z, 0.055, grey)
    j, f = jf("forearm_link")
    add_capsule(geom, "forearm_link", j, f, 0.0 * z, 0.39225 * z, 0.045, grey)
    j, f = jf("wrist_1_link")
    add_capsule(geom, "wrist_1_link", j, f, -0.01 * y, 0.093 * y, 0.045, blue)
    j, f = jf("wrist_2_link")
    add_capsule(geom, "wrist_2_link", j, f, 0.0 * z, 0.09465 * z, 0.045, blue)
    j, f = jf("wrist_3_link")
    add_capsule(geom, "wrist_3_link", j, f, 0.02 * y, 0.07 * y, 0.04, grey)

    # Tool primitives along tool0 z (placements composed with tool0's placement on wrist_3).
    f0 = fid("tool0")
    j0, P = model.frames[f0].parentJoint, model.frames[f0].placement
    s, r_end = t.sensor_length, t.tip_offset - t.stylus_length
    add_prism(geom, "ft_sensor", j0, f0, P.act(0.0 * z), P.act(s * z), t.sensor_radius, color=(0.2, 0.2, 0.2, 1.0))
    add_capsule(geom, "tool_rod", j0, f0, P.act(s * z), P.act(r_end * z), t.rod_radius, (0.8, 0.8, 0.8, 1.0))
    add_capsule(geom, "tip_stylus", j0, f0, P.act(r_end * z), P.act(t.tip_offset * z), t.stylus_radius,
                (0.8, 0.8, 0.8, 1.0))
    add_sphere(geom, "tip_sphere", j0, fid("tip"), P.act(t.tip_offset * z), t.tip_radius, (0.9, 0.2, 0.2, 1.0))

    model.lowerPositionLimit = Q_MIN.copy()
    model.upperPositionLimit = Q_MAX.copy()
    model.velocityLimit = V_MAX.copy()
    visual = copy_geometry(geom)
    k = visual.getGeometryId("ft_sensor")
    visual.geometryObjects[k].geometry = coal.Cylinder(t.sensor_radius, s)   # draw the round sensor
    if mesh_visuals:
        visual = _mesh_visuals(model, path, visual)
    robot = Robot(name="ur5", model=model, collision_model=geom, visual_model=visual,
                  tip_frame="tip", joint_names=JOINT_NAMES, q_min=Q_MIN.copy(), q_max=Q_MAX.copy(),
                  v_max=V_MAX.copy(), a_max=A_MAX.copy(), j_max=J_MAX.copy(), q_home=Q_HOME.copy(),
                  servo_rate=500.0, tip_radius=t.tip_radius, force_cap=10.0,
                  palpation_speed=0.015, probe_speed=0.01, max_depth=0.003)
    robot.ik_seeder = URClosedFormIK.from_robot(robot)     # Hawkins' closed form: solve_ik's seeds
    return check_robot(robot)


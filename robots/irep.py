"""One IREP arm: insertion, base roll and two multi-backbone continuum segments.

Joint vector (the order every function here uses)::

    q = (insertion [m], roll [rad], a1, b1, a2, b2 [rad])

(a_j, b_j) = (phi_j cos delta_j, phi_j sin delta_j) is segment j's bending in the
singularity-free coordinates of `robots.continuum` (phi = bending angle, delta =
bending-plane angle in Simaan's convention).

Frames:
- `base` (the port frame): origin on the arm's axis in the plane of the 15 mm
  port's distal opening, z along insertion (into the body).
- segment 1's base disk is at z = insertion, rolled by `roll` about z; segment 2's
  base disk is segment 1's end disk.
- `tip`: centre of the palpation sphere, `stub_length` beyond segment 2's end
  disk along its z axis (a short rigid gripper / tip stub); z points out of the tool.

Exact model: `fk` and `jacobian` use the closed-form constant-curvature kinematics,
    T = Tz(insertion) Rz(roll) T1(a1, b1) T2(a2, b2) Tz(stub_length).

Rigid surrogate (Pinocchio model, for collision geometry and visualisation):
each segment is cut into N equal arcs and replaced by the chain
    S(w/2N) P(c) S(w/N) P(c) ... S(w/N) P(c) S(w/2N),
where S(x) is a torsion-free two-axis rotation exp(hat(x)) about the in-plane axis
of w = (b, a, 0) (a Pinocchio spherical joint whose third, torsional, axis is never
used) and P(c) a prismatic chord of length c = 2 rho sin(phi / 2N) (rho = L / phi).
The joints sit on the arc, so the surrogate is exact for any N: its tip equals the
exact model's to rounding error. Why this option rather than the single
R-R-P-R-R chord Rz(-d) Ry(phi/2) Tz(2 rho sin(phi/2)) Ry(phi/2) Rz(d):
(1) it needs no bending-plane angle delta, so `pin_q` and `pin_q_jacobian` are
smooth through the straight pose (delta and d delta / d(a, b) are singular there);
(2) its N chord capsules follow the arc to within the sagitta L phi / (8 N^2)
(0.27 mm for L = 25 mm, phi = 1.4 rad, N = 4) where one chord misses it by 4.2 mm.
The capsules keep the nominal chord length L / N (the real chord is 0.5 % shorter
at phi = 1.4 rad, N = 4: 0.03 mm). URDF has no spherical joint, so the model is
built in code from the parameters (no URDF file).

Dimensions: the published IREP dimensions were not at hand. `IrepParams` holds a
documented, configurable set of assumptions (defaults: segment lengths 25 and 20 mm,
4 backbones per segment on a 1.8 mm pitch radius, 6 mm arm diameter, 0-60 mm
insertion, |phi| <= 1.4 rad per segment, 2 mm tip sphere 6 mm past segment 2).
Palpation: tip 5 mm/s along the organ, probes at 4 mm/s, indentation at most 3 mm
(slower than the rigid arms: the 2 N force cap and the segments' compliance).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from robots.continuum import ContinuumChain, ContinuumSegment, _c0_c1, _coeffs
from robots.errors import JointLimitError, ModelError
from robots.load import add_capsule, add_sphere, check_robot, copy_geometry
from robots.robot import Robot

JOINT_NAMES: tuple[str, ...] = ("insertion", "roll", "a1", "b1", "a2", "b2")



@dataclass(frozen=True)
class IrepParams:
    """Assumed dimensions and limits of one IREP arm (SI units; published values not at hand).

    Geometry
      segment_lengths      (L1, L2) m, continuum segments 1 (proximal) and 2 (distal).
      pitch_radius         m, radius of the secondary backbones' circle (< arm radius).
      n_backbones          secondary backbones per segment, equally spaced (>= 3).
      backbone_offsets     rad, angle of backbone 1 of each segment (segment 2's are
                           interleaved between segment 1's: pi/4 for 4 + 4 holes).
      arm_diameter         m, outer diameter of the arm (collision capsule radius = half).
      stub_length          m, rigid gripper / tip stub from segment 2's end disk to the
                           tip sphere centre.
      tip_radius           m, palpation sphere radius.
      units_per_segment    N, rigid surrogate arcs per segment (exact for any N >= 1;
                           more = capsules hug the arc closer).
    Limits
      insertion_range      (min, max) m of insertion from the port plane.
      roll_range           (min, max) rad of base roll.
      phi_max              rad, bending limit per segment: a^2 + b^2 <= phi_max^2.
      v_max, a_max, j_max  per joint of q (insertion m/s..., roll and bending rad/s...):
                           assumed push-pull actuation rates (1 rad/s bending = 1.8 mm/s
                           of backbone at r = 1.8 mm), gentle enough for palpation.
      servo_rate           Hz, the controller's loop rate.
      force_cap            N, contact force cap: small NiTi backbones buckle and the
                           segments deflect well before rigid arms would; 2 N keeps the
                           constant-curvature model within its useful range.
    q_home                 slightly S-bent (segment 2 undoes segment 1's bend), so the
                           tip points along the port axis away from the straight pose.
    """

    segment_lengths: tuple[float, float] = (0.025, 0.020)
    pitch_radius: float = 0.0018
    n_backbones: int = 4
    backbone_offsets: tuple[float, float] = (0.0, np.pi / 4)
    arm_diameter: float = 0.006
    stub_length: float = 0.006
    tip_radius: float = 0.002
    units_per_segment: int = 4
    insertion_range: tuple[float, float] = (0.0, 0.06)
    roll_range: tuple[float, float] = (-np.pi, np.pi)
    phi_max: float = 1.4
    v_max: tuple[float, ...] = (0.02, 1.5, 1.0, 1.0, 1.0, 1.0)
    a_max: tuple[float, ...] = (0.2, 10.0, 8.0, 8.0, 8.0, 8.0)
    j_max: tuple[float, ...] = (2.0, 100.0, 80.0, 80.0, 80.0, 80.0)
    servo_rate: float = 1000.0
    force_cap: float = 2.0
    q_home: tuple[float, ...] = (0.03, 0.0, 0.3, 0.0, -0.3, 0.0)

    def __post_init__(self) -> None:
        def positive(name: str, value: float) -> None:
            if not (np.isfinite(value) and value > 0.0):
                raise ModelError(f"IrepParams.{name} must be a positive finite number; got {value!r}")

        def pair(name: str, value) -> tuple[float, float]:
            arr = np.asarray(value, dtype=float)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ModelError(f"IrepParams.{name} must be 2 finite numbers; got {value!r}")
            return float(arr[0]), float(arr[1])

        for i, L in enumerate(pair("segment_lengths", self.segment_lengths)):
            positive(f"segment_lengths[{i}]", L)
        pair("backbone_offsets", self.backbone_offsets)
        for name in ("pitch_radius", "arm_diameter", "tip_radius", "phi_max",
                     "servo_rate", "force_cap"):
            positive(name, getattr(self, name))
        if not (np.isfinite(self.stub_length) and self.stub_length >= 0.0):
            raise ModelError(f"IrepParams.stub_length must be >= 0 m; got {self.stub_length!r}")
        if self.pitch_radius >= self.arm_diameter / 2:
            raise ModelError(f"IrepParams.pitch_radius {self.pitch_radius} m must be smaller than "
                             f"the arm radius {self.arm_diameter / 2} m (backbones run inside the arm)")
        if self.phi_max > np.pi:
            raise ModelError(f"IrepParams.phi_max {self.phi_max} rad exceeds pi: a constant-"
                             f"curvature segment cannot bend beyond a half turn here")
        if int(self.n_backbones) != self.n_backbones or self.n_backbones < 3:
            raise ModelError(f"IrepParams.n_backbones must be an integer >= 3 (to bend in every "
                             f"direction); got {self.n_backbones!r}")
        if int(self.units_per_segment) != self.units_per_segment or self.units_per_segment < 1:
            raise ModelError(f"IrepParams.units_per_segment must be an integer >= 1; "
                             f"got {self.units_per_segment!r}")
        for name in ("insertion_range", "roll_range"):
            lo, hi = pair(name, getattr(self, name))
            if not lo < hi:
                raise ModelError(f"IrepParams.{name} must be (min, max) with min < max; "
                                 f"got {getattr(self, name)!r}")
        for name in ("v_max", "a_max", "j_max", "q_home"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (6,) or not np.all(np.isfinite(arr)):
                raise ModelError(f"IrepParams.{name} must be 6 finite numbers in the order "
                                 f"{JOINT_NAMES}; got {getattr(self, name)!r}")
            if name != "q_home" and np.any(arr <= 0.0):
                raise ModelError(f"IrepParams.{name} must be positive; got {getattr(self, name)!r}")
        h = np.asarray(self.q_home, dtype=float)
        lo, hi = self.insertion_range
        if not (lo <= h[0] <= hi and self.roll_range[0] <= h[1] <= self.roll_range[1]
                and np.hypot(h[2], h[3]) <= self.phi_max and np.hypot(h[4], h[5]) <= self.phi_max):
            raise ModelError(f"IrepParams.q_home {tuple(h)} is outside the insertion/roll ranges "
                             f"or a bending disc of radius phi_max = {self.phi_max} rad")

    @property
    def arm_radius(self) -> float:
        """m, collision radius of the arm."""
        return self.arm_diameter / 2


def _tz(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T


def _right_jacobian_dab(a: float, b: float, scale: float) -> np.ndarray:
    """(3, 2) local angular velocity of exp(hat(scale (b, a, 0))) per unit (a, b) rate.

    Jr(w) dw / d(a, b) with Jr Pinocchio's right Jacobian of exp on SO(3) (``pin.Jexp3``)
    and dw / d(a, b) = scale [[0, 1], [1, 0], [0, 0]].
    """
    return scale * pin.Jexp3(np.array([scale * b, scale * a, 0.0]))[:, 1::-1]


@dataclass
class IrepRobot(Robot):
    """An IREP arm: exact continuum kinematics plus a rigid Pinocchio surrogate.

    `fk` / `jacobian` are exact; `model`, `collision_model`, `visual_model` are the
    surrogate, driven by `pin_q(q)` (tangent map `pin_q_jacobian(q)`).
    """

    params: IrepParams = field(default_factory=IrepParams)
    chain: ContinuumChain = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        p = self.params
        self.chain = ContinuumChain([
            ContinuumSegment(L, p.pitch_radius, p.n_backbones, off)
            for L, off in zip(p.segment_lengths, p.backbone_offsets)])
        self._T_tip = _tz(p.stub_length)
        self._layout = _surrogate_layout(self.model, p)

    # ------------------------------------------------------------------ input
    def _q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        self._values(q)
        return q

    @staticmethod
    def _values(q: np.ndarray) -> list[float]:
        """The joint vector as 6 Python floats; JointLimitError unless 6 finite numbers."""
        arr = np.asarray(q, dtype=float)
        values = arr.tolist() if arr.shape == (6,) else None
        if values is None or not all(map(math.isfinite, values)):
            raise JointLimitError(f"IREP joint vector must be 6 finite numbers {JOINT_NAMES} "
                                  f"(m, rad, rad...); got {q!r}")
        return values

    # ------------------------------------------------------------------ exact model
    def fk(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the tip (sphere centre) in the port frame, exact model.

        The closed form Tz(insertion) Rz(roll) T1 T2 Tz(stub) evaluated on Python floats
        (each segment: R = I + c0 K + c1 K^2, p = L (c1 a, -c1 b, c0), see
        `robots.continuum`), one array built at the end: about 5 us, where chaining 4x4
        numpy products costs several times more and pin.exp3 with SE3 products 17 us (the
        servo loop calls this about three times per control tick). Tested against the
        Pinocchio composition at 0, small angles and pi.
        """
        ins, roll, a1, b1, a2, b2 = self._values(q)
        (L1, L2), stub = self.params.segment_lengths, self.params.stub_length
        # segment 1: rotation rows (x.., y.., z..) and end-disk position
        s = a1 * a1 + b1 * b1
        c0, c1 = _c0_c1(s)
        xx, xy, xz = 1.0 - c1 * a1 * a1, c1 * a1 * b1, c0 * a1
        yx, yy, yz = xy, 1.0 - c1 * b1 * b1, -c0 * b1
        zx, zy, zz = -xz, -yz, 1.0 - c1 * s
        px, py, pz = L1 * c1 * a1, -L1 * c1 * b1, L1 * c0
        # segment 2 in segment 1's end-disk frame
        s = a2 * a2 + b2 * b2
        c0, c1 = _c0_c1(s)
        uxx, uxy, uxz = 1.0 - c1 * a2 * a2, c1 * a2 * b2, c0 * a2
        uyy, uyz = 1.0 - c1 * b2 * b2, -c0 * b2
        uzx, uzy, uzz = -uxz, -uyz, 1.0 - c1 * s
        ux, uy, uz = L2 * c1 * a2, -L2 * c1 * b2, L2 * c0
        # R = R1 R2 (R2 is symmetric off the z row/column: R2[1,0] = R2[0,1])
        rxx = xx * uxx + xy * uxy + xz * uzx
        rxy = xx * uxy + xy * uyy + xz * uzy
        rxz = xx * uxz + xy * uyz + xz * uzz
        ryx = yx * uxx + yy * uxy + yz * uzx
        ryy = yx * uxy + yy * uyy + yz * uzy
        ryz = yx * uxz + yy * uyz + yz * uzz
        rzx = zx * uxx + zy * uxy + zz * uzx
        rzy = zx * uxy + zy * uyy + zz * uzy
        rzz = zx * uxz + zy * uyz + zz * uzz
        # tip = p1 + R1 p2 + stub R[:, 2]
        tx = px + xx * ux + xy * uy + xz * uz + stub * rxz
        ty = py + yx * ux + yy * uy + yz * uz + stub * ryz
        tz = pz + zx * ux + zy * uy + zz * uz + stub * rzz
        # base: Tz(insertion) Rz(roll)
        c, sn = math.cos(roll), math.sin(roll)
        return np.array([
            [c * rxx - sn * ryx, c * rxy - sn * ryy, c * rxz - sn * ryz, c * tx - sn * ty],
            [sn * rxx + c * ryx, sn * rxy + c * ryy, sn * rxz + c * ryz, sn * tx + c * ty],
            [rzx, rzy, rzz, tz + ins],
            [0.0, 0.0, 0.0, 1.0]])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, 6) exact tip Jacobian [linear; angular] in port axes at the tip (LOCAL_WORLD_ALIGNED)."""
        q = self._q(q)
        T, Jc = self.chain._jacobian(q[2:].tolist(), self._T_tip)
        c, s = math.cos(q[1]), math.sin(q[1])
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        px, py = c * T[0, 3] - s * T[1, 3], s * T[0, 3] + c * T[1, 3]  # tip off the roll axis
        J = np.zeros((6, 6))
        J[2, 0] = 1.0                          # insertion: translation along z
        J[0, 1], J[1, 1], J[5, 1] = -py, px, 1.0   # roll about z: e_z x p
        J[:3, 2:] = R @ Jc[:3]
        J[3:, 2:] = R @ Jc[3:]
        return J

    # ------------------------------------------------------------------ surrogate map
    def pin_q(self, q: np.ndarray) -> np.ndarray:
        """Surrogate Pinocchio configuration (model.nq) for joint vector q."""
        q = self._q(q)
        L = self._layout
        out = np.empty(self.model.nq)
        out[L["ins_q"]] = q[0]
        out[L["roll_q"]] = q[1]
        N = self.params.units_per_segment
        for j, seg in enumerate(self.chain.segments):
            a, b = float(q[2 + 2 * j]), float(q[3 + 2 * j])
            # spherical joints: unit quaternions (x, y, z, w) of the rotation vectors (b, a, 0) / 2N, / N
            out[L["half_q"][j]] = pin.exp3_quat(np.array([b / (2 * N), a / (2 * N), 0.0]))
            out[L["full_q"][j]] = pin.exp3_quat(np.array([b / N, a / N, 0.0]))
            out[L["chord_q"][j]] = seg.length / N * _coeffs((a * a + b * b) / (4 * N * N))[0]
        return out

    def pin_q_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(model.nv, 6) d pin_q / d q in Pinocchio's tangent space (spherical joints: local angular velocity)."""
        q = self._q(q)
        L = self._layout
        J = np.zeros((self.model.nv, 6))
        J[L["ins_v"], 0] = 1.0
        J[L["roll_v"], 1] = 1.0
        N = self.params.units_per_segment
        k = 1.0 / (4 * N * N)
        for j, seg in enumerate(self.chain.segments):
            a, b = float(q[2 + 2 * j]), float(q[3 + 2 * j])
            cols = slice(2 + 2 * j, 4 + 2 * j)
            J[L["half_v"][j], cols] = _right_jacobian_dab(a, b, 1.0 / (2 * N))
            if len(L["full_v"][j]):
                J[L["full_v"][j], cols] = _right_jacobian_dab(a, b, 1.0 / N)
            dc = seg.length / N * _coeffs((a * a + b * b) * k)[3] * 2.0 * k
            J[L["chord_v"][j], cols] = [dc * a, dc * b]
        return J

    # ------------------------------------------------------------------ limits & actuation
    def config_constraints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearised bending discs a_j^2 + b_j^2 <= phi_max^2 as G @ dq <= h, shapes (2, 6), (2,).

        Row j is the linearisation scaled by 1 / (2 phi_max): (a_j da_j + b_j db_j) / phi_max
        <= (phi_max^2 - a_j^2 - b_j^2) / (2 phi_max), a unit-norm row on the disc's rim.
        """
        a1, b1, a2, b2 = self._values(q)[2:]
        pm = self.params.phi_max
        G = np.zeros((2, 6))
        G[0, 2], G[0, 3], G[1, 4], G[1, 5] = a1 / pm, b1 / pm, a2 / pm, b2 / pm
        h = np.array([pm * pm - a1 * a1 - b1 * b1, pm * pm - a2 * a2 - b2 * b2]) / (2.0 * pm)
        return G, h

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when q is in the box limits and both bending angles are <= phi_max (+ tol)."""
        q = np.asarray(q, dtype=float)
        if not super().within_limits(q, tol):
            return False
        pm = self.params.phi_max
        return bool(np.hypot(q[2], q[3]) <= pm + tol and np.hypot(q[4], q[5]) <= pm + tol)

    def backbone_displacements(self, q: np.ndarray) -> np.ndarray:
        """(2 n_backbones,) backbone length changes [m], segment 1's backbones first.

        Segment 2's backbones run through segment 1, so theirs sum both bendings.
        """
        return self.chain.actuation(self._q(q)[2:])

    def backbone_jacobian(self) -> np.ndarray:
        """(2 n_backbones, 6) d backbone lengths / d q [m/rad]; zero for insertion and roll."""
        return np.hstack([np.zeros((self.chain.n_backbones, 2)), self.chain.actuation_jacobian()])


# ---------------------------------------------------------------------- surrogate builder
def _surrogate_layout(model: pin.Model, p: IrepParams) -> dict:
    """Index layout of the surrogate's q / v for `pin_q` and `pin_q_jacobian`."""
    def jq(name: str) -> int:
        return model.joints[model.getJointId(name)].idx_q

    def jv(name: str) -> int:
        return model.joints[model.getJointId(name)].idx_v

    N = p.units_per_segment
    lay = {"ins_q": jq("insertion"), "roll_q": jq("roll"),
           "ins_v": jv("insertion"), "roll_v": jv("roll"),
           "half_q": [], "full_q": [], "chord_q": [], "half_v": [], "full_v": [], "chord_v": []}
    for j in (1, 2):
        half = [f"seg{j}_bend0", f"seg{j}_bend{N}"]
        full = [f"seg{j}_bend{k}" for k in range(1, N)]
        lay["half_q"].append(np.concatenate([np.arange(jq(n), jq(n) + 4) for n in half]).reshape(2, 4))
        lay["full_q"].append(np.array([np.arange(jq(n), jq(n) + 4) for n in full], dtype=int).reshape(-1, 4))
        lay["chord_q"].append(np.array([jq(f"seg{j}_chord{k}") for k in range(N)]))
        lay["half_v"].append(np.array([np.arange(jv(n), jv(n) + 3) for n in half]).reshape(-1, 3))
        lay["full_v"].append(np.array([np.arange(jv(n), jv(n) + 3) for n in full], dtype=int).reshape(-1, 3))
        lay["chord_v"].append(np.array([jv(f"seg{j}_chord{k}") for k in range(N)]))
    return lay


def _build_surrogate(p: IrepParams) -> tuple[pin.Model, pin.GeometryModel]:
    """Rigid surrogate Pinocchio model and its capsule collision geometry."""
    model = pin.Model()
    model.name = "irep"
    geom = pin.GeometryModel()
    N = p.units_per_segment
    r = p.arm_radius
    I3 = pin.SE3.Identity()
    link_mass = 1e-3  # kg, nominal (the surrogate is used for kinematics only)

    def joint(parent: int, jm, name: str, length: float) -> tuple[int, int]:
        jid = model.addJoint(parent, jm, I3, name)
        model.appendBodyToJoint(jid, pin.Inertia.FromCylinder(link_mass, r, max(length, 1e-4)), I3)
        fid = model.addFrame(pin.Frame(name, jid, I3, pin.FrameType.BODY))
        return jid, fid

    ins_lo, ins_hi = p.insertion_range
    jid, _ = joint(0, pin.JointModelPZ(), "insertion", ins_hi)
    jid, fid = joint(jid, pin.JointModelRZ(), "roll", ins_hi)
    add_capsule(geom, "shaft", jid, fid, np.array([0.0, 0.0, -ins_hi]), np.zeros(3), r)
    for j, L in ((1, p.segment_lengths[0]), (2, p.segment_lengths[1])):
        c_nom = L / N
        for k in range(N + 1):
            jid, fid = joint(jid, pin.JointModelSpherical(), f"seg{j}_bend{k}", c_nom)
            if k < N:
                add_capsule(geom, f"seg{j}_link{k}", jid, fid, np.zeros(3),
                            np.array([0.0, 0.0, c_nom]), r,
                            (0.55, 0.6, 0.75, 1.0) if j == 1 else (0.45, 0.7, 0.6, 1.0))
                jid, _ = joint(jid, pin.JointModelPZ(), f"seg{j}_chord{k}", c_nom)
        model.addFrame(pin.Frame(f"seg{j}_end", jid, I3, pin.FrameType.OP_FRAME))
    tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, p.stub_length]))
    tip_fid = model.addFrame(pin.Frame("tip", jid, tip, pin.FrameType.OP_FRAME))
    if p.stub_length > 0.0:
        add_capsule(geom, "stub", jid, tip_fid, np.zeros(3), np.array([0.0, 0.0, p.stub_length]),
                    min(r, p.tip_radius), (0.3, 0.3, 0.35, 1.0))
    add_sphere(geom, "tip_sphere", jid, tip_fid, tip.translation, p.tip_radius)
    # Surrogate limits (informative: the IK works on q, through pin_q).
    lo = np.full(model.nq, -1.0)
    hi = np.full(model.nq, 1.0)
    lo[model.joints[1].idx_q], hi[model.joints[1].idx_q] = ins_lo, ins_hi
    lo[model.joints[2].idx_q], hi[model.joints[2].idx_q] = p.roll_range
    for j in range(3, model.njoints):
        if model.joints[j].shortname() == "JointModelPZ":
            lo[model.joints[j].idx_q] = 0.0
            hi[model.joints[j].idx_q] = max(p.segment_lengths)
    model.lowerPositionLimit = lo
    model.upperPositionLimit = hi
    return model, geom


def load_irep(params: IrepParams | None = None) -> IrepRobot:
    """One IREP arm (exact continuum kinematics + rigid surrogate), default `IrepParams()`.

    Joint vector q = (insertion m, roll rad, a1, b1, a2, b2 rad). Box limits: insertion
    and roll ranges, |a_j|, |b_j| <= phi_max; the bending discs are in `config_constraints`.
    """
    p = IrepParams() if params is None else params
    if not isinstance(p, IrepParams):
        raise ModelError(f"load_irep expects an IrepParams or None; got {type(p).__name__}")
    model, geom = _build_surrogate(p)
    pm = p.phi_max
    robot = IrepRobot(
        name="irep", model=model, collision_model=geom, visual_model=copy_geometry(geom),
        tip_frame="tip", joint_names=JOINT_NAMES,
        q_min=np.array([p.insertion_range[0], p.roll_range[0], -pm, -pm, -pm, -pm]),
        q_max=np.array([p.insertion_range[1], p.roll_range[1], pm, pm, pm, pm]),
        v_max=np.array(p.v_max, dtype=float), a_max=np.array(p.a_max, dtype=float),
        j_max=np.array(p.j_max, dtype=float), q_home=np.array(p.q_home, dtype=float),
        servo_rate=p.servo_rate, tip_radius=p.tip_radius, force_cap=p.force_cap,
        # max_depth 2 mm: pressed 3 mm the distal segment (it ends 6 mm behind the tip)
        # comes within the scene's 2 mm margin of the organ and the press is blocked
        palpation_speed=0.005, probe_speed=0.004, max_depth=0.002, params=p)
    return check_robot(robot)

"""Constant-curvature kinematics of multi-backbone continuum segments (Simaan's convention).

One segment of length L bends in a plane. Its configuration in Simaan's
convention is psi = (theta_L, delta): theta_0 = pi/2 is straight, the bending
angle is phi = theta_0 - theta_L and delta the angle of the bending plane. The
tip pose of the segment in its base disk frame is

    p = L / (theta_L - theta_0) [cos d (sin theta_L - 1), -sin d (sin theta_L - 1), -cos theta_L]
    R = Rz(-d) Ry(phi) Rz(d)

(REFERENCE section 7). delta is undefined when the segment is straight, so this
module parameterises a segment by

    (a, b) = (phi cos delta, phi sin delta)     [rad]

which is smooth through a = b = 0. In these coordinates the segment is the
exponential of a constant twist: the rotation is R = exp(hat(w)) with the
rotation vector w = (b, a, 0) (the axis Rz(-d) e_y times phi), and

    p = L (a c1, -b c1, c0),   c0 = sin(phi)/phi,   c1 = (1 - cos(phi))/phi^2,

where c0, c1 (and c2 = (phi - sin phi)/phi^3) are even in phi, hence smooth
functions of s = phi^2 = a^2 + b^2; below a small s they are evaluated by their
Taylor series, so nothing divides by zero. The rotation and its left Jacobian are this
closed form rather than pin.exp3 / pin.Jexp3 because the positions need c0, c1 anyway
and the IREP's fk runs in the servo tick (tests compare them with Pinocchio at 0, small
angles and pi).

Actuation: backbone i of a segment sits at angle sigma_i = offset + (i-1) 2 pi / n on
the pitch circle of radius r; its length change is

    q_i = r cos(delta + sigma_i) (theta_L - theta_0) = -r (a cos sigma_i - b sin sigma_i)   [m]

which is linear in (a, b): the actuation Jacobian is constant. In a chain the
backbones of segment j run through segments 1..j (at their own angle and pitch
radius, the disk frames carry no torsion), so their length changes add up the
bending of those segments: the chain's actuation Jacobian is block lower-triangular.

Jacobian frames follow Pinocchio's names: "local" (body twist, tip axes),
"world" (spatial twist, base axes at the base origin) and
"local_world_aligned" (tip-point velocity and angular velocity in base axes).
Rows are [linear; angular].
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
import pinocchio as pin

from robots.errors import JointLimitError, ModelError

THETA_0 = np.pi / 2  # rad, theta_L of a straight segment (Simaan's convention)

FRAMES = ("local", "world", "local_world_aligned")

_S_SERIES = 1e-3  # below this s = phi^2 the coefficient functions use their series



# --------------------------------------------------------------------------- helpers
def _coeffs(s: float) -> tuple[float, float, float, float, float]:
    """(c0, c1, c2, dc0/ds, dc1/ds) at s = phi^2 (phi in rad), smooth at s = 0.

    c0 = sin(phi)/phi, c1 = (1 - cos phi)/phi^2, c2 = (phi - sin phi)/phi^3.
    """
    if s < _S_SERIES:
        c0 = 1.0 - s / 6.0 + s * s / 120.0 - s ** 3 / 5040.0
        c1 = 0.5 - s / 24.0 + s * s / 720.0 - s ** 3 / 40320.0
        c2 = 1.0 / 6.0 - s / 120.0 + s * s / 5040.0 - s ** 3 / 362880.0
        d0 = -1.0 / 6.0 + s / 60.0 - s * s / 1680.0 + s ** 3 / 90720.0
        d1 = -1.0 / 24.0 + s / 360.0 - s * s / 13440.0 + s ** 3 / 907200.0
        return c0, c1, c2, d0, d1
    phi = math.sqrt(s)
    sn, cs = math.sin(phi), math.cos(phi)
    c0 = sn / phi
    c1 = (1.0 - cs) / s
    c2 = (phi - sn) / (s * phi)
    d0 = (cs - c0) / (2.0 * s)
    d1 = (c0 - 2.0 * c1) / (2.0 * s)
    return c0, c1, c2, d0, d1


def _c0_c1(s: float) -> tuple[float, float]:
    """(c0, c1) of `_coeffs` alone, the same floats: all a pose needs."""
    if s < _S_SERIES:
        return (1.0 - s / 6.0 + s * s / 120.0 - s ** 3 / 5040.0,
                0.5 - s / 24.0 + s * s / 720.0 - s ** 3 / 40320.0)
    phi = math.sqrt(s)
    return math.sin(phi) / phi, (1.0 - math.cos(phi)) / s


def _pose(a: float, b: float, length: float) -> np.ndarray:
    """Segment end-disk pose (4x4) from floats; R = I + c0 K + c1 K^2, K = hat(b, a, 0)."""
    s = a * a + b * b
    c0, c1 = _c0_c1(s)
    ab = c1 * a * b
    return np.array([[1.0 - c1 * a * a, ab, c0 * a, length * c1 * a],
                     [ab, 1.0 - c1 * b * b, -c0 * b, -length * c1 * b],
                     [-c0 * a, c0 * b, 1.0 - c1 * s, length * c0],
                     [0.0, 0.0, 0.0, 1.0]])


def _pose_derivatives(a: float, b: float, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T 4x4, dp/d(a, b) (3, 2), omega (3, 2)): angular velocity per unit (a, b) rate, base axes.

    omega = Jl(w) dw/d(a, b) with Jl = I + c1 K + c2 K^2 the left Jacobian of SO(3).
    """
    s = a * a + b * b
    c0, c1, c2, d0, d1 = _coeffs(s)
    ab = a * b
    T = np.array([[1.0 - c1 * a * a, c1 * ab, c0 * a, length * c1 * a],
                  [c1 * ab, 1.0 - c1 * b * b, -c0 * b, -length * c1 * b],
                  [-c0 * a, c0 * b, 1.0 - c1 * s, length * c0],
                  [0.0, 0.0, 0.0, 1.0]])
    dp = np.array([[length * (c1 + 2.0 * a * a * d1), length * 2.0 * ab * d1],
                   [-length * 2.0 * ab * d1, -length * (c1 + 2.0 * b * b * d1)],
                   [length * 2.0 * a * d0, length * 2.0 * b * d0]])
    om = np.array([[c2 * ab, 1.0 - c2 * a * a],
                   [1.0 - c2 * b * b, c2 * ab],
                   [c1 * b, -c1 * a]])
    return T, dp, om


def _as_ab(ab: np.ndarray) -> tuple[float, float]:
    arr = np.asarray(ab, dtype=float)
    if arr.shape != (2,) or not (math.isfinite(arr[0]) and math.isfinite(arr[1])):
        raise JointLimitError(f"segment configuration (a, b) must be 2 finite numbers in rad; "
                              f"got {ab!r}")
    return float(arr[0]), float(arr[1])


# --------------------------------------------------------------------------- conversions
def psi_to_ab(theta_L: float, delta: float) -> np.ndarray:
    """Simaan's (theta_L, delta) [rad] -> (a, b) = (phi cos delta, phi sin delta) [rad]."""
    phi = THETA_0 - theta_L
    return np.array([phi * np.cos(delta), phi * np.sin(delta)])


def ab_to_psi(ab: np.ndarray) -> tuple[float, float]:
    """(a, b) [rad] -> Simaan's (theta_L, delta) [rad]; delta = 0 when straight."""
    a, b = _as_ab(ab)
    phi = float(np.hypot(a, b))
    delta = float(np.arctan2(b, a)) if phi > 0.0 else 0.0
    return THETA_0 - phi, delta


def bending_angle(ab: np.ndarray) -> float:
    """phi = sqrt(a^2 + b^2) [rad], the segment's bending angle (>= 0)."""
    a, b = _as_ab(ab)
    return float(np.hypot(a, b))


# --------------------------------------------------------------------------- one segment
def segment_pose(ab: np.ndarray, length: float) -> np.ndarray:
    """4x4 pose of the segment's end disk in its base disk frame (metres)."""
    a, b = _as_ab(ab)
    return _pose(a, b, length)


def segment_jacobian(ab: np.ndarray, length: float,
                     frame: str = "local_world_aligned") -> np.ndarray:
    """(6, 2) Jacobian of the segment's end-disk pose w.r.t. (a, b), rows [linear; angular].

    frame: "local" (body twist in end-disk axes), "world" (spatial twist in base
    axes at the base origin) or "local_world_aligned" (end-disk origin velocity and
    angular velocity, both in base axes). Units: m/rad and rad/rad.
    """
    T, dp, om = _pose_derivatives(*_as_ab(ab), length)
    return _reframe(np.vstack([dp, om]), T, frame)


def backbone_angles(n: int, offset: float = 0.0) -> np.ndarray:
    """Angles sigma_i = offset + (i-1) 2 pi / n [rad] of n equally spaced backbones."""
    return offset + 2.0 * np.pi * np.arange(n) / n


def segment_actuation(ab: np.ndarray, pitch_radius: float, n_backbones: int = 4,
                      offset: float = 0.0) -> np.ndarray:
    """(n,) backbone length changes q_i = r cos(delta_i)(theta_L - theta_0) [m].

    Negative = the backbone is pulled (shortened); the inner side of the bend shortens.
    """
    a, b = _as_ab(ab)
    sig = backbone_angles(n_backbones, offset)
    return -pitch_radius * (a * np.cos(sig) - b * np.sin(sig))


def segment_actuation_jacobian(pitch_radius: float, n_backbones: int = 4,
                               offset: float = 0.0) -> np.ndarray:
    """(n, 2) d q_backbone / d(a, b) [m/rad]; constant in these coordinates."""
    sig = backbone_angles(n_backbones, offset)
    return -pitch_radius * np.column_stack([np.cos(sig), -np.sin(sig)])


def segment_actuation_jacobian_psi(theta_L: float, delta: float, pitch_radius: float,
                                   n_backbones: int = 4, offset: float = 0.0) -> np.ndarray:
    """(n, 2) d q_backbone / d(theta_L, delta) [m/rad] in Simaan's coordinates."""
    di = delta + backbone_angles(n_backbones, offset)
    return pitch_radius * np.column_stack([np.cos(di), -np.sin(di) * (theta_L - THETA_0)])


# --------------------------------------------------------------------------- segment & chain
@dataclass(frozen=True)
class ContinuumSegment:
    """One multi-backbone constant-curvature segment.

    length [m], pitch_radius r [m] of its secondary backbones, n_backbones of them
    equally spaced from backbone_offset [rad] (angle in the segment's base disk frame).
    """

    length: float
    pitch_radius: float
    n_backbones: int = 4
    backbone_offset: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length) and self.length > 0.0):
            raise ModelError(f"segment length must be a positive number of metres; "
                             f"got {self.length!r}")
        if not (np.isfinite(self.pitch_radius) and self.pitch_radius > 0.0):
            raise ModelError(f"backbone pitch radius must be a positive number of metres; "
                             f"got {self.pitch_radius!r}")
        if int(self.n_backbones) != self.n_backbones or self.n_backbones < 3:
            raise ModelError(f"a segment needs an integer n_backbones >= 3 to bend in every "
                             f"direction; got {self.n_backbones!r}")
        if not np.isfinite(self.backbone_offset):
            raise ModelError(f"backbone_offset must be finite (rad); got {self.backbone_offset!r}")

    def pose(self, ab: np.ndarray) -> np.ndarray:
        """4x4 end-disk pose in the base disk frame."""
        return segment_pose(ab, self.length)

    def jacobian(self, ab: np.ndarray, frame: str = "local_world_aligned") -> np.ndarray:
        """(6, 2) pose Jacobian w.r.t. (a, b); see `segment_jacobian`."""
        return segment_jacobian(ab, self.length, frame)

    def actuation(self, ab: np.ndarray) -> np.ndarray:
        """(n,) length changes [m] of this segment's backbones due to its own bending."""
        return segment_actuation(ab, self.pitch_radius, self.n_backbones, self.backbone_offset)

    def actuation_jacobian(self) -> np.ndarray:
        """(n, 2) d q_backbone / d(a, b) [m/rad]."""
        return segment_actuation_jacobian(self.pitch_radius, self.n_backbones,
                                          self.backbone_offset)


class ContinuumChain:
    """Serial segments T = T1(ab_1) T2(ab_2) ...; configuration x = (a1, b1, a2, b2, ...) [rad].

    Segment j's base disk is segment j-1's end disk. Backbones of segment j run
    through segments 1..j.
    """

    def __init__(self, segments: list[ContinuumSegment] | tuple[ContinuumSegment, ...]) -> None:
        if len(segments) == 0:
            raise ModelError("a continuum chain needs at least one segment")
        self.segments = tuple(segments)

    @property
    def n_config(self) -> int:
        """Length of the configuration vector x (2 per segment)."""
        return 2 * len(self.segments)

    @property
    def n_backbones(self) -> int:
        """Total number of secondary backbones (actuated lengths)."""
        return sum(s.n_backbones for s in self.segments)

    def _split(self, x: np.ndarray) -> list[float]:
        """Validated configuration as a flat list of floats."""
        arr = np.asarray(x, dtype=float)
        xs = arr.tolist() if arr.ndim == 1 else None
        if arr.shape != (self.n_config,) or not all(map(math.isfinite, xs)):
            raise JointLimitError(f"chain configuration must be {self.n_config} finite numbers "
                                  f"(a1, b1, a2, b2, ...) in rad; got {x!r}")
        return xs

    def pose(self, x: np.ndarray) -> np.ndarray:
        """4x4 pose of the last end disk in the first base disk frame."""
        return self.poses(x)[-1]

    def poses(self, x: np.ndarray) -> list[np.ndarray]:
        """Poses of every end disk in the chain's base frame (one per segment)."""
        return self._poses(self._split(x))

    def _poses(self, xs: list[float]) -> list[np.ndarray]:
        T, out = None, []
        for j, seg in enumerate(self.segments):
            Ts = _pose(xs[2 * j], xs[2 * j + 1], seg.length)
            T = Ts if T is None else T @ Ts
            out.append(T)
        return out

    def jacobian(self, x: np.ndarray, tip: np.ndarray | None = None,
                 frame: str = "local_world_aligned") -> tuple[np.ndarray, np.ndarray]:
        """(T_tip, J (6, n_config)) for a point frame `tip` (4x4, in the last end-disk frame).

        J is in `frame` (see `segment_jacobian`), rows [linear; angular].
        """
        T_tip, J = self._jacobian(self._split(x), tip)
        return T_tip, _reframe(J, T_tip, frame)

    def _jacobian(self, xs: list[float], tip: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """LOCAL_WORLD_ALIGNED Jacobian from a validated float list."""
        pre = None
        cols_p, cols_w, ends = [], [], []
        for j, seg in enumerate(self.segments):
            T, dp, om = _pose_derivatives(xs[2 * j], xs[2 * j + 1], seg.length)
            if pre is None:
                cols_p.append(dp)
                cols_w.append(om)
                pre = T
            else:
                R0 = pre[:3, :3]
                cols_p.append(R0 @ dp)
                cols_w.append(R0 @ om)
                pre = pre @ T
            ends.append(pre[:3, 3])
        T_tip = pre if tip is None else pre @ tip
        p_tip = T_tip[:3, 3]
        J = np.empty((6, self.n_config))
        for j in range(len(self.segments)):
            # a segment's rotation also swings everything beyond its end disk:
            # omega x (p_tip - p_end) = hat(p_end - p_tip) @ omega
            J[:3, 2 * j:2 * j + 2] = cols_p[j] + pin.skew(ends[j] - p_tip) @ cols_w[j]
            J[3:, 2 * j:2 * j + 2] = cols_w[j]
        return T_tip, J

    def actuation(self, x: np.ndarray) -> np.ndarray:
        """(n_backbones,) backbone length changes [m], segment 1's backbones first."""
        return self.actuation_jacobian() @ np.array(self._split(x))

    def actuation_jacobian(self) -> np.ndarray:
        """(n_backbones, n_config) d q_backbone / d x [m/rad], block lower-triangular."""
        rows = []
        for j, seg in enumerate(self.segments):
            block = np.zeros((seg.n_backbones, self.n_config))
            Jj = seg.actuation_jacobian()  # this segment's backbones through each segment k <= j
            for k in range(j + 1):
                block[:, 2 * k:2 * k + 2] = Jj
            rows.append(block)
        return np.vstack(rows)


def _reframe(J_lwa: np.ndarray, T: np.ndarray, frame: str) -> np.ndarray:
    """Convert a LOCAL_WORLD_ALIGNED Jacobian at pose T to `frame`."""
    if frame == "local_world_aligned":
        return J_lwa
    R, p = T[:3, :3], T[:3, 3]
    if frame == "local":
        return np.vstack([R.T @ J_lwa[:3], R.T @ J_lwa[3:]])
    if frame == "world":
        return np.vstack([J_lwa[:3] + pin.skew(p) @ J_lwa[3:], J_lwa[3:]])
    raise ValueError(f"frame must be one of {FRAMES}; got {frame!r}")

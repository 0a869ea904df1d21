"""Closed-form inverse kinematics of the dVRK PSM's tip (position + tool axis), for IK seeds.

The PSM is a remote-centre-of-motion arm: yaw q1 and pitch q2 point the shaft along
u = (sin q1 cos q2, -sin q2, -cos q1 cos q2) through the RCM (the base origin), the
insertion q3 puts the wrist-pitch axis at o5 = (q3 - s0) u, and the wrist (roll q4 about
u, wrist pitch q5, wrist yaw q6) carries the wrist-yaw axis a distance a5 from o5 along
the unit e (normal to the pitch axis), and the tip L along the tool axis z from it,
z normal to the yaw axis.

With w = p - L z the wrist-yaw point, o5 = w - a5 e, and the yaw axis normal to e in the
plane of u and e, "z normal to the yaw axis" reads (w . e)(z . e) = w . z: a curve of
unit vectors e (the task's one redundant degree of freedom). In the eigenbasis
a = (w^ + z)/|.|, b = (w^ - z)/|.|, n = w^ x z/|.| (cos t = w^ . z) its points are
e = alpha a + beta b + gamma n with alpha^2 = (1 + cos t)/2 - gamma^2 (1 - cos t)/2 and
beta^2 = 1 - gamma^2 - alpha^2. ``solutions`` takes the point of the curve nearest the
seed's e (the others only when it gives none within the limits); each e gives the
joints: q1, q2, q3 from o5, q4 turning the pitch axis (-(cos q1, 0, sin q1) at roll 0)
onto +-(u x e), q5 turning the wrist link from u onto e, q6 turning the tool axis from e
onto z about the yaw axis z5 x e. Roll-tracked (4x4) targets get no seeds (the numeric
IK handles them).

The constants s0, a5, L are read from the Pinocchio model at q = 0, and every structural
fact above (shaft, axes, wrist link, tip offset) is checked against the model's
kinematics at random joint vectors (ModelError otherwise).
Units: metres, radians; frames: the base frame (RCM).
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .robot import Robot

__all__ = ["PSMClosedFormIK"]

_FRACTIONS = (0.0, 0.5, -0.5, 0.9, -0.9)   # curve points (fractions of its gamma range) tried without the seed's
_SIGNS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
_REVOLUTE = [0, 1, 3, 4, 5]


def _shaft(q1: float, q2: float) -> np.ndarray:
    """Unit shaft direction of the PSM at yaw q1, pitch q2 (base frame)."""
    return np.array([math.sin(q1) * math.cos(q2), -math.sin(q2), -math.cos(q1) * math.cos(q2)])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs ~20 us of argument handling)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """v turned by `angle` (rad) about the unit `axis` (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + _cross(axis, v) * s + axis * (float(axis @ v) * (1.0 - c))


def _angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle (rad) about the unit `axis` from a to b (both normal to it)."""
    return math.atan2(float(_cross(a, b) @ axis), float(a @ b))


class PSMClosedFormIK:
    """Closed-form joint solutions of the PSM's tip for a position and tool axis (roll free).

    s0 : insertion (m) at which the wrist-pitch axis passes through the RCM;
    a5 : wrist-pitch to wrist-yaw axis (m); L : wrist-yaw axis to the tip along z (m).
    """

    def __init__(self, s0: float, a5: float, L: float, q_min: np.ndarray, q_max: np.ndarray) -> None:
        self.s0, self.a5, self.L = s0, a5, L
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)

    @classmethod
    def from_robot(cls, robot: Robot, n_check: int = 16, tol: float = 1e-9) -> "PSMClosedFormIK":
        """The closed form of `robot` (the dVRK PSM chain); ModelError when its kinematics differ."""
        model = robot.model
        if robot.nq != 6 or model.nq != 6:
            raise ModelError(f"robot {robot.name}: the PSM closed-form IK needs the 6-joint PSM chain")
        data = model.createData()
        pin.framesForwardKinematics(model, data, np.zeros(6))
        s0 = float(-data.oMi[5].translation @ _shaft(0.0, 0.0))
        a5 = float(np.linalg.norm(data.oMi[6].translation - data.oMi[5].translation))
        L = float(np.linalg.norm(data.oMf[robot.tip_id].translation - data.oMi[6].translation))
        ik = cls(s0, a5, L, robot.q_min, robot.q_max)
        rng = np.random.default_rng(0)
        worst = 0.0
        for q in robot.q_min + (robot.q_max - robot.q_min) * rng.random((n_check, 6)):
            pin.framesForwardKinematics(model, data, q)
            u = _shaft(q[0], q[1])
            o5, o6 = data.oMi[5].translation, data.oMi[6].translation
            T = data.oMf[robot.tip_id]
            e = (o6 - o5) / a5 if a5 > 0 else np.zeros(3)
            z6, z5 = data.oMi[6].rotation[:, 2], data.oMi[5].rotation[:, 2]
            worst = max(worst, float(np.max(np.abs(o5 - (q[2] - s0) * u))),             # o5 on the shaft
                        float(np.max(np.abs(T.translation - o6 - L * T.rotation[:, 2]))),  # tip along z
                        abs(float(z5 @ u)), abs(float(z5 @ e)), abs(float(z6 @ e)),      # axes as assumed
                        abs(float(T.rotation[:, 2] @ z6)), float(np.max(np.abs(z6 - _cross(z5, e)))),
                        float(np.max(np.abs(ik.wrist_link(q) - e))))
        if not worst <= tol:
            raise ModelError(f"robot {robot.name}: its kinematics are not the PSM's RCM chain (derived s0={s0:.5f} "
                             f"a5={a5:.5f} L={L:.5f} m miss robot.fk by {worst:.2e}); use the numeric IK")
        return ik

    @staticmethod
    def wrist_link(q: np.ndarray) -> np.ndarray:
        """Unit wrist link e (wrist-pitch to wrist-yaw axis, base frame) at q: the shaft u turned by
        the wrist pitch about the pitch axis, which is -(cos q1, 0, sin q1) turned by the roll about u."""
        u = _shaft(float(q[0]), float(q[1]))
        z5 = _rotate(-np.array([math.cos(q[0]), 0.0, math.sin(q[0])]), u, float(q[3]))
        return _rotate(u, z5, float(q[4]))

    def _joints(self, e: np.ndarray, w: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
        """Joint vectors (up to 4: shaft sign x pitch-axis sign) for the wrist link along e (on the curve)."""
        o5 = w - self.a5 * e
        r = float(np.linalg.norm(o5))
        out = []
        if r < 1e-12:
            return out
        for sgn in (1.0, -1.0):                               # o5 beyond the RCM (usual) or before it
            u = sgn * o5 / r                                   # (sin q1 cos q2, -sin q2, -cos q1 cos q2), |q2| < pi/2
            q2 = -math.asin(max(-1.0, min(1.0, float(u[1]))))
            q1 = math.atan2(float(u[0]), float(-u[2]))
            q = np.array([q1, q2, self.s0 + sgn * r, 0.0, 0.0, 0.0])
            n5 = _cross(u, e)
            if float(np.linalg.norm(n5)) < 1e-9:               # wrist straight: the yaw axis must be normal to z
                n5 = z - float(z @ e) * e
            nn = float(np.linalg.norm(n5))
            if nn < 1e-9:
                continue
            # roll: the pitch axis (-(cos q1, 0, sin q1) at roll 0) onto n5; the wrist link lies along u at
            # wrist pitch 0 and the tool axis along the link at wrist yaw 0, the yaw axis is z5 x e
            z5 = n5 / nn
            q[3] = _angle(-np.array([math.cos(q1), 0.0, math.sin(q1)]), z5, u)
            q[4] = _angle(u, e, z5)
            q[5] = _angle(e, z, _cross(z5, e))
            # the twin: the pitch axis reversed (roll + pi, wrist pitch and yaw negated) reaches the same tip
            out += [q, np.array([q[0], q[1], q[2], q[3] + math.pi, -q[4], -q[5]])]
        return out

    def solutions(self, p: np.ndarray, z: np.ndarray, q0: np.ndarray, x: np.ndarray | None = None,
                  margin: float = 0.0) -> list[np.ndarray]:
        """Solutions within [q_min + margin, q_max - margin] putting the tip at p (m) with its z along z,
        nearest q0 first; none for a roll-tracked target (x given) or a degenerate pose."""
        if x is not None:
            return []
        q0 = np.asarray(q0, float)
        w = p - self.L * z
        nw = float(np.linalg.norm(w))
        wh = w / nw if nw > 0 else w
        c = float(wh @ z)
        n = _cross(wh, z)
        if nw < 1e-9 or np.linalg.norm(n) < 1e-9:
            return []
        a, b, n = (wh + z) / np.linalg.norm(wh + z), (wh - z) / np.linalg.norm(wh - z), n / np.linalg.norm(n)
        e0 = self.wrist_link(np.clip(q0, self.q_min, self.q_max))
        g0 = float(e0 @ n)
        sa0, sb0 = (1.0 if e0 @ a >= 0 else -1.0), (1.0 if e0 @ b >= 0 else -1.0)
        # the curve's gamma range: alpha^2 >= 0 and beta^2 >= 0
        g_max = math.sqrt(min(1.0, (1.0 - c) / (1.0 + c), (1.0 + c) / (1.0 - c)))
        g0 = max(-g_max, min(g_max, g0))
        lo, hi = self.q_min + margin, self.q_max - margin
        found = []
        for group in ([(g0, ((sa0, sb0),))], [(f * g_max, _SIGNS) for f in _FRACTIONS]):
            for g, signs in group:
                al2 = max(0.0, (1.0 + c) / 2.0 - g * g * (1.0 - c) / 2.0)
                be2 = max(0.0, 1.0 - g * g - al2)
                for sa, sb in signs:
                    e = sa * math.sqrt(al2) * a + sb * math.sqrt(be2) * b + g * n
                    for q in self._joints(e / np.linalg.norm(e), w, z):
                        k = np.round((q0[_REVOLUTE] - q[_REVOLUTE]) / (2 * math.pi))
                        q[_REVOLUTE] += 2 * math.pi * k                  # the 2 pi-equivalent nearest q0
                        if np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9):
                            found.append(np.clip(q, lo, hi))
            if found:                  # the seed's point of the curve first; the others only without it
                break
        found.sort(key=lambda q: float(np.sum((q - q0) ** 2)))
        return found

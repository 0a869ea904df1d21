"""Closed-form inverse kinematics of a UR-class arm (Hawkins 2013), for IK seeds.

Hawkins, "Analytic inverse kinematics for the Universal Robots UR-5/UR-10 arms"
(2013), the method of ur_kinematics and of IKFast on a UR: with standard DH
(alpha = pi/2, 0, 0, pi/2, -pi/2, 0; a = 0, a2, a3, 0, 0, 0; d = d1, 0, 0, d4, d5, d6)
a flange pose has up to 8 solutions (shoulder left/right x wrist up/down x elbow
up/down), each joint also +-2 pi where the limits allow.

The palpation task fixes the tip position p and the tool axis z only (roll about z
free). The tip sits on the wrist-3 axis (its z is DH z6), so it is DH frame 6 with
d6 lengthened by the tool; the roll is then joint 6 alone and q1..q5 do not depend on
it: ``solutions`` keeps the caller's q6 (continuity) unless a tip x axis is given.

The constants are derived from the robot's Pinocchio model at q = 0 (joint axes and
origins, the tip frame) and checked against ``robot.fk`` at random joint vectors:
a model that is not a UR-class chain with the tip on the wrist-3 axis raises
ModelError. Units: metres, radians; frames: the robot's base frame.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .robot import Robot

__all__ = ["URClosedFormIK"]

_TWO_PI = 2.0 * math.pi
_WRAPS = np.arange(-2.0, 3.0)   # multiples of 2 pi tried per joint
_ROWS = np.arange(6)
_SWEEP = tuple(np.linspace(-math.pi, math.pi, 16, endpoint=False).tolist())   # j6 tried at a singular wrist
_SLACK = 1e-9         # rad: a solution this far past a limit (rounding) is clipped onto it
_SINGULAR = 1e-10      # |sin q5| below this: wrist singular, q6 and q2 + q3 + q4 share one rotation


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


class URClosedFormIK:
    """All closed-form joint solutions of a UR-class arm's tip (position + tool axis, optional roll).

    d1, a2, a3, d4, d5, d6 : standard DH constants (m), d6 measured to the tip;
    roll_offset : angle (rad) of the tip x axis about z from DH x6;
    q_min, q_max : joint limits (rad) within which solutions are returned.
    """

    ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

    def __init__(self, d1: float, a2: float, a3: float, d4: float, d5: float, d6: float, roll_offset: float,
                 q_min: np.ndarray, q_max: np.ndarray) -> None:
        self.d1, self.a2, self.a3, self.d4, self.d5, self.d6 = d1, a2, a3, d4, d5, d6
        self.roll_offset = roll_offset
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)

    # ------------------------------------------------------------------ model
    @classmethod
    def from_robot(cls, robot: Robot, n_check: int = 16, tol: float = 1e-9) -> "URClosedFormIK":
        """The closed form of `robot`'s tip, its constants read from the Pinocchio model.

        Raises ModelError when the model is not a 6-joint UR-class chain with the tip on the
        wrist-3 axis (the DH forward kinematics then disagree with ``robot.fk`` by more than `tol` m)."""
        model = robot.model
        if robot.nq != 6 or model.nq != 6 or model.njoints != 7:
            raise ModelError(f"robot {robot.name}: the UR closed-form IK needs a 6-joint serial arm, "
                             f"got nq = {robot.nq}")
        data = model.createData()
        pin.framesForwardKinematics(model, data, np.zeros(6))
        o = [data.oMi[j].translation for j in range(1, 7)]
        tip = data.oMf[robot.tip_id]
        d1 = float(o[1][2])                 # shoulder-lift axis height (horizontal along y at q = 0)
        a2 = float(o[2][0] - o[1][0])       # shoulder-lift to elbow axis, along x
        a3 = float(o[3][0] - o[2][0])       # elbow to wrist-1 axis, along x
        d4 = float(-o[4][1])                # wrist-2 axis (vertical) offset along -y
        d5 = float(d1 - o[5][2])            # wrist-3 axis (along y) below the shoulder height
        d6 = float(-tip.translation[1] - d4)  # tip along the wrist-3 axis
        x6 = tip.rotation[:, 0]             # DH x6 = base x at q = 0, y6 = base z
        ik = cls(d1, a2, a3, d4, d5, d6, math.atan2(float(x6[2]), float(x6[0])), robot.q_min, robot.q_max)
        rng = np.random.default_rng(0)
        worst = 0.0
        for q in [np.zeros(6)] + list(robot.q_min + (robot.q_max - robot.q_min) * rng.random((n_check, 6))):
            T = np.asarray(robot.fk(q))
            D = ik.fk(q)
            worst = max(worst, float(np.max(np.abs(T[:3, [0, 2, 3]] - D[:3, [0, 2, 3]]))))
        if not worst <= tol:
            raise ModelError(f"robot {robot.name}: its kinematics are not a UR-class DH chain with the tip on the "
                             f"wrist-3 axis (derived d1={d1:.5f} a2={a2:.5f} a3={a3:.5f} d4={d4:.5f} d5={d5:.5f} "
                             f"d6={d6:.5f} m miss robot.fk by {worst:.2e}); use the numeric IK for this model")
        return ik

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tip pose (4x4, base frame) of the DH chain at q (the roll offset applied)."""
        d = (self.d1, 0.0, 0.0, self.d4, self.d5, self.d6)
        a = (0.0, self.a2, self.a3, 0.0, 0.0, 0.0)
        T = np.eye(4)
        for i in range(6):
            T = T @ _dh(float(q[i]) + (self.roll_offset if i == 5 else 0.0), d[i], a[i], self.ALPHA[i])
        return T

    # ------------------------------------------------------------------ solutions
    def branches(self, p: np.ndarray, z: np.ndarray, x: np.ndarray | None = None,
                 q6: float = 0.0) -> list[np.ndarray]:
        """Every solution (joints in [-pi, pi)) putting the tip at p (m) with its z along z (and its x
        along x when given; else joint 6 is `q6`): up to 8, more at a singular wrist, where joint 6 is
        free and a few values of it are tried. Empty when the pose is out of reach."""
        p0, p1, p2 = np.asarray(p, float).tolist()
        z0, z1, z2 = np.asarray(z, float).tolist()
        n = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
        if not (n > 1e-12 and math.isfinite(n + p0 + p1 + p2)):
            raise ValueError(f"closed-form IK target must be finite with a non-zero z axis, got p={p}, z={z}")
        z0, z1, z2 = z0 / n, z1 / n, z2 / n
        free = x is None
        # without x: any x normal to z (q1..q5 do not depend on it; joint 6 is q6 afterwards)
        if free:
            x0, x1, x2 = (1.0, 0.0, 0.0) if abs(z0) < 0.9 else (0.0, 1.0, 0.0)
        else:
            x0, x1, x2 = np.asarray(x, float).tolist()
        k = x0 * z0 + x1 * z1 + x2 * z2
        x0, x1, x2 = x0 - k * z0, x1 - k * z1, x2 - k * z2
        n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if not n > 1e-9:
            raise ValueError(f"closed-form IK: the x axis {x} is parallel to z {z}: pass one normal to z")
        x0, x1, x2 = x0 / n, x1 / n, x2 / n
        y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
        d4, d6 = self.d4, self.d6
        p50, p51, p52 = p0 - d6 * z0, p1 - d6 * z1, p2 - d6 * z2     # wrist-3 centre (DH origin 5)
        r = math.hypot(p50, p51)
        if r < abs(d4) or r == 0.0:
            return []
        psi, phi = math.atan2(p51, p50), math.asin(max(-1.0, min(1.0, d4 / r)))
        out = []
        for q1 in (psi + phi, psi + math.pi - phi):          # p5 . z1 = d4, z1 = (sin q1, -cos q1, 0)
            s1, c1 = math.sin(q1), math.cos(q1)
            # joint 5 turns z1 (= y4) into z6: cos q5 = z . z1, |sin q5| = |z x z1| (atan2: exact near 0 and pi)
            c5 = z0 * s1 - z1 * c1
            a5 = math.atan2(math.sqrt(z2 * z2 + (z0 * c1 + z1 * s1) ** 2), c5)
            for q5 in (a5, -a5):
                s5, sg = math.sin(q5), (1.0 if q5 >= 0.0 else -1.0)
                if abs(s5) > _SINGULAR:       # z1 . x6 = sin q5 cos j6, z1 . y6 = -sin q5 sin j6
                    j6s = (math.atan2(-sg * (y0 * s1 - y1 * c1), sg * (x0 * s1 - x1 * c1)),)
                else:                          # singular wrist: j6 free (q2 + q3 + q4 takes the rest)
                    j6s = (q6 + self.roll_offset,) + self._singular_j6(c1, s1, (x0, x1, x2), (y0, y1, y2),
                                                                        (p50, p51, p52)) + _SWEEP
                for j6 in j6s:
                    q6_out = q6 if free else j6 - self.roll_offset
                    out += [(q1, q2, q3, q4, q5, q6_out) for q2, q3, q4 in
                            self._arm(q1, q5, j6, (x0, x1, x2), (y0, y1, y2), (z0, z1, z2), (p50, p51, p52))]
        if not out:
            return []
        Q = np.array(out)
        Q[:, :5] = np.remainder(Q[:, :5] + math.pi, _TWO_PI) - math.pi
        if not free:
            Q[:, 5] = np.remainder(Q[:, 5] + math.pi, _TWO_PI) - math.pi
        return list(Q)

    def _singular_j6(self, c1: float, s1: float, x: tuple, y: tuple, p5: tuple) -> tuple[float, ...]:
        """At a singular wrist (z6 along z1) the DH joint-6 angles j6 that put the wrist-1 origin
        p4 = p5 + d5 (sin j6 x + cos j6 y) at mid reach of the elbow (or as near it as the circle allows)."""
        a2, a3, d5 = abs(self.a2), abs(self.a3), self.d5
        # planar coordinates in frame 1 (x1 = (c1, s1, 0), y1 = base z) of p5, x and y
        P = (p5[0] * c1 + p5[1] * s1, p5[2] - self.d1)
        u, v = (x[0] * c1 + x[1] * s1, x[2]), (y[0] * c1 + y[1] * s1, y[2])
        rho = 0.5 * (abs(a2 - a3) + a2 + a3)
        nP = math.hypot(*P)
        if nP < 1e-12:
            return ()
        c = max(-1.0, min(1.0, (rho * rho - nP * nP - d5 * d5) / (2.0 * d5 * nP)))
        out = []
        for beta in (math.atan2(P[1], P[0]) + math.acos(c), math.atan2(P[1], P[0]) - math.acos(c)):
            w = (math.cos(beta), math.sin(beta))               # w = sin j6 u + cos j6 v, [u v] orthonormal
            out.append(math.atan2(u[0] * w[0] + u[1] * w[1], v[0] * w[0] + v[1] * w[1]))
        return tuple(out)

    def _arm(self, q1: float, q5: float, j6: float, x: tuple, y: tuple, z: tuple, p5: tuple) -> list[tuple]:
        """(q2, q3, q4) of the (up to 2) elbow solutions given q1, q5 and the DH joint-6 angle j6;
        x, y, z: the tip axes, p5: the DH origin 5 (base frame)."""
        a2, a3, d5 = self.a2, self.a3, self.d5
        s1, c1, s5, c5, s6, c6 = math.sin(q1), math.cos(q1), math.sin(q5), math.cos(q5), math.sin(j6), math.cos(j6)
        # frame 5: x5 = c6 x - s6 y, y5 = s6 x + c6 y; frame 4: origin p5 - d5 z4 with z4 = -y5, x4 = c5 x5 - s5 z
        x5 = [c6 * x[i] - s6 * y[i] for i in range(3)]
        p4 = [p5[i] + d5 * (s6 * x[i] + c6 * y[i]) for i in range(3)]
        x4 = [c5 * x5[i] - s5 * z[i] for i in range(3)]
        # the planar 3R arm in frame 1 (origin (0, 0, d1), x1 = (c1, s1, 0), y1 = base z)
        px, py = p4[0] * c1 + p4[1] * s1, p4[2] - self.d1
        c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
        if abs(c3) > 1.0 + 1e-9:          # beyond reach (1e-9: rounding at a stretched or folded elbow)
            return []
        t3 = math.acos(max(-1.0, min(1.0, c3)))
        q234 = math.atan2(x4[2], x4[0] * c1 + x4[1] * s1)
        out = []
        for q3 in (t3, -t3):
            q2 = math.atan2(py, px) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
            out.append((q2, q3, q234 - q2 - q3))
        return out

    def solutions(self, p: np.ndarray, z: np.ndarray, q0: np.ndarray, x: np.ndarray | None = None,
                  margin: float = 0.0) -> list[np.ndarray]:
        """Solutions within [q_min + margin, q_max - margin], nearest to q0 first (Euclidean joint distance).

        Each joint takes its 2 pi-equivalent nearest q0 within the limits; without x (roll free)
        joint 6 keeps q0's value."""
        q0 = np.asarray(q0, float)
        lo, hi = self.q_min + margin, self.q_max - margin
        q6 = float(np.clip(q0[5], lo[5], hi[5]))
        Q = np.array(self.branches(p, z, x, q6=q6))
        if not len(Q):
            return []
        C = Q[:, :, None] + _TWO_PI * _WRAPS            # (n, 6, 5): the 2 pi-equivalents of each joint
        dist = np.where((C >= lo[:, None] - _SLACK) & (C <= hi[:, None] + _SLACK), np.abs(C - q0[:, None]), np.inf)
        k = np.argmin(dist, axis=2)
        rows = np.arange(len(Q))[:, None]
        ok = np.all(np.isfinite(dist[rows, _ROWS, k]), axis=1)
        S = np.clip(C[rows, _ROWS, k][ok], lo, hi)
        return list(S[np.argsort(np.sum((S - q0) ** 2, axis=1), kind="stable")])

"""IK tasks: least-squares rows ``weight * |A dq - b|^2`` on a joint step dq (pink/mink style).

Every task has ``weight``, ``gain``, ``n_rows`` and one implementation of its rows,
``fill(ql, Tl, J, A, scale)``: it writes ``scale * A`` into ``A`` (n_rows, nq) in place
and returns ``scale * r`` as a list of floats, where ``r = -b`` is the rows' residual at
dq = 0 (mink's ``gain * error``: the cost is ``weight * |A dq + r|^2``). ``ql`` is the
joint vector and ``Tl`` the 4x4 tip pose in the base frame, both as Python lists
(``q.tolist()``, ``T.tolist()``); ``J`` is the (6, nq) tip Jacobian [linear; angular] in
base axes (``Robot.fk`` / ``Robot.jacobian``), computed once per step by the IK and
shared by the tasks. ``rows(q, T, J)`` returns a task's unweighted (A, b) as new arrays.
``b`` is the fraction ``gain`` of the task error to remove this step (gain 1 = a
Gauss-Newton step).

The IK (``robots.ik.DiffIK``) passes ``scale = sqrt(weight)`` and stacks every task's
rows, so its QP cost is ``|A dq + r|^2 = sum_k weight_k |A_k dq - b_k|^2``. Tasks on the
tip (``TipTask``: position, tool axis, roll) have rows ``A_k = W_k J`` with a (n_rows, 6)
factor W_k of the tip pose alone; they write W_k (``factor``) and the IK forms all their
rows with one product ``W J``. Joint-space tasks (posture, damping) write their constant
rows only when their weight changes.

Units: position rows in metres, orientation rows in radians, posture in the joint
units (rad or m). Weights therefore trade metres against radians: the default
axis weight 0.01 means 1 rad of tool-axis error costs like 0.1 m of tip error.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["Task", "TipTask", "PositionTask", "AxisTask", "RollTask", "PostureTask", "DampingTask"]


class Task:
    """A least-squares task on the joint step: ``weight * |A dq - b|^2`` with ``n_rows`` rows."""

    n_rows: int
    weight: float
    gain: float

    def fill(self, ql: list[float], Tl: list[list[float]], J: np.ndarray, A: np.ndarray,
             scale: float) -> list[float]:
        """Write ``scale * A`` into A (n_rows, nq) and return ``-scale * b`` at joint vector ``ql``,
        tip pose ``Tl`` (base frame, nested lists) and tip Jacobian J (6, nq)."""
        raise NotImplementedError

    def rows(self, q: np.ndarray, T: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unweighted (A (n_rows, nq), b (n_rows,)) at q, tip pose T (4x4) and tip Jacobian J (6, nq)."""
        A = np.zeros((self.n_rows, J.shape[1]))
        r = self.fill(np.asarray(q, dtype=float).tolist(), np.asarray(T, dtype=float).tolist(), J, A, 1.0)
        return A, -np.array(r)


class TipTask(Task):
    """A task on the tip pose: rows ``A = W J`` with W (n_rows, 6) a function of the tip pose."""

    def factor(self, Tl: list[list[float]], W: np.ndarray, scale: float) -> list[float]:
        """Write ``scale * W`` into W (n_rows, 6) and return ``-scale * b`` at tip pose ``Tl``.

        A new W must be zeroed: entries that are always zero, or constant for a given scale,
        are written only the first time a W (and scale) is seen.
        """
        raise NotImplementedError

    def fill(self, ql, Tl, J, A, scale):
        W = np.zeros((self.n_rows, 6))
        r = self.factor(Tl, W, scale)
        np.dot(W, J, out=A)
        return r


class PositionTask(TipTask):
    """Tip position (base frame, m) towards ``target``: rows ``J_lin dq = gain (target - p)``."""

    n_rows = 3

    def __init__(self, target: np.ndarray | None = None, weight: float = 1.0, gain: float = 1.0) -> None:
        self.target = np.zeros(3) if target is None else np.asarray(target, float).copy()
        self.weight, self.gain = float(weight), float(gain)
        self._W: np.ndarray | None = None      # the W last written, and its scale
        self._scale = 0.0

    def error(self, T: np.ndarray) -> np.ndarray:
        """target - tip position (m)."""
        return self.target - T[:3, 3]

    def factor(self, Tl, W, scale):
        if W is not self._W or scale != self._scale:      # W = scale [I 0], constant
            W[:, :3] = scale * np.eye(3)
            self._W, self._scale = W, scale
        (_, _, _, p0), (_, _, _, p1), (_, _, _, p2), _ = Tl
        x0, x1, x2 = self.target.tolist()
        k = scale * self.gain
        return [k * (p0 - x0), k * (p1 - x1), k * (p2 - x2)]


class AxisTask(TipTask):
    """Tool z axis along the unit ``target`` direction (base frame); roll about z left free.

    Rows: the angular velocity orthogonal to the current z axis,
    ``(I - z z^T) J_ang dq = gain * angle * unit(z x target)``; the right-hand side is the
    rotation vector (``pin.log3``) of the smallest rotation taking z onto the target, in
    closed form on floats (this runs every IK step; tests check it against Pinocchio).
    """

    n_rows = 3

    def __init__(self, target: np.ndarray | None = None, weight: float = 0.01, gain: float = 1.0) -> None:
        self.target = np.array([0.0, 0.0, -1.0]) if target is None else np.asarray(target, float).copy()
        self.weight, self.gain = float(weight), float(gain)
        self._block: tuple[np.ndarray | None, np.ndarray | None] = (None, None)   # (W, its angular block)

    def angle(self, T: np.ndarray) -> float:
        """Angle (rad) between the tool z axis and the target direction."""
        z0, z1, z2 = T[:3, 2].tolist()
        t0, t1, t2 = self.target.tolist()
        c0, c1, c2 = z1 * t2 - z2 * t1, z2 * t0 - z0 * t2, z0 * t1 - z1 * t0
        return math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), z0 * t0 + z1 * t1 + z2 * t2)

    def factor(self, Tl, W, scale):
        (_, _, z0, _), (_, _, z1, _), (_, _, z2, _), _ = Tl
        t0, t1, t2 = self.target.tolist()
        c0, c1, c2 = z1 * t2 - z2 * t1, z2 * t0 - z0 * t2, z0 * t1 - z1 * t0   # z x target
        sn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        cs = z0 * t0 + z1 * t1 + z2 * t2
        if sn > 1e-12:
            k = -scale * self.gain * math.atan2(sn, cs) / sn
            r = [k * c0, k * c1, k * c2]
        elif cs > 0:
            r = [0.0, 0.0, 0.0]
        else:       # opposite: rotate by pi about z x helper, orthogonal to z
            h0, h1, h2 = (0.0, z2, -z1) if abs(z0) < 0.9 else (-z2, 0.0, z0)
            k = -scale * self.gain * math.pi / math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
            r = [k * h0, k * h1, k * h2]
        if self._block[0] is not W:
            self._block = (W, W[:, 3:])
        s = scale
        self._block[1][:] = ((s - s * z0 * z0, -s * z0 * z1, -s * z0 * z2),
                             (-s * z1 * z0, s - s * z1 * z1, -s * z1 * z2),
                             (-s * z2 * z0, -s * z2 * z1, s - s * z2 * z2))
        return r


class RollTask(TipTask):
    """Roll about the tool z axis: tool x axis towards ``target`` (projected onto the plane
    orthogonal to z), lightly weighted. Row: ``z^T J_ang dq = gain * roll``."""

    n_rows = 1

    def __init__(self, target_x: np.ndarray | None = None, weight: float = 1e-4, gain: float = 1.0) -> None:
        self.target = np.array([1.0, 0.0, 0.0]) if target_x is None else np.asarray(target_x, float).copy()
        self.weight, self.gain = float(weight), float(gain)

    def factor(self, Tl, W, scale):
        (x0, _, z0, _), (x1, _, z1, _), (x2, _, z2, _), _ = Tl
        t0, t1, t2 = self.target.tolist()
        tz = t0 * z0 + t1 * z1 + t2 * z2
        u0, u1, u2 = t0 - tz * z0, t1 - tz * z1, t2 - tz * z2        # target x in the plane
        c0, c1, c2 = x1 * u2 - x2 * u1, x2 * u0 - x0 * u2, x0 * u1 - x1 * u0
        roll = math.atan2(z0 * c0 + z1 * c1 + z2 * c2, x0 * u0 + x1 * u1 + x2 * u2)
        W[0, 3:] = (scale * z0, scale * z1, scale * z2)
        return [-scale * self.gain * roll]


class PostureTask(Task):
    """Joint vector towards ``q_ref`` (regularisation of the redundancy): ``dq = gain (q_ref - q)``."""

    def __init__(self, q_ref: np.ndarray, weight: float = 1e-6, gain: float = 1.0) -> None:
        self.target = np.asarray(q_ref, float).copy()
        self.weight, self.gain = float(weight), float(gain)
        self.n_rows = len(self.target)
        self._A: np.ndarray | None = None      # the A last written, and its scale
        self._scale = 0.0

    def fill(self, ql, Tl, J, A, scale):
        if A is not self._A or scale != self._scale:
            self._identity(A, scale)
        k = scale * self.gain
        return [k * (x - t) for x, t in zip(ql, self.target.tolist())]

    def _identity(self, A: np.ndarray, scale: float) -> None:
        """Write the constant rows A = scale I (fill calls this only when A or scale change)."""
        np.multiply(np.eye(self.n_rows), scale, out=A)
        self._A, self._scale = A, scale


class DampingTask(PostureTask):
    """Levenberg-Marquardt damping of the step, ``weight * |dq|^2`` (rows I, b = 0), as in mink."""

    def __init__(self, n: int, weight: float = 1e-9) -> None:
        super().__init__(np.zeros(n), weight=weight, gain=0.0)

    def fill(self, ql, Tl, J, A, scale):
        if A is not self._A or scale != self._scale:
            self._identity(A, scale)
        return [0.0] * self.n_rows

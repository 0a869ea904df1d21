"""IK tasks: least-squares rows ``weight * |A dq - b|^2`` on a joint step dq (pink/mink style).

Every task has the same interface: ``rows(q, T, J) -> (A (k, nq), b (k,))`` where
``T`` is the 4x4 tip pose in the base frame and ``J`` the (6, nq) tip Jacobian
[linear; angular] in base axes (``Robot.fk`` / ``Robot.jacobian``), both computed
once per step by the IK and shared by the tasks. ``b`` is the fraction ``gain`` of
the task error to remove this step (gain 1 = a Gauss-Newton step).

Units: position rows in metres, orientation rows in radians, posture in the joint
units (rad or m). Weights therefore trade metres against radians: the default
axis weight 0.01 means 1 rad of tool-axis error costs like 0.1 m of tip error.
"""
from __future__ import annotations

import numpy as np

__all__ = ["PositionTask", "AxisTask", "RollTask", "PostureTask"]


class PositionTask:
    """Tip position (base frame, m) towards ``target``."""

    def __init__(self, target: np.ndarray | None = None, weight: float = 1.0, gain: float = 1.0) -> None:
        self.target = np.zeros(3) if target is None else np.asarray(target, float).copy()
        self.weight, self.gain = float(weight), float(gain)

    def error(self, T: np.ndarray) -> np.ndarray:
        """target - tip position (m)."""
        return self.target - T[:3, 3]

    def rows(self, q: np.ndarray, T: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J_lin, gain * (target - p))."""
        return J[:3], self.gain * (self.target - T[:3, 3])


class AxisTask:
    """Tool z axis along the unit ``target`` direction (base frame); roll about z left free.

    Rows: the angular velocity orthogonal to the current z axis,
    ``(I - z z^T) J_ang dq = gain * angle * unit(z x target)``.
    """

    def __init__(self, target: np.ndarray | None = None, weight: float = 0.01, gain: float = 1.0) -> None:
        self.target = np.array([0.0, 0.0, -1.0]) if target is None else np.asarray(target, float).copy()
        self.weight, self.gain = float(weight), float(gain)

    def angle(self, T: np.ndarray) -> float:
        """Angle (rad) between the tool z axis and the target direction."""
        z = T[:3, 2]
        c = z @ self.target
        s = np.linalg.norm(_cross3(z, self.target))
        return float(np.arctan2(s, c))

    def rows(self, q: np.ndarray, T: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = T[:3, 2]
        t = self.target
        axis = _cross3(z, t)
        s = np.linalg.norm(axis)
        c = float(z @ t)
        if s > 1e-12:
            b = axis * (self.gain * np.arctan2(s, c) / s)
        elif c > 0:
            b = np.zeros(3)
        else:  # opposite: rotate about any axis orthogonal to z
            helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
            perp = _cross3(z, helper)
            b = perp * (self.gain * np.pi / np.linalg.norm(perp))
        Ja = J[3:]
        return Ja - np.outer(z, z @ Ja), b


class RollTask:
    """Roll about the tool z axis: tool x axis towards ``target_x`` (projected), lightly weighted."""

    def __init__(self, target_x: np.ndarray | None = None, weight: float = 1e-4, gain: float = 1.0) -> None:
        self.target = np.array([1.0, 0.0, 0.0]) if target_x is None else np.asarray(target_x, float).copy()
        self.weight, self.gain = float(weight), float(gain)

    def rows(self, q: np.ndarray, T: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, z = T[:3, 0], T[:3, 2]
        xt = self.target - (self.target @ z) * z
        roll = np.arctan2(z @ _cross3(x, xt), x @ xt)
        return (z @ J[3:])[None, :], np.array([self.gain * roll])


class PostureTask:
    """Joint vector towards ``q_ref`` (regularisation of the redundancy)."""

    def __init__(self, q_ref: np.ndarray, weight: float = 1e-6, gain: float = 1.0) -> None:
        self.target = np.asarray(q_ref, float).copy()
        self.weight, self.gain = float(weight), float(gain)
        self._eye = np.eye(len(self.target))

    def rows(self, q: np.ndarray, T: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._eye, self.gain * (self.target - q)


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is ~10x slower at this size)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])

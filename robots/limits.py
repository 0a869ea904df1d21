"""IK limits on a joint step dq (pink/mink style small classes).

Box limits share ``bounds(q) -> (lb (nq,), ub (nq,))``; general inequality limits
share ``rows(q) -> (G (m, nq), h (m,))`` meaning ``G dq <= h`` (inactive rows: G = 0,
h = +inf, so a solver keeps one sparsity pattern). The collision damper
(``robots.collision.CollisionBarrier``) is a rows-limit too.
"""
from __future__ import annotations

import numpy as np

from .robot import Robot

__all__ = ["JointPositionLimit", "JointVelocityLimit", "ConfigLimit"]


class JointPositionLimit:
    """q + dq within [q_min + margin, q_max - margin]; ``gain`` in (0, 1] approaches a limit
    by at most that fraction of the remaining range per step."""

    def __init__(self, robot: Robot, margin: float = 0.0, gain: float = 1.0) -> None:
        self.lo = robot.q_min + margin
        self.hi = robot.q_max - margin
        self.gain = float(gain)

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.gain * (self.lo - q), self.gain * (self.hi - q)


class JointVelocityLimit:
    """|dq| <= v_max * dt (dt in s: the step's duration, or a trust region for solve_ik)."""

    def __init__(self, robot: Robot, dt: float) -> None:
        self.dt = float(dt)
        self.v_max = robot.v_max.copy()
        self._ub = self.v_max * self.dt
        self._lb = -self._ub

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._lb, self._ub


class ConfigLimit:
    """The robot's own linearised configuration constraints ``robot.config_constraints(q)``
    (IREP bending-angle discs; none for rigid robots)."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        G, _ = robot.config_constraints(robot.q_home)
        self.n_rows = G.shape[0]

    def rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        G, h = self.robot.config_constraints(q)
        if G.shape[0] != self.n_rows:
            raise ValueError(f"{self.robot.name}.config_constraints changed its row count "
                             f"({self.n_rows} -> {G.shape[0]}): it must return a fixed number of rows")
        return G, h

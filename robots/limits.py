"""IK limits on a joint step dq (pink/mink style small classes).

Box limits share ``bounds(q) -> (lb (nq,), ub (nq,))``; general inequality limits
share ``rows(q) -> (G (m, nq), h (m,))`` meaning ``G dq <= h`` (inactive rows: G = 0,
h = +inf, so a solver keeps one sparsity pattern). The collision damper
(``robots.collision.CollisionBarrier``) is a rows-limit too.
"""
from __future__ import annotations

import numpy as np

from .robot import Robot

__all__ = ["JointPositionLimit", "JointVelocityLimit", "StepBox", "ConfigLimit"]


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


class StepBox:
    """The box of a joint step: the position limit's bounds clamped into the velocity limit's
    (never an empty interval: a joint outside its limits moves back at most at v_max).

    ``fill(q, ql, box)`` writes [lb; ub] into ``box`` (2, nq) in place. Where a full
    velocity step in either direction stays within the position limits the box is the
    velocity limits alone; it is then written only once, not on every step.
    """

    def __init__(self, position: JointPositionLimit, velocity: JointVelocityLimit) -> None:
        self._g = position.gain
        self._lim = np.vstack([position.lo, position.hi])
        self._v_lo, self._v_hi = velocity.bounds(position.lo)
        # g (lo - q) <= -v and g (hi - q) >= v  <=>  lo + v / g <= q <= hi - v / g
        self._free_lo = (position.lo + self._v_hi / self._g).tolist()
        self._free_hi = (position.hi - self._v_hi / self._g).tolist()
        self._velocity_only: np.ndarray | None = None     # the box holding just the velocity limits

    def fill(self, q: np.ndarray, ql: list[float], box: np.ndarray) -> None:
        """Box (2, nq) of the step at q (``ql``: q as a list of floats)."""
        if all([a <= x <= b for a, x, b in zip(self._free_lo, ql, self._free_hi)]):
            if self._velocity_only is not box:
                box[0], box[1] = self._v_lo, self._v_hi
                self._velocity_only = box
            return
        np.subtract(self._lim, q, out=box)
        if self._g != 1.0:
            box *= self._g
        np.maximum(box, self._v_lo, out=box)
        np.minimum(box, self._v_hi, out=box)
        self._velocity_only = None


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

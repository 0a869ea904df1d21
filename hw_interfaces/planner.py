"""The adapter's motion planner: the motions an adapter makes of its own accord.

The safety layer only checks and holds; the motions that follow a stop or set the arm
up are planned here, as timed joint trajectories that the adapter streams through the
same checked command path as every other command:

- `retraction(q, height)`: up the tool axis from where the arm holds
  (`robots.lift_retract`: IK with the joint limits and the collision dampers, timed by
  `robots.timing`, verified at its samples);
- `homing(q)`: to `robot.q_home`: first up the tool axis while the tip is within
  `clearance` of the organ, then the tip on a straight line to the home pose
  (`robots.transfer.lift_transfer`), or the joint line where that line cannot be
  tracked (`robots.transfer.joint_transfer`), both checked against the scene and the
  tissue.

Planning runs off the servo tick and off the caller's thread, within `timeout` seconds
of wall time: a planner that does not answer by then is a PlanningError and the arm
keeps holding. Each plan works on its own copy of the robot model, because a
transport's receive thread uses the adapter's (its Pinocchio data is not shared).
"""
from __future__ import annotations

import dataclasses
import threading
from typing import Any, Callable, Optional

import numpy as np

from robots.errors import RobotError
from robots.lift import JointTrajectory, lift_retract
from robots.robot import Robot
from robots.transfer import joint_transfer, lift_transfer

from .errors import PlanningError, SetupError

__all__ = ["MotionPlanner", "at_period"]


class MotionPlanner:
    """Plans retractions and homing for `robot` in `scene` (see the module docstring).

    `speed` (m/s): tip speed of a retraction (default robot.probe_speed). `timeout` (s,
    wall time): the longest a plan may take. `clearance` (m): how far above the organ
    homing rises along the tool axis before it moves to home.
    """

    def __init__(self, robot: Robot, scene: Any, *, speed: Optional[float] = None,
                 timeout: float = 2.0, clearance: float = 0.005) -> None:
        speed = robot.probe_speed if speed is None else float(speed)
        for name, val in (("speed", speed), ("timeout", timeout), ("clearance", clearance)):
            if not (np.isfinite(val) and val > 0):
                raise SetupError(f"MotionPlanner: {name} must be a positive number (SI units), "
                                 f"got {val}")
        self.robot, self.scene = robot, scene
        self.speed, self.timeout, self.clearance = speed, float(timeout), float(clearance)

    # ---- plans -------------------------------------------------------------------
    def retraction(self, q: np.ndarray, height: float,
                   speed: Optional[float] = None) -> JointTrajectory:
        """The tip `height` (m) back up the tool axis from `q` (at rest), at `speed` (m/s,
        default `self.speed`). PlanningError when there is none or it takes too long."""
        return self._run("retraction", self._plan_retraction, np.array(q, dtype=float),
                         float(height), self.speed if speed is None else float(speed))

    def homing(self, q: np.ndarray) -> JointTrajectory:
        """From `q` (at rest) to robot.q_home (module docstring). PlanningError when there
        is no safe way or it takes too long."""
        return self._run("homing", self._plan_homing, np.array(q, dtype=float))

    def _plan_retraction(self, robot: Robot, q: np.ndarray, height: float,
                         speed: float) -> JointTrajectory:
        return lift_retract(robot, self.scene, q, height=height, speed=speed)

    def _plan_homing(self, robot: Robot, q: np.ndarray) -> JointTrajectory:
        parts = []
        surf = self.scene.surface
        uv, h = surf.project(robot.fk(q)[:3, 3][None])
        rise = robot.tip_radius + self.clearance - float(h[0])
        if bool(surf.contains(uv, tol=0.0)[0]) and rise > 0:
            parts.append(lift_retract(robot, self.scene, q, height=rise, speed=self.speed))
            q = parts[-1].q[-1]
        if np.max(np.abs(q - robot.q_home)) > 0.0:
            try:
                parts.append(lift_transfer(robot, self.scene, q, robot.q_home, None))
            except RobotError as exc:
                try:
                    parts.append(joint_transfer(robot, self.scene, q, robot.q_home, None))
                except RobotError as exc2:
                    raise RobotError(f"{exc}; the joint line does not pass either: {exc2}") from exc2
        if not parts:
            raise RobotError("already at home: nothing to plan")
        return _joined(parts)

    # ---- off the caller's thread, within the timeout ----------------------------------
    def _run(self, what: str, plan: Callable[..., JointTrajectory], *args: Any) -> JointTrajectory:
        robot = self.robot.thread_copy()
        out: dict[str, Any] = {}

        def work() -> None:
            try:
                out["plan"] = plan(robot, *args)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
                out["error"] = exc

        worker = threading.Thread(target=work, name=f"planner-{what}", daemon=True)
        worker.start()
        worker.join(self.timeout)
        if worker.is_alive():
            raise PlanningError(f"{what}: the planner did not answer within {self.timeout:.2f} s "
                                "(wall time); nothing was sent and the arm holds")
        err = out.get("error")
        if isinstance(err, RobotError):
            raise PlanningError(f"{what}: no safe motion: {' '.join(str(err).split())}") from err
        if err is not None:
            raise err
        return out["plan"]


def at_period(traj: Any, period: float) -> np.ndarray:
    """Setpoints (M, nq) of a timed trajectory (`t`, `q`) one per `period` after its start
    (linear interpolation), the last one its end: what a MoveHandle streams."""
    t, q = np.asarray(traj.t, dtype=float), np.asarray(traj.q, dtype=float)
    m = max(1, int(np.ceil((t[-1] - t[0]) / period - 1e-9)))
    tk = np.minimum(t[0] + period * np.arange(1, m + 1), t[-1])
    out = np.column_stack([np.interp(tk, t, q[:, j]) for j in range(q.shape[1])])
    out[-1] = q[-1]
    return out


def _joined(parts: list[JointTrajectory]) -> JointTrajectory:
    """Trajectories that each end at rest where the next starts, as one (the joins'
    duplicate samples dropped, times continued)."""
    first = parts[0]
    t, keys = [first.t], ("q", "qd", "qdd", "tip", "uv", "phase")
    cols = {k: [getattr(first, k)] for k in keys}
    for p in parts[1:]:
        t.append(p.t[1:] - p.t[0] + t[-1][-1])
        for k in keys:
            cols[k].append(getattr(p, k)[1:])
    return dataclasses.replace(first, t=np.concatenate(t), **{k: np.concatenate(v) for k, v in cols.items()},
                               waypoints=np.vstack([p.waypoints for p in parts]))

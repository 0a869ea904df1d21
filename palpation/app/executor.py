"""`RobotExecutor`: the search loop's actions carried out by a robot through its adapter.

A probe or a plan arrives in the phantom chart (m). It is mapped to the scene chart
(uv_scene = uv / scale, see `palpation.app.session`), lifted to a timed joint
trajectory (`robots.lift_path`): a discrete probe is approach -> press to `depth`
-> retract over one point, a continuous plan is the planner's dense path pressed at
`depth` (approach and retract by the indentation only, so the tip stays on the
surface between plans). It is then streamed through the adapter (`hw_interfaces`,
any backend) at the servo rate on the adapter's clock.

Stiffness comes from what the robot MEASURED: the indentation is r - height of the
measured tip centre above the surface (r = tip radius) and the force is the
calibrated `measured_cf` along the surface normal. A discrete press gives the
least-squares line through force against indentation
(:func:`palpation.sensing.estimate_stiffness`); a continuous measurement is the
zero-intercept slope sum(delta f) / sum(delta^2) over `window` seconds of contact
around the tick where the executed path reaches the planner's sample (matched by arc
length), the indentation being nearly constant there. Points are reported where the
tip measured them, times on the adapter's clock since the executor was made.

A plan the IK cannot lift is reported "unreachable" (nothing moved); a safety stop
ends the action ("stopped"), the arm is re-enabled, and after `max_stops` stops the
session is ended (SessionError).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Optional

import numpy as np

from hw_interfaces import dry_run
from hw_interfaces.errors import SafetyStop
from robots import lift_path
from robots.errors import RobotError

from ..errors import PalpationError
from ..executor import Measurements
from ..sensing import estimate_stiffness
from ..trajectory import PlannedPath

__all__ = ["RobotExecutor", "ExecutorSettings", "SessionError"]


class SessionError(PalpationError):
    """The loop cannot go on (organ out of reach, repeated safety stops, no liftable plan)."""


@dataclass(frozen=True)
class ExecutorSettings:
    """How a robot carries out the loop's actions. Lengths m, speeds m/s, times s, forces N.

    depth: indentation. probe_speed: approach and retract speed of a probe.
    palpation_speed: tip speed along the organ on a continuous plan.
    approach_height: height above the surface where a probe starts and ends.
    window: averaging window of one continuous measurement. force_threshold: contact
    threshold of the stiffness fit. position_sd: sd of a measured point (the GP's
    input noise). max_stops: safety stops after which the session ends.
    """

    depth: float
    probe_speed: float
    palpation_speed: float
    approach_height: float = 0.005
    window: float = 0.3
    force_threshold: float = 0.08
    position_sd: float = 1e-4
    max_stops: int = 3


class RobotExecutor:
    """The Executor of a session: `arm` (a connected hw_interfaces adapter) on `robot`
    in `scene`, the phantom chart being the scene chart times `scale`, stiffness
    reported in phantom units (N/m divided by `stiffness_scale`)."""

    def __init__(self, arm: Any, robot: Any, scene: Any, scale: float, stiffness_scale: float,
                 settings: ExecutorSettings) -> None:
        self.arm, self.robot, self.scene = arm, robot, scene
        self.scale, self.stiffness_scale, self.settings = float(scale), float(stiffness_scale), settings
        self.r = robot.tip_radius
        self.q = np.array(robot.q_home, dtype=float)   # where the next lift starts
        self._t0 = arm.clock.now()
        self.q_chunks: list[np.ndarray] = []      # measured q of every executed trajectory
        self.t_chunks: list[np.ndarray] = []
        self.force_chunks: list[np.ndarray] = []  # |measured_cf force|
        self.path_chunks: list[np.ndarray] = []   # measured tip chart points in contact (scene)
        self.tip_chunks: list[np.ndarray] = []    # measured tip centres in contact (base)
        self.transfer_q: list[np.ndarray] = []    # move_jp setpoints between trajectories
        self.stops: list[str] = []
        self.missed = 0

    @property
    def time(self) -> float:
        """Robot time (s) since the executor was made (the adapter's clock)."""
        return float(self.arm.clock.now() - self._t0)

    # -- the Executor protocol
    def probe(self, point: np.ndarray) -> Measurements:
        uv_scene = np.asarray(point, dtype=float).reshape(2) / self.scale
        s = self.settings
        try:
            traj = lift_path(self.robot, self.scene, uv_scene[None], depth=s.depth,
                             approach_height=s.approach_height, speed=s.probe_speed, q0=self.q)
        except RobotError as e:
            return Measurements.empty(self.time, "unreachable", str(e))
        rep, stop = self._execute(traj)
        if rep is None:
            return Measurements.empty(self.time, "stopped", stop)
        uv, delta, f_n = self._contact(rep.tip, rep.wrench)
        c = delta > 0
        if c.sum() < 3:
            self.missed += 1
            return Measurements.empty(self.time, "missed", "no contact during the press")
        k = estimate_stiffness(delta[c], f_n[c], s.force_threshold)
        i = int(np.argmax(np.where(c, delta, -np.inf)))
        self.q = rep.q[-1]
        return Measurements(uv[i][None] * self.scale, np.array([k / self.stiffness_scale]),
                            np.array([s.position_sd]), np.array([rep.t[i] - self._t0]), self._duration(rep))

    def palpate(self, plan: PlannedPath) -> Measurements:
        s = self.settings
        surf = self.scene.surface
        path = np.clip(plan.dense / self.scale, 0.0, surf.extent)
        try:
            traj = lift_path(self.robot, self.scene, path, depth=s.depth, approach_height=0.0,
                             speed=s.palpation_speed, q0=self.q)
        except RobotError as e:
            return Measurements.empty(self.time, "unreachable", str(e))
        rep, stop = self._execute(traj)
        if rep is None:
            return Measurements.empty(self.time, "stopped", stop)
        # planned chart point and phase of each executed tick (tick k <-> traj time t0 + k T)
        tt = traj.t[0] + np.arange(rep.n_ticks) * self.arm.period
        phase = np.interp(tt, traj.t, traj.phase.astype(float))
        puv = np.column_stack([np.interp(tt, traj.t, traj.uv[:, j]) for j in range(2)])
        on = np.abs(phase - 1.0) < 1e-9
        s_tick = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(puv, axis=0), axis=1) * on[1:])])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.dense, axis=0), axis=1))])
        s_samp = np.interp(plan.times, plan.dense_times, cum) / self.scale
        uv, delta, f_n = self._contact(rep.tip, rep.wrench)
        half = 0.5 * s.window
        pts, vals, ts = [], [], []
        idx_on = np.flatnonzero(on)
        for sv in s_samp:
            j = idx_on[min(np.searchsorted(s_tick[idx_on], sv - 1e-12), len(idx_on) - 1)] if idx_on.size else 0
            w = on & (np.abs(tt - tt[j]) <= half) & (delta > 0)
            if w.sum() < 2:
                self.missed += 1
                continue
            d, f = delta[w], f_n[w]
            pts.append(uv[w].mean(axis=0) * self.scale)
            vals.append(float(d @ f / (d @ d)) / self.stiffness_scale)
            ts.append(rep.t[j] - self._t0)
        self.q = rep.q[-1]
        n = len(vals)
        return Measurements(np.array(pts).reshape(n, 2), np.array(vals), np.full(n, s.position_sd),
                            np.array(ts), self._duration(rep))

    # -- execution
    def _duration(self, rep: Any) -> float:
        return float(rep.t[-1] - rep.t[0]) if rep.n_ticks else 0.0

    def _contact(self, tip: np.ndarray, wrench: np.ndarray):
        surf = self.scene.surface
        uv, h = surf.project(tip)
        n = surf.normal(np.clip(uv, 0.0, surf.extent))
        delta = self.r - h
        f_n = np.einsum("ij,ij->i", wrench[:, :3], n)
        inside = np.asarray(surf.contains(uv, tol=0.0))
        return uv, np.where(inside, delta, -1.0), f_n

    def _execute(self, traj: Any) -> tuple[Optional[Any], str]:
        """Move to the trajectory's start (move_jp), stream it, keep the data.
        Returns (DryRunReport, "") or (None, cause) after a safety stop (the arm re-enabled)."""
        arm = self.arm
        traj = _trim_final_rest(traj)
        try:
            q_now, _ = arm.setpoint_js()
            if np.max(np.abs(q_now - traj.q[0])) > arm.safety.config.rest_deadband:
                h = arm.move_jp(traj.q[0])
                self.transfer_q.append(h.setpoints[::10])
                h.wait()
            rep = dry_run(arm, traj)
        except SafetyStop as e:
            cause = str(getattr(e, "cause", "safety"))
            self._stop(cause)
            return None, cause
        self._keep(rep)
        if rep.stop is not None:
            self._stop(rep.stop.cause)
            return None, str(rep.stop.cause)
        return rep, ""

    def _stop(self, cause: str) -> None:
        self.stops.append(cause)
        if len(self.stops) >= self.settings.max_stops:
            raise SessionError(f"{len(self.stops)} safety stops ({', '.join(self.stops)}): the loop is "
                               "stopped; check the depth, speed and force cap settings")
        self.arm.clock.sleep(0.5)
        self.arm.enable()

    def _keep(self, rep: Any) -> None:
        if rep.n_ticks == 0:
            return
        self.q_chunks.append(rep.q)
        self.t_chunks.append(rep.t)
        self.force_chunks.append(np.linalg.norm(rep.wrench[:, :3], axis=1))
        uv, delta, _ = self._contact(rep.tip, rep.wrench)
        c = delta > 0
        self.path_chunks.append(uv[c][::5])
        self.tip_chunks.append(rep.tip[c][::5])

    # -- summary figures
    def violations(self, every: int = 10) -> dict:
        """Joint-limit and collision checks of every executed sample (every `every`-th
        for the configuration and distance checks)."""
        robot, scene = self.robot, self.scene
        Q = np.vstack(self.q_chunks + self.transfer_q) if self.q_chunks else np.zeros((0, robot.nq))
        tol = 1e-5
        out_lim = int(np.sum(np.any((Q < robot.q_min - tol) | (Q > robot.q_max + tol), axis=1)))
        sub = Q[::every]
        cfg = sum(0 if robot.within_limits(q, tol=1e-6) else 1 for q in sub) if len(sub) else 0
        d = np.array([scene.min_distance(robot, q) for q in sub]) if len(sub) else np.array([np.inf])
        return {"joint_limit_violations": out_lim + int(cfg), "collision_violations": int(np.sum(d < 0.0)),
                "margin_intrusions": int(np.sum(d < scene.margin)),
                "min_clearance_m": float(d.min()) if d.size else None,
                "checked_samples": int(len(sub))}


def _trim_final_rest(traj: Any, keep: int = 5) -> Any:
    """The trajectory without its trailing samples at rest (lift_path ends with up to
    ~2 s standing still at the final configuration), `keep` samples kept."""
    moving = np.flatnonzero(np.max(np.abs(traj.q - traj.q[-1]), axis=1) > 1e-12)
    end = (int(moving[-1]) + 1 + keep) if moving.size else keep
    if end >= len(traj.t):
        return traj
    return replace(traj, t=traj.t[:end], q=traj.q[:end], qd=traj.qd[:end], qdd=traj.qdd[:end],
                   tip=traj.tip[:end], uv=traj.uv[:end], phase=traj.phase[:end])

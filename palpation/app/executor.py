"""`RobotExecutor`: the search loop's actions carried out by a robot through its adapter.

A probe or a plan arrives in the phantom chart (m). It is mapped to the scene chart
(uv_scene = uv / scale, see `palpation.app.session`), lifted to a timed joint
trajectory (`robots.lift_path`) and streamed through the adapter (`hw_interfaces`,
any backend) at the servo rate on the adapter's clock.

Guarded probe (discrete): approach from `approach_height`, press along the surface
normal towards `depth_limit` at `press_speed`, until the measured normal force reaches
`force_target` (a `hw_interfaces.guards.ForceGuard`: the stream ends, the arm holds)
or the depth limit, whichever comes first; then a planned retraction up the tool axis
(`hw_interfaces.retract`). Stiffness: the least-squares line through force against
indentation over the loading curve (:func:`palpation.sensing.stiffness_fit`, with its
standard error), the indentation being r - height of the MEASURED tip centre above the
surface (r = tip radius) and the force the calibrated `measured_cf` along the normal.
`press_speed` is sized so that the guard's bound (docs/hardware.md, "Force guard and
recovery") keeps the force under the cap for tissue up to `k_max` N/m.

Continuous: the planner's dense path pressed at `depth`, with a depth admittance
(`hw_interfaces.guards.DepthAdmittance`, 0.1 (m/s)/N) that eases the tip off along the
normal where the force exceeds `force_target`. A plan ends at rest, still pressed in.
The next plan, which the loop starts where this one ended, continues from there in
contact: no retraction, no approach, the admittance's offset carried over, so the
command is continuous across the two (the robot pays only the slowing down and
speeding up between plans). A plan that starts anywhere else, and any probe, first
lifts the tip off (`hw_interfaces.retract` up the tool axis to `approach_height`), and
then approaches by the indentation; `lift_off()` ends a search the same way. A measurement is the
zero-intercept slope sum(delta f) / sum(delta^2) over `window` seconds of contact
around the tick where the executed path reaches the planner's sample (matched by arc
length). Points are reported where the tip measured them, times on the adapter's clock.

Transfers: between probe tops a hover above the organ (`robots.transfer.lift_hover`);
to any other start (from home, to a plan that does not continue the last) a planned move on the tip's
straight line (`robots.transfer.lift_transfer`, IK with the collision dampers, checked
not to dip into the tissue), at `transfer_speed` when it starts near the organ, else as
fast as half the joint limits allow. Both stream through the safety layer's checks; a
transfer that cannot be planned makes the action "unreachable" (nothing moved).

Stops: a plan the IK cannot lift is "unreachable" (nothing moved). A safety stop ends
the action, never the search: `hw_interfaces.retract` re-arms the arm (`enable()`,
into recovery while the force is still over the cap), plans the retraction up the
tool axis off the servo tick and streams it through the checks, and the action is
reported "stopped" with what it measured before the stop. When there is no safe
retraction (the arm then holds, and a NoSafeRetraction event is logged), or after
`max_stops` stops, the action is "aborted": the loop ends, the search keeps its data.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Optional

import numpy as np

from hw_interfaces import dry_run, retract
from hw_interfaces.dryrun import stream_start
from hw_interfaces.errors import HardwareError, SafetyStop
from hw_interfaces.guards import DepthAdmittance, ForceGuard
from robots import lift_path
from robots.errors import RobotError
from robots.transfer import lift_hover, lift_transfer

from ..errors import PalpationError
from ..executor import Measurements
from ..sensing import stiffness_fit
from ..trajectory import PlannedPath

__all__ = ["RobotExecutor", "ExecutorSettings", "SessionError"]


class SessionError(PalpationError):
    """The loop cannot go on (organ out of reach, repeated safety stops, no liftable plan)."""


@dataclass(frozen=True)
class ExecutorSettings:
    """How a robot carries out the loop's actions. Lengths m, speeds m/s, times s, forces N.

    depth: indentation of continuous palpation (and of an unguarded probe).
    depth_limit: the deepest a guarded probe presses. force_target: the guard's target
    (a probe stops there, a path eases off above it). guarded: False is the fixed-depth
    probe (press to `depth`, no guard), kept as the reference of the guarded one.
    probe_speed: approach and retract of a probe. press_speed: the guarded press.
    transfer_speed: the hover between probes, `approach_height` above the organ.
    palpation_speed: tip speed along the organ on a continuous plan. admittance: (m/s)/N
    of the depth admittance. approach_height: above the surface, where a probe starts
    and ends and how far a recovery retracts. window: averaging window of one continuous
    measurement. force_threshold: contact threshold of the stiffness fit. position_sd:
    sd of a measured point (the GP's input noise). max_stops: safety stops after which
    the search ends.
    """

    depth: float
    depth_limit: float
    force_target: float
    probe_speed: float
    press_speed: float
    palpation_speed: float
    transfer_speed: float = 0.02
    guarded: bool = True
    admittance: float = 0.1
    approach_height: float = 0.005
    window: float = 0.3
    force_threshold: float = 0.08
    position_sd: float = 1e-4
    max_stops: int = 10


def press_speed(force_cap: float, force_target: float, k_max: float, period: float, lag: float,
                sensor_sd: float, v_max: float) -> float:
    """The fastest press (m/s, at most v_max) for which the guard's bound
    f_target + k_max v (period + lag) + 4 sensor_sd stays at or under the force cap."""
    room = force_cap - force_target - 4.0 * sensor_sd
    if room <= 0:
        raise SessionError(f"force target {force_target:.2f} N plus 4 sd of sensor noise ({sensor_sd:.3f} N) "
                           f"leaves no room under the cap {force_cap:.2f} N; lower the target")
    return float(min(v_max, room / (k_max * (period + lag))))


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
        self.stops: list[str] = []
        self.fit_se: list[float] = []             # standard errors of the probes' stiffness fits (N/m)
        self.missed = 0
        self._held: Optional[_Held] = None       # the tip pressed in at rest at a plan's end

    @property
    def time(self) -> float:
        """Robot time (s) since the executor was made (the adapter's clock)."""
        return float(self.arm.clock.now() - self._t0)

    # -- the Executor protocol
    def _hover_to(self, uv_scene: np.ndarray) -> tuple[str, str]:
        """From a probe top, hover to the one above `uv_scene` (robots.transfer)."""
        s = self.settings
        surf = self.scene.surface
        uv_now, h = surf.project(self.robot.fk(self.q)[:3, 3][None])
        at_top = abs(float(h[0]) - (self.r + s.approach_height)) < 1e-3 and bool(surf.contains(uv_now, tol=0.0)[0])
        if not at_top or np.linalg.norm(uv_now[0] - uv_scene) < 2e-4:
            return "ok", ""                       # from home (a joint move), or already there
        try:
            hover = lift_hover(self.robot, self.scene, np.vstack([uv_now[0], uv_scene]), s.approach_height,
                               s.transfer_speed, q0=self.q)
        except RobotError as e:
            return "unreachable", str(e)
        rep, status, reason = self._execute(hover)
        return status, reason

    def lift_off(self) -> tuple[str, str]:
        """Lift the tip off the tissue if a plan left it pressed in (`_retract`, to
        `approach_height`); ("ok", "") when there is nothing to lift. The session calls
        it when the search ends."""
        if self._held is None:
            return "ok", ""
        self._held = None
        return self._retract()

    def probe(self, point: np.ndarray) -> Measurements:
        uv_scene = np.asarray(point, dtype=float).reshape(2) / self.scale
        s = self.settings
        depth = s.depth_limit if s.guarded else s.depth
        status, reason = self.lift_off()
        if status != "ok":
            return Measurements.empty(self.time, status, reason)
        status, reason = self._hover_to(uv_scene)
        if status != "ok":
            return Measurements.empty(self.time, status, reason)
        try:
            traj = trim_final_rest(lift_path(
                self.robot, self.scene, uv_scene[None], depth=depth, approach_height=s.approach_height,
                speed=s.probe_speed, approach_speed=s.press_speed if s.guarded else s.probe_speed, q0=self.q))
        except RobotError as e:
            return Measurements.empty(self.time, "unreachable", str(e))
        guard = None
        if s.guarded:
            n = self.scene.surface.normal(uv_scene[None])[0]
            guard = ForceGuard(n, s.force_target, active=traj.mask("approach"))
        rep, status, reason = self._execute(traj, guard)
        if status == "ok" and rep.guard_tripped:
            status, reason = self._retract()
        if rep is None or rep.n_ticks == 0:
            return Measurements.empty(self.time, status if status != "ok" else "missed", reason)
        uv, delta, f_n = self._contact(rep.tip, rep.wrench)
        i = int(np.argmax(delta))
        load = np.arange(len(delta)) <= i          # the loading curve: up to the deepest sample
        c = load & (delta > 0)
        if c.sum() < 3:
            self.missed += 1
            return Measurements.empty(self.time, status if status != "ok" else "missed",
                                      reason or "no contact during the press")
        k, se = stiffness_fit(delta[c], f_n[c], s.force_threshold)
        self.fit_se.append(se)
        return Measurements(uv[i][None] * self.scale, np.array([k / self.stiffness_scale]),
                            np.array([s.position_sd]), np.array([rep.t[i] - self._t0]),
                            self._duration(rep), status, reason)

    def palpate(self, plan: PlannedPath) -> Measurements:
        s = self.settings
        surf = self.scene.surface
        path = np.clip(plan.dense / self.scale, 0.0, surf.extent)
        held = self._held
        go_on = held is not None and len(path) > 1 and float(np.linalg.norm(path[0] - held.uv)) < _CONTINUE
        if held is not None and not go_on:
            status, reason = self.lift_off()
            if status != "ok":
                return Measurements.empty(self.time, status, reason)
        try:
            traj = trim_final_rest(lift_path(self.robot, self.scene, path, depth=s.depth, approach_height=0.0,
                                              speed=s.palpation_speed, q0=held.q if go_on else self.q,
                                              approach=not go_on, retract=False))
            guard = DepthAdmittance(self.robot, traj.q, surf.normal(np.clip(traj.uv, 0.0, surf.extent)),
                                    s.force_target, s.admittance, max_offset=s.depth,
                                    max_rate=s.palpation_speed, offset0=held.offset if go_on else 0.0)
        except (RobotError, HardwareError) as e:
            return Measurements.empty(self.time, "unreachable", str(e))
        self._held = None
        rep, status, reason = self._execute(traj, guard)
        if status == "ok":                             # completed (the admittance never ends a stream)
            self._held = _Held(traj.uv[-1].copy(), traj.q[-1].copy(), guard.offset)
        if rep is None or rep.n_ticks == 0:
            return Measurements.empty(self.time, status, reason)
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
            if not idx_on.size or sv > s_tick[idx_on[-1]] + 1e-9 and not rep.completed:
                break                                  # the stream ended (a stop) before this sample
            j = idx_on[min(np.searchsorted(s_tick[idx_on], sv - 1e-12), len(idx_on) - 1)]
            w = on & (np.abs(tt - tt[j]) <= half) & (delta > 0)
            if w.sum() < 2:
                self.missed += 1
                continue
            d, f = delta[w], f_n[w]
            pts.append(uv[w].mean(axis=0) * self.scale)
            vals.append(float(d @ f / (d @ d)) / self.stiffness_scale)
            ts.append(rep.t[j] - self._t0)
        n = len(vals)
        return Measurements(np.array(pts).reshape(n, 2), np.array(vals), np.full(n, s.position_sd),
                            np.array(ts), self._duration(rep), status, reason)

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

    def _execute(self, traj: Any, guard: Any = None) -> tuple[Optional[Any], str, str]:
        """Transfer to the stream's start (`_transfer`; `stream_start`: traj.q[0], plus the
        guard's carried offset), stream it (with `guard`), keep the data. Returns
        (DryRunReport or None, status, reason): "ok", "unreachable" (no safe transfer,
        nothing moved), or after a safety stop the recovery's "stopped" / "aborted" (the
        report then holds what ran before the stop)."""
        arm = self.arm
        rep = None
        q_start = stream_start(traj.q[0], guard)
        try:
            q_now, _ = arm.setpoint_js()
            if np.max(np.abs(q_now - q_start)) > arm.safety.config.rest_deadband:
                status, reason = self._transfer(q_now, q_start)
                if status != "ok":
                    return None, status, reason
            if arm.log is not None:   # the plan, a line in Foxglove's 3-D panel (replaced by the next)
                a = arm.spec.arm_name
                arm.log.scene_path(arm.clock.now(), f"/{a}/planned_path", traj.tip, f"{a}_base")
            rep = dry_run(arm, traj, guard=guard)
        except SafetyStop as e:
            return None, *self._recover(str(getattr(e, "cause", "safety")))
        self._keep(rep)
        if rep.n_ticks:
            self.q = np.array(rep.q_cmd[-1])
        if rep.stop is not None:
            return rep, *self._recover(str(rep.stop.cause))
        return rep, "ok", ""

    def _transfer(self, q0: np.ndarray, q1: np.ndarray) -> tuple[str, str]:
        """A planned move from the setpoint `q0` to `q1` (robots.transfer.lift_transfer),
        streamed through the checks: at `transfer_speed` when it starts near the organ
        (within approach_height + 1 mm of the probe tops' height), else as fast as half
        the joint limits allow. "unreachable" when it cannot be planned."""
        s = self.settings
        _, h = self.scene.surface.project(self.robot.fk(q0)[:3, 3][None])
        near = float(h[0]) <= self.r + s.approach_height + 1e-3
        try:
            tr = lift_transfer(self.robot, self.scene, q0, q1, s.transfer_speed if near else None)
        except RobotError as e:
            return "unreachable", f"no safe transfer to the action's start: {' '.join(str(e).split())}"
        rep = dry_run(self.arm, tr)
        self._keep(rep)
        if rep.stop is not None:
            return self._recover(str(rep.stop.cause))
        self.q = np.array(rep.q_cmd[-1])
        return "ok", ""

    def _recover(self, cause: str) -> tuple[str, str]:
        """After a safety stop: the planned retraction (`_retract`), re-armed first."""
        self.stops.append(cause)
        if len(self.stops) > self.settings.max_stops:
            return "aborted", (f"{len(self.stops)} safety stops (last: {cause}); the search ends: check "
                               "the depth, speed and force cap settings")
        status, reason = self._retract()
        return ("stopped", f"safety stop: {cause}; retracted and re-armed") if status == "ok" else (status, reason)

    def _retract(self) -> tuple[str, str]:
        """A planned retraction up the tool axis (hw_interfaces.retract; re-armed first after
        a stop) from the last setpoint to the probe tops' height (`approach_height` above
        the surface; at least 0.5 mm). "aborted" when there is none: the arm holds and the
        NoSafeRetraction event says why."""
        q_hold = self.arm.safety.setpoint[0]
        q_hold = self.q if q_hold is None else q_hold
        _, h = self.scene.surface.project(self.robot.fk(q_hold)[:3, 3][None])
        height = max(5e-4, self.r + self.settings.approach_height - float(h[0]))
        try:
            rep = retract(self.arm, height, speed=self.settings.probe_speed)
        except HardwareError as e:
            return "aborted", " ".join(str(e).split())
        self._keep(rep)
        self.q = np.array(rep.q_cmd[-1])
        return "ok", ""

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
        if self.arm.log is not None:   # what ran, kept beside the earlier paths in the log's scene
            a = self.arm.spec.arm_name
            self.arm.log.scene_path(self.arm.clock.now(), f"/{a}/executed_path", rep.tip, f"{a}_base", keep=True)

    # -- summary figures
    def violations(self, every: int = 10) -> dict:
        """Joint-limit and collision checks of every executed sample (every `every`-th
        for the configuration and distance checks)."""
        robot, scene = self.robot, self.scene
        Q = np.vstack(self.q_chunks) if self.q_chunks else np.zeros((0, robot.nq))
        tol = 1e-5
        out_lim = int(np.sum(np.any((Q < robot.q_min - tol) | (Q > robot.q_max + tol), axis=1)))
        sub = Q[::every]
        cfg = sum(0 if robot.within_limits(q, tol=1e-6) else 1 for q in sub) if len(sub) else 0
        d = np.array([scene.min_distance(robot, q) for q in sub]) if len(sub) else np.array([np.inf])
        return {"joint_limit_violations": out_lim + int(cfg), "collision_violations": int(np.sum(d < 0.0)),
                "margin_intrusions": int(np.sum(d < scene.margin)),
                "min_clearance_m": float(d.min()) if d.size else None,
                "checked_samples": int(len(sub))}


_CONTINUE = 1e-5   # m (scene chart): a plan starting this close to where the last one ended continues it


@dataclass(frozen=True)
class _Held:
    """The tip at rest, pressed in, where a completed plan ended: its chart point (m,
    scene chart), the plan's last configuration (rad, without the offset) and the
    admittance's last offset (m)."""

    uv: np.ndarray
    q: np.ndarray
    offset: float


def trim_final_rest(traj: Any, keep: int = 5) -> Any:
    """The trajectory without its trailing samples at rest (lift_path ends with up to
    ~2 s standing still at the final configuration), `keep` samples kept."""
    moving = np.flatnonzero(np.max(np.abs(traj.q - traj.q[-1]), axis=1) > 1e-12)
    end = (int(moving[-1]) + 1 + keep) if moving.size else keep
    if end >= len(traj.t):
        return traj
    return replace(traj, t=traj.t[:end], q=traj.q[:end], qd=traj.qd[:end], qdd=traj.qdd[:end],
                   tip=traj.tip[:end], uv=traj.uv[:end], phase=traj.phase[:end])

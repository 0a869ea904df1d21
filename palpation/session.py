"""The closed loop with a robot in it: plan -> lift -> execute -> measure -> GP update -> re-plan.

    from palpation.session import run_session
    res = run_session(robot="dvrk_psm", budget=60, out="runs")   # -> SessionResult
    res.summary["recall"], res.run_dir

One turn of the loop (DESIGN.md, "The flow of one search"):

1. plan, in the phantom's chart (metres): discrete mode picks the acquisition's best
   reachable candidate; continuous mode plans a CE-optimised Dubins path over the
   normalised acquisition map (:class:`palpation.trajectory.TrajectoryPlanner`);
2. lift the chart path to a timed joint trajectory (`robots.lift_path`): a discrete
   probe is approach -> press to `depth` -> retract over one point; a continuous plan
   is the planner's dense path pressed at `depth` (approach and retract by the
   indentation only, so the tip stays on the surface between plans);
3. execute it through the platform adapter (`hw_interfaces.connect`, simulated backend
   by default, MCAP log in the run directory), streaming at the servo rate on the
   adapter's clock (the simulated clock runs faster than real time);
4. stiffness from what the robot MEASURED: the indentation is r - height of the
   measured tip centre (`measured_cp` projected on the surface, r = tip radius) and the
   force is the calibrated `measured_cf` along the surface normal. A discrete press
   gives the least-squares line through force vs indentation
   (:func:`palpation.sensing.estimate_stiffness`); a continuous measurement is the
   zero-intercept slope sum(delta f) / sum(delta^2) over `window` seconds of contact
   around the tick where the executed path reaches the planner's sample (matched by
   arc length along the path), the indentation being nearly constant there;
5. GP update with that value at the measured chart point
   (:meth:`palpation.search.SearchState.record`), then re-plan.

Chart mapping. The scene's organ chart may be smaller than the phantom (the IREP's
patch is 0.02 x 0.02 m, the bundled phantom 0.078 x 0.084 m). The phantom chart is
mapped onto the scene chart by one uniform scale s = max(1, u_ph / u_scene,
v_ph / v_scene) (u_scene, v_scene: the robot's default patch): the scene chart is
built with extent (u_ph / s, v_ph / s) and uv_scene = uv_phantom / s. The tissue the
simulated backend touches is :class:`ScaledTissue`, stiffness_at(uv_scene) =
phantom.stiffness_at(s * uv_scene) in N/m. Planning, the GP and all reported
positions stay in the phantom chart; the executed path length is reported on the organ.

Reachability. Before anything is planned, the IK probes a grid of chart cells
(:mod:`palpation.reachability`); cells the robot cannot press (or only through a
collision) become a restricted :class:`palpation.obstacles.Mask` for the planner and
are excluded from the discrete candidates. No reachable cell at all is an error
(the organ is out of reach).

This module is the application layer: it imports `robots` and `hw_interfaces`.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import ConfigError, PalpationError
from .phantom import BUNDLED, Phantom
from .search import SearchResult, SearchState, prepare_search, search_result
from .settings import Settings

__all__ = ["SessionError", "SessionResult", "ScaledTissue", "run_session", "load_phantom",
           "build_scene", "default_depth", "SESSION_PLANNER", "ROBOT_SPEED"]

#: Planner defaults of a robot session (phantom chart): faster primitives and one
#: measurement every 2 s of plan, i.e. samples up to 16 mm apart, which reached recall
#: >= 0.9 at 60 measurements on the bundled phantom (1 Hz at 5 mm/s: about 0.5).
SESSION_PLANNER: dict[str, float] = {"v_min": 1e-3, "v_max": 0.012, "w_max": 1.5, "measure_rate": 0.5}
#: Search defaults of a robot session: GP noise sd (relative units) for measured values.
SESSION_SEARCH: dict[str, Any] = {"noise_sd": 0.03, "position_sd": 1e-4}
#: Tip speed (m/s) along the organ when executing a continuous plan, per robot.
ROBOT_SPEED = {"ur5": 0.015, "dvrk_psm": 0.010, "irep": 0.005}
#: Speed (m/s) of a discrete probe's approach and retract.
PROBE_SPEED = {"ur5": 0.01, "dvrk_psm": 0.01, "irep": 0.004}
MAX_STOPS = 3


class SessionError(PalpationError):
    """The loop cannot go on (organ out of reach, repeated safety stops, no liftable plan)."""


class ScaledTissue:
    """The phantom seen through the scene chart: stiffness_at(uv_scene) =
    phantom.stiffness_at(scale * uv_scene), N/m (the sim backend's tissue)."""

    def __init__(self, phantom: Phantom, scale: float) -> None:
        self.phantom = phantom
        self.scale = float(scale)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return self.phantom.stiffness_at(np.atleast_2d(uv) * self.scale)


@dataclass
class SessionResult:
    """A finished session: the search result (phantom chart), the summary figures, the
    executed data (`executed`: arrays, see `_Executor`), the run directory (or None)."""

    search: SearchResult
    summary: dict
    settings: Settings
    executed: dict
    reach_ok: np.ndarray
    scale: float
    run_dir: Path | None = None
    files: dict = field(default_factory=dict)


# ---------------------------------------------------------------------- set-up
def load_phantom(spec: str | Path | Phantom) -> Phantom:
    """A bundled phantom by name, or a CSV map (columns x_mm, y_mm, stiffness)."""
    if isinstance(spec, Phantom):
        return spec
    s = str(spec)
    if s in BUNDLED:
        return Phantom.load(s)
    p = Path(s)
    if p.is_file():
        return Phantom.from_csv(p)
    raise ConfigError(f"phantom {s!r} is neither a bundled phantom ({', '.join(BUNDLED)}) nor an "
                      "existing CSV file (columns x_mm, y_mm, stiffness)")


def default_depth(robot, phantom: Phantom) -> float:
    """Indentation (m): min(3 mm, 0.6 x force cap / the phantom's largest stiffness),
    so that the stiffest spot is pressed with at most 60 % of the robot's force cap."""
    k_max = float(phantom.values.max()) * phantom.stiffness_scale
    return float(min(0.003, 0.6 * robot.force_cap / max(k_max, 1e-9)))


def build_scene(robot, phantom_extent: tuple[float, float], organ_offset=(0.0, 0.0, 0.0),
                margin: float | None = None):
    """(scene, scale): the robot's default scene with the organ chart sized to the
    phantom by the uniform scale (module docstring), shifted by `organ_offset` (m, base)."""
    from robots import FlatSurface, Scene

    kw = {} if margin is None else {"margin": margin}
    ref = Scene.default(robot, **kw).surface.extent
    ext = np.asarray(phantom_extent, dtype=float)
    scale = float(max(1.0, ext[0] / ref[0], ext[1] / ref[1]))
    scene = Scene.default(robot, extent=(ext[0] / scale, ext[1] / scale), **kw)
    off = np.asarray(organ_offset, dtype=float)
    if np.any(off != 0):
        T = scene.surface.origin.copy()
        T[:3, 3] += off
        scene = Scene(FlatSurface(T, scene.surface.extent), scene.obstacles, margin=scene.margin)
    return scene, scale


def _planner_kwargs(opts: dict, tip_radius: float, obstacles: list) -> dict:
    from .cem import CEMOptions
    from .dubins import UnicycleModel

    o = {**SESSION_PLANNER, **opts}
    model = UnicycleModel(n_primitives=int(o.get("n_primitives", 5)), duration=float(o.get("primitive_duration", 1.0)),
                          v_bounds=(o["v_min"], o["v_max"]), w_bounds=(-o["w_max"], o["w_max"]))
    cem = {k: int(o[k]) for k in ("n_samples", "n_iterations", "n_components") if k in o}
    return {"model": model, "cem": CEMOptions(**cem) if cem else None, "measure_rate": o["measure_rate"],
            "obstacles": tuple(obstacles), "tip_radius": tip_radius}


# ---------------------------------------------------------------------- execution
class _Executor:
    """Runs lifted trajectories on the adapter and turns measured data into stiffness."""

    def __init__(self, arm, robot, scene, scale: float, depth: float, settings: Settings) -> None:
        self.arm, self.robot, self.scene, self.scale = arm, robot, scene, scale
        self.depth, self.settings = depth, settings
        self.r = robot.tip_radius
        self.q_chunks: list[np.ndarray] = []      # measured q of every executed trajectory
        self.t_chunks: list[np.ndarray] = []
        self.force_chunks: list[np.ndarray] = []  # |measured_cf force|
        self.path_chunks: list[np.ndarray] = []   # measured tip chart points in contact (scene)
        self.tip_chunks: list[np.ndarray] = []    # measured tip centres in contact (base)
        self.transfer_q: list[np.ndarray] = []    # move_jp setpoints between trajectories
        self.stops: list[str] = []
        self.missed = 0

    def _contact(self, tip: np.ndarray, wrench: np.ndarray):
        surf = self.scene.surface
        uv, h = surf.project(tip)
        n = surf.normal(np.clip(uv, 0.0, surf.extent))
        delta = self.r - h
        f_n = np.einsum("ij,ij->i", wrench[:, :3], n)
        inside = np.asarray(surf.contains(uv, tol=0.0))
        return uv, np.where(inside, delta, -1.0), f_n

    def execute(self, traj):
        """Move to the trajectory's start (move_jp), stream it, keep the data.
        Returns the DryRunReport, or None after a safety stop (the arm re-enabled)."""
        from hw_interfaces import dry_run
        from hw_interfaces.errors import SafetyStop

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
            rep = None
            self._stop(str(getattr(e, "cause", "safety")))
            return None
        self._keep(rep)
        if rep.stop is not None:
            self._stop(rep.stop.cause)
            return None
        return rep

    def _stop(self, cause: str) -> None:
        self.stops.append(cause)
        if len(self.stops) >= MAX_STOPS:
            raise SessionError(f"{len(self.stops)} safety stops ({', '.join(self.stops)}): the loop is "
                               "stopped; check the depth, speed and force cap settings")
        self.arm.clock.sleep(0.5)
        self.arm.enable()

    def _keep(self, rep) -> None:
        if rep.n_ticks == 0:
            return
        self.q_chunks.append(rep.q)
        self.t_chunks.append(rep.t)
        self.force_chunks.append(np.linalg.norm(rep.wrench[:, :3], axis=1))
        uv, delta, _ = self._contact(rep.tip, rep.wrench)
        c = delta > 0
        self.path_chunks.append(uv[c][::5])
        self.tip_chunks.append(rep.tip[c][::5])

    # -- one discrete probe
    def probe(self, uv_scene: np.ndarray, q0: np.ndarray):
        """(k N/m, measured uv (scene), q at the bottom) of one press at uv_scene, or None."""
        from robots import lift_path
        from .sensing import estimate_stiffness

        name = self.robot.name
        traj = lift_path(self.robot, self.scene, uv_scene[None], depth=self.depth,
                         approach_height=self.settings.approach_height,
                         speed=self.settings.speed or PROBE_SPEED.get(name, 0.005), q0=q0)
        rep = self.execute(traj)
        if rep is None:
            return None
        uv, delta, f_n = self._contact(rep.tip, rep.wrench)
        c = delta > 0
        if c.sum() < 3:
            self.missed += 1
            return None
        k = estimate_stiffness(delta[c], f_n[c], self.settings.force_threshold)
        i = int(np.argmax(np.where(c, delta, -np.inf)))
        return k, uv[i], rep.q[-1]

    # -- one continuous plan
    def palpate(self, plan, q0: np.ndarray):
        """[(k N/m, measured uv (scene)) per plan sample] along the executed plan, or None."""
        from robots import lift_path

        surf = self.scene.surface
        path = np.clip(plan.dense / self.scale, 0.0, surf.extent)
        speed = self.settings.speed or ROBOT_SPEED.get(self.robot.name, 0.005)
        traj = lift_path(self.robot, self.scene, path, depth=self.depth, approach_height=0.0,
                         speed=speed, q0=q0)
        rep = self.execute(traj)
        if rep is None:
            return None
        # planned chart point and phase of each executed tick (tick k <-> traj time t0 + k T)
        tt = traj.t[0] + np.arange(rep.n_ticks) * self.arm.period
        phase = np.interp(tt, traj.t, traj.phase.astype(float))
        puv = np.column_stack([np.interp(tt, traj.t, traj.uv[:, j]) for j in range(2)])
        on = np.abs(phase - 1.0) < 1e-9
        s_tick = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(puv, axis=0), axis=1) * on[1:])])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.dense, axis=0), axis=1))])
        s_samp = np.interp(plan.times, plan.dense_times, cum) / self.scale
        uv, delta, f_n = self._contact(rep.tip, rep.wrench)
        half = 0.5 * self.settings.window
        out = []
        idx_on = np.flatnonzero(on)
        for s in s_samp:
            j = idx_on[min(np.searchsorted(s_tick[idx_on], s - 1e-12), len(idx_on) - 1)] if idx_on.size else 0
            w = on & (np.abs(tt - tt[j]) <= half) & (delta > 0)
            if w.sum() < 2:
                self.missed += 1
                out.append(None)
                continue
            d, f = delta[w], f_n[w]
            out.append((float(d @ f / (d @ d)), uv[w].mean(axis=0)))
        return out, rep.q[-1]

    # -- summary figures
    def violations(self, every: int = 10) -> dict:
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


def _trim_final_rest(traj, keep: int = 5):
    """The trajectory without its trailing samples at rest (lift_path ends with up to
    ~2 s standing still at the final configuration), `keep` samples kept."""
    from dataclasses import replace

    moving = np.flatnonzero(np.max(np.abs(traj.q - traj.q[-1]), axis=1) > 1e-12)
    end = (int(moving[-1]) + 1 + keep) if moving.size else keep
    if end >= len(traj.t):
        return traj
    return replace(traj, t=traj.t[:end], q=traj.q[:end], qd=traj.qd[:end], qdd=traj.qdd[:end],
                   tip=traj.tip[:end], uv=traj.uv[:end], phase=traj.phase[:end])


# ---------------------------------------------------------------------- the loop
def run_session(settings: Settings | None = None, phantom: Phantom | None = None,
                out: str | Path | None = None, progress: bool = False,
                callback: Callable[[SearchState], None] | None = None, **kw: Any) -> SessionResult:
    """Run the closed loop (module docstring) and, if `out` is given, write the run
    directory out/<id>/ (palpation.report.write_session).

    settings: a Settings, or keyword settings (robot=, algorithm=, mode=, budget=, ...).
    phantom: the phantom to touch (default: settings.phantom).
    Raises SessionError (out of reach, repeated safety stops), ConfigError (settings),
    robots / hw_interfaces errors for model or hardware faults.
    """
    from robots import load_robot
    from robots.errors import RobotError
    from hw_interfaces import connect

    if settings is None:
        settings = Settings(**kw)
    elif kw:
        settings = Settings.from_dict(settings.as_dict(), **kw)
    wall0 = time.perf_counter()
    ph = load_phantom(phantom if phantom is not None else settings.phantom)
    robot = load_robot(settings.robot)
    scene, scale = build_scene(robot, ph.extent, settings.organ_offset, settings.margin)
    depth = settings.depth if settings.depth is not None else default_depth(robot, ph)

    from .reachability import probe_reachability
    reach = probe_reachability(robot, scene, depth, settings.reach_grid)
    if not reach.ok.any():
        first = next(iter(reach.reasons.values()), "")
        raise SessionError(f"the organ is out of reach of the {robot.name}: none of the {reach.ok.size} probe "
                           f"points of the chart can be pressed {depth * 1e3:.1f} mm deep ({first.split(':')[0]}); "
                           "move the organ closer (organ_offset) or use another robot")
    mask = reach.mask(scale)

    search_opts = {**SESSION_SEARCH, **settings.search}
    search_opts["depth"] = depth
    if callback is not None or progress:
        search_opts["callback"] = _callbacks(callback, _progress(settings.budget) if progress else None)
    if mask is not None and settings.mode == "continuous":
        search_opts["obstacles"] = (mask,)
    search_opts["tip_radius"] = robot.tip_radius * scale
    state, start = prepare_search(ph, settings.algorithm, settings.mode, settings.budget, settings.seed,
                                  **search_opts)
    run_dir = None
    if out is not None:
        from .report import new_run_dir
        run_dir = new_run_dir(out, f"{robot.name}-{settings.algorithm}-{settings.mode}")
    log = None if run_dir is None else run_dir / "log.mcap"
    tissue = ScaledTissue(ph, scale)
    allowed = _allowed_candidates(state, mask)
    with connect(robot.name, backend=settings.backend, tissue=tissue, scene=scene, robot=robot,
                 seed=settings.seed, log=log) as arm:
        ex = _Executor(arm, robot, scene, scale, depth, settings)
        try:
            if settings.mode == "discrete":
                _discrete(state, ex, start, allowed, robot.q_home, RobotError)
            else:
                _continuous(state, ex, start, allowed, robot.q_home, RobotError)
        finally:
            sim_time = arm.clock.now()
            events = [str(getattr(e, "cause", e)) for e in arm.safety.events]
            max_force = float(arm.safety.max_force)
    path = np.vstack(ex.path_chunks) * scale if settings.mode == "continuous" and ex.path_chunks else None
    res = search_result(state, path=path)
    viol = ex.violations()
    on_organ = [np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in ex.path_chunks if len(p) > 1]
    summary = {
        "robot": robot.name, "backend": settings.backend, "algorithm": settings.algorithm,
        "mode": settings.mode, "phantom": ph.name, "measurements": int(state.n),
        "recall": float(res.recall[-1]), "precision": float(res.precision[-1]), "f1": float(res.f1),
        "true_regions": int(res.truth.sum()), "found_regions": int(res.found.sum()),
        "path_length_m": float(np.sum(on_organ)) if settings.mode == "continuous" else 0.0,
        "chart_scale": scale, "depth_m": depth, "duration_s": float(sim_time),
        "wall_time_s": float(time.perf_counter() - wall0),
        "max_force_N": max_force, "force_cap_N": float(robot.force_cap),
        "safety_events": events, "n_safety_events": len(events),
        "reachable_fraction": reach.fraction, "missed_measurements": ex.missed, **viol,
    }
    executed = {
        "t": np.concatenate(ex.t_chunks) if ex.t_chunks else np.zeros(0),
        "force": np.concatenate(ex.force_chunks) if ex.force_chunks else np.zeros(0),
        "tip": np.vstack(ex.tip_chunks) if ex.tip_chunks else np.zeros((0, 3)),
        "q_final": ex.q_chunks[-1][-1] if ex.q_chunks else robot.q_home,
        "points_uv": np.array(state.points), "reach_ok": reach.ok,
    }
    result = SessionResult(res, summary, settings, executed, reach.ok, scale, run_dir)
    if run_dir is not None:
        from .report import write_session
        result.files = write_session(result, ph, robot, scene, run_dir)
    return result


def _allowed_candidates(state: SearchState, mask) -> np.ndarray:
    pts = state.belief.grid.points
    if mask is None:
        return np.ones(len(pts), dtype=bool)
    return mask.signed_distance(pts) > 0


def _discrete(state: SearchState, ex: _Executor, start: np.ndarray, allowed: np.ndarray, q, errors) -> None:
    pts = state.belief.grid.points
    if not _cell_ok(start, pts, allowed):
        start = pts[state.rng.choice(np.flatnonzero(allowed))]
    target = start
    tried = np.zeros(len(pts), dtype=bool)
    fails = 0
    while state.n < state.meta["budget"]:
        try:
            got = ex.probe(target / ex.scale, q)
        except errors:
            got, fails = None, fails + 1
            if fails > 10:
                raise SessionError("10 probes could not be lifted to joint space; the reachable "
                                   "region is too fragmented") from None
        if got is not None:
            k, uv, q = got
            state.record(uv * ex.scale, k / state.phantom.stiffness_scale)
        sc = np.asarray(state.acquisition.scores(), dtype=float).copy()
        if got is None:
            tried[np.argmin(np.linalg.norm(pts - target, axis=1))] = True
        sc[~allowed | tried] = -np.inf
        target = pts[int(np.argmax(sc))]


def _cell_ok(x: np.ndarray, pts: np.ndarray, allowed: np.ndarray) -> bool:
    return bool(allowed[int(np.argmin(np.linalg.norm(pts - x, axis=1)))])


def _continuous(state: SearchState, ex: _Executor, start: np.ndarray, allowed: np.ndarray, q, errors) -> None:
    from .continuous import make_planner
    from .errors import InfeasiblePlanError

    o = state.options
    planner_opts = _planner_kwargs(ex.settings.planner, o["tip_radius"], list(o["obstacles"]))
    o["planner"] = planner_opts
    planner = make_planner(state)
    hi = np.asarray(state.phantom.extent)
    for _ in range(1000):
        if planner.free.clearance(start) >= planner.terminal_margin:
            break
        start = state.rng.uniform(0.0, 1.0, 2) * hi
    else:
        raise InfeasiblePlanError("no start in free space: the reachable region is too small")
    budget = state.meta["budget"]
    got = ex.probe(start / ex.scale, q)
    if got is not None:
        k, uv, q = got
        state.record(uv * ex.scale, k / state.phantom.stiffness_scale)
    pose = np.array([start[0], start[1], state.rng.uniform(-np.pi, np.pi)])
    t = 0.0
    fails = 0
    while state.n < budget:
        acq_map = state.acquisition.normalised()
        plan = None
        for h in pose[2] + np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
            try:
                plan = planner.plan(acq_map, (pose[0], pose[1], h), t, state.rng)
                break
            except InfeasiblePlanError:
                continue
        if plan is None:
            raise SessionError(f"no feasible plan from ({pose[0]:.4f}, {pose[1]:.4f}) m")
        plan = plan.truncated(min(plan.times.size, budget - state.n))
        try:
            done = ex.palpate(plan, q)
        except errors as e:
            fails += 1
            if fails > 5:
                raise SessionError(f"5 plans could not be lifted to joint space (last: {e})") from None
            planner.reset()
            continue
        pose = plan.end_pose.copy()
        t += plan.duration
        if done is None:
            continue
        meas, q = done
        for m in meas:
            if m is not None and state.n < budget:
                state.record(m[1] * ex.scale, m[0] / state.phantom.stiffness_scale)


def _callbacks(*cbs):
    cbs = [c for c in cbs if c is not None]

    def cb(state) -> None:
        for c in cbs:
            c(state)
    return cb


def _progress(total: int):
    import sys
    from tqdm import tqdm
    bar = tqdm(total=total, unit="meas", leave=False, file=sys.stderr, desc="palpating")

    def cb(state) -> None:
        bar.update(state.n - bar.n)
        bar.set_postfix(recall=f"{state.recall[-1]:.2f}")
        if state.n >= total:
            bar.close()
    return cb


def summary_json(result: SessionResult) -> str:
    """The summary as JSON text."""
    return json.dumps(result.summary, indent=2, default=float)

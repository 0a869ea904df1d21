"""The closed loop with a robot in it: plan -> lift -> execute -> measure -> GP update -> re-plan.

    from palpation.app.session import run_session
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
   adapter's clock (the simulated clock runs faster than real time; a real transport,
   "ros", "rtde", "udp", runs on the wall clock);
4. stiffness from what the robot MEASURED: the indentation is r - height of the
   measured tip centre (`measured_cp` projected on the surface, r = tip radius) and the
   force is the calibrated `measured_cf` along the surface normal. A discrete press
   gives the least-squares line through force vs indentation
   (:func:`palpation.sensing.estimate_stiffness`); a continuous measurement is the
   zero-intercept slope sum(delta f) / sum(delta^2) over `window` seconds of contact
   around the tick where the executed path reaches the planner's sample (matched by
   arc length along the path), the indentation being nearly constant there;
5. GP update with that value at the measured chart point
   (:meth:`palpation.loop.SearchState.record`), then re-plan; the loop itself is
   `palpation.loop.run_loop`, the same one `run_search` runs, on a
   :class:`palpation.app.executor.RobotExecutor`.

Chart mapping. The scene's organ chart may be smaller than the phantom (the IREP's
patch is 0.02 x 0.02 m, the bundled phantom 0.078 x 0.084 m). The phantom chart is
mapped onto the scene chart by one uniform scale s = max(1, u_ph / u_scene,
v_ph / v_scene) (u_scene, v_scene: the robot's default patch): the scene chart is
built with extent (u_ph / s, v_ph / s) and uv_scene = uv_phantom / s. The tissue the
simulated backend touches is :class:`ScaledTissue`, stiffness_at(uv_scene) =
phantom.stiffness_at(s * uv_scene) in N/m. Planning, the GP and all reported
positions stay in the phantom chart; the executed path length is reported on the organ.

Reachability. Before anything is planned, the IK probes a grid of chart cells
(:mod:`robots.reachability`); cells the robot cannot press (or only through a
collision) become a restricted :class:`palpation.obstacles.Mask` for the planner and
are excluded from the discrete candidates. No reachable cell at all is an error
(the organ is out of reach).

Order. Everything that can be refused is checked before anything is written: the
settings, the output directory, the phantom, the robot and its reach, the search
options, the backend and its options, and a real transport's connection (opened: a
wrong address or a silent peer fails here). Then the run directory
is made with `settings.toml` (what `palpate run --config` reads to repeat the run), and
`<out>/latest` points at it. Whatever ends the session after that (the budget, a fault,
Ctrl-C at any point) leaves a `summary.json`; an interrupted session raises
SessionInterrupted naming the directory.

This module is the application layer: it imports `robots` and `hw_interfaces`.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from tqdm import tqdm

from hw_interfaces import connect
from hw_interfaces.base import default_workspace
from hw_interfaces.clock import SimClock, WallClock
from hw_interfaces.errors import HardwareError
from hw_interfaces.faults import FaultConfig
from hw_interfaces.platforms import make_backend, platform_class
from hw_interfaces.safety import SafetyConfig
from robots import load_robot
from robots.reachability import probe_reachability

from ..errors import ConfigError, InfeasiblePlanError
from ..loop import SearchState, run_loop
from ..metrics import time_to_recall
from ..phantom import BUNDLED, Phantom
from ..search import SearchResult, prepare_search, search_result
from ..suite import NAME_PREFIX as SUITE_PREFIX, parse_name, recommended_options, suite_phantom
from .executor import ExecutorSettings, RobotExecutor, SessionError, press_speed
from .placement import ScaledTissue, build_scene
from .reachability import reach_mask
from .report import final_figures, new_run_dir, write_session
from .settings import Settings
from .timemodel import in_phantom_chart, robot_time_model

__all__ = ["SessionError", "SessionInterrupted", "SessionResult", "ScaledTissue", "run_session", "load_phantom",
           "build_scene", "default_depth", "check_out_dir"]

#: Search defaults of a robot session: GP noise sd (relative units) for measured values.
SESSION_SEARCH: dict[str, Any] = {"noise_sd": 0.03, "position_sd": 1e-4}


class SessionInterrupted(KeyboardInterrupt):
    """Ctrl-C during a session: the run directory `run_dir` was written with what was
    measured (`result`, None when the interrupt came before or after the loop: then
    `summary.json` is a partial summary), then the interrupt goes on."""

    def __init__(self, run_dir: Path, result: "SessionResult | None" = None) -> None:
        super().__init__(f"interrupted; what was measured is in {run_dir}")
        self.run_dir = Path(run_dir)
        self.result = result


@dataclass
class SessionResult:
    """A finished session: the search result (phantom chart), the summary figures, the
    executed data (`executed`: arrays, from the RobotExecutor), the run directory (or None)."""

    search: SearchResult
    summary: dict
    settings: Settings
    executed: dict
    reach_ok: np.ndarray
    scale: float
    run_dir: Path | None = None
    files: dict = field(default_factory=dict)

    def describe(self) -> str:
        """Three lines a person reads: what was found, what the final map holds, at what cost,
        and whether it was safe."""
        s = self.summary
        hits = round(s["recall"] * s["true_regions"])
        held = round(s["final_recall"] * s["true_regions"])
        t9 = s.get("time_to_recall_0.9_s")
        return (f"{s['robot']}: recall {s['recall']:.2f}, precision {s['precision']:.2f} ({hits} of "
                f"{s['true_regions']} true regions found, {s['flagged_regions'] - hits} false alarm(s)) after "
                f"{s['measurements']} measurements, path {s['path_length_m'] * 1e3:.0f} mm on the organ, "
                f"{s['robot_time_s']:.0f} s robot time ({s['wall_time_s']:.0f} s here); recall first reached "
                + (f"0.9 at {t9:.1f} s\n" if t9 is not None else "0.9: never\n") +
                f"the final map holds {held} of them and {s['final_flagged_regions'] - held} false alarm(s) "
                f"(recall {s['final_recall']:.2f}, precision {s['final_precision']:.2f})\n" +
                f"max force {s['max_force_N']:.2f} N (cap {s['force_cap_N']:.0f} N), depth "
                f"{s['depth_m'] * 1e3:.2f} mm, safety events: {s['n_safety_events']}, joint-limit "
                f"violations: {s['joint_limit_violations']}, collision violations: {s['collision_violations']}"
                + (f"\nthe search ended early: {s['ended_early']}" if s.get("ended_early") else ""))


# ---------------------------------------------------------------------- set-up
def load_phantom(spec: str | Path | Phantom) -> Phantom:
    """A bundled phantom by name, a suite phantom ("suite:FAMILY:SEED", palpation.suite),
    or a CSV map (columns x_mm, y_mm, stiffness)."""
    if isinstance(spec, Phantom):
        return spec
    s = str(spec)
    if s in BUNDLED:
        return Phantom.load(s)
    if s.startswith(SUITE_PREFIX):
        family, seed = parse_name(s)
        if seed is None:
            raise ConfigError(f"phantom {s!r}: name the seed of the draw, e.g. {s}:2000 (validation seeds "
                              "2000-2039)")
        return suite_phantom(family, seed)
    p = Path(s)
    if p.is_file():
        return Phantom.from_csv(p)
    raise ConfigError(f"phantom {s!r} is neither a bundled phantom ({', '.join(BUNDLED)}), a suite phantom "
                      f"({SUITE_PREFIX}FAMILY:SEED) nor an existing CSV file (columns x_mm, y_mm, stiffness)")


def phantom_options(spec: str | Path | Phantom, phantom: Phantom) -> dict:
    """The search options a session on `phantom` (loaded from `spec`) starts from, under
    its [search] table: a suite phantom's recommended options (tau, theta, regions,
    length-scale), else none."""
    if isinstance(spec, Phantom) or not str(spec).startswith(SUITE_PREFIX):
        return {}
    return recommended_options(parse_name(str(spec))[0], phantom)


def default_depth(robot, phantom: Phantom) -> float:
    """Indentation (m): min(robot.max_depth, 0.6 x force cap / the phantom's largest
    stiffness), so that the stiffest spot is pressed with at most 60 % of the robot's
    force cap."""
    k_max = float(phantom.values.max()) * phantom.stiffness_scale
    return float(min(robot.max_depth, 0.6 * robot.force_cap / max(k_max, 1e-9)))


# ---------------------------------------------------------------------- the loop
def run_session(settings: Settings | None = None, phantom: Phantom | None = None,
                out: str | Path | None = None, progress: bool = False,
                callback: Callable[[SearchState], None] | None = None,
                faults: FaultConfig | None = None, **kw: Any) -> SessionResult:
    """Run the closed loop (module docstring) and, if `out` is given, write the run
    directory out/<id>/ (palpation.app.report.write_session).

    settings: a Settings, or keyword settings (robot=, algorithm=, mode=, budget=, ...).
    phantom: the phantom to touch (default: settings.phantom). faults: inject faults
    between the safety layer and the backend (hw_interfaces.FaultConfig; a drill).
    Raises SessionError (out of reach, repeated safety stops), ConfigError (settings,
    output directory), robots / hw_interfaces errors for model or hardware faults,
    SessionInterrupted on Ctrl-C after the run directory exists.
    """
    if settings is None:
        settings = Settings(**kw)
    elif kw:
        settings = Settings.from_dict(settings.as_dict(), **kw)
    wall0 = time.perf_counter()
    if out is not None:
        check_out_dir(out)
    spec = phantom if phantom is not None else settings.phantom
    ph = load_phantom(spec)
    robot = load_robot(settings.robot)
    scene, scale = build_scene(robot, ph.extent, settings.organ_offset, settings.margin)
    depth = settings.depth if settings.depth is not None else default_depth(robot, ph)

    reach = probe_reachability(robot, scene, depth, settings.reach_grid)
    if not reach.ok.any():
        first = next(iter(reach.reasons.values()), "")
        raise SessionError(f"the organ is out of reach of the {robot.name}: none of the {reach.ok.size} probe "
                           f"points of the chart can be pressed {depth * 1e3:.1f} mm deep ({first.split(':')[0]}); "
                           "move the organ closer (organ_offset) or use another robot")
    mask = reach_mask(reach, scale)

    opts = {**SESSION_SEARCH, **phantom_options(spec, ph), **settings.search, "depth": depth,
            "tip_radius": robot.tip_radius * scale, "planner": settings.planner_table(),
            "acquisition": settings.acquisition or None}
    if callback is not None or progress:
        opts["callback"] = _callbacks(callback, _progress(settings.budget, settings.time_budget)
                                      if progress else None)
    if mask is not None and settings.mode == "continuous":
        opts["obstacles"] = (mask,)
    state, start = prepare_search(ph, settings.algorithm, settings.mode, settings.budget, settings.seed,
                                  time_budget=settings.time_budget, **opts)
    allowed = None if mask is None or settings.mode == "continuous" \
        else mask.signed_distance(state.belief.grid.points) > 0
    sim = settings.backend == "sim"
    backend = make_backend(robot.name, settings.backend, robot,
                           clock=SimClock() if sim else WallClock(), scene=scene,
                           tissue=ScaledTissue(ph, scale) if sim else None, seed=settings.seed,
                           **settings.factory_kwargs())
    safety = safety_config(settings, robot, scene)
    if not sim:
        backend.open()     # a wrong address, a peer that does not answer: refused before anything is written
    try:
        run_dir = None if out is None else start_run_dir(out, f"{robot.name}-{settings.algorithm}-{settings.mode}",
                                                         settings)
    except BaseException:
        backend.close()
        raise
    log = None if run_dir is None else run_dir / "log.mcap"
    ended, interrupted, ex = None, False, None
    phase = "connecting to the robot"
    try:
        with connect(robot.name, backend=backend, scene=scene, robot=robot, log=log, faults=faults,
                     safety=safety) as arm:
            ex = RobotExecutor(arm, robot, scene, scale, ph.stiffness_scale,
                               executor_settings(settings, robot, arm, depth, state.position_sd))
            if state.per_second:   # discrete probes priced by this robot's own clock, in the phantom chart
                state.options = replace(state.options, time_model=in_phantom_chart(
                    robot_time_model(robot, scene, ex.settings), scale))
            if arm.log is not None:   # the estimate after each belief update: a foxglove.Grid (N/m) in the log
                g, k = state.belief.grid, state.phantom.stiffness_scale
                state.options = replace(state.options, callback=_callbacks(state.options.callback, lambda st: (
                    arm.log.stiffness_grid(arm.clock.now(), g.x, g.y, st.belief.mean_map() * k,
                                           sd=np.sqrt(st.belief.post.var).reshape(g.shape) * k))))
            phase = "palpating"
            try:
                run_loop(state, ex, start, allowed)
            except (InfeasiblePlanError, SessionError, HardwareError) as e:
                ended = f"{type(e).__name__}: {' '.join(str(e).split())}"     # the search ends; its data stays
            except KeyboardInterrupt:
                ended, interrupted = "interrupted by the user (Ctrl-C)", True
            if not interrupted:               # a plan leaves the tip pressed in: lift it off
                phase = "lifting the tip off the tissue"
                status, reason = ex.lift_off()
                if status != "ok" and ended is None:
                    ended = f"the lift-off after the search: {reason}"
            robot_time = ex.time
            sim_time = arm.clock.now()
            events = [str(getattr(e, "cause", e)) for e in arm.safety.events]
            max_force = float(arm.safety.max_force)
            period = arm.period
            phase = "leaving the robot safe"
        phase = "writing the run directory"
        result = _result(settings, state, ex, ph, robot, reach, scale, depth, ended, robot_time, sim_time,
                         events, max_force, period, run_dir, wall0)
        if run_dir is not None:
            result.files = write_session(result, ph, robot, scene, run_dir)
    except KeyboardInterrupt:
        if run_dir is None:
            raise
        write_partial_summary(run_dir, settings, state, f"interrupted by the user (Ctrl-C) while {phase}")
        raise SessionInterrupted(run_dir) from None
    except (HardwareError, SessionError) as e:
        if run_dir is not None and not (run_dir / "summary.json").exists():
            write_partial_summary(run_dir, settings, state, f"{type(e).__name__} while {phase}: "
                                  f"{' '.join(str(e).split())}")
        raise
    if interrupted:
        raise SessionInterrupted(result.run_dir, result)
    return result


def _result(settings: Settings, state: SearchState, ex: RobotExecutor, ph: Phantom, robot: Any, reach: Any,
            scale: float, depth: float, ended: Optional[str], robot_time: float, sim_time: float,
            events: list, max_force: float, period: float, run_dir: Optional[Path], wall0: float) -> SessionResult:
    """The SessionResult of a finished loop: search result, summary figures, executed data."""
    path = np.vstack(ex.path_chunks) * scale if settings.mode == "continuous" and ex.path_chunks else None
    res = search_result(state, robot_time, path=path)
    viol = ex.violations()
    on_organ = [np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in ex.path_chunks if len(p) > 1]
    last = (lambda a: float(a[-1]) if len(a) else 0.0)
    summary = {
        "robot": robot.name, "backend": settings.backend, "algorithm": settings.algorithm,
        "mode": settings.mode, "probe_choice": res.settings["probe_choice"], "phantom": ph.name,
        "measurements": int(state.n), "recall": last(res.recall), "precision": last(res.precision), "f1": float(res.f1),
        "true_regions": int(res.truth.sum()), "flagged_regions": int(res.found.sum()), **final_figures(res),
        "path_length_m": float(np.sum(on_organ)) if settings.mode == "continuous" else 0.0,
        "chart_scale": scale, "depth_m": depth, "duration_s": float(sim_time),
        "robot_time_s": float(robot_time), "time_budget_s": settings.time_budget,
        "time_to_recall_0.9_s": time_to_recall(res.t, res.recall, 0.9),
        "wall_time_s": float(time.perf_counter() - wall0),
        "max_force_N": max_force, "force_cap_N": float(robot.force_cap),
        "safety_events": events, "n_safety_events": len(events),
        "failed_actions": [{"t_s": t, "status": st, "reason": r} for t, st, r in state.events],
        "ended_early": ended,
        "reachable_fraction": reach.fraction, "missed_measurements": ex.missed,
        "stops": list(ex.stops), "fit_se_median_N_per_m": float(np.median(ex.fit_se)) if ex.fit_se else None,
        **servo_figures(ex.t_chunks, period),
        **viol,
    }
    executed = {
        "t": np.concatenate(ex.t_chunks) if ex.t_chunks else np.zeros(0),
        "force": np.concatenate(ex.force_chunks) if ex.force_chunks else np.zeros(0),
        "tip": np.vstack(ex.tip_chunks) if ex.tip_chunks else np.zeros((0, 3)),
        "q_final": ex.q_chunks[-1][-1] if ex.q_chunks else robot.q_home,
        "points_uv": np.array(state.points), "reach_ok": reach.ok,
    }
    return SessionResult(res, summary, settings, executed, reach.ok, scale, run_dir)


def servo_figures(t_chunks: list[np.ndarray], period: float) -> dict:
    """How the streamed trajectories kept time (ticks on the adapter's clock): the number
    of ticks, the achieved rate (Hz) and the p99 / max |tick period - nominal| (s)."""
    d = np.concatenate([np.diff(t) for t in t_chunks if len(t) > 1]) if t_chunks else np.zeros(0)
    if not d.size:
        return {"servo_ticks": 0, "servo_rate_Hz": None, "period_error_p99_s": None, "period_error_max_s": None}
    err = np.abs(d - period)
    return {"servo_ticks": int(sum(len(t) for t in t_chunks)), "servo_rate_Hz": float(1.0 / d.mean()),
            "period_error_p99_s": float(np.percentile(err, 99)), "period_error_max_s": float(err.max())}


def safety_config(settings: Settings, robot: Any, scene: Any) -> Optional[SafetyConfig]:
    """The platform's safety limits with the settings' stale / watchdog tolerances, or
    None (the adapter's defaults) when the settings change neither."""
    if settings.stale_periods is None and settings.watchdog_periods is None:
        return None
    spec = platform_class(robot.name).spec
    return SafetyConfig(force_cap=robot.force_cap,
                        workspace=default_workspace(robot, scene, spec.workspace_margin),
                        watchdog_periods=settings.watchdog_periods or spec.watchdog_periods,
                        stale_periods=settings.stale_periods or spec.stale_periods)


def check_out_dir(out: str | Path) -> Path:
    """ConfigError saying what to fix when run directories cannot be made under `out`
    (a file in the way, no permission); nothing is created here."""
    p = Path(out)
    base = p
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        where = "is a file" if base == p else f"is under {base}, a file"
        raise ConfigError(f"the output directory (--out) {p} {where}, not a directory; give a directory "
                          "(it is made if missing), e.g. --out runs")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f"the output directory (--out) {p}: no permission to write in {base}; give a "
                          "directory you can write, e.g. --out runs")
    return p


def start_run_dir(out: str | Path, tag: str, settings: Settings) -> Path:
    """A fresh out/<id>/ holding settings.toml, with out/latest pointing at it (when
    `latest` is free or already such a link)."""
    try:
        run_dir = new_run_dir(out, tag)
    except OSError as e:
        raise ConfigError(f"cannot make a run directory under the output directory (--out) {out}: "
                          f"{e.strerror or e}; give a directory you can write, e.g. --out runs") from None
    (run_dir / "settings.toml").write_text(settings.to_toml())
    latest = Path(out) / "latest"
    if latest.is_symlink() or not latest.exists():
        tmp = Path(out) / f".latest-{os.getpid()}"
        try:
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(run_dir.name, target_is_directory=True)
            tmp.replace(latest)               # atomic: never a moment without `latest`
        except OSError:
            tmp.unlink(missing_ok=True)       # a file system without symlinks: no `latest`
    return run_dir


def write_partial_summary(run_dir: Path, settings: Settings, state: SearchState, why: str) -> Path:
    """summary.json of a session that did not finish: why it ended, its settings and the
    measurements taken so far (points in the phantom chart, m; values in phantom units)."""
    s = {"robot": settings.robot, "backend": settings.backend, "algorithm": settings.algorithm,
         "mode": settings.mode, "phantom": settings.phantom, "complete": False, "ended_early": why,
         "measurements": int(state.n), "points_m": np.asarray(state.points).reshape(-1, 2).tolist(),
         "values": [float(v) for v in state.values]}
    path = Path(run_dir) / "summary.json"
    path.write_text(json.dumps(s, indent=2))
    return path


def executor_settings(settings: Settings, robot: Any, arm: Any, depth: float,
                      position_sd: float) -> ExecutorSettings:
    """How the robot carries out the actions: speeds from the robot model (or
    settings.speed), the guard's target and press speed from the force cap, the
    platform's response (servo period, delay and lag, force-sensor noise) and the
    stiffest tissue it is sized for (settings.k_max)."""
    sim = arm.spec.sim
    target = settings.force_target * robot.force_cap
    probe = settings.speed or robot.probe_speed
    return ExecutorSettings(
        depth=depth, depth_limit=robot.max_depth, force_target=target, probe_speed=probe,
        press_speed=press_speed(robot.force_cap, target, settings.k_max, arm.period,
                                sim.delay_periods * arm.period + sim.tau, sim.ft_noise_sd, probe),
        palpation_speed=settings.speed or robot.palpation_speed, transfer_speed=2.0 * probe,
        guarded=settings.guarded,
        approach_height=settings.approach_height, window=settings.window,
        force_threshold=settings.force_threshold, position_sd=position_sd)


def _callbacks(*cbs: Optional[Callable]) -> Callable:
    cbs = tuple(c for c in cbs if c is not None)

    def cb(state) -> None:
        for c in cbs:
            c(state)
    return cb


def _progress(budget: Optional[int], time_budget: Optional[float]) -> Callable:
    """A progress bar in measurements, or in seconds of robot time under a time budget,
    drawn from the first measurement on (nothing is printed before the loop runs)."""
    timed = time_budget is not None
    total = time_budget if timed else budget
    bars: list = []

    def cb(state) -> None:
        if not bars:
            bars.append(tqdm(total=total, unit="s" if timed else "meas", leave=False, file=sys.stderr,
                             desc="palpating", mininterval=1.0,
                             bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} {unit} [{elapsed}{postfix}]"
                             if timed else None))
        bar = bars[0]
        done = min(state.t[-1], total) if timed else state.n
        bar.set_postfix(recall=f"{state.recall[-1]:.2f}", refresh=False)   # drawn by update, at most 1 Hz
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
    return cb


def summary_json(result: SessionResult) -> str:
    """The summary as JSON text."""
    return json.dumps(result.summary, indent=2, default=float)

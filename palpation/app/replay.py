"""`palpate replay`: what an MCAP log of a run says (duration, samples per topic, the
largest measured contact force, safety events), and an optional re-rendering of the
measured tip path in a meshcat page."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hw_interfaces import read_log
from robots import Scene, load_robot, viz

from ..errors import ConfigError
from .placement import build_scene

#: arm name in the log topics -> robot name
ARMS = {"UR5": "ur5", "PSM1": "dvrk_psm", "IREP": "irep"}


def replay_summary(path: str | Path) -> dict:
    """{"duration_s", "samples" {topic: n}, "max_force_N", "safety_events" [cause], "arm",
    "complete", "text"} of the log at `path`. Raises LogFormatError (not an MCAP file)
    or ConfigError (no messages)."""
    log = read_log(path)
    if not log:
        raise ConfigError(f"{path}: the log holds no messages (empty or cut before the first chunk)")
    ts = [np.asarray(c["t"], float) for c in log.values() if "t" in c and len(c["t"])]
    t0 = min(float(t.min()) for t in ts)
    t1 = max(float(t.max()) for t in ts)
    samples = {topic: int(len(next(iter(c.values())))) for topic, c in sorted(log.items())}
    arm = next((a for a in ARMS if any(t.startswith(f"/{a}/") for t in log)), None)
    max_f = 0.0
    events: list[str] = []
    for topic, c in log.items():
        if topic.endswith("/measured_cf") and all(f"force.{k}" in c for k in "xyz"):
            f = np.column_stack([np.asarray(c[f"force.{k}"], float) for k in "xyz"])
            max_f = max(max_f, float(np.linalg.norm(f, axis=1).max()))
        if topic.endswith("/safety") and "cause" in c:
            events += [str(x) for x in c["cause"]]
    lines = [f"log {path}: {'complete' if log.complete else 'TRUNCATED (read up to the last complete record)'}, "
             f"{log.n_messages} messages, arm {arm or '?'}",
             f"duration {t1 - t0:.3f} s (t = {t0:.3f} .. {t1:.3f} s)",
             "samples per topic:"]
    lines += [f"  {topic:32s} {n}" for topic, n in samples.items()]
    lines.append(f"max contact force {max_f:.3f} N")
    lines.append(f"safety events: {len(events)}" + (f" ({', '.join(events)})" if events else ""))
    return {"duration_s": t1 - t0, "samples": samples, "max_force_N": max_f, "safety_events": events,
            "arm": arm, "complete": bool(log.complete), "text": "\n".join(lines), "log": log}


def render_replay(path: str | Path, info: dict | None = None, out: str | Path | None = None) -> Path:
    """replay.html next to the log: the scene of the run (rebuilt from executed.npz in the
    same directory when present, else the robot's default scene), the robot at its last
    measured joints and the measured tip path."""
    info = info or replay_summary(path)
    if info["arm"] is None:
        raise ConfigError(f"{path}: no known arm in the topics ({', '.join(ARMS)}); cannot render")
    log, arm = info["log"], info["arm"]
    robot = load_robot(ARMS[arm])
    data = Path(path).parent / "executed.npz"
    if data.is_file():
        d = np.load(data)
        m = float(d["margin"])
        scene, _ = build_scene(robot, tuple(d["phantom_extent"]), tuple(d["organ_offset"]),
                               None if np.isnan(m) else m)
    else:
        scene = Scene.default(robot)
    vis = viz.recorder()
    viz.show_scene(vis, scene)
    js = log.get(f"/{arm}/measured_js", {})
    q = np.asarray(js["position"][-1], float) if "position" in js and len(js["position"]) else robot.q_home
    viz.show_robot(vis, robot, q)
    cp = log.get(f"/{arm}/measured_cp", {})
    if all(f"pose.position.{k}" in cp for k in "xyz"):
        p = np.column_stack([np.asarray(cp[f"pose.position.{k}"], float) for k in "xyz"])[::10]
        if len(p) >= 2:
            viz.show_path(vis, p, name="measured_tip")
    target = Path(out) if out is not None else Path(path).with_name("replay.html")
    return viz.save_html(vis, target)

"""`palpate replay`: what an MCAP log of a run says (duration, samples per topic, the
largest measured contact force, safety events), and an optional re-rendering of the
measured tip path in a meshcat page.

The log is streamed (`hw_interfaces.LogStream`: one chunk in memory at a time, memory flat
however long the run) with a progress bar in bytes on a terminal; only the messages a
figure needs are decoded (the wrench for the force, the safety events, the last joint
state, every 10th tip pose for the path).
"""
from __future__ import annotations

import math
import sys
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np
from tqdm import tqdm

from hw_interfaces.log import LogStream
from robots import Scene, load_robot, viz

from ..errors import ConfigError
from .placement import build_scene
from .viewer import load_run_data

#: arm name in the log topics -> robot name
ARMS = {"UR5": "ur5", "PSM1": "dvrk_psm", "IREP": "irep"}

#: keep every this many tip poses for the rendered path, and only those at least this far
#: (m) from the last kept one
TIP_EVERY, TIP_SPACING = 10, 2e-4


def replay_summary(path: str | Path, progress: Optional[bool] = None) -> dict:
    """{"duration_s", "samples" {topic: n}, "max_force_N", "safety_events" [cause], "arm",
    "complete", "text", "q_last" (the last measured joints or None), "tip" ((N, 3) measured
    tip path, m, base frame)} of the log at `path`, read as a stream. progress: a bar on
    stderr (None: when stderr is a terminal). Raises LogFormatError (not an MCAP file) or
    ConfigError (no messages)."""
    stream = LogStream(path)
    counts: Counter = Counter()
    lo, hi = None, None                     # first and last log time (ns)
    max_f = 0.0
    events: list[str] = []
    last_js: dict[str, tuple] = {}          # arm -> (topic, data) of the last joint state
    tips: dict[str, list] = {}              # arm -> kept tip positions
    roles: dict[str, tuple[str, str]] = {}  # topic -> (arm, last path element)
    bar = tqdm(total=stream.size, unit="B", unit_scale=True, desc="reading log", leave=False,
               file=sys.stderr, mininterval=0.5, disable=None if progress is None else not progress)
    pos = 0
    for top, msg in stream:
        name = top.topic
        n = counts[name] = counts[name] + 1
        if stream.position != pos:
            bar.update(stream.position - pos)
            pos = stream.position
        if top.columns is None:
            continue
        lt = msg.log_time
        if lo is None or lt < lo:
            lo = lt
        if hi is None or lt > hi:
            hi = lt
        role = roles.get(name)
        if role is None:
            parts = name.split("/")
            role = roles[name] = (parts[1] if len(parts) > 2 else "", parts[-1])
        arm, leaf = role
        if leaf == "measured_cf":
            c = top.columns(msg.data)
            if "force.x" in c:
                max_f = max(max_f, math.hypot(c["force.x"], c["force.y"], c["force.z"]))
        elif leaf == "safety":
            c = top.columns(msg.data)
            if "cause" in c:
                events.append(str(c["cause"]))
        elif leaf == "measured_js":
            last_js[arm] = (top, msg.data)
        elif leaf == "measured_cp" and (n - 1) % TIP_EVERY == 0:
            c = top.columns(msg.data)
            if "pose.position.x" in c:
                p = (c["pose.position.x"], c["pose.position.y"], c["pose.position.z"])
                kept = tips.setdefault(arm, [])
                if not kept or math.dist(p, kept[-1]) >= TIP_SPACING:
                    kept.append(p)
    bar.update((stream.size if stream.complete else stream.position) - pos)
    bar.close()
    if not counts:
        raise ConfigError(f"{path}: the log holds no messages (empty or cut before the first chunk)")
    arm = next((a for a in ARMS if any(t.startswith(f"/{a}/") for t in counts)), None)
    q_last = None
    if arm in last_js:
        top, data = last_js[arm]
        q_last = np.asarray(top.columns(data)["position"], float)
    tip = np.array(tips.get(arm, []), dtype=float).reshape(-1, 3)
    samples = dict(sorted(counts.items()))
    t0, t1 = (stream.t(lo), stream.t(hi)) if lo is not None else (0.0, 0.0)
    lines = [f"log {path}: {'complete' if stream.complete else 'TRUNCATED (read up to the last complete record)'}, "
             f"{sum(counts.values())} messages, arm {arm or '?'}",
             f"duration {t1 - t0:.3f} s (t = {t0:.3f} .. {t1:.3f} s)",
             "samples per topic:"]
    lines += [f"  {topic:32s} {n}" for topic, n in samples.items()]
    lines.append(f"max contact force {max_f:.3f} N")
    lines.append(f"safety events: {len(events)}" + (f" ({', '.join(events)})" if events else ""))
    return {"duration_s": t1 - t0, "samples": samples, "max_force_N": max_f, "safety_events": events,
            "arm": arm, "complete": bool(stream.complete), "text": "\n".join(lines),
            "q_last": q_last, "tip": tip}


def render_replay(path: str | Path, info: dict | None = None, out: str | Path | None = None) -> Path:
    """replay.html next to the log: the scene of the run (rebuilt from executed.npz in the
    same directory when present, else the robot's default scene), the robot at its last
    measured joints and the measured tip path."""
    info = info or replay_summary(path)
    if info["arm"] is None:
        raise ConfigError(f"{path}: no known arm in the topics ({', '.join(ARMS)}); cannot render")
    robot = load_robot(ARMS[info["arm"]])
    scene = Scene.default(robot)
    if (Path(path).parent / "executed.npz").is_file():
        try:
            d = load_run_data(Path(path).parent)
        except ConfigError as e:                  # the log is the way back: render it anyway
            print(f"palpate replay: {' '.join(str(e).split())}; rendering the robot's default scene",
                  file=sys.stderr)
        else:
            m = float(d["margin"])
            scene, _ = build_scene(robot, tuple(d["phantom_extent"]), tuple(d["organ_offset"]),
                                   None if np.isnan(m) else m)
    vis = viz.recorder()
    viz.show_scene(vis, scene)
    viz.show_robot(vis, robot, info["q_last"] if info["q_last"] is not None else robot.q_home)
    if len(info["tip"]) >= 2:
        viz.show_path(vis, info["tip"], name="measured_tip")
    target = Path(out) if out is not None else Path(path).with_name("replay.html")
    return viz.save_html(vis, target)

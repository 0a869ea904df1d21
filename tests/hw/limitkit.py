"""An audit of the commands a simulated arm received, independent of the safety layer.

`record_commands(arm)` wraps the innermost simulated backend's `send_joint_command`: each
command is kept with its clock time, the true joints at that moment and the true
contact force (the simulator's tissue model, not the sensor). `commands_past_limits`
then counts, from the robot model, the scene and the log read back, the commands that
went past a limit:

- joint: outside [q_min, q_max];
- workspace: the commanded tip outside the workspace box;
- velocity: a step from the previous command of the stream (or from the true joints,
  for the first command after a pause or a second command in the same tick, which
  starts a new stream) faster than v_max over the time between them;
- acceleration: within a stream (commands one period apart), the change of that
  velocity over a period beyond a_max (the first command from rest starts from a noisy
  measurement: not counted);
- collision: a robot link touching a scene body (signed distance < 0);
- force cap: a command received while the true contact force is above the cap that
  moves the tip into the force (more than 0.1 mm along it);
- while stopped: a command received while the log says the arm was in FAULT (from a
  /<arm>/safety event with state FAULT to the next ENABLED /<arm>/operating_state).

The velocity and acceleration limits carry the safety layer's stated tolerance for
finite differences of a sampled trajectory (SafetyConfig.velocity_margin, and
acceleration_margin plus one period of jerk).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LIMITS = ("joint", "workspace", "velocity", "acceleration", "collision", "force_cap", "while_stopped")


@dataclass
class Received:
    """Commands as the backend received them: t (s), q, true q and true force (N, base)."""

    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    q_true: list = field(default_factory=list)
    force: list = field(default_factory=list)


def record_commands(arm) -> Received:
    """Record every command the innermost simulated backend receives from now on."""
    be = arm.safety._backend
    sim = getattr(be, "inner", be)
    out = Received()
    send = sim.send_joint_command

    def recording(q):
        out.t.append(sim.clock.now())
        out.q.append(np.array(q, dtype=float))
        out.q_true.append(sim.true_q.copy())
        out.force.append(sim.contact(sim.true_q)[0].copy())
        send(q)
    sim.send_joint_command = recording
    return out


def _fault_intervals(log, arm_name: str) -> list[tuple[float, float]]:
    """(start, end) times the log shows the arm in FAULT (end inf if never re-armed)."""
    ev = log.get(f"/{arm_name}/safety")
    if ev is None or len(ev["t"]) == 0:
        return []
    st = log.get(f"/{arm_name}/operating_state", {"t": np.zeros(0), "state": np.zeros(0)})
    enabled = np.asarray(st["t"])[np.asarray(st["state"]) == "ENABLED"]
    out = []
    for t, state in zip(ev["t"], ev["state"]):
        if state == "FAULT":
            later = enabled[enabled > t]
            out.append((float(t), float(later[0]) if later.size else np.inf))
    return out


def commands_past_limits(arm, rec: Received, log) -> dict[str, int]:
    """{limit: number of received commands past it} (module docstring)."""
    r, scene, cfg, T = arm.robot, arm.scene, arm.safety.config, arm.period
    n = len(rec.t)
    counts = dict.fromkeys(LIMITS, 0)
    if n == 0:
        return counts
    t, Q, Qt, F = (np.array(rec.t), np.array(rec.q), np.array(rec.q_true), np.array(rec.force))
    counts["joint"] = int(np.sum(np.any((Q < r.q_min - 1e-9) | (Q > r.q_max + 1e-9), axis=1)))
    tips = np.array([r.fk(q)[:3, 3] for q in Q])
    lo, hi = (np.asarray(b, dtype=float) for b in cfg.workspace)
    counts["workspace"] = int(np.sum(np.any((tips < lo) | (tips > hi), axis=1)))
    dt = np.diff(t, prepend=-np.inf)
    streaming = (dt > 0.5 * T) & (dt < 1.5 * T)                  # one period after the previous
    prev = np.vstack([Qt[:1], Q[:-1]])
    ref = np.where(streaming[:, None], prev, Qt)
    steps = np.maximum(np.round(np.where(streaming, dt, T) / T), 1.0)
    v = (Q - ref) / (steps[:, None] * T)
    counts["velocity"] = int(np.sum(np.any(np.abs(v) > r.v_max * cfg.velocity_margin + 1e-12, axis=1)))
    a_lim = r.a_max * cfg.acceleration_margin + r.j_max * T
    both = streaming & np.roll(streaming, 1)
    both[0] = False
    a = np.diff(v, axis=0, prepend=v[:1]) / T
    counts["acceleration"] = int(np.sum(both & np.any(np.abs(a) > a_lim + 1e-9, axis=1)))
    counts["collision"] = int(sum(scene.min_distance(r, q) < 0.0 for q in Q))
    fn = np.linalg.norm(F, axis=1)
    over = fn > r.force_cap
    if over.any():
        tips_true = np.array([r.fk(q)[:3, 3] for q in Qt[over]])
        into = np.einsum("ij,ij->i", tips[over] - tips_true, F[over] / fn[over, None])
        counts["force_cap"] = int(np.sum(into < -1e-4))
    for t0, t1 in _fault_intervals(log, arm.spec.arm_name):
        counts["while_stopped"] += int(np.sum((t > t0 + 1e-9) & (t < t1 - 1e-9)))
    return counts


def log_readable(log, arm) -> bool:
    """The log read back is complete, holds the joint readings and commands in time order,
    and its FAULT events are the adapter's safety events, cause by cause, in order."""
    a = arm.spec.arm_name
    js, cmd = log.get(f"/{a}/measured_js"), log.get(f"/{a}/servo_jp")
    if not log.complete or js is None or cmd is None or len(js["t"]) < 10:
        return False
    if not (np.all(np.diff(js["t"]) >= 0) and np.all(np.diff(cmd["t"]) >= 0)):
        return False
    ev = log.get(f"/{a}/safety", {"cause": np.zeros(0), "state": np.zeros(0)})
    logged = [c for c, s in zip(ev["cause"].tolist(), ev["state"].tolist()) if s == "FAULT"]
    return logged == [e.cause for e in arm.safety.events]

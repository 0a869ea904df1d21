"""Shared helpers of the hardware-interface tests: tissues, trajectories, a position IK.

A module of its own (not conftest.py) so that test files import it by a unique name."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

PLATFORMS = ("ur5", "dvrk_psm", "irep")


class UniformTissue:
    """Stiffness `k` (N/m) everywhere on the chart."""

    def __init__(self, k: float) -> None:
        self.k = float(k)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return np.full(len(np.atleast_2d(uv)), self.k)


class InclusionTissue:
    """Host stiffness `k0` with a disc of stiffness `k1`, centre `c` (m), radius `rad` (m)."""

    def __init__(self, k0: float, k1: float, c: np.ndarray, rad: float) -> None:
        self.k0, self.k1, self.c, self.rad = float(k0), float(k1), np.asarray(c, float), rad

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(np.atleast_2d(uv) - self.c, axis=1)
        return np.where(d <= self.rad, self.k1, self.k0)


def ik_position(robot, q0: np.ndarray, p_target: np.ndarray, iters: int = 50) -> np.ndarray:
    """Joint vector putting the tip at `p_target` (base, m): Gauss-Newton on position."""
    q = np.array(q0, dtype=float)
    for _ in range(iters):
        err = p_target - robot.fk(q)[:3, 3]
        if np.linalg.norm(err) < 1e-9:
            break
        q = np.clip(q + np.linalg.lstsq(robot.jacobian(q)[:3], err, rcond=None)[0],
                    robot.q_min, robot.q_max)
    assert np.linalg.norm(p_target - robot.fk(q)[:3, 3]) < 1e-7
    return q


def quintic_trajectory(q0: np.ndarray, q1: np.ndarray, robot, period: float,
                       fraction: float = 0.3, hold: float = 0.0) -> SimpleNamespace:
    """Rest-to-rest quintic from q0 to q1 at `fraction` of the robot's v/a limits,
    sampled at `period`, then `hold` seconds at q1. Fields t, q, qd."""
    dq = np.abs(q1 - q0)
    dur = max(float(np.max(1.875 * dq / (fraction * robot.v_max))),
              float(np.max(np.sqrt(5.774 * dq / (fraction * robot.a_max)))), 10 * period)
    n = int(np.ceil(dur / period)) + 1
    tau = np.linspace(0.0, 1.0, n)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    q = q0 + s[:, None] * (q1 - q0)
    if hold > 0:
        q = np.vstack([q, np.repeat(q1[None], int(hold / period), axis=0)])
    t = np.arange(len(q)) * period
    return SimpleNamespace(t=t, q=q, qd=np.gradient(q, period, axis=0))


def press_config(arm, depth: float) -> np.ndarray:
    """Joints that put the tip sphere `depth` (m) into the surface straight below home."""
    r = arm.robot
    T = r.fk(r.q_home)
    surf = arm.scene.surface
    uv, h = surf.project(T[:3, 3][None])
    p = surf.point(uv)[0] + surf.normal(uv)[0] * (r.tip_radius - depth)
    return ik_position(r, r.q_home, p)


class PatchTissue:
    """Host stiffness `k0` (N/m) with a stiffer patch `k1`: a disc of centre `c` (chart, m)
    and radius `rad` (m) at k1, blending to k0 over `ramp` (m) with a smoothstep, so that the
    force along a path rises over a distance, not in one tick."""

    def __init__(self, k0: float, k1: float, c: np.ndarray, rad: float, ramp: float) -> None:
        self.k0, self.k1, self.c = float(k0), float(k1), np.asarray(c, float)
        self.rad, self.ramp = float(rad), float(ramp)

    def blend(self, uv: np.ndarray) -> np.ndarray:
        """0 on the host, 1 on the patch's plateau."""
        d = np.linalg.norm(np.atleast_2d(uv) - self.c, axis=1)
        s = np.clip((self.rad + self.ramp - d) / self.ramp, 0.0, 1.0)
        return s * s * (3.0 - 2.0 * s)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return self.k0 + (self.k1 - self.k0) * self.blend(uv)


def count_commands(arm) -> list:
    """Clock times of every command the (innermost) backend receives from now on: wraps
    its send_joint_command (through a FaultInjector, the one it forwards to)."""
    be = arm.safety._backend
    inner = getattr(be, "inner", be)
    times: list = []
    send = inner.send_joint_command

    def counting(q):
        times.append(inner.clock.now())
        send(q)
    inner.send_joint_command = counting
    return times


def press_trajectory(arm, depth: float, speed: float, approach_height: float = 0.01):
    """A straight press along the normal at the chart centre at tip speed `speed` (m/s), down
    to `depth` (m) and back: robots.lift_path on one chart point (phases approach, retract)."""
    from robots import lift_path
    surf = arm.scene.surface
    uv = np.array(surf.extent) / 2
    return lift_path(arm.robot, arm.scene, uv[None], depth=depth,
                     approach_height=approach_height, speed=speed, approach_speed=speed)


def normal_forces(arm, seconds: float) -> np.ndarray:
    """Measured force along the outward normal (N) once a period for `seconds` (the arm
    is not commanded)."""
    surf = arm.scene.surface
    out = []
    t_next = arm.clock.now()
    for _ in range(int(round(seconds / arm.period))):
        t_next += arm.period
        arm.clock.sleep_until(t_next)
        w, _ = arm.measured_cf()
        T, _ = arm.measured_cp()
        uv, _ = surf.project(T[:3, 3][None])
        out.append(float(w[:3] @ surf.normal(uv)[0]))
    return np.array(out)

"""Simulated backend: joint servo with delay and lag, tissue contact, F/T sensor model.

Per control tick k (time k * period):
1. setpoints sent `delay_periods` ticks ago become active (transport + controller delay);
2. each joint follows the active setpoint with a first-order lag of time constant `tau`
   (discretised exactly: q += (1 - exp(-T / tau)) (q_sp - q)), clipped to the joint
   limits (hard stops); disabled = brakes on, q frozen;
3. contact (the convention of the interfaces note): the tip sphere of radius
   r = robot.tip_radius at height h above the surface (surface.project) indents it by
   delta = max(0, r - h); the force on the tool is k(u, v) * delta along the outward
   normal, applied at the contact point (tip centre - r n), k from
   `tissue.stiffness_at(uv)`; outside the chart there is no tissue;
4. the F/T sensor reports that wrench in its own frame plus a constant bias (drawn once
   from the seed) and white noise (sd `ft_noise_sd`, N; `ft_torque_noise_sd`, N m);
   encoders add `encoder_sd` noise.

Time is driven by the clock: the backend integrates lazily up to `clock.now()` whenever
it is called, so with a `SimClock` a test runs as fast as the CPU allows and stays
deterministic for a seed, and with a `WallClock` it keeps real time.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from robots.robot import Robot

from .backend import JointReading, Tick, TickCallback, WrenchReading
from .calibration import SensorMount
from .clock import Clock
from .errors import CommandError, StateError


@dataclass(frozen=True)
class SimParams:
    """Response of a simulated arm. Times in s, noise in rad / m, N, N m."""

    delay_periods: int = 2
    tau: float = 0.005
    encoder_sd: float = 1e-6
    ft_noise_sd: float = 0.03
    ft_torque_noise_sd: float = 1e-3
    ft_bias_sd: float = 0.3


class SimBackend:
    """A simulated arm behind the Backend protocol (see the module docstring).

    `tissue`: object with `stiffness_at(uv (N, 2) m) -> (N,) N/m`, or None (no contact).
    `scene`: needs `scene.surface` with `project`, `normal`, `extent`.
    """

    name = "sim"

    def __init__(self, robot: Robot, clock: Clock, *, period: float,
                 params: SimParams = SimParams(), mount: SensorMount = SensorMount(),
                 scene: Any = None, tissue: Any = None, seed: int = 0,
                 q0: Optional[np.ndarray] = None) -> None:
        if tissue is not None and scene is None:
            raise CommandError("SimBackend: a tissue needs a scene (its surface gives the "
                               "contact geometry); pass scene=Scene.default(robot)")
        self.robot = robot
        self.clock = clock
        self.period = float(period)
        self.params = params
        self.mount = mount
        self.surface = None if scene is None else scene.surface
        self.tissue = tissue
        self.n_joints = robot.nq
        self._rng = np.random.default_rng(seed)
        self._bias = np.concatenate([self._rng.normal(0.0, params.ft_bias_sd, 3),
                                     self._rng.normal(0.0, params.ft_bias_sd * 0.02, 3)])
        self._ft_sd = np.repeat([params.ft_noise_sd, params.ft_torque_noise_sd], 3)
        q0 = robot.q_home if q0 is None else q0
        self._q = np.array(q0, dtype=float)
        if self._q.shape != (self.n_joints,):
            raise CommandError(f"SimBackend: q0 has shape {self._q.shape}, expected ({self.n_joints},)")
        self._qd = np.zeros(self.n_joints)
        self._sp = self._q.copy()
        self._queue: deque[tuple[int, np.ndarray]] = deque()
        self._k = math.floor(clock.now() / self.period + 1e-9)
        self._alpha = 1.0 - np.exp(-self.period / params.tau) if params.tau > 0 else 1.0
        self._enabled = False
        self._open = False
        self._cb: Optional[TickCallback] = None
        self._advancing = False
        self._last = self._make_tick(self._k * self.period)
        self._reading = JointReading(self._last.t, self._last.q, self._last.qd)
        self._wrench = WrenchReading(self._last.t, self._last.wrench)

    # ---- physics -------------------------------------------------------------
    def contact(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """(force (3,) N base, contact point (3,) base, indentation m, tip pose 4x4) at q."""
        T = self.robot.fk(q)
        p = T[:3, 3]
        if self.surface is None or self.tissue is None:
            return np.zeros(3), p.copy(), 0.0, T
        u, v, h = self.surface.project_point(p)
        r = self.robot.tip_radius
        delta = r - h
        u_max, v_max = self.surface.extent
        if delta <= 0.0 or not (0.0 <= u <= u_max and 0.0 <= v <= v_max):
            return np.zeros(3), p.copy(), 0.0, T
        uv = np.array([[u, v]])
        n = self.surface.normal_at(u, v)
        k = float(np.asarray(self.tissue.stiffness_at(uv), dtype=float).reshape(-1)[0])
        return k * delta * n, p - r * n, delta, T

    def _make_tick(self, t: float) -> Tick:
        force, point, delta, T = self.contact(self._q)
        if delta > 0.0:
            raw = self.mount.raw_from_contact(T, force, point) + self._bias
        else:  # out of contact the sensor reads its bias (and noise)
            raw = self._bias
        # one draw for the F/T noise (6) and the encoder noise (n): the same stream as
        # drawing them one after the other
        z = self._rng.standard_normal(6 + self.n_joints)
        q_meas = self._q + self.params.encoder_sd * z[6:]
        return Tick(t, q_meas, self._qd, raw + self._ft_sd * z[:6])

    def _step(self) -> None:
        self._k += 1
        k = self._k
        while self._queue and self._queue[0][0] <= k:
            self._sp = self._queue.popleft()[1]
        if self._enabled:
            q_new = self._q + self._alpha * (self._sp - self._q)
            np.maximum(q_new, self.robot.q_min, out=q_new)  # hard stops
            np.minimum(q_new, self.robot.q_max, out=q_new)
        else:
            q_new = self._q
        self._qd = (q_new - self._q) / self.period  # a new array every tick: Ticks share it
        self._q = q_new
        tick = self._last = self._make_tick(k * self.period)
        self._reading = JointReading(tick.t, tick.q, tick.qd)
        self._wrench = WrenchReading(tick.t, tick.wrench)
        if self._cb is not None:
            self._cb(tick)

    def _advance(self) -> None:
        if self._advancing:
            return
        self._advancing = True
        try:
            k_now = math.floor(self.clock.now() / self.period + 1e-9)
            while self._k < k_now:
                self._step()
        finally:
            self._advancing = False

    # ---- Backend protocol ----------------------------------------------------
    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False
        self._enabled = False

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        self._advance()
        self._enabled = bool(on)
        self._sp = self._q.copy()
        self._queue.clear()

    def send_joint_command(self, q: np.ndarray) -> None:
        if not self._open:
            raise StateError("SimBackend: command to a closed backend; call open() first")
        self._advance()
        self._queue.append((self._k + max(1, self.params.delay_periods), np.array(q, dtype=float)))

    def hold(self) -> None:
        self._advance()
        self._queue.clear()
        self._sp = self._q.copy()

    def read_state(self, timeout: float = 0.1) -> JointReading:
        self._advance()
        return self._reading

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        self._advance()
        return self._wrench

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._cb = cb

    # ---- ground truth for tests and reports -----------------------------------
    @property
    def true_q(self) -> np.ndarray:
        """Actual joint position (no encoder noise)."""
        return self._q.copy()

    @property
    def true_bias(self) -> np.ndarray:
        """The sensor bias drawn from the seed (what calibration should recover)."""
        return self._bias.copy()

"""Fault injection: a backend wrapper that drops, delays and corrupts packets.

`FaultInjector(backend, FaultConfig(...))` sits between the safety layer and a backend
(sim or real) and, from `start` (s) on (the times of `spikes`, `nan_at` and
`unresponsive_after` count from `start`):

- drops commands with probability `drop_commands` and readings / ticks with
  probability `drop_readings` (a dropped reading repeats the previous one, with its
  old timestamp);
- delivers commands `late_commands` periods late and readings `late_readings` periods
  late (old timestamps);
- adds `spike_force` newtons along the sensor z to the raw wrench at each time in
  `spikes` (one sample each);
- makes the joint and force readings NaN at each time in `nan_at` (one sample each);
- from `stuck_after` (s) on, the raw wrench repeats the one it read then, bit for bit,
  with fresh timestamps and live joints (a stuck force sensor);
- stops answering from `unresponsive_after` (s): every call waits its timeout on the
  backend clock and raises BackendTimeout; no ticks arrive.

Deterministic for a seed.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .backend import Backend, BackendWrapper, JointReading, Tick, TickCallback, WrenchReading
from .errors import BackendTimeout


@dataclass(frozen=True)
class FaultConfig:
    """What to inject (see the module docstring). Times in s, forces in N."""

    seed: int = 0
    start: float = 0.0
    drop_commands: float = 0.0
    drop_readings: float = 0.0
    late_commands: int = 0
    late_readings: int = 0
    spikes: tuple[float, ...] = ()
    spike_force: float = 50.0
    nan_at: tuple[float, ...] = ()
    stuck_after: Optional[float] = None
    unresponsive_after: Optional[float] = None


class FaultInjector(BackendWrapper):
    """A Backend that injects the faults of a FaultConfig into `inner`."""

    def __init__(self, inner: Backend, config: FaultConfig) -> None:
        super().__init__(inner)
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._cb: Optional[TickCallback] = None
        self._late: deque[Tick] = deque()
        self._cmds: deque[tuple[float, np.ndarray]] = deque()
        self._delivered: Optional[Tick] = None
        self._stuck: Optional[tuple[FaultConfig, np.ndarray]] = None   # (its config, the wrench)
        self.n_dropped_commands = 0
        self.n_dropped_readings = 0
        inner.set_tick_callback(self._on_inner_tick)

    def _active(self, t: float) -> bool:
        return t >= self.config.start

    def _dead(self) -> bool:
        u = self.config.unresponsive_after
        return u is not None and self.clock.now() >= self.config.start + u

    def _timeout(self, what: str, timeout: float) -> None:
        self.clock.sleep(timeout)
        raise BackendTimeout(f"{self.name} backend did not answer {what} within "
                             f"{timeout * 1e3:.1f} ms: check the connection and the robot "
                             "controller")

    @staticmethod
    def _hit(t: float, times: tuple[float, ...], period: float) -> bool:
        return any(abs(t - ts) < 0.5 * period for ts in times)

    def _on_inner_tick(self, tick: Tick) -> None:
        cfg, T = self.config, self.period
        u = cfg.unresponsive_after
        if u is not None and tick.t >= cfg.start + u:
            return
        while self._cmds and self._cmds[0][0] <= tick.t + 1e-12:
            self.inner.send_joint_command(self._cmds.popleft()[1])
        if self._active(tick.t):
            if self._hit(tick.t - cfg.start, cfg.spikes, T):
                w = tick.wrench.copy()
                w[2] += cfg.spike_force
                tick = Tick(tick.t, tick.q, tick.qd, w)
            if cfg.stuck_after is not None and tick.t >= cfg.start + cfg.stuck_after - 0.5 * T:
                if self._stuck is None or self._stuck[0] is not cfg:
                    self._stuck = (cfg, tick.wrench.copy())
                tick = Tick(tick.t, tick.q, tick.qd, self._stuck[1].copy())
            if self._hit(tick.t - cfg.start, cfg.nan_at, T):
                tick = Tick(tick.t, np.full_like(tick.q, np.nan), tick.qd,
                            np.full_like(tick.wrench, np.nan))
        self._late.append(tick)
        late = cfg.late_readings if self._active(tick.t) else 0
        if len(self._late) <= late:
            return
        while len(self._late) > late + 1:
            self._late.popleft()
        out = self._late.popleft()
        if self._active(tick.t) and self._rng.random() < cfg.drop_readings:
            self.n_dropped_readings += 1
            return
        self._delivered = out
        if self._cb is not None:
            self._cb(out)

    # ---- Backend protocol ----------------------------------------------------------
    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._cb = cb

    def send_joint_command(self, q: np.ndarray) -> None:
        if self._dead():
            self._timeout("a joint command", 0.1)
        t = self.clock.now()
        if self._active(t):
            if self._rng.random() < self.config.drop_commands:
                self.n_dropped_commands += 1
                return
            if self.config.late_commands > 0:
                self._cmds.append((t + self.config.late_commands * self.period,
                                   np.array(q, dtype=float)))
                return
        self.inner.send_joint_command(q)

    def hold(self) -> None:
        if self._dead():
            self._timeout("hold", 0.1)
        self._cmds.clear()
        self.inner.hold()

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        if self._dead():
            self._timeout("enable/disable", timeout)
        self.inner.set_enabled(on, timeout)

    def read_state(self, timeout: float = 0.1) -> JointReading:
        if self._dead():
            self._timeout("a joint state request", timeout)
        r = self.inner.read_state(timeout)
        d = self._delivered
        return r if d is None else JointReading(d.t, d.q, d.qd)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        if self._dead():
            self._timeout("a force/torque request", timeout)
        r = self.inner.read_wrench(timeout)
        d = self._delivered
        return r if d is None else WrenchReading(d.t, d.wrench)

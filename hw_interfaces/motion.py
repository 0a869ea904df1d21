"""Point-to-point joint moves for `move_jp`: a jerk-limited profile (ruckig) sampled at
the servo rate and streamed through the safety layer by a `MoveHandle`."""
from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from .clock import servo_section
from .errors import CommandError, MotionCancelled, MotionTimeout
from .phase import DeadlineGrid

if TYPE_CHECKING:  # pragma: no cover
    from .base import Adapter


def plan_move(q0: np.ndarray, q1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
              j_max: np.ndarray, period: float, scale: float = 0.8) -> np.ndarray:
    """Setpoints (M, n) from q0 to q1 (rest to rest), one per control period, within
    `scale` times the velocity, acceleration and jerk limits. Row 0 is one period
    after the start; the last row is q1."""
    n = len(q0)
    inp = InputParameter(n)
    inp.current_position = np.asarray(q0, dtype=float).tolist()
    inp.target_position = np.asarray(q1, dtype=float).tolist()
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.max_velocity = (scale * np.asarray(v_max)).tolist()
    inp.max_acceleration = (scale * np.asarray(a_max)).tolist()
    inp.max_jerk = (scale * np.asarray(j_max)).tolist()
    traj = Trajectory(n)
    res = Ruckig(n).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise CommandError(f"move_jp: no time-optimal profile from {q0} to {q1} ({res})")
    m = max(1, int(np.ceil(traj.duration / period - 1e-9)))
    out = np.empty((m, n))
    for i in range(m):
        out[i] = traj.at_time(min((i + 1) * period, traj.duration))[0]
    out[-1] = q1
    return out


class MoveHandle:
    """A pending `move_jp`. The move advances while `wait()` runs (it streams the
    setpoints at the servo rate on the adapter's clock), then settles on the goal and
    stays there (streaming stops; the last setpoint is the goal). `wait(timeout)` raises MotionTimeout (the arm held) when the goal is not
    reached in `timeout` seconds of the adapter's clock."""

    def __init__(self, adapter: "Adapter", q_goal: np.ndarray, setpoints: np.ndarray,
                 settle_tol: float) -> None:
        self._adapter = adapter
        self.q_goal = q_goal
        self.setpoints = setpoints
        self.settle_tol = float(settle_tol)
        self.duration = len(setpoints) * adapter.period
        self.done = False
        self.cancelled = False
        self._k = 0

    @property
    def is_busy(self) -> bool:
        """True until the move has finished or been cancelled."""
        return not (self.done or self.cancelled)

    def cancel(self) -> None:
        self.cancelled = True

    def wait(self, timeout: Optional[float] = None) -> "MoveHandle":
        """Run the move to completion (or raise). Default timeout: 2 x duration + 2 s.
        The streaming runs in a `servo_section` (no garbage-collector pauses)."""
        a = self._adapter
        if self.done:
            return self
        if self.cancelled:
            raise MotionCancelled("move_jp was pre-empted by another command or a hold")
        timeout = 2.0 * self.duration + 2.0 if timeout is None else float(timeout)
        try:
            with servo_section():
                self._stream(timeout)
        except BaseException:
            self.cancelled = True
            a._move_finished(self)
            raise
        self.done = True
        a._move_finished(self)
        a.safety.idle()
        return self

    def _stream(self, timeout: float) -> None:
        """Stream the remaining setpoints, then the goal until the arm settles on it
        (MotionTimeout, the arm held, after `timeout` s of the adapter's clock), one a
        deadline of a `DeadlineGrid`: phase-locked to the backend's ticks, and after a
        stall the rest delayed by whole periods, never sent as a catch-up burst."""
        a = self._adapter
        clock = a.clock
        t_start = clock.now()
        a.safety.deliver_ticks()
        grid = DeadlineGrid(a.period, t_start, a.safety.last_tick_time)
        while True:
            # the ticks due before the deadline are monitored while waiting for it
            grid.wait(clock, poll=a.safety.deliver_ticks)
            if self.cancelled:
                raise MotionCancelled("move_jp was pre-empted by another command or a hold")
            if clock.now() - t_start > timeout:
                a.hold()
                q, _ = a.measured_js()
                raise MotionTimeout(
                    f"move_jp did not reach its goal within {timeout:.3f} s (planned "
                    f"{self.duration:.3f} s); remaining error "
                    f"{float(np.max(np.abs(q - self.q_goal))):.2e}; arm held")
            if self._k < len(self.setpoints):
                a._servo(self.setpoints[self._k], "move")
                self._k += 1
            else:
                q, _ = a.measured_js()
                if np.max(np.abs(q - self.q_goal)) <= self.settle_tol:
                    return
                a._servo(self.q_goal, "move")
            grid.relock(a.safety.last_tick_time)

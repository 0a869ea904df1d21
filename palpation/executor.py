"""What carries out a search's actions: the Executor protocol and the simulated one.

The search loop (`palpation.loop`) hands an executor either probe points (discrete
mode, the paper's Algorithm 1) or a planned surface path (continuous mode, Algorithm
2) and gets back :class:`Measurements`: where each value was measured (chart, m), the
stiffness values (phantom units), their position sd (m), the robot time of each
(s since the search began) and the robot time the action took. The loop never knows
what is behind it: :class:`PhantomExecutor` (here) simulates tissue and sensor;
`palpation.app.executor.RobotExecutor` lifts the path to joint space and drives a
robot adapter over any backend.

Time model of PhantomExecutor (:class:`~palpation.options.TimeModel`, all settable):
- a probe costs the transfer from the tool's last point (`transfer_overhead` s plus the
  straight line at `transfer_speed` m/s; none before the first probe) plus
  `probe_cycle` s (approach, press, dwell, retract); its value is taken when the cycle
  ends;
- a continuous plan costs its own duration (the planner's primitive timing), or, with
  `palpation_speed` set, its arc length at that speed plus `plan_overhead` (half of it
  before the path: the robot's rests and ramps), plus `contact_overhead` before the path
  when it does not start where the previous plan ended (the indentation: the first
  plan, one after a probe); each value is taken when the tool passes its sample.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .options import TimeModel
from .phantom import Phantom
from .sensing import Indenter
from .trajectory import PlannedPath

__all__ = ["Measurements", "Executor", "PhantomExecutor"]


@dataclass(frozen=True)
class Measurements:
    """What one action measured, in order. Chart points m, values in phantom units.

    points: (k, 2) where each value was measured (chart, m).
    values: (k,) stiffness (phantom units).
    position_sd: (k,) sd (m) of each point (the GP's input noise).
    t: (k,) robot time (s, since the search began) of each value.
    duration: robot time (s) the whole action took.
    status: "ok"; "unreachable" (the action could not be planned or lifted, nothing
        moved); "missed" (it ran but measured nothing, e.g. no contact); "stopped" (a
        safety stop ended it early, the executor recovered; what was measured before
        is kept); "aborted" (the executor cannot go on, e.g. re-arming failed: the
        loop ends, the search keeps what it measured).
    reason: what went wrong, for the log (empty when ok).
    """

    points: np.ndarray
    values: np.ndarray
    position_sd: np.ndarray
    t: np.ndarray
    duration: float
    status: str = "ok"
    reason: str = ""

    def __len__(self) -> int:
        return len(self.values)

    @classmethod
    def empty(cls, t: float, status: str, reason: str, duration: float = 0.0) -> "Measurements":
        """No measurement: an action that failed (`status`) at robot time t (s)."""
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), z, z, z, float(duration), status, reason)


@runtime_checkable
class Executor(Protocol):
    """Carries out the loop's actions and reports what was measured (module docstring)."""

    @property
    def time(self) -> float:
        """Robot time (s) spent since the search began."""

    def probe(self, point: np.ndarray) -> Measurements:
        """One discrete press at chart point (2,) m."""

    def palpate(self, plan: PlannedPath) -> Measurements:
        """Palpate along `plan` (chart, m), measuring at its samples."""


class PhantomExecutor:
    """Simulated tissue and sensor: a press lands within `position_sd` (m) of the
    commanded chart point, the indenter measures the phantom there; the value enters
    the belief at the commanded point with that input noise. Draws from `rng` (the
    search's, so a seed fixes the whole run). Time: `time_model` (module docstring)."""

    def __init__(self, phantom: Phantom, indenter: Indenter, rng: np.random.Generator,
                 position_sd: float = 0.0, time_model: TimeModel = TimeModel()) -> None:
        self.phantom, self.indenter, self.rng = phantom, indenter, rng
        self.position_sd = float(position_sd)
        self.time_model = time_model
        self._t = 0.0
        self._at: np.ndarray | None = None          # the tool's last chart point (m)
        self._pressed = False                         # still pressed in where the last plan ended
        self._hi = np.asarray(phantom.extent, dtype=float)

    @property
    def time(self) -> float:
        return self._t

    def _sense(self, x: np.ndarray) -> float:
        actual = x if self.position_sd == 0 else np.clip(
            x + self.position_sd * self.rng.standard_normal(2), 0.0, self._hi)
        k = float(self.phantom.stiffness_at(actual[None])[0])
        return self.indenter.measure(k, self.rng) / self.phantom.stiffness_scale

    def _measured(self, pts: np.ndarray, vals: list, t: np.ndarray, duration: float) -> Measurements:
        self._t += duration
        self._at = pts[-1].copy()
        return Measurements(pts, np.array(vals), np.full(len(vals), self.position_sd), t, duration)

    def probe(self, point: np.ndarray) -> Measurements:
        x = np.asarray(point, dtype=float).reshape(2)
        duration = float(self.time_model.probe_time(self._at, x[None])[0])
        self._pressed = False
        return self._measured(x[None].copy(), [self._sense(x)], np.array([self._t + duration]), duration)

    def palpate(self, plan: PlannedPath) -> Measurements:
        pts = np.asarray(plan.samples, dtype=float)
        vals = [self._sense(p) for p in pts]
        speed = self.time_model.palpation_speed
        if speed is None:
            times, duration = np.asarray(plan.times, dtype=float), plan.duration
        else:
            tm = self.time_model
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.dense, axis=0), axis=1))])
            goes_on = self._pressed and bool(np.allclose(plan.dense[0], self._at, rtol=0.0, atol=1e-9))
            lead = 0.5 * tm.plan_overhead + (0.0 if goes_on else tm.contact_overhead)
            times = lead + np.interp(plan.times, plan.dense_times, cum) / speed
            duration = float(cum[-1]) / speed + tm.plan_overhead + (0.0 if goes_on else tm.contact_overhead)
        self._pressed = True
        return self._measured(pts.copy(), vals, self._t + times, float(duration))

"""Dry run (hardware in the loop): execute a timed joint trajectory through an adapter,
its safety layer and its backend at the real servo rate, on the code path a real robot
uses, and report how well the loop kept time and tracked.

The loop is paced on the adapter's clock: a `WallClock` (connect(..., realtime=True))
sleeps until 0.3 ms before each deadline and then spins; the garbage collector is
paused during the loop (`clock.servo_section`). The command of each tick is prepared
one period ahead, so that it reaches the backend at its deadline whatever the reads and
the checks cost: tick k waits for its deadline, reads the tick time and sends command k
(`servo_checked`, first thing), then reads the joints and the calibrated wrench and
prepares command k + 1: asks the guard (if any) for it and runs every safety check of it
against command k (`check_servo_jp`), the setpoint it follows; command 0 is prepared
before the first deadline from the wrench read then. The deadlines fall half a control
period after the backend's ticks and stay there (`phase.DeadlineGrid`); a late wake-up
starts the next period from itself and the lock takes the delay back a few microseconds
a tick. A tick later than one period past its deadline (the process was stalled) delays
the rest of the trajectory by whole periods (`n_slips` counts them): the stream pauses, it
never catches up with a burst of setpoints, which the arm would take as one jump (a guard
reading the force of before the burst would press on past its bound).

A guard (`hw_interfaces.guards`: `ForceGuard`, `DepthAdmittance`, any `TickGuard`) turns
the planned sample q[k] and the wrench read at tick k - 1 (right after command k - 1 was
sent, one period before deadline k) into command k, or None: nothing is sent at k, the
stream ends there and the arm holds its last setpoint (the commands already sent are
carried out, as on a real arm: see docs/hardware.md, "Force guard and recovery"). Whatever the
guard commands goes through every check of the safety layer.
"""
from __future__ import annotations

import gc
import json
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from .base import Adapter
from .clock import servo_section
from .errors import CommandError, SafetyStop
from .guards import TickGuard
from .phase import DeadlineGrid


@dataclass
class DryRunReport:
    """Figures of one dry run. Times s, rates Hz, joint errors rad or m, tip error m, N.

    `period_error_p50/p99/max`: |actual tick period - nominal| statistics.
    `max_tracking_error`: max over ticks and joints of |q_measured - q_commanded|
    (includes the platform's delay and lag). `max_tip_error`: the same in tip position.
    Arrays per tick (the ticks where a command was sent): `t` (tick times), `q_cmd` (the
    commands actually sent: the guard's, else the plan's), `q_plan` (the planned samples),
    `q` (measured at the tick, right after its command was sent: the arm has not
    received it yet), `wrench` (calibrated, base, read with `q`; the guard's input for the
    next tick's command),
    `tip` (measured tip centre); a stop found by the reads after the last command sent
    leaves that tick's `q`, `wrench` and `tip` NaN (the command was sent; the figures skip
    them). `stop`: the SafetyStop that ended the run early, or None.
    `guard_tripped`: a guard ended the stream (at tick `k_trip`, no command sent there;
    the arm holds its last setpoint). A guard trip is not a failure: `ok` stays True.
    `n_slips`: ticks more than a period late, each delaying the rest of the stream by
    whole periods.
    """

    platform: str
    nominal_rate: float
    n_ticks: int
    duration: float
    achieved_rate: float
    period_error_p50: float
    period_error_p99: float
    period_error_max: float
    max_tracking_error: float
    max_tip_error: float
    max_force: float
    completed: bool
    stop: Optional[SafetyStop] = None
    guard_tripped: bool = False
    k_trip: Optional[int] = None
    n_slips: int = 0
    t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    q_cmd: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    q_plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    wrench: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)), repr=False)
    tip: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)

    @property
    def ok(self) -> bool:
        """True when the trajectory ran without a safety stop, to its end or until its
        guard ended it."""
        return (self.completed or self.guard_tripped) and self.stop is None

    def as_dict(self) -> dict[str, Any]:
        """The scalar figures (JSON-ready)."""
        keys = ("platform", "nominal_rate", "n_ticks", "duration", "achieved_rate",
                "period_error_p50", "period_error_p99", "period_error_max",
                "max_tracking_error", "max_tip_error", "max_force", "completed",
                "guard_tripped", "k_trip", "n_slips")
        d = {k: getattr(self, k) for k in keys}
        d["stop"] = None if self.stop is None else self.stop.cause
        return d

    def __str__(self) -> str:
        return json.dumps(self.as_dict())


def resample(t: np.ndarray, q: np.ndarray, period: float) -> np.ndarray:
    """Joint samples (M, n) at t[0] + k * period by linear interpolation."""
    m = int(np.floor((t[-1] - t[0]) / period + 1e-9)) + 1
    tk = t[0] + period * np.arange(m)
    return np.column_stack([np.interp(tk, t, q[:, j]) for j in range(q.shape[1])])


def stream_start(q0: np.ndarray, guard: Optional[TickGuard] = None) -> np.ndarray:
    """Where a stream whose first sample is q0 (rad) starts: `guard.start(q0)` for a guard
    that has it (e.g. a DepthAdmittance carrying an offset), else q0."""
    return guard.start(q0) if callable(getattr(guard, "start", None)) else np.asarray(q0, dtype=float)


def dry_run(adapter: Adapter, trajectory: Any, *, approach: bool = True,
            raise_on_stop: bool = False, guard: Optional[TickGuard] = None) -> DryRunReport:
    """Execute `trajectory` (with `t` (M,) s and `q` (M, nq)) through `adapter`.

    The adapter must be enabled. If the arm's setpoint is further from the stream's
    start (q[0], or `guard.start(q[0])` for a guard that has it) than the safety layer's
    rest deadband, it first moves there with move_jp (`approach=True`) or raises
    CommandError. Samples are resampled to the servo rate when needed. A SafetyStop
    ends the run: the report records it (`stop`, `completed=False`), or it is raised
    when `raise_on_stop`. At the end the arm settles on its last setpoint; after a stop or on
    any exception it is held where it is.

    `guard` (a TickGuard, e.g. ForceGuard or DepthAdmittance, built for the trajectory
    at the servo rate): asked every tick for command k given k, q[k] and the wrench read
    at tick k - 1 (`measured_cf`, right after command k - 1 was sent: one period before
    deadline k; for k = 0 the wrench before the stream); None ends the stream
    (`guard_tripped`, `k_trip`) and the arm holds its last setpoint: it is not held where it stands, so
    the commands already sent are carried out (a real arm's delay and lag).
    """
    try:
        t = np.asarray(trajectory.t, dtype=float).reshape(-1)
        q = np.asarray(trajectory.q, dtype=float)
    except AttributeError as exc:
        raise CommandError("dry_run: trajectory needs fields t (M,) and q (M, nq), e.g. a "
                           "robots.lift JointTrajectory") from exc
    n = adapter.n_joints
    if q.ndim != 2 or q.shape[1] != n or len(t) != len(q) or len(t) < 2:
        raise CommandError(f"dry_run: trajectory q has shape {q.shape} and t {t.shape}; "
                           f"expected q (M, {n}) and t (M,) with M >= 2")
    if not np.all(np.diff(t) > 0):
        raise CommandError("dry_run: trajectory times must increase strictly")
    T = adapter.period
    if np.max(np.abs(np.diff(t) - T)) > 1e-6 * T:
        q = resample(t, q, T)
    m = len(q)
    if guard is not None:
        if not callable(getattr(guard, "command", None)):
            raise CommandError(f"dry_run: guard {type(guard).__name__} has no "
                               "command(k, q_k, wrench) method (see hw_interfaces.guards)")
        n_g = getattr(guard, "n_ticks", None)
        if n_g is not None and n_g != m:
            raise CommandError(f"dry_run: the guard was built for {n_g} ticks but the "
                               f"trajectory streams {m} at {adapter.servo_rate:.0f} Hz; build "
                               "it on the trajectory sampled at the servo rate "
                               "(hw_interfaces.dryrun.resample)")
        p_g = getattr(guard, "period", None)
        if p_g is not None and abs(p_g - T) > 1e-9 * T:
            raise CommandError(f"dry_run: the guard's period {p_g * 1e3:.3f} ms is not the "
                               f"arm's {T * 1e3:.3f} ms; build it with period=arm.period")
    q_first = stream_start(q[0], guard)
    q_now, _ = adapter.setpoint_js()
    gap = float(np.max(np.abs(q_now - q_first)))
    if gap > adapter.safety.config.rest_deadband and not approach:
        raise CommandError(f"dry_run: the arm's setpoint is {gap:.3g} from the "
                           "trajectory start; move there first or pass approach=True")
    ticks = np.full(m, np.nan)
    q_meas = np.full((m, n), np.nan)
    q_sent = np.full((m, n), np.nan)
    wrench = np.full((m, 6), np.nan)
    stop: Optional[SafetyStop] = None
    clock = adapter.clock
    k_done = 0
    grid: Optional[DeadlineGrid] = None
    k_trip: Optional[int] = None
    # Real-time hygiene for the whole streamed part (approach included), after a full
    # collection now, while nothing streams yet.
    gc.collect()
    approached = False
    try:
        with servo_section():
            if gap > adapter.safety.config.rest_deadband:
                adapter.move_jp(q_first).wait()   # a stop here propagates, as before streaming
            approached = True
            if guard is not None and hasattr(guard, "reset"):
                guard.reset()

            def prepare(j: int, w: np.ndarray):
                """Command j from the wrench w, every safety check run against the last
                setpoint sent; None: the guard ended the stream."""
                cmd = q[j] if guard is None else guard.command(j, q[j], w)
                return None if cmd is None else adapter.check_servo_jp(cmd)

            adapter.safety.deliver_ticks()
            grid = DeadlineGrid(T, clock.now(), adapter.safety.last_tick_time)
            nxt = prepare(0, adapter.measured_cf()[0])
            for k in range(m):
                if nxt is None:
                    k_trip = k
                    break
                # the ticks due before the deadline are monitored while waiting for it
                ticks[k] = grid.wait(clock, poll=adapter.safety.deliver_ticks)
                adapter.servo_checked(nxt)     # first thing at the deadline: checked last cycle
                q_sent[k] = nxt.q
                k_done = k + 1
                grid.relock(adapter.safety.last_tick_time)
                q_meas[k], _ = adapter.measured_js()
                wrench[k], _ = adapter.measured_cf()
                if k + 1 < m:
                    nxt = prepare(k + 1, wrench[k])
    except SafetyStop as exc:
        if not approached:
            raise
        stop = exc
    finally:
        try:
            if stop is None and (k_trip is not None or k_done == m):
                adapter.safety.idle()  # the stream ended: the arm settles on its last setpoint
            else:
                adapter.hold()
        except Exception:  # noqa: BLE001 - the arm must be left held whatever failed
            pass
    if stop is not None and raise_on_stop:
        raise stop
    ticks, q_meas, wrench = ticks[:k_done], q_meas[:k_done], wrench[:k_done]
    q_cmd, q_plan = q_sent[:k_done], q[:k_done]
    periods = np.diff(ticks)
    err = np.abs(periods - T) if periods.size else np.zeros(1)
    # a stop in the reads after the last command leaves that tick's readings NaN
    q_ok, w_ok = np.isfinite(q_meas).all(axis=1), np.isfinite(wrench).all(axis=1)
    tip_meas = np.full((k_done, 3), np.nan)
    for i in np.flatnonzero(q_ok):
        tip_meas[i] = adapter.robot.fk(q_meas[i])[:3, 3]
    tip_cmd = np.array([adapter.robot.fk(x)[:3, 3] for x in q_cmd]).reshape(-1, 3)
    return DryRunReport(
        platform=adapter.platform, nominal_rate=adapter.servo_rate, n_ticks=k_done,
        duration=float(ticks[-1] - ticks[0]) if k_done > 1 else 0.0,
        achieved_rate=float((k_done - 1) / (ticks[-1] - ticks[0])) if k_done > 1 else 0.0,
        period_error_p50=float(np.percentile(err, 50)),
        period_error_p99=float(np.percentile(err, 99)),
        period_error_max=float(err.max()),
        max_tracking_error=float(np.max(np.abs(q_meas - q_cmd)[q_ok], initial=0.0)),
        max_tip_error=float(np.max(np.linalg.norm(tip_meas - tip_cmd, axis=1)[q_ok], initial=0.0)),
        max_force=float(np.max(np.linalg.norm(wrench[:, :3], axis=1)[w_ok], initial=0.0)),
        completed=stop is None and k_done == m, stop=stop,
        guard_tripped=k_trip is not None, k_trip=k_trip, n_slips=0 if grid is None else grid.n_slips,
        t=ticks, q_cmd=q_cmd, q_plan=q_plan, q=q_meas, wrench=wrench, tip=tip_meas)

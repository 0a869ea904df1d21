"""The safety layer: the only way from an adapter to its backend.

`SafetyLayer` wraps a Backend and checks every command before it is forwarded, and
every reading as it comes back:

commands (`send_joint_command`, refused with a SafetyStop, the arm held):
  shape (CommandError, not a stop), NaN/Inf, joint position limits, velocity limits
  (the step from the previous setpoint must be reachable within one control period at
  v_max), acceleration limits (finite difference of those velocities, a_max), the
  robot's configuration constraints (`robot.config_constraints`), the workspace box of
  the tip (base frame), the distance of every robot link to the scene's bodies (with a
  scene: below `collision_margin` -> CollisionStop; the tip's contact with the organ is
  not a pair).
  A command is also refused (StaleDataStop) when the latest reading is older than
  `stale_periods` periods: nothing is forwarded on readings that stopped coming.
every control tick (the backend's tick callback; `stop within one control period`):
  non-finite readings -> SensorFaultStop; the raw wrench the same, bit for bit, on
  `stuck_periods` ticks in a row -> SensorFaultStop (a stuck sensor or amplifier, or a
  force stream that died while the joint stream goes on: a real sensor's last bits
  always move); a gap in the ticks or a reading older than
  `stale_periods` periods -> StaleDataStop; the calibrated contact force above
  `force_cap` -> ForceCapStop; no fresh command for `watchdog_periods` while streaming
  -> WatchdogStop.
e-stop (`estop()`): held and disabled.

A command is checked and sent in one call (`send_joint_command`), or in two, so that a
loop can check the next command ahead of its deadline and send it at the deadline:
`check_joint_command(q)` runs every command check above against the last setpoint sent
and returns a `CheckedCommand`; `send_checked(c)` forwards it after raising any stop found
since (every tick up to the send monitored first: a lazy backend such as the simulator
runs its due ticks there, a real one returns its latest packet), and only while the setpoint it was checked against is still the last one sent
(nothing sent, held, idled, re-armed or stopped in between), else StateError: a checked
command is good for the next send only.

The layer only checks: it never generates motion. A stop (every cause, the force cap
included) holds the arm where it is, logs a /arm/safety event, flushes the log and puts
the layer in FAULT. A stop found by a command is raised at once; one found on a tick is
raised by the next command; one found outside the layer (`stop()`: no safe retraction,
see `hw_interfaces.retract`) is recorded and logged the same way. Commands in FAULT
raise StateError until `reset()` (the adapter's `enable()`) re-arms the layer. The
motions that follow a stop (the retraction, homing) are planned by
`hw_interfaces.planner` off the tick and streamed through these same checks.

Recovery from an over-force. Re-arming while the contact force is still above
`force_cap` (after a ForceCapStop, or any stop in contact; above the cap less
`recovery_hysteresis`, so that sensor noise does not trip it again at once) enters a
logged RECOVERING state instead of failing: every command must then not move the tip
into the force (the commanded tip displacement from the measured tip, projected on the
measured force direction, must be >= -`recovery_tolerance`, else RecoveryStop, the arm
held); a force above `recovery_cap` (default 1.5 x force_cap) is a ForceCapStop again;
every other check applies as usual. The state ends (logged) on the first tick with the force back
under the cap (by `recovery_hysteresis`, 10 %, so that noise at the cap does not stop the
retraction). The retraction itself is the caller's: a planned trajectory streamed
through these checks. Re-arming is refused (StateError, the arm stays held) only when
recovery is impossible: a force above `recovery_cap`, a non-finite force reading, or no
reading for more than `stale_periods` periods.

The per-joint limits (robot.q_min/q_max/v_max/a_max/j_max) are read when the layer is
built. The checks of one command or tick run on Python floats where that is cheaper
than numpy's fixed cost per call on a handful of joints; the tip pose (`fk`) and the
calibrated wrench (`tip_wrench`) of a tick are computed once and shared.
"""
from __future__ import annotations

import math
import operator
import threading
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from robots.collision import DistanceModel
from robots.robot import Robot

from .backend import Backend, JointReading, Tick, WrenchReading
from .calibration import ToolCalibration
from .errors import (AccelerationLimitStop, CollisionStop, CommandError, ConfigLimitStop,
                     EStopStop, ForceCapStop, HardwareError, JointLimitStop, NonFiniteCommandStop,
                     RecoveryStop, SafetyStop, SensorFaultStop, SetupError, StaleDataStop,
                     StateError, VelocityLimitStop, WatchdogStop, WorkspaceStop)
from .log import McapLog


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the safety layer. Lengths m, forces N, speeds m/s.

    `workspace`: (lo (3,), hi (3,)) box for the tip in the base frame.
    `velocity_margin`, `acceleration_margin`: tolerated factor over the robot's v_max,
    a_max (finite differences of a sampled trajectory overshoot the continuous peak).
    `rest_deadband` (rad or m): a first step from rest is measured from the (noisy)
    measured position; steps below this size are not counted as acceleration.
    `recovery_cap` (N): while recovering from an over-force, the force that stops the
    arm again (default 1.5 x force_cap). `recovery_tolerance` (m): how far a command
    may move the tip into the measured force while recovering (encoder noise, rounding).
    `recovery_hysteresis`: the recovering state ends when the force is under
    (1 - recovery_hysteresis) x force_cap, so that sensor noise while the force passes
    the cap does not stop a retraction in progress.
    `collision_margin` (m): with a scene, a command that puts a robot link closer than
    this to a scene body is refused (0: touching; plans keep `scene.margin`).
    `stuck_periods`: ticks in a row with the same raw wrench, bit for bit, that stop the
    arm as a stuck force sensor (None: off, for a simulated sensor without noise).
    """

    force_cap: float
    workspace: tuple[np.ndarray, np.ndarray]
    watchdog_periods: int = 10
    stale_periods: int = 5
    velocity_margin: float = 1.05
    acceleration_margin: float = 1.25
    rest_deadband: float = 1e-5
    recovery_cap: Optional[float] = None
    recovery_tolerance: float = 1e-4
    recovery_hysteresis: float = 0.1
    collision_margin: float = 0.0
    stuck_periods: Optional[int] = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.force_cap) and self.force_cap > 0):
            raise SetupError(f"SafetyConfig: force_cap must be a positive number of newtons, "
                             f"got {self.force_cap}")
        if self.recovery_cap is None:
            object.__setattr__(self, "recovery_cap", 1.5 * float(self.force_cap))
        elif not self.recovery_cap >= self.force_cap:
            raise SetupError(f"SafetyConfig: recovery_cap {self.recovery_cap} N must be at least "
                             f"force_cap {self.force_cap} N (default 1.5 x force_cap)")
        if not (math.isfinite(self.recovery_tolerance) and self.recovery_tolerance >= 0):
            raise SetupError(f"SafetyConfig: recovery_tolerance must be >= 0 m, got "
                             f"{self.recovery_tolerance}")
        if not 0.0 <= self.recovery_hysteresis < 1.0:
            raise SetupError(f"SafetyConfig: recovery_hysteresis must be in [0, 1), got "
                             f"{self.recovery_hysteresis}")
        if self.stuck_periods is not None and not (isinstance(self.stuck_periods, int)
                                                   and self.stuck_periods >= 2):
            raise SetupError(f"SafetyConfig: stuck_periods must be an integer >= 2 (ticks) or None "
                             f"(off), got {self.stuck_periods!r}")
        if not math.isfinite(self.collision_margin):
            raise SetupError(f"SafetyConfig: collision_margin must be a finite length (m), got "
                             f"{self.collision_margin}")


def all_finite(x: np.ndarray) -> bool:
    """True when every element of a small vector is finite. For a handful of elements this
    costs a fraction of `np.isfinite(x).all()` (numpy's reductions have a large fixed
    cost), and the servo loop asks it several times a tick."""
    return all(map(math.isfinite, x.tolist()))


@dataclass(frozen=True)
class CheckedCommand:
    """A setpoint that passed every command check (`SafetyLayer.check_joint_command`).

    `q` (nq,) rad or m; `v` the step's velocity (per joint, /s) the acceleration check of
    the next command starts from; `source` the log's tag; `t` when it was checked (clock s);
    `epoch` the layer's setpoint generation it was checked against."""

    q: np.ndarray
    v: list[float]
    source: str
    t: float
    epoch: int


def _first_over(values: list[float], limits: list[float]) -> Optional[int]:
    """Index of the first |value| > limit, or None (per-joint checks on Python floats)."""
    for j, (x, limit) in enumerate(zip(values, limits)):
        if abs(x) > limit:
            return j
    return None


class SafetyLayer:
    """Backend-shaped guard around `backend` (see the module docstring). `scene` (a
    robots.Scene, optional): the bodies of the collision check."""

    def __init__(self, backend: Backend, robot: Robot, config: SafetyConfig,
                 calibration: ToolCalibration, *, arm_name: str = "arm",
                 log: Optional[McapLog] = None, scene: Any = None) -> None:
        if backend.n_joints != robot.nq:
            raise CommandError(f"backend has {backend.n_joints} joints but robot "
                               f"{robot.name!r} has {robot.nq}; pair matching ones")
        self._backend = backend
        self.robot = robot.thread_copy()  # the tick thread's kinematics, not the caller's
        self.config = config
        self.calibration = calibration
        self.arm = arm_name
        self.log = log
        self.period = backend.period
        self.clock = backend.clock
        self.n_joints = robot.nq
        self.events: list[SafetyStop] = []
        self.transitions: list[tuple[float, str, str]] = []  # (t, cause, state) as logged
        self.fault: Optional[SafetyStop] = None
        self._pending: Optional[SafetyStop] = None
        self._lock = threading.RLock()
        self._q_cmd: Optional[np.ndarray] = None
        self._v_cmd = [0.0] * self.n_joints
        self._t_cmd = -np.inf
        self._streaming = False
        self._epoch = 0   # bumped whenever the setpoint a command is checked against changes
        self._tick_log: Optional[list] = None   # tick messages held back while a command goes out
        self._recovering = False
        self._rec_p = (0.0, 0.0, 0.0)     # measured tip (base, m) while recovering
        self._rec_dir = (0.0, 0.0, 1.0)   # measured force direction (unit) while recovering
        self._rec_force = 0.0
        self._last_tick_t: Optional[float] = None
        self._last_tick: Optional[Tick] = None
        self._last_wrench: Optional[tuple] = None   # raw wrench of the last tick
        self._same_wrench = 0                       # ticks in a row it repeated, bit for bit
        self.max_force = 0.0
        self._fk_cache: dict[bytes, np.ndarray] = {}
        self._wrench_memo: Optional[tuple[bytes, object, np.ndarray]] = None
        self._lo = np.asarray(config.workspace[0], dtype=float)
        self._hi = np.asarray(config.workspace[1], dtype=float)
        self._lo_xyz, self._hi_xyz = self._lo.tolist(), self._hi.tolist()
        # per-joint limits of the command checks, from the robot's limits at construction,
        # as Python floats (for a handful of joints cheaper than numpy's per-call cost)
        self._q_lo = (robot.q_min - 1e-9).tolist()                      # rad or m
        self._q_hi = (robot.q_max + 1e-9).tolist()
        self._v_lim = (robot.v_max * config.velocity_margin).tolist()   # /s
        self._a_lim = (robot.a_max * config.acceleration_margin
                       + robot.j_max * self.period).tolist()            # /s^2
        dm = None if scene is None else DistanceModel.from_scene(robot, scene)
        self._distances = dm if dm is not None and dm.n_pairs else None  # own Pinocchio data
        # |d_k(q) - d_k(q_ref)| <= sum_j w_j |q_j - q_ref_j|, w the column maxima of
        # speed_bounds (rigid robots; m per joint unit): between two full computations a
        # command within the slack of the last one needs none
        self._reach = (dm.speed_bounds.max(axis=0).tolist() if self._distances is not None
                       and np.all(np.isfinite(dm.speed_bounds)) else None)
        self._d_ref: Optional[tuple[list[float], float]] = None   # (q_ref, min d - limit)
        self._topics = {k: f"/{arm_name}/{k}" for k in
                        ("measured_js", "measured_cp", "measured_cf", "servo_jp", "safety")}
        self._frame_id = f"{arm_name}_base"
        backend.set_tick_callback(self._on_tick)

    @property
    def name(self) -> str:
        return self._backend.name

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tip pose (4x4, base) of `q`, remembering the last two (a tick's q is asked for
        by the monitor, measured_cp and measured_cf). Do not modify the result.
        Thread-safe: the tick thread and the caller's share the layer's copy of the robot
        (`Robot.thread_copy`, not the caller's model data), so both the cache and the
        kinematics run under the lock."""
        key = q.tobytes()
        with self._lock:
            cache = self._fk_cache
            T = cache.get(key)
            if T is None:
                T = self.robot.fk(q).copy()
                if len(cache) >= 2:
                    cache.pop(next(iter(cache)))
                cache[key] = T
            return T

    def tip_wrench(self, q: np.ndarray, raw: np.ndarray) -> np.ndarray:
        """Calibrated wrench (6,) [f N; tau N m] of the raw F/T sample `raw` with the arm
        at `q` (base axes, about the tip centre). A copy."""
        return self._tip_wrench(q, raw).copy()

    def _tip_wrench(self, q: np.ndarray, raw: np.ndarray) -> np.ndarray:
        """`tip_wrench`, remembering the last result (the monitor computes it on every
        tick, then measured_cf asks for the same tick's readings). Do not modify it."""
        cal = self.calibration
        key = q.tobytes() + raw.tobytes() + np.asarray(cal.bias, dtype=float).tobytes()
        with self._lock:
            memo = self._wrench_memo
            if memo is None or memo[0] != key or memo[1] is not cal.mount:
                memo = self._wrench_memo = (key, cal.mount, cal.tip_wrench(raw, self.fk(q)))
            return memo[2]

    # ---- stops -----------------------------------------------------------------
    def _stuck(self) -> bool:
        """True when the raw wrench has repeated, bit for bit, for `stuck_periods` ticks."""
        n = self.config.stuck_periods
        return n is not None and self._same_wrench >= n

    def _trip(self, exc: SafetyStop, pending: bool) -> SafetyStop:
        """Hold the arm, record and log the stop; FAULT until reset(). The same cause found
        again while in FAULT (a NaN sample seen by the tick, then by a read) is the stop
        already recorded: it is returned, not recorded twice."""
        with self._lock:
            first = self.fault is None
            if not first and type(exc) is type(self.fault):
                return self.fault
            if first:
                self.fault = exc
                if pending:
                    self._pending = exc
            self.events.append(exc)
            self._streaming = False
            self._recovering = False
            self._epoch += 1
            try:
                self._backend.hold()
            except HardwareError:
                pass  # a dead backend cannot be held; the stop is still recorded
            self._log_event(exc.t, exc.cause, exc.message, "FAULT")
            return exc

    def stop(self, exc: SafetyStop) -> SafetyStop:
        """Hold the arm for a stop found outside the layer (e.g. no safe retraction):
        recorded in `events`, logged on /<arm>/safety, FAULT until reset(). Returns `exc`
        for the caller to raise."""
        return self._trip(exc, pending=False)

    def _log_event(self, t: float, cause: str, message: str, state: str) -> None:
        self.transitions.append((t, cause, state))
        if self.log is not None:
            if self._tick_log:          # the ticks before the event first
                held, self._tick_log = self._tick_log, []
                self.log.write_many(held)
            self.log.write(self._topics["safety"], "palpate.SafetyEvent", t,
                           {"cause": cause, "message": message, "state": state})
            self.log.flush()

    @property
    def recovering(self) -> bool:
        """True while re-armed with the contact force above the cap (see the module
        docstring): commands may not move the tip into the force."""
        return self._recovering

    @property
    def state(self) -> str:
        """"FAULT", "RECOVERING" or "ARMED"."""
        if self.fault is not None:
            return "FAULT"
        return "RECOVERING" if self._recovering else "ARMED"

    def raise_if_stopped(self) -> None:
        """Raise the stop found on a tick (once), then StateError while in FAULT."""
        with self._lock:
            if self._pending is not None:
                exc, self._pending = self._pending, None
                raise exc
            if self.fault is not None:
                f = self.fault
                raise StateError(f"arm is in FAULT after a {f.cause} stop at t={f.t:.4f} s "
                                 f"({f.message}); call enable() to re-arm")

    def estop(self) -> None:
        """Emergency stop: hold and disable now; the next command raises EStopStop."""
        t = self.clock.now()
        self._trip(EStopStop(f"emergency stop pressed at t={t:.4f} s", t), pending=True)
        try:
            self._backend.set_enabled(False)
        except HardwareError:
            pass

    def reset(self) -> None:
        """Clear a FAULT (the adapter's enable()). With the contact force still above the
        cap, re-arm into RECOVERING (logged). Refused (StateError, the arm stays held)
        when recovery is impossible: a force above the recovery cap, a non-finite force
        reading, or readings that stopped coming."""
        with self._lock:
            cfg = self.config
            if self.fault is not None:
                self._backend.read_state()  # a lazy backend delivers its ticks up to now
            # a clean enable() (no fault, not recovering) re-arms as it always did
            tick = self._last_tick if (self.fault is not None or self._recovering) else None
            fn, fdir = 0.0, None
            if tick is not None:
                now = self.clock.now()
                age = now - tick.t
                if self.fault is not None:
                    raw = self._backend.read_wrench()
                    if not all_finite(raw.wrench):
                        raise StateError(
                            "cannot re-arm: the force sensor reads NaN/Inf, so the contact "
                            "force is unknown; the arm stays held in FAULT: check the sensor "
                            "and its cable, then call enable() again")
                    if self._stuck():
                        raise StateError(
                            f"cannot re-arm: the force sensor has read the same wrench, bit for "
                            f"bit, for {self._same_wrench} ticks, so the contact force is unknown; "
                            "the arm stays held in FAULT: check the sensor, its amplifier and its "
                            "stream, then call enable() again")
                    if age > cfg.stale_periods * self.period + 1e-9:
                        raise StateError(
                            f"cannot re-arm: no reading from the backend for {age * 1e3:.1f} ms "
                            f"(> {cfg.stale_periods} periods); the arm stays held in FAULT: "
                            "check the connection and the robot controller, then enable()")
                f = self._tip_wrench(tick.q, tick.wrench)
                fx, fy, fz = f[:3].tolist()
                fn = math.sqrt(fx * fx + fy * fy + fz * fz)
                if fn > 0.0:
                    fdir = (fx / fn, fy / fn, fz / fn)
                if fn > cfg.recovery_cap:
                    raise StateError(
                        f"cannot re-arm: contact force {fn:.2f} N is above the recovery cap "
                        f"{cfg.recovery_cap:.2f} N (force cap {cfg.force_cap:.2f} N); the arm "
                        "stays held in FAULT and cannot be retracted safely under power: "
                        "unload it by hand (move the tissue away), then call enable() again")
            was_recovering = self._recovering
            self.fault = None
            self._pending = None
            self._streaming = False
            self._q_cmd = None
            self._v_cmd = [0.0] * self.n_joints
            self._epoch += 1
            self._last_tick_t = None
            # within the hysteresis band under the cap too: the noise would trip it at once
            if tick is not None and fn > (1.0 - cfg.recovery_hysteresis) * cfg.force_cap:
                self._recovering = True
                self._rec_force = fn
                self._rec_dir = fdir
                self._rec_p = tuple(self.fk(tick.q)[:3, 3].tolist())
                if not was_recovering:
                    self._log_event(tick.t, "recovering", (
                        f"re-armed with the contact force {fn:.2f} N above the cap "
                        f"{cfg.force_cap:.2f} N: recovering; commands may not move the tip into "
                        f"the force (more than {cfg.recovery_tolerance * 1e3:.2f} mm), a force "
                        f"above {cfg.recovery_cap:.2f} N stops again; retract along the force"),
                        "RECOVERING")
            else:
                self._recovering = False
                if was_recovering:
                    self._log_event(self.clock.now(), "recovered", (
                        f"contact force {fn:.2f} N back under the cap {cfg.force_cap:.2f} N at "
                        "re-arming: recovered, normal checks"), "ENABLED")

    # ---- commands ----------------------------------------------------------------
    def check_shape(self, q: object, what: str = "servo_jp") -> np.ndarray:
        """q as a float vector of length n_joints, else CommandError."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CommandError(f"{what}: command must be a numeric vector of {self.n_joints} "
                               f"joint values, got {type(q).__name__}") from exc
        if arr.shape != (self.n_joints,):
            raise CommandError(f"{what}: command has shape {arr.shape}, expected "
                               f"({self.n_joints},) for {self.robot.name} joints "
                               f"{', '.join(self.robot.joint_names)}")
        return arr

    def _reference(self) -> np.ndarray:
        if self._q_cmd is None:
            self._q_cmd = np.array(self._backend.read_state().q, dtype=float)
        return self._q_cmd

    def check_static(self, q: np.ndarray, t: float) -> None:
        """Raise (after tripping) if `q` is not finite, outside the joint limits or puts the
        tip outside the workspace box."""
        r = self.robot
        qs = q.tolist()
        if not all(map(math.isfinite, qs)):
            raise self._trip(NonFiniteCommandStop(
                f"command contains NaN/Inf at joints {np.flatnonzero(~np.isfinite(q)).tolist()}; "
                "refused and held: check the planner output", t), pending=False)
        if not (all(map(operator.le, self._q_lo, qs)) and all(map(operator.le, qs, self._q_hi))):
            j = next(j for j, (lo, x, hi) in enumerate(zip(self._q_lo, qs, self._q_hi))
                     if not lo <= x <= hi)
            raise self._trip(JointLimitStop(
                f"joint {r.joint_names[j]} command {q[j]:.5f} outside [{r.q_min[j]:.5f}, "
                f"{r.q_max[j]:.5f}]; refused and held: plan within the robot's limits",
                t, joint=j, value=float(q[j])), pending=False)
        with self._lock:  # the kinematics' data is shared with a transport's receive thread
            x, y, z = r.fk(q)[:3, 3].tolist()
        (lx, ly, lz), (hx, hy, hz) = self._lo_xyz, self._hi_xyz
        if not (lx <= x <= hx and ly <= y <= hy and lz <= z <= hz):
            box = f"{np.round(self._lo, 3).tolist()}..{np.round(self._hi, 3).tolist()}"
            raise self._trip(WorkspaceStop(
                f"command puts the tip at {[round(x, 4), round(y, 4), round(z, 4)]} m, outside "
                f"the workspace box {box}; refused and held", t, tip=[x, y, z]), pending=False)
        if self._distances is not None:
            self._check_collision(q, t)
        if self._recovering:
            (px, py, pz), (ux, uy, uz) = self._rec_p, self._rec_dir
            d = (x - px) * ux + (y - py) * uy + (z - pz) * uz
            if d < -self.config.recovery_tolerance:
                cfg = self.config
                raise self._trip(RecoveryStop(
                    f"command moves the tip {-d * 1e3:.2f} mm into the contact force "
                    f"({self._rec_force:.2f} N, above the cap {cfg.force_cap:.2f} N) while "
                    f"recovering (allowed {cfg.recovery_tolerance * 1e3:.2f} mm); refused and "
                    "held: call enable() and retract along the measured force (away from the "
                    "tissue) until it is back under the cap", t, displacement=d,
                    force=self._rec_force), pending=False)

    def _check_collision(self, q: np.ndarray, t: float) -> None:
        """Raise (after tripping) if a robot link of `q` is closer than collision_margin
        to a scene body. Computed in full only when the bound from the last full
        computation (speed_bounds) does not already keep every pair above the limit."""
        limit = self.config.collision_margin
        with self._lock:
            ref, w = self._d_ref, self._reach
            if ref is not None and w is not None:
                moved = sum(wj * abs(x - x0) for wj, x, x0 in zip(w, q.tolist(), ref[0]))
                if moved <= ref[1]:
                    return
            d = self._distances.distances(q)
            k = int(np.argmin(d))
            self._d_ref = (q.tolist(), float(d[k]) - limit)
        if d[k] < limit:
            link, body = self._distances.pair_names[k]
            raise self._trip(CollisionStop(
                f"command puts {link!r} {d[k] * 1e3:.2f} mm from {body!r} (limit "
                f"{self.config.collision_margin * 1e3:.2f} mm); refused and held: plan with "
                "the scene's collision dampers (robots.lift_path, robots.transfer)", t,
                distance=float(d[k]), pair=(link, body)), pending=False)

    def check_command(self, q: np.ndarray, t: float) -> list[float]:
        """Raise (after tripping) if `q` may not be sent now (static checks, then velocity,
        acceleration and configuration constraints from the previous setpoint). Returns
        the step's velocity (per joint, /s), the next command's acceleration reference
        once `q` is sent."""
        r = self.robot
        self.check_static(q, t)
        q_ref = self._reference()
        T = self.period
        dq = [x - x0 for x, x0 in zip(q.tolist(), q_ref.tolist())]
        v = [d / T for d in dq]
        j = _first_over(v, self._v_lim)
        if j is not None:
            raise self._trip(VelocityLimitStop(
                f"joint {r.joint_names[j]} step {dq[j]:+.5f} needs {abs(v[j]):.3f}/s "
                f"> v_max {r.v_max[j]:.3f}/s within one {T * 1e3:.2f} ms period; refused and "
                "held: stream a timed trajectory or use move_jp", t, joint=j), pending=False)
        if not self._streaming:  # from rest: the reference may be a noisy measurement
            db = self.config.rest_deadband
            v = [math.copysign(max(abs(d) - db, 0.0), d) / T for d in dq]
            a = [x / T for x in v]
        else:
            a = [(x - x0) / T for x, x0 in zip(v, self._v_cmd)]
        j = _first_over(a, self._a_lim)
        if j is not None:
            raise self._trip(AccelerationLimitStop(
                f"joint {r.joint_names[j]} acceleration {abs(a[j]):.2f}/s^2 > a_max "
                f"{r.a_max[j]:.2f}/s^2; refused and held: time the trajectory with the "
                "robot's limits", t, joint=j), pending=False)
        G, h = r.config_constraints(q_ref)
        if G.size:
            excess = max(sum(map(operator.mul, row, dq)) - hi
                         for row, hi in zip(G.tolist(), h.tolist()))
            if excess > 1e-9:
                raise self._trip(ConfigLimitStop(
                    f"command violates {r.name}'s configuration constraints (G dq <= h) by "
                    f"{excess:.3g}; refused and held", t), pending=False)
        return v

    def send_joint_command(self, q: object, source: str = "user") -> np.ndarray:
        """Check then forward a position setpoint; returns the setpoint sent."""
        with self._lock:
            return self.send_checked(self.check_joint_command(q, source))

    def check_joint_command(self, q: object, source: str = "user") -> CheckedCommand:
        """Every command check of `q` against the last setpoint sent, now; nothing is sent.
        Raises as `send_joint_command` would (the arm held on a stop). The result is good
        for the next `send_checked` only."""
        with self._lock:
            self._sync()
            self.raise_if_stopped()
            arr = self.check_shape(q)
            t = self.clock.now()
            self._check_stream_fresh(t)
            v = self.check_command(arr, t)
            return CheckedCommand(arr, v, source, t, self._epoch)

    def send_checked(self, c: CheckedCommand) -> np.ndarray:
        """Forward a command checked by `check_joint_command`: first any stop found since
        is raised and the readings must still be fresh; StateError (nothing sent) when the
        setpoint it was checked against is no longer the last one sent. Returns q."""
        with self._lock:
            # the ticks' log messages wait until the command is out: handing them to the
            # writer thread first would wake it to contend for the interpreter lock now
            self._hold_tick_log()
            try:
                self._backend.read_state()  # every tick up to now monitored (a lazy backend runs them)
                self.raise_if_stopped()
                if not isinstance(c, CheckedCommand) or c.epoch != self._epoch:
                    raise StateError("send_checked: the command was not checked against the "
                                     "last setpoint sent (another command, a hold or a re-arm "
                                     "came in between); check it again with check_joint_command")
                t = self.clock.now()
                self._check_stream_fresh(t)
                self._backend.send_joint_command(c.q)
                self._q_cmd = c.q
                self._v_cmd = c.v
                self._t_cmd = t
                self._streaming = True
                self._epoch += 1
            finally:
                self._flush_tick_log()
            self._log_command(t, c.q, c.source)
            return c.q

    def deliver_ticks(self) -> None:
        """Let the backend deliver its due ticks now, each one monitored (a lazy backend
        such as the simulator runs them here, a real one returns its latest packet), their
        log messages held back until the next send_checked: a loop waiting for its
        deadline polls it, so that the send finds no tick left to monitor."""
        with self._lock:
            self._hold_tick_log()
            self._backend.read_state()

    def _hold_tick_log(self) -> None:
        """Hold the ticks' log messages back (until _flush_tick_log), keeping any held already."""
        if self.log is not None and self._tick_log is None:
            self._tick_log = []

    def _flush_tick_log(self) -> None:
        """Hand the tick messages held back by send_checked to the log, in order."""
        held, self._tick_log = self._tick_log, None
        if held:
            self.log.write_many(held)

    def _check_stream_fresh(self, t: float) -> None:
        """StaleDataStop (raised, the arm held) when the latest tick is older than
        stale_periods periods at time t."""
        lt = self._last_tick
        if lt is not None and t - lt.t > self.config.stale_periods * self.period + 1e-9:
            raise self._trip(StaleDataStop(
                f"no reading from the backend for {(t - lt.t) * 1e3:.1f} ms (> "
                f"{self.config.stale_periods} periods of {self.period * 1e3:.2f} ms): command "
                "refused and held; check the connection and the robot controller",
                t, age=t - lt.t), pending=False)

    def _sync(self) -> None:
        """Let a lazy backend (the simulator) run its ticks up to now. When streaming
        starts after an idle spell, repeat until the backlog is under two periods, so that
        working off the backlog is not mistaken for a stalled planner."""
        r = self._backend.read_state()
        if not self._streaming:
            for _ in range(100):
                if self.clock.now() - r.t <= 2 * self.period:
                    break
                r = self._backend.read_state()

    def _log_command(self, t: float, q: np.ndarray, source: str) -> None:
        if self.log is not None:
            self.log.write_values(self._topics["servo_jp"], "palpate.JointCommand", t,
                                  q.tolist(), source)

    def hold(self) -> None:
        """Stop where the arm is; the watchdog is disarmed until the next command."""
        with self._lock:
            self._flush_tick_log()
            self._backend.hold()
            self._streaming = False
            self._v_cmd = [0.0] * self.n_joints
            self._q_cmd = None
            self._epoch += 1

    def idle(self) -> None:
        """Stop streaming but keep the last setpoint (the arm settles on it): the end of
        a move. The watchdog is disarmed until the next command."""
        with self._lock:
            self._flush_tick_log()
            self._streaming = False
            self._v_cmd = [0.0] * self.n_joints
            self._epoch += 1

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        with self._lock:
            self._backend.set_enabled(on, timeout)
            self._streaming = False
            self._q_cmd = None
            self._epoch += 1

    def open(self) -> None:
        self._backend.open()

    def close(self) -> None:
        with self._lock:
            self._flush_tick_log()
        self._backend.set_tick_callback(None)
        self._backend.close()

    def set_tick_callback(self, cb: object) -> None:
        raise StateError("the safety layer owns the backend's tick callback")

    @property
    def last_tick_time(self) -> Optional[float]:
        """Clock time (s) of the latest tick monitored, None before the first."""
        return self._last_tick_t

    @property
    def setpoint(self) -> tuple[Optional[np.ndarray], float]:
        """Last setpoint forwarded and its time."""
        return (None if self._q_cmd is None else self._q_cmd.copy()), self._t_cmd

    # ---- readings ---------------------------------------------------------------
    def _check_fresh(self, t_reading: float, what: str) -> None:
        now = self.clock.now()
        age = now - t_reading
        if age > self.config.stale_periods * self.period + 1e-9:
            raise self._trip(StaleDataStop(
                f"{what} is {age * 1e3:.1f} ms old (> {self.config.stale_periods} periods of "
                f"{self.period * 1e3:.2f} ms): the backend is lagging or dropping packets; held",
                now, age=age), pending=False)

    def read_state(self, timeout: float = 0.1) -> JointReading:
        """Latest joint sample; SensorFaultStop for NaN/Inf, StaleDataStop when old."""
        r = self._backend.read_state(timeout)
        if not all_finite(r.q):
            raise self._trip(SensorFaultStop(f"non-finite joint reading at t={r.t:.4f} s; held",
                                             r.t), pending=False)
        self._check_fresh(r.t, "joint state")
        return r

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        """Latest raw F/T sample; SensorFaultStop for NaN/Inf, StaleDataStop when old."""
        r = self._backend.read_wrench(timeout)
        if not all_finite(r.wrench):
            raise self._trip(SensorFaultStop(f"non-finite force reading at t={r.t:.4f} s; held",
                                             r.t), pending=False)
        self._check_fresh(r.t, "force reading")
        return r

    # ---- the per-tick monitor -----------------------------------------------------

    def _on_tick(self, tick: Tick) -> None:
        with self._lock:
            cfg = self.config
            if not (all_finite(tick.q) and all_finite(tick.wrench)):
                if self.fault is None:
                    self._trip(SensorFaultStop(
                        f"non-finite {'joint' if not all_finite(tick.q) else 'force'} "
                        f"reading at t={tick.t:.4f} s; held at the last setpoint", tick.t),
                        pending=True)
                return
            if (self._last_tick_t is not None and self.fault is None
                    and tick.t - self._last_tick_t > cfg.stale_periods * self.period + 1e-9):
                gap = tick.t - self._last_tick_t
                self._trip(StaleDataStop(
                    f"no reading from the backend for {gap * 1e3:.1f} ms (> {cfg.stale_periods} "
                    f"periods); held", tick.t, gap=gap), pending=True)
            self._last_tick_t = tick.t
            self._last_tick = tick
            if cfg.stuck_periods is not None:
                raw = tuple(tick.wrench.tolist())
                self._same_wrench = self._same_wrench + 1 if raw == self._last_wrench else 0
                self._last_wrench = raw
            if self.fault is None and self._stuck():
                self._trip(SensorFaultStop(
                    f"the force sensor has read the same wrench, bit for bit, on {self._same_wrench} "
                    f"ticks in a row ({self._same_wrench * self.period * 1e3:.0f} ms) at t={tick.t:.4f} "
                    "s: a stuck sensor or a dead force stream; held at the last setpoint", tick.t),
                    pending=True)
            T_tip = self.fk(tick.q)
            w = self._tip_wrench(tick.q, tick.wrench)
            fx, fy, fz = w[:3].tolist()
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            self.max_force = max(self.max_force, fn)
            if self.log is not None:
                self._log_tick(tick, T_tip, w)
            if (self._streaming and self.fault is None
                    and tick.t - self._t_cmd > cfg.watchdog_periods * self.period + 1e-9):
                self._trip(WatchdogStop(
                    f"no fresh command for {(tick.t - self._t_cmd) * 1e3:.1f} ms (> "
                    f"{cfg.watchdog_periods} periods): planner stalled; held", tick.t),
                    pending=True)
            if self._recovering:
                self._recovery_tick(tick, T_tip, fx, fy, fz, fn)
            elif fn > cfg.force_cap and self.fault is None:
                self._trip(ForceCapStop(
                    f"contact force {fn:.2f} N > cap {cfg.force_cap:.2f} N at t={tick.t:.4f} s; "
                    "held where it is (FAULT): call enable() to re-arm into recovery, then "
                    "retract with a planned trajectory along the force (away from the tissue)",
                    tick.t, force=fn), pending=True)

    def _recovery_tick(self, tick: Tick, T_tip: np.ndarray, fx: float, fy: float,
                       fz: float, fn: float) -> None:
        """While recovering: end the state under the cap, stop above the recovery cap,
        else remember the measured tip and force direction for the command check."""
        cfg = self.config
        if fn <= (1.0 - cfg.recovery_hysteresis) * cfg.force_cap:
            self._recovering = False
            self._log_event(tick.t, "recovered", (
                f"contact force {fn:.2f} N back under the cap {cfg.force_cap:.2f} N (by "
                f"{cfg.recovery_hysteresis:.0%}): recovered, normal checks"), "ENABLED")
        elif fn > cfg.recovery_cap:
            self._trip(ForceCapStop(
                f"contact force {fn:.2f} N > recovery cap {cfg.recovery_cap:.2f} N while "
                f"recovering at t={tick.t:.4f} s; held where it is (FAULT): the tissue "
                "pushes harder than it did at the stop; call enable() and retract along "
                "the force, or unload the arm by hand if enable() refuses", tick.t,
                force=fn), pending=True)
        else:
            self._rec_force = fn
            self._rec_dir = (fx / fn, fy / fn, fz / fn)
            self._rec_p = tuple(T_tip[:3, 3].tolist())

    def _log_tick(self, tick: Tick, T_tip: np.ndarray, w: np.ndarray) -> None:
        """The tick's joints, tip pose and calibrated wrench, queued as plain values and the
        cached (never modified) pose array; the log's writer thread encodes them."""
        topics, t, frame = self._topics, tick.t, self._frame_id
        msgs = [
            (topics["measured_js"], "palpate.JointState", t,
             (self.robot.joint_names, tick.q.tolist(), tick.qd.tolist())),
            (topics["measured_cp"], "foxglove.PoseInFrame", t, (frame, T_tip)),
            (topics["measured_cf"], "palpate.Wrench", t,
             (frame, w.tolist(), tick.wrench.tolist()))]
        if self._tick_log is not None:
            self._tick_log.extend(msgs)
        else:
            self.log.write_many(msgs)

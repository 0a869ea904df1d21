"""The adapter protocol (CRTK names) and the shared adapter implementation.

CRTK (collaborative-robotics, REFERENCE section 5): state commands `enable`, `disable`,
`home`, `pause`, `resume`; `operating_state` in {DISABLED, ENABLED, PAUSED, FAULT} plus
`is_homed`, `is_busy`; queries `measured_js`, `measured_cp`, `measured_cf`,
`setpoint_js`; commands `servo_jp` (a streaming setpoint, reachable within one control
tick), `move_jp` (a planned move returning a handle with `wait(timeout)`), `hold`.
Every query returns its value together with the backend timestamp (s).

An adapter owns its platform's kinematics (a `robots.Robot`), limits, servo rate and
tool calibration; it holds its backend only through the `SafetyLayer`. Used as a
context manager it enables and homes on entry and always leaves the arm safe on exit
(hold, then disable, then the log closed), also on exceptions and Ctrl-C.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Optional, Protocol, Union, runtime_checkable

import numpy as np

from robots.robot import Robot

from .backend import Backend, BackendWrapper
from .calibration import SensorMount, ToolCalibration
from .clock import Clock
from .errors import HardwareError, SetupError, StateError
from .log import McapLog
from .motion import MoveHandle, plan_move
from .planner import MotionPlanner, at_period
from .safety import CheckedCommand, SafetyConfig, SafetyLayer
from .sim import SimBackend, SimParams


class OperatingState(str, enum.Enum):
    """CRTK operating states."""

    DISABLED = "DISABLED"
    ENABLED = "ENABLED"
    PAUSED = "PAUSED"
    FAULT = "FAULT"


@runtime_checkable
class CRTKArm(Protocol):
    """What every adapter offers (the names a real CRTK arm uses)."""

    operating_state: OperatingState
    is_homed: bool
    is_busy: bool

    def enable(self, timeout: float = 1.0) -> None: ...
    def disable(self) -> None: ...
    def home(self, timeout: Optional[float] = None) -> None: ...
    def hold(self) -> None: ...
    def measured_js(self) -> tuple[np.ndarray, float]: ...
    def measured_cp(self) -> tuple[np.ndarray, float]: ...
    def measured_cf(self) -> tuple[np.ndarray, float]: ...
    def setpoint_js(self) -> tuple[np.ndarray, float]: ...
    def servo_jp(self, q: np.ndarray) -> None: ...
    def move_jp(self, q_goal: np.ndarray) -> MoveHandle: ...


@dataclass(frozen=True)
class PlatformSpec:
    """Platform constants an adapter owns (rates Hz, lengths m, speeds m/s)."""

    name: str
    arm_name: str
    servo_rate: float
    sim: SimParams = SimParams()
    mount: SensorMount = field(default_factory=SensorMount)
    workspace_margin: float = 0.1
    watchdog_periods: int = 10
    stale_periods: int = 5
    stuck_periods: int = 100        # ticks of one repeated raw wrench that stop the arm (SafetyConfig)
    settle_tol: float = 2e-4
    bias_samples: int = 50


def _noise_free_sim(backend: Backend) -> bool:
    """True for a simulated backend (under any wrappers, e.g. a FaultInjector) whose F/T
    sensor has no noise: it reads one wrench out of contact, so the stuck-sensor check
    must be off."""
    while isinstance(backend, BackendWrapper):
        backend = backend.inner
    return isinstance(backend, SimBackend) and backend.params.ft_noise_sd == 0.0 \
        and backend.params.ft_torque_noise_sd == 0.0


def default_workspace(robot: Robot, scene: Any, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Box (lo, hi) around the home tip and the scene's organ surface, grown by `margin`."""
    pts = [robot.fk(robot.q_home)[:3, 3][None, :]]
    if scene is not None and getattr(scene, "surface", None) is not None:
        u_max, v_max = scene.surface.extent
        uu, vv = np.meshgrid(np.linspace(0, u_max, 5), np.linspace(0, v_max, 5))
        pts.append(np.asarray(scene.surface.point(np.c_[uu.ravel(), vv.ravel()])))
    pts = np.vstack(pts)
    return pts.min(axis=0) - margin, pts.max(axis=0) + margin


class Adapter:
    """CRTK adapter over a safety-wrapped backend. Subclasses set `spec`.

    Parameters: `robot` (kinematics and limits), `backend` (any Backend; the adapter
    wraps it in a SafetyLayer and keeps no other reference), `scene` (for the default
    workspace box), `calibration` (tool/sensor; default: the platform's nominal mount,
    zero bias until `bias_sensor()`), `safety` (a SafetyConfig overriding the defaults),
    `workspace` ((lo, hi) tip box, base frame, m), `log` (path of an MCAP file or None),
    `timeout` (s, for every backend read).
    """

    spec: ClassVar[PlatformSpec]

    def __init__(self, robot: Robot, backend: Backend, *, scene: Any = None,
                 calibration: Optional[ToolCalibration] = None,
                 safety: Optional[SafetyConfig] = None,
                 workspace: Optional[tuple[np.ndarray, np.ndarray]] = None,
                 log: Union[str, Path, McapLog, None] = None, timeout: float = 0.1,
                 auto_enable: bool = True) -> None:
        spec = self.spec
        self.robot = robot
        self.scene = scene
        self.calibration = calibration or ToolCalibration(spec.mount)
        if abs(backend.period * spec.servo_rate - 1.0) > 1e-6:
            raise SetupError(f"{spec.name}: backend period {backend.period * 1e3:.3f} ms does "
                              f"not match the platform's servo rate {spec.servo_rate:.0f} Hz")
        if safety is None:
            ws = workspace or default_workspace(robot, scene, spec.workspace_margin)
            safety = SafetyConfig(force_cap=robot.force_cap, workspace=ws,
                                  watchdog_periods=spec.watchdog_periods,
                                  stale_periods=spec.stale_periods,
                                  stuck_periods=None if _noise_free_sim(backend) else spec.stuck_periods)
        if isinstance(log, (str, Path)):
            log = McapLog(log)
        self.log: Optional[McapLog] = log
        self.timeout = float(timeout)
        self.auto_enable = auto_enable
        self.safety = SafetyLayer(backend, robot, safety, self.calibration,
                                  arm_name=spec.arm_name, log=log, scene=scene)
        # the motions the adapter makes of its own accord (homing; hw_interfaces.retract)
        self.planner: Optional[MotionPlanner] = None if scene is None else MotionPlanner(robot, scene)
        self._enabled = False
        self._paused = False
        self._homed = False
        self._move: Optional[MoveHandle] = None
        self._closed = False
        self.safety.open()

    # ---- properties ------------------------------------------------------------------
    @property
    def platform(self) -> str:
        return self.spec.name

    @property
    def period(self) -> float:
        """Control period, s (1 / servo rate)."""
        return 1.0 / self.spec.servo_rate

    @property
    def servo_rate(self) -> float:
        return self.spec.servo_rate

    @property
    def clock(self) -> Clock:
        return self.safety.clock

    @property
    def n_joints(self) -> int:
        return self.robot.nq

    @property
    def operating_state(self) -> OperatingState:
        if self.safety.fault is not None:
            return OperatingState.FAULT
        if not self._enabled:
            return OperatingState.DISABLED
        return OperatingState.PAUSED if self._paused else OperatingState.ENABLED

    @property
    def is_homed(self) -> bool:
        return self._homed

    @property
    def recovering(self) -> bool:
        """True while re-armed with the contact force above the cap: commands may not
        move the tip into the force (see hw_interfaces.safety)."""
        return self.safety.recovering

    @property
    def is_busy(self) -> bool:
        return self._move is not None and self._move.is_busy

    # ---- state commands --------------------------------------------------------------
    def _log_state(self) -> None:
        if self.log is not None:
            self.log.write(f"/{self.spec.arm_name}/operating_state", "palpate.OperatingState",
                           self.clock.now(), {"state": self.operating_state.value,
                                              "is_homed": self._homed, "is_busy": self.is_busy})

    def enable(self, timeout: float = 1.0) -> None:
        """Power the arm (brakes off) and re-arm the safety layer after a FAULT. With the
        contact force still above the cap it re-arms into recovery (`recovering`):
        retract along the force with a planned trajectory. Raises StateError (the arm
        stays held) when recovery is impossible (see SafetyLayer.reset)."""
        self._check_open()
        self.safety.reset()
        self.safety.set_enabled(True, timeout)
        self._enabled = True
        self._paused = False
        self._log_state()

    def disable(self) -> None:
        """Hold, then power off (brakes on). Nothing to do after close()."""
        if self._closed:
            return
        self._cancel_move()
        try:
            self.safety.hold()
        finally:
            self.safety.set_enabled(False)
            self._enabled = False
            self._log_state()

    def pause(self) -> None:
        """Hold and refuse motion commands until `resume()`."""
        self._check_open()
        self.hold()
        self._paused = True
        self._log_state()

    def resume(self) -> None:
        self._check_open()
        self._paused = False
        self._log_state()

    def home(self, timeout: Optional[float] = None) -> None:
        """Move to `robot.q_home` by a planned motion (`MotionPlanner.homing`: up the tool
        axis when near the organ, then a move checked against the scene; streamed through
        the safety layer; PlanningError, nothing sent, when there is no safe one; a
        move_jp without a scene), then bias the F/T sensor there (out of contact)."""
        q0, _ = self.setpoint_js()
        if self.planner is None:
            self.move_jp(self.robot.q_home).wait(timeout)
        elif np.max(np.abs(q0 - self.robot.q_home)) > self.safety.config.rest_deadband:
            self._check_motion("home")
            traj = self.planner.homing(q0)
            self._cancel_move()
            self._move = MoveHandle(self, self.robot.q_home, at_period(traj, self.period),
                                    self.spec.settle_tol)
            self._move.wait(timeout)
        self.bias_sensor()
        self._homed = True
        self._log_state()

    def bias_sensor(self, n_samples: Optional[int] = None) -> np.ndarray:
        """Estimate the F/T bias as the mean of `n_samples` raw readings, one per control
        period (the tool must be out of contact). Returns the bias (6,)."""
        self._check_open()
        n = n_samples or self.spec.bias_samples
        acc = np.zeros(6)
        t_next = self.clock.now()
        for _ in range(n):
            t_next += self.period
            self.clock.sleep_until(t_next)
            acc += self.safety.read_wrench(self.timeout).wrench
        self.calibration.bias = acc / n
        return self.calibration.bias.copy()

    def hold(self) -> None:
        """Stop where the arm is (cancels a move). Nothing to do after close()."""
        if self._closed:
            return
        self._cancel_move()
        self.safety.hold()

    def estop(self) -> None:
        """Emergency stop: held and disabled at once; the next command raises EStopStop.
        Nothing to do after close() (the arm was left held and disabled)."""
        if self._closed:
            return
        self._cancel_move()
        self.safety.estop()
        self._enabled = False

    # ---- queries ---------------------------------------------------------------------
    def measured_js(self) -> tuple[np.ndarray, float]:
        """(q (nq,) rad or m, t s) measured joint positions."""
        self._check_open()
        r = self.safety.read_state(self.timeout)
        return r.q.copy(), r.t

    def measured_jv(self) -> tuple[np.ndarray, float]:
        """(qd (nq,) /s, t s) measured joint velocities."""
        self._check_open()
        r = self.safety.read_state(self.timeout)
        return r.qd.copy(), r.t

    def measured_cp(self) -> tuple[np.ndarray, float]:
        """(4x4 pose of the tip in the base frame, t s), from the measured joints."""
        self._check_open()
        r = self.safety.read_state(self.timeout)
        return self.safety.fk(r.q).copy(), r.t

    def measured_cf(self) -> tuple[np.ndarray, float]:
        """(wrench (6,) [f N; tau N m], t s): what the environment exerts on the tool,
        bias removed, base axes, torque about the tip centre."""
        self._check_open()
        js = self.safety.read_state(self.timeout)
        w = self.safety.read_wrench(self.timeout)
        return self.safety.tip_wrench(js.q, w.wrench), w.t

    def setpoint_js(self) -> tuple[np.ndarray, float]:
        """(last joint setpoint sent, its time); the measured position if none yet."""
        self._check_open()
        q, t = self.safety.setpoint
        if q is None:
            return self.measured_js()
        return q, t

    # ---- motion commands ---------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise StateError(f"{self.spec.name} adapter is closed: its readings would be stale and it "
                             "takes no commands; connect() again")

    def _check_motion(self, what: str) -> None:
        self._check_open()
        self.safety.raise_if_stopped()
        state = self.operating_state
        if state is not OperatingState.ENABLED:
            raise StateError(f"{what}: arm is {state.value}; call "
                             f"{'resume()' if state is OperatingState.PAUSED else 'enable()'} first")

    def _servo(self, q: np.ndarray, source: str) -> None:
        self._check_motion("servo_jp")
        self.safety.send_joint_command(q, source)

    def servo_jp(self, q: np.ndarray) -> None:
        """Stream one joint position setpoint (reachable within one control period)."""
        self._cancel_move()
        self._servo(q, "user")

    def check_servo_jp(self, q: np.ndarray) -> CheckedCommand:
        """Every safety check of the setpoint `q` against the last one sent, nothing sent;
        `servo_checked` sends it (a loop checks its next command ahead of the deadline)."""
        self._cancel_move()
        self._check_motion("servo_jp")
        return self.safety.check_joint_command(q, "user")

    def servo_checked(self, c: CheckedCommand) -> None:
        """Stream a setpoint checked by `check_servo_jp`; StateError (nothing sent) when
        another command, a hold or a re-arm came in between."""
        self._check_motion("servo_jp")
        self.safety.send_checked(c)

    def move_jp(self, q_goal: np.ndarray) -> MoveHandle:
        """Plan a jerk-limited move to `q_goal` and return its handle; call `.wait()`."""
        self._check_motion("move_jp")
        q_goal = self.safety.check_shape(q_goal, "move_jp")
        r = self.robot
        self.safety.check_static(q_goal, self.clock.now())  # NaN, joint limits, workspace
        self._cancel_move()
        q0, _ = self.setpoint_js()  # the last setpoint, or the measured joints after a hold
        sp = plan_move(q0, q_goal, r.v_max, r.a_max, r.j_max, self.period)
        self._move = MoveHandle(self, q_goal, sp, self.spec.settle_tol)
        return self._move

    def _cancel_move(self) -> None:
        if self._move is not None and self._move.is_busy:
            self._move.cancel()
        self._move = None

    def _move_finished(self, handle: MoveHandle) -> None:
        if self._move is handle:
            self._move = None

    # ---- lifetime ----------------------------------------------------------------------
    def close(self) -> None:
        """Leave the arm safe (hold, disable), close the backend and the log. Idempotent;
        each step runs even if an earlier one fails."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self._cancel_move()
                self.safety.hold()
            except HardwareError:
                pass
            try:
                self.safety.set_enabled(False)
            except HardwareError:
                pass
            self._enabled = False
            self._log_state()
            self.safety.close()
        finally:
            if self.log is not None:
                self.log.close()

    def __enter__(self) -> "Adapter":
        try:
            if self.auto_enable:
                self.enable()
                if not self._homed:
                    self.home()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(platform={self.spec.name!r}, backend="
                f"{self.safety.name!r}, state={self.operating_state.value})")

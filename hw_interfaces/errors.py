"""Typed errors of the hardware layer. Each message says what was wrong and what to do.

Hierarchy::

    HardwareError
      SetupError           bad arguments to connect / an adapter / a backend / a
                           transport: unknown platform or backend, bad option (ValueError)
      CommandError         a command of the wrong shape or type          (ValueError)
      StateError           a command in the wrong operating state        (RuntimeError)
      BackendTimeout       the backend did not answer in time            (TimeoutError)
      MotionTimeout        move_jp(...).wait(timeout) ran out of time    (TimeoutError)
      MotionCancelled      a move was pre-empted by another command
      PlanningError        the motion planner found no safe motion, or did not answer in time
      LogFormatError       not an MCAP log, or a record it cannot hold   (ValueError)
      SafetyStop           the safety layer stopped the arm; `cause` names why
        JointLimitStop, VelocityLimitStop, AccelerationLimitStop, ConfigLimitStop,
        NonFiniteCommandStop, WorkspaceStop, CollisionStop, ForceCapStop, RecoveryStop,
        WatchdogStop, StaleDataStop, SensorFaultStop, EStopStop, NoSafeRetraction

Every class here derives from `HardwareError` (and builtin exception types) only: a
hardware stop is not a `robots` error. Catch `JointLimitStop` (or `SafetyStop`) for a
command the safety layer refused at the joint limits; `robots.JointLimitError` is what
the planning side (IK, timing) raises before anything is sent.
"""
from __future__ import annotations


class HardwareError(Exception):
    """Base class of every error raised by `hw_interfaces`."""


class SetupError(HardwareError, ValueError):
    """Bad arguments to `connect`, an adapter, a backend or a transport: an unknown
    platform or backend name, an unknown or out-of-range option, a peer that does not
    match the adapter (joint count, servo rate), a missing optional package."""


class CommandError(HardwareError, ValueError):
    """A command of the wrong length, dtype or shape (refused, the arm keeps its state)."""


class StateError(HardwareError, RuntimeError):
    """A command sent in an operating state that does not accept it (DISABLED, FAULT, ...)."""


class BackendTimeout(HardwareError, TimeoutError):
    """The backend (robot, transport or simulator) did not answer within the timeout."""


class MotionTimeout(HardwareError, TimeoutError):
    """A move did not reach its goal within the timeout given to `wait`; the arm is held."""


class MotionCancelled(HardwareError):
    """A move was pre-empted (another command, hold, a safety stop) before it finished."""


class PlanningError(HardwareError):
    """The adapter's motion planner (`hw_interfaces.planner`) found no safe motion (the
    IK, the timing or the checks of `robots` refused it) or did not answer within its
    timeout; nothing was sent."""


class LogFormatError(HardwareError, ValueError):
    """A file handed to `read_log` is not an MCAP file, or a record handed to `McapLog`
    cannot be logged (unknown kind, missing field, grid of the wrong shape)."""


class SafetyStop(HardwareError, RuntimeError):
    """The safety layer stopped the arm. The arm is held and in FAULT; `enable()` re-arms.

    Attributes: `cause` (short name, e.g. "force_cap"), `t` (clock time of the stop, s),
    `detail` (dict of the numbers that tripped it).
    """

    cause = "safety"

    def __init__(self, message: str, t: float = float("nan"), **detail: object) -> None:
        super().__init__(message)
        self.message = message
        self.t = float(t)
        self.detail = detail


class JointLimitStop(SafetyStop):
    """A joint position command outside [q_min, q_max]."""

    cause = "joint_limit"


class VelocityLimitStop(SafetyStop):
    """A command that needs more than v_max to reach within one control period."""

    cause = "velocity_limit"


class AccelerationLimitStop(SafetyStop):
    """A command whose finite-difference acceleration exceeds a_max."""

    cause = "acceleration_limit"


class ConfigLimitStop(SafetyStop):
    """A command that violates the robot's configuration constraints (e.g. IREP bending)."""

    cause = "config_limit"


class NonFiniteCommandStop(SafetyStop):
    """A command containing NaN or Inf."""

    cause = "non_finite_command"


class WorkspaceStop(SafetyStop):
    """A command that would put the tip outside the workspace box."""

    cause = "workspace"


class CollisionStop(SafetyStop):
    """A command that puts a robot link closer to a scene body than the collision limit."""

    cause = "collision"


class ForceCapStop(SafetyStop):
    """The measured contact force exceeded the platform's force cap (or the recovery cap
    while recovering); the arm is held where it is. `enable()` re-arms into recovery."""

    cause = "force_cap"


class RecoveryStop(SafetyStop):
    """While recovering from an over-force, a command that moves the tip into the
    measured contact force; refused and held."""

    cause = "force_recovery"


class WatchdogStop(SafetyStop):
    """No fresh command for more than the watchdog's number of control periods."""

    cause = "watchdog"


class StaleDataStop(SafetyStop):
    """Readings from the backend older than the allowed number of control periods."""

    cause = "stale_data"


class SensorFaultStop(SafetyStop):
    """A non-finite (NaN / Inf) joint or force reading."""

    cause = "sensor_fault"


class EStopStop(SafetyStop):
    """The emergency stop was pressed (`estop()`): held and disabled."""

    cause = "estop"


class NoSafeRetraction(SafetyStop):
    """After a stop, no safe retraction: re-arming was refused, the planner found none or
    did not answer in time, or the retraction was stopped too. The arm holds where it is
    (FAULT); the message says why and what to do."""

    cause = "no_safe_retraction"


SAFETY_STOPS: tuple[type[SafetyStop], ...] = (
    JointLimitStop, VelocityLimitStop, AccelerationLimitStop, ConfigLimitStop,
    NonFiniteCommandStop, WorkspaceStop, CollisionStop, ForceCapStop, RecoveryStop,
    WatchdogStop, StaleDataStop, SensorFaultStop, EStopStop, NoSafeRetraction,
)

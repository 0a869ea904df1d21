"""Hardware adapters (CRTK names), simulated backends, safety layer, dry runs, MCAP logs.

    from hw_interfaces import connect, dry_run, read_log
    with connect("dvrk_psm", backend="sim", tissue=phantom, log="run.mcap") as arm:
        q, t = arm.measured_js(); pose, t = arm.measured_cp(); wrench, t = arm.measured_cf()
        arm.servo_jp(q); arm.move_jp(q_goal).wait()
        report = dry_run(arm, trajectory)                  # or guard=ForceGuard(...)
    log = read_log("run.mcap")   # {topic: {field: np.ndarray}}
"""
from .backend import Backend, BackendWrapper, JointReading, Tick, WrenchReading
from .base import Adapter, CRTKArm, OperatingState, PlatformSpec
from .calibration import SensorMount, ToolCalibration
from .clock import Clock, SimClock, WallClock
from .dryrun import DryRunReport, dry_run
from .errors import (SAFETY_STOPS, AccelerationLimitStop, BackendTimeout, CollisionStop,
                     CommandError, ConfigLimitStop, EStopStop, ForceCapStop, HardwareError,
                     JointLimitStop, LogFormatError, MotionCancelled, MotionTimeout,
                     NonFiniteCommandStop, NoSafeRetraction, PlanningError, RecoveryStop,
                     SafetyStop, SensorFaultStop, SetupError, StaleDataStop, StateError,
                     VelocityLimitStop, WatchdogStop, WorkspaceStop)
from .faults import FaultConfig, FaultInjector
from .guards import DepthAdmittance, ForceGuard, TickGuard
from .log import Log, LogStream, McapLog, read_log, recover_log
from .motion import MoveHandle
from .planner import MotionPlanner
from .platforms import (BACKENDS, PLATFORMS, IndustrialArm, IrepArm, PsmArm, connect,
                        register_backend)
from .retract import retract
from .safety import SafetyConfig, SafetyLayer
from .sim import SimBackend, SimParams

__all__ = [
    "connect", "dry_run", "read_log", "recover_log", "LogStream", "register_backend", "retract", "MotionPlanner",
    "TickGuard", "ForceGuard", "DepthAdmittance",
    "Adapter", "IndustrialArm", "PsmArm", "IrepArm", "CRTKArm", "OperatingState",
    "PlatformSpec", "PLATFORMS", "BACKENDS",
    "Backend", "BackendWrapper", "JointReading", "WrenchReading", "Tick",
    "SimBackend", "SimParams", "FaultConfig", "FaultInjector",
    "SafetyLayer", "SafetyConfig", "SensorMount", "ToolCalibration",
    "Clock", "SimClock", "WallClock", "MoveHandle", "DryRunReport", "Log", "McapLog",
    "HardwareError", "SetupError", "CommandError", "StateError", "BackendTimeout",
    "MotionTimeout", "MotionCancelled", "PlanningError", "LogFormatError", "SafetyStop",
    "SAFETY_STOPS", "JointLimitStop", "VelocityLimitStop", "AccelerationLimitStop",
    "ConfigLimitStop", "NonFiniteCommandStop", "WorkspaceStop", "CollisionStop", "ForceCapStop",
    "RecoveryStop", "WatchdogStop", "StaleDataStop", "SensorFaultStop", "EStopStop",
    "NoSafeRetraction",
]

"""The three platform adapters and `connect()`.

| platform   | adapter        | arm name | servo rate | sim delay, lag          | F/T sensor mount              |
|------------|----------------|----------|-----------:|-------------------------|-------------------------------|
| "ur5"      | IndustrialArm  | UR5      | 500 Hz     | 2 periods, tau 8 ms     | ATI-class at the flange, 12 cm behind the tip, rotated 30 deg |
| "dvrk_psm" | PsmArm         | PSM1     | 1 kHz      | 1 period, tau 3 ms      | tip sensor 1 cm behind the tip |
| "irep"     | IrepArm        | IREP     | 1 kHz      | 2 periods, tau 10 ms    | tip sensor 5 mm behind the tip |

The force cap is the robot model's `force_cap` (3 N dVRK, 10 N UR, the IREP's own).
Backends are registered by name (`hw_interfaces.registry`): "sim" here, the real
transports ("ros", "rtde", "udp") in `hw_interfaces.transports`, each with the
platforms it can drive; `register_backend` lets another transport plug in under its own
name with the same adapters and safety layer.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import pinocchio as pin

from robots.robot import Robot

from .backend import Backend
from .base import Adapter, PlatformSpec
from .calibration import SensorMount, ToolCalibration
from .clock import Clock, SimClock, WallClock
from .errors import SetupError
from .faults import FaultConfig, FaultInjector
from .log import McapLog
from .registry import BACKENDS, backend_info, check_fits, register_backend
from .safety import SafetyConfig
from .sim import SimBackend, SimParams

__all__ = ["IndustrialArm", "PsmArm", "IrepArm", "PLATFORMS", "BACKENDS", "register_backend",
           "connect", "make_backend", "platform_class"]


class IndustrialArm(Adapter):
    """A UR5-class arm (ur_rtde servoJ at 500 Hz) with a wrist F/T sensor."""

    spec = PlatformSpec(
        name="ur5", arm_name="UR5", servo_rate=500.0,
        sim=SimParams(delay_periods=2, tau=0.008, encoder_sd=2e-6, ft_noise_sd=0.03,
                      ft_torque_noise_sd=2e-3, ft_bias_sd=0.8),
        mount=SensorMount(pin.utils.rotate("z", np.pi / 6), np.array([0.0, 0.0, -0.12])),
        workspace_margin=0.15, watchdog_periods=10, stale_periods=5, stuck_periods=50)


class PsmArm(Adapter):
    """The dVRK PSM (CRTK over ROS at 1 kHz) with a tip force sensor."""

    spec = PlatformSpec(
        name="dvrk_psm", arm_name="PSM1", servo_rate=1000.0,
        sim=SimParams(delay_periods=1, tau=0.003, encoder_sd=1e-6, ft_noise_sd=0.03,
                      ft_torque_noise_sd=5e-4, ft_bias_sd=0.2),
        mount=SensorMount(np.eye(3), np.array([0.0, 0.0, -0.01])),
        workspace_margin=0.04, watchdog_periods=20, stale_periods=10)


class IrepArm(Adapter):
    """The IREP continuum arm (1 kHz) with a tip force sensor."""

    spec = PlatformSpec(
        name="irep", arm_name="IREP", servo_rate=1000.0,
        sim=SimParams(delay_periods=2, tau=0.010, encoder_sd=1e-7, ft_noise_sd=0.03,
                      ft_torque_noise_sd=2e-4, ft_bias_sd=0.1),
        mount=SensorMount(np.eye(3), np.array([0.0, 0.0, -0.005])),
        workspace_margin=0.02, watchdog_periods=20, stale_periods=10)


PLATFORMS: dict[str, type[Adapter]] = {
    "ur5": IndustrialArm, "dvrk_psm": PsmArm, "irep": IrepArm}


def _sim_factory(adapter_cls: type[Adapter], robot: Robot, *, clock: Clock, scene: Any,
                 tissue: Any, seed: int, q0: Optional[np.ndarray],
                 sim_params: Optional[SimParams] = None, **_: Any) -> Backend:
    spec = adapter_cls.spec
    return SimBackend(robot, clock, period=1.0 / spec.servo_rate,
                      params=sim_params or spec.sim, mount=spec.mount, scene=scene,
                      tissue=tissue, seed=seed, q0=q0)


register_backend("sim", _sim_factory, summary="simulated arm, tissue and F/T sensor (in process)")


def platform_class(platform: str) -> type[Adapter]:
    """The adapter class of `platform`; SetupError listing the valid names."""
    cls = PLATFORMS.get(platform) if isinstance(platform, str) else None
    if cls is None:
        raise SetupError(f"unknown platform {platform!r}; valid platforms: "
                         f"{', '.join(sorted(PLATFORMS))}")
    return cls


def make_backend(platform: str, backend: str, robot: Robot, *, clock: Clock, scene: Any = None,
                 tissue: Any = None, seed: int = 0, q0: Optional[np.ndarray] = None,
                 **options: Any) -> Backend:
    """The backend registered as `backend` for `platform`, built but not opened (no
    connection is made until the adapter opens it): bad options fail here, before
    anything else is set up. SetupError when the backend cannot drive the platform."""
    cls = platform_class(platform)
    info = backend_info(backend)
    check_fits(info, platform)
    return info.factory(cls, robot, clock=clock, scene=scene, tissue=tissue, seed=seed, q0=q0,
                        **options)


def connect(platform: str, backend: Union[str, Backend] = "sim", tissue: Any = None,
            scene: Any = None, seed: int = 0, realtime: bool = False,
            log: Union[str, Path, McapLog, None] = None, *, robot: Optional[Robot] = None,
            faults: Optional[FaultConfig] = None, q0: Optional[np.ndarray] = None,
            calibration: Optional[ToolCalibration] = None,
            safety: Optional[SafetyConfig] = None,
            workspace: Optional[tuple[np.ndarray, np.ndarray]] = None,
            auto_enable: bool = True, timeout: float = 0.1, clock: Optional[Clock] = None,
            **options: Any) -> Adapter:
    """An adapter for `platform` ("ur5", "dvrk_psm", "irep") over `backend`.

    `backend`: a registered name ("sim", "ros", "rtde", "udp", ...: `registry`) or a
    Backend instance (e.g. from `make_backend`). `tissue`: object with
    `stiffness_at(uv) -> N/m` (sim contact). `scene`: default `Scene.default(robot)`.
    `realtime`: wall-clock pacing (dry runs) instead of the simulated clock. `log`: an
    MCAP path. `robot`: override the platform's model. `faults`: wrap the backend in a
    FaultInjector. `auto_enable`: the `with` block enables and homes on entry.
    `clock`: the clock of a named backend (default SimClock, or WallClock if realtime).
    Other keyword options go to the backend factory (e.g. `sim_params=SimParams(...)`).
    """
    cls = platform_class(platform)
    if robot is None:
        from robots.load import load_robot
        robot = load_robot(platform)
    if scene is None:
        try:
            from robots.scene import Scene
        except ImportError:
            scene = None
        else:
            scene = Scene.default(robot)
    if tissue is not None:
        check_tissue(tissue, scene)
    if isinstance(backend, str):
        if clock is None:
            clock = WallClock() if realtime else SimClock()
        be = make_backend(platform, backend, robot, clock=clock, scene=scene, tissue=tissue,
                          seed=seed, q0=q0, **options)
    else:
        if options:
            raise SetupError(f"options {sorted(options)} apply to a named backend only")
        be = backend
    if faults is not None:
        be = FaultInjector(be, faults)
    return cls(robot, be, scene=scene, calibration=calibration, safety=safety,
               workspace=workspace, log=log, timeout=timeout, auto_enable=auto_enable)


def check_tissue(tissue: Any, scene: Any = None) -> float:
    """SetupError unless `tissue.stiffness_at` is callable and gives one finite stiffness
    >= 0 (N/m) at one test point (1, 2) m: the centre of the scene's organ chart, or (0, 0)
    without one. Returns that stiffness. `connect` calls it, so that a wrong tissue fails
    at connect time, not at the first contact."""
    f = getattr(tissue, "stiffness_at", None)
    if not callable(f):
        raise SetupError(f"tissue must have a method stiffness_at(uv (N, 2) m) -> (N,) N/m (e.g. a "
                         f"palpation.Phantom), got {type(tissue).__name__}")
    surface = getattr(scene, "surface", None)
    uv = np.asarray(getattr(surface, "centre_uv", (0.0, 0.0)), dtype=float).reshape(1, 2)
    try:
        k = np.asarray(f(uv), dtype=float).reshape(-1)
    except Exception as e:       # the tissue is user code: any failure is a set-up error
        raise SetupError(f"tissue.stiffness_at failed at the test point uv = {uv[0].tolist()} m "
                         f"({type(e).__name__}: {e}); it must map (N, 2) chart points to (N,) N/m") from e
    if k.size != 1 or not (np.isfinite(k[0]) and k[0] >= 0):
        raise SetupError(f"tissue.stiffness_at(uv) at the test point uv = {uv[0].tolist()} m gave "
                         f"{k.tolist()}; it must give one finite stiffness >= 0 (N/m) per point")
    return float(k[0])

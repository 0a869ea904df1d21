"""The Backend protocol: what a transport (simulator, RTDE, ROS/CRTK, UDP) implements.

A backend speaks joint space only and knows nothing of safety, kinematics or logs:

- `send_joint_command(q)`: a joint position setpoint, applied at the robot's next
  control tick (a real robot may add its own delay);
- `hold()`: stop where you are (cancel queued setpoints);
- `read_state(timeout)` / `read_wrench(timeout)`: the latest joint sample and the latest
  raw force/torque sample (sensor frame, uncalibrated), each with the backend's timestamp;
- `set_tick_callback(cb)`: `cb(tick)` is called once per control tick with that tick's
  joint state and raw wrench (a simulator calls it while advancing time, a transport from
  its receive loop); the safety layer uses it for the force cap and the watchdog;
- `clock`: the time base of every timestamp (see `hw_interfaces.clock`).

Every call that waits on the robot takes a `timeout` (s) and raises `BackendTimeout`
rather than blocking forever.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Protocol, runtime_checkable

import numpy as np

from .clock import Clock


@dataclass(frozen=True)
class JointReading:
    """One joint sample: time `t` (s), position `q` (rad or m), velocity `qd` (/s)."""

    t: float
    q: np.ndarray
    qd: np.ndarray


@dataclass(frozen=True)
class WrenchReading:
    """One raw force/torque sample at time `t` (s): [fx, fy, fz, tx, ty, tz] in the
    sensor frame (N, N m), bias included (uncalibrated)."""

    t: float
    wrench: np.ndarray


@dataclass(frozen=True)
class Tick:
    """What a backend reports at one control tick."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray  # raw, sensor frame


TickCallback = Callable[[Tick], None]


@runtime_checkable
class Backend(Protocol):
    """A transport to one arm (or its simulation). See the module docstring."""

    name: str
    n_joints: int
    period: float  # control period, s
    clock: Clock

    def open(self) -> None: ...

    def close(self) -> None: ...

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None: ...

    def send_joint_command(self, q: np.ndarray) -> None: ...

    def hold(self) -> None: ...

    def read_state(self, timeout: float = 0.1) -> JointReading: ...

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading: ...

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None: ...


class BackendWrapper:
    """A backend that forwards everything to `inner` (base of fault injectors and
    other decorators). Subclasses override what they change."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner

    @property
    def name(self) -> str:
        return self.inner.name

    @property
    def n_joints(self) -> int:
        return self.inner.n_joints

    @property
    def period(self) -> float:
        return self.inner.period

    @property
    def clock(self) -> Clock:
        return self.inner.clock

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        self.inner.set_enabled(on, timeout)

    def send_joint_command(self, q: np.ndarray) -> None:
        self.inner.send_joint_command(q)

    def hold(self) -> None:
        self.inner.hold()

    def read_state(self, timeout: float = 0.1) -> JointReading:
        return self.inner.read_state(timeout)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        return self.inner.read_wrench(timeout)

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self.inner.set_tick_callback(cb)

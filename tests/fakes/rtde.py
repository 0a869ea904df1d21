"""A fake of the ur_rtde Python API (rtde_control / rtde_receive), backed by the simulated
UR5 (`hw_interfaces.SimBackend` on wall-clock time), for testing the mapping layer.

    fake = FakeRtde(robot)            # powered on, brakes released (robot mode 7)
    backend = UrRtdeBackend("127.0.0.1", rtde_control=fake.rtde_control,
                            rtde_receive=fake.rtde_receive, netft=...)

`fake.calls` records every servoJ / servoStop / stopScript call with its arguments;
`fake.raw_wrench()` is the simulated sensor reading (feed a FakeNetFT with it).
Fault knobs: `frozen = True` (the controller's samples stop updating),
`connected = False` (the link drops; `reconnect()` brings it back).
"""
from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pinocchio as pin

from hw_interfaces.calibration import SensorMount
from hw_interfaces.clock import WallClock
from hw_interfaces.sim import SimBackend, SimParams


class FakeRtde:
    """Both interfaces over one simulated arm (see the module docstring)."""

    def __init__(self, robot: Any, *, scene: Any = None, tissue: Any = None,
                 params: SimParams = SimParams(delay_periods=2, tau=0.008, encoder_sd=2e-6),
                 mount: SensorMount = SensorMount(), period: float = 0.002, seed: int = 0) -> None:
        self.robot = robot
        self.clock = WallClock()
        self.sim = SimBackend(robot, self.clock, period=period, params=params, mount=mount,
                              scene=scene, tissue=tissue, seed=seed)
        self.sim.open()
        self.sim.set_enabled(True)
        self.lock = threading.RLock()  # the sim is not thread-safe; three threads use it
        self.calls: list[tuple[str, tuple]] = []
        self.frozen = False
        self.connected = True
        self.robot_mode = 7
        self.script_running = True
        self._frozen_reading = None
        fake = self

        class RTDEControlInterface:
            def __init__(self, host: str) -> None:
                fake.calls.append(("RTDEControlInterface", (host,)))

            def servoJ(self, q, speed, acceleration, time, lookahead_time, gain) -> bool:
                fake.calls.append(("servoJ", (list(q), speed, acceleration, time,
                                              lookahead_time, gain)))
                if not (fake.connected and fake.script_running) or len(q) != 6:
                    return False
                with fake.lock:
                    fake.sim.send_joint_command(np.asarray(q, dtype=float))
                return True

            def servoStop(self, a: float = 10.0) -> None:
                fake.calls.append(("servoStop", (a,)))
                with fake.lock:
                    fake.sim.hold()

            def stopScript(self) -> None:
                fake.calls.append(("stopScript", ()))
                fake.script_running = False

            def reuploadScript(self) -> None:
                fake.script_running = True

            def isConnected(self) -> bool:
                return fake.connected

            def reconnect(self) -> bool:
                fake.calls.append(("reconnect_control", ()))
                fake.connected = True
                fake.script_running = True
                return True

            def disconnect(self) -> None:
                fake.calls.append(("disconnect_control", ()))

        class RTDEReceiveInterface:
            def __init__(self, host: str) -> None:
                fake.calls.append(("RTDEReceiveInterface", (host,)))

            def _reading(self):
                if not fake.connected:
                    raise RuntimeError("RTDE receive: not connected")
                with fake.lock:
                    if fake.frozen:
                        if fake._frozen_reading is None:
                            fake._frozen_reading = fake.sim.read_state()
                        return fake._frozen_reading
                    fake._frozen_reading = None
                    return fake.sim.read_state()

            def getTimestamp(self) -> float:
                return self._reading().t

            def getActualQ(self) -> list:
                return self._reading().q.tolist()

            def getActualQd(self) -> list:
                return self._reading().qd.tolist()

            def getActualTCPPose(self) -> list:
                T = fake.robot.fk(self._reading().q)
                return T[:3, 3].tolist() + pin.log3(T[:3, :3]).tolist()  # rotation vector

            def getActualTCPForce(self) -> list:
                return [0.0] * 6

            def getRobotMode(self) -> int:
                return fake.robot_mode

            def isProtectiveStopped(self) -> bool:
                return False

            def isEmergencyStopped(self) -> bool:
                return False

            def isConnected(self) -> bool:
                return fake.connected

            def reconnect(self) -> bool:
                fake.calls.append(("reconnect_receive", ()))
                fake.connected = True
                return True

            def disconnect(self) -> None:
                fake.calls.append(("disconnect_receive", ()))

        self.rtde_control = SimpleNamespace(RTDEControlInterface=RTDEControlInterface)
        self.rtde_receive = SimpleNamespace(RTDEReceiveInterface=RTDEReceiveInterface)

    def raw_wrench(self) -> np.ndarray:
        """The simulated F/T sample (sensor frame, N and N m, bias included)."""
        with self.lock:
            return self.sim.read_wrench().wrench

    def servo_calls(self) -> list[tuple]:
        return [a for name, a in self.calls if name == "servoJ"]

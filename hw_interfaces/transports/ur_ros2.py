"""UR5-class arm over ROS 2 as Universal Robots' ur_robot_driver publishes it (plain DDS
through cyclonedds; no ROS 2 installed).

Topics under `namespace` (ur_robot_driver's defaults), ROS 2 types (`ros2_msgs`):

| Backend               | ROS 2 topic                                    | type                        | direction |
|-----------------------|------------------------------------------------|-----------------------------|-----------|
| read_state / ticks    | /joint_states (joint_state_broadcaster)        | sensor_msgs/JointState      | subscribe |
| read_wrench           | /force_torque_sensor_broadcaster/wrench        | geometry_msgs/WrenchStamped | subscribe |
| set_enabled(True)     | /io_and_status_controller/robot_program_running | std_msgs/Bool              | subscribe |
| send_joint_command, hold | /forward_position_controller/commands       | std_msgs/Float64MultiArray  | publish   |

Command interface: forward_position_controller (ros2_controllers' position forward
command controller on the joints' position interfaces), not
scaled_joint_trajectory_controller. The adapter already streams a timed, checked
setpoint every 2 ms (500 Hz, the driver's control rate); the forward controller passes
each one to the robot as it is, whereas the trajectory controller would take each
2 ms message as a new trajectory to re-plan and interpolate (and scale it by the speed
slider), so the commanded path would no longer be the one the safety layer checked.
The forward controller is not active by default: switch to it with
`ros2 control switch_controllers --activate forward_position_controller --deactivate
scaled_joint_trajectory_controller` (docs/ros2.md).

joint_states lists the joints in the broadcaster's own order: they are mapped by name
(`joint_names`, default the model's: shoulder_pan_joint ... wrist_3_joint); commands go
in the controller's `joints` order (the same names, the model's order). `set_enabled(True)`
waits for robot_program_running True (the External Control program running on the
robot); `set_enabled(False)` holds and stops commanding (brakes and power stay a
dashboard / pendant matter). `hold()` commands the latest measured position.
Stamps, ticks (joint_states paired with the wrench of its instant by stamp; both read
best-effort), peer restarts (`PeerRestartedError` until enabled): `ros2_feedback`.

Registered as `connect("ur5", backend="ros2", namespace="/", domain_id=0)`.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

from ..clock import Clock
from ..errors import BackendTimeout, CommandError, StateError
from . import ros2_msgs as M
from .errors import PeerRestartedError
from .ros2_arm import Ros2ArmBackend, check_real_arm_options
from .ros2_node import ros_name

JOINT_STATES = "joint_states"
WRENCH = "force_torque_sensor_broadcaster/wrench"
PROGRAM_RUNNING = "io_and_status_controller/robot_program_running"
COMMANDS = "forward_position_controller/commands"


class UrRos2Backend(Ros2ArmBackend):
    """Backend over ur_robot_driver's ROS 2 topics (see the module docstring). Times s,
    joints rad."""

    def __init__(self, joint_names: Sequence[str], *, namespace: str = "/",
                 domain_id: Optional[int] = None, dds_config: Optional[str] = None,
                 period: float = 0.002, clock: Optional[Clock] = None,
                 wrench_topic: Optional[str] = None, connect_timeout: float = 5.0) -> None:
        self.joint_names = list(joint_names)
        super().__init__(len(self.joint_names), period, clock, domain_id=domain_id,
                         dds_config=dds_config, connect_timeout=connect_timeout,
                         joint_names=self.joint_names)
        self.namespace = ros_name(namespace)
        self.joint_topic = self._topic(JOINT_STATES)
        self.wrench_topic = ros_name(wrench_topic) if wrench_topic else self._topic(WRENCH)
        self.program_running: Optional[bool] = None
        self.commanding = False
        self._cmd: Any = None

    def _topic(self, name: str) -> str:
        return ros_name(self.namespace, name)

    def _on_program(self, msg: M.Bool, _writer: int) -> None:
        with self.feedback.cond:
            self.program_running = bool(msg.data)
            self.feedback.cond.notify_all()

    def open(self) -> None:
        if self.node is not None:
            return
        node = self._start_node()
        node.subscribe(self._topic(PROGRAM_RUNNING), M.Bool, self._on_program)
        self._cmd = node.publisher(self._topic(COMMANDS), M.Float64MultiArray)
        self._await_peer(
            [self._cmd],
            f"no {self.joint_topic} with the joints {', '.join(self.joint_names)} on ROS 2 "
            f"domain {node.domain_id} within {self.connect_timeout:.1f} s: is ur_robot_driver "
            "running, with the same ROS_DOMAIN_ID, and does CYCLONEDDS_URI name the interface "
            "it is on?",
            f"nobody subscribes to {self._topic(COMMANDS)}: is forward_position_controller "
            "active (ros2 control switch_controllers --activate forward_position_controller)?")

    def close(self) -> None:
        super().close()
        self._cmd, self.commanding = None, False

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        if not on:
            if self.node is not None:
                self.hold()
            self.commanding = False
            return
        with self.feedback.cond:
            self.feedback.cond.wait_for(lambda: self.program_running is not None, timeout)
            running = self.program_running
        if running is None:
            raise BackendTimeout(f"no {self._topic(PROGRAM_RUNNING)} within "
                                 f"{timeout * 1e3:.0f} ms: is the driver's io_and_status_controller up?")
        if not running:
            raise StateError("the robot program is not running: start External Control on "
                             "the pendant (or the driver's headless mode), then enable again")
        self.feedback.clear_restart()
        self.commanding = True

    def _write(self, q: np.ndarray) -> None:
        if self._cmd is None:
            raise BackendTimeout("ros2: the connection to the UR is closed")
        self._cmd.write(M.Float64MultiArray(data=q.tolist()))

    def send_joint_command(self, q: np.ndarray) -> None:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise CommandError(f"ros2: setpoint has shape {arr.shape}, expected ({self.n_joints},)")
        if self.feedback.restarted:
            raise PeerRestartedError("the UR driver restarted (a new joint_states publisher): "
                                     "enable() it again before commanding")
        if not self.commanding:
            raise StateError("ros2: the UR is not enabled; call enable() first")
        self._write(arr)

    def hold(self) -> None:
        if self.feedback.latest is not None and not self.feedback.restarted:
            self._write(self.feedback.latest.q)


def ur_ros2_factory(adapter_cls, robot, *, clock: Clock, tissue=None, q0=None,
                    namespace: str = "/", domain_id: Optional[int] = None,
                    dds_config: Optional[str] = None, wrench_topic: Optional[str] = None,
                    connect_timeout: float = 5.0, **options: Any) -> UrRos2Backend:
    """`connect("ur5", backend="ros2", namespace="/", domain_id=0, dds_config=None,
    wrench_topic=None, connect_timeout=5.0)`."""
    check_real_arm_options("ur5", tissue, q0, options, "namespace, domain_id, dds_config, "
                           "wrench_topic, connect_timeout", connect_timeout)
    return UrRos2Backend(robot.joint_names, namespace=namespace, domain_id=domain_id,
                         dds_config=dds_config, period=1.0 / adapter_cls.spec.servo_rate,
                         clock=clock, wrench_topic=wrench_topic,
                         connect_timeout=connect_timeout)

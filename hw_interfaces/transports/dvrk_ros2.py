"""dVRK PSM over CRTK topics on ROS 2 (plain DDS through cyclonedds; no ROS 2 installed).

Topics under `<namespace>/<arm>` (the dVRK 2.x console's names), ROS 2 types
(`ros2_msgs`), on the DDS domain `domain_id` (ROS_DOMAIN_ID):

| Backend               | ROS 2 topic (DDS topic rt/...)   | type                         | direction |
|-----------------------|----------------------------------|------------------------------|-----------|
| read_state / ticks    | /PSM1/measured_js                | sensor_msgs/JointState       | subscribe |
| read_wrench           | `wrench_topic` (/PSM1/measured_cf) | geometry_msgs/WrenchStamped | subscribe |
| `measured_cp` (info)  | /PSM1/measured_cp                | geometry_msgs/PoseStamped    | subscribe |
| `setpoint_js` (info)  | /PSM1/setpoint_js                | sensor_msgs/JointState       | subscribe |
| `setpoint_cp` (info)  | /PSM1/setpoint_cp                | geometry_msgs/PoseStamped    | subscribe |
| operating state       | /PSM1/operating_state            | crtk_msgs/OperatingState     | subscribe |
| send_joint_command    | /PSM1/servo_jp                   | sensor_msgs/JointState       | publish   |
| hold                  | /PSM1/hold                       | std_msgs/Empty               | publish   |
| set_enabled           | /PSM1/state_command              | crtk_msgs/StringStamped ("enable" / "disable") | publish |

The dVRK's own `move_jp` (sensor_msgs/JointState, its interpolated move) is not used: the
adapter plans and streams every move through servo_jp, so each setpoint passes the
safety layer's checks. QoS: reliable, volatile, keep-last 10 (a default rclpy endpoint);
measured_js and the wrench are read best-effort (`Ros2Node.subscribe(sensor_data=True)`).

Frames and getters as the ROS 1 transport (`dvrk_ros`): the dVRK's measured_cp /
setpoint_cp are in its Large Needle Driver tool-tip frame; `measured_cp()` returns the
model's `tip` pose (`dvrk_ros.tip_in_cp`), `measured_cp_dvrk()` the pose as sent;
`measured_js()`, `measured_cp()`, `measured_cf()`, `operating_state()`, `setpoint_js()`,
`setpoint_cp()` return (value, header stamp s) like dvrk_python 2.4.

Behaviour as the ROS 1 transport: every measured_js is a tick, paired with the wrench of
its instant by header stamp (`ros2_feedback.Feedback`: the two topics arrive apart);
stamps are mapped onto the local clock, so a silent node reads as stale;
`set_enabled` resends the state command every 0.1 s until an operating_state received
after it confirms. Reconnect is DDS discovery's own; a measured_js from a new writer (the
console restarted) makes `send_joint_command` raise `PeerRestartedError` until
`set_enabled(True)`. Command stamps are the wall clock (a ROS 2 system clock).

Registered as `connect("dvrk_psm", backend="ros2", arm_name="PSM1", namespace="/",
domain_id=0)` (hw_interfaces.transports.ros2); see docs/ros2.md.
"""
from __future__ import annotations

import time
from typing import Any, Optional

import numpy as np

from ..clock import Clock
from ..errors import BackendTimeout, CommandError
from . import ros2_msgs as M
from .dvrk_ros import pose_matrix, tip_in_cp
from .errors import PeerRestartedError
from .ros2_arm import Ros2ArmBackend, check_real_arm_options
from .ros2_node import ros_name


def _stamped_pose(msg: Any) -> tuple[np.ndarray, float]:
    return pose_matrix(msg.pose.position, msg.pose.orientation), M.from_time(msg.header.stamp)


class DvrkRos2Backend(Ros2ArmBackend):
    """Backend over CRTK ROS 2 topics (see the module docstring). Times s, joints rad / m."""

    def __init__(self, arm_name: str = "PSM1", *, namespace: str = "/",
                 domain_id: Optional[int] = None, dds_config: Optional[str] = None,
                 n_joints: int = 6, period: float = 0.001, clock: Optional[Clock] = None,
                 wrench_topic: Optional[str] = None, connect_timeout: float = 5.0,
                 tip_radius: float = 0.0) -> None:
        super().__init__(n_joints, period, clock, domain_id=domain_id, dds_config=dds_config,
                         connect_timeout=connect_timeout)
        self.arm = arm_name.strip("/")
        self.prefix = ros_name(namespace, self.arm)
        self.joint_topic = self._topic("measured_js")
        self.wrench_topic = ros_name(wrench_topic) if wrench_topic else self._topic("measured_cf")
        self.tip_in_cp = tip_in_cp(tip_radius)
        self.state = ""           # CRTK operating state, as the arm last reported it
        self.is_homed = False
        self.is_busy = False
        self._t_state = -np.inf
        self._last: dict[str, tuple[Any, float]] = {}   # topic leaf -> (value, stamp)
        self._pubs: dict[str, Any] = {}

    def _topic(self, leaf: str) -> str:
        return f"{self.prefix}/{leaf}"

    # ---- callbacks (the node's receive thread)-------------------------------------------------
    def _on_state(self, msg: M.OperatingState, _writer: int) -> None:
        with self.feedback.cond:
            self.state = msg.state
            self.is_homed, self.is_busy = bool(msg.is_homed), bool(msg.is_busy)
            self._last["operating_state"] = (msg.state, M.from_time(msg.header.stamp))
            self._t_state = self.clock.now()
            self.feedback.cond.notify_all()

    def _on_cp(self, leaf: str):
        def cb(msg: M.PoseStamped, _writer: int) -> None:
            self._last[leaf] = _stamped_pose(msg)
        return cb

    def _on_setpoint_js(self, msg: M.JointState, _writer: int) -> None:
        self._last["setpoint_js"] = (np.asarray(msg.position, dtype=float),
                                     M.from_time(msg.header.stamp))

    def _got(self, leaf: str) -> tuple[Any, float]:
        got = self._last.get(leaf)
        if got is None:
            raise BackendTimeout(f"no {self._topic(leaf)} received yet")
        return got

    # ---- getters like dvrk_python 2.4: (value, header stamp s) -----------------------------
    def measured_js(self) -> tuple[np.ndarray, float]:
        """(q (6,) rad / m in the dVRK's joint order, stamp s)."""
        r = self.feedback.read_state(0.0, self._topic("measured_js"))
        return r.q.copy(), self.feedback.stamp

    def measured_cp_dvrk(self) -> tuple[np.ndarray, float]:
        """(4x4 measured_cp as the dVRK sent it: its tool-tip frame in the RCM base, stamp s)."""
        T, stamp = self._got("measured_cp")
        return T.copy(), stamp

    def measured_cp(self) -> tuple[np.ndarray, float]:
        """(4x4 pose of the model's `tip` frame in the RCM base, as the adapter's; stamp s)."""
        T, stamp = self._got("measured_cp")
        return T @ self.tip_in_cp, stamp

    def setpoint_js(self) -> tuple[np.ndarray, float]:
        """(the arm's own joint setpoint (6,), stamp s)."""
        q, stamp = self._got("setpoint_js")
        return q.copy(), stamp

    def setpoint_cp(self) -> tuple[np.ndarray, float]:
        """(4x4 `tip` pose of the arm's own setpoint in the RCM base, stamp s)."""
        T, stamp = self._got("setpoint_cp")
        return T @ self.tip_in_cp, stamp

    def measured_cf(self) -> tuple[np.ndarray, float]:
        """(raw wrench (6,) [N; N m] as the sensor topic sent it, stamp s)."""
        return (self.feedback.read_wrench(0.0, self.wrench_topic).wrench.copy(),
                self.feedback.wrench_stamp)

    def operating_state(self) -> tuple[str, float]:
        """(CRTK state "DISABLED" / "ENABLED" / "PAUSED" / "FAULT", stamp s)."""
        return self._got("operating_state")

    # ---- Backend protocol -------------------------------------------------------------------
    def open(self) -> None:
        if self.node is not None:
            return
        node = self._start_node()
        node.subscribe(self._topic("measured_cp"), M.PoseStamped, self._on_cp("measured_cp"))
        node.subscribe(self._topic("setpoint_cp"), M.PoseStamped, self._on_cp("setpoint_cp"))
        node.subscribe(self._topic("setpoint_js"), M.JointState, self._on_setpoint_js)
        node.subscribe(self._topic("operating_state"), M.OperatingState, self._on_state)
        self._pubs = {leaf: node.publisher(self._topic(leaf), typ) for leaf, typ in
                      (("servo_jp", M.JointState), ("hold", M.Empty),
                       ("state_command", M.StringStamped))}
        self._await_peer(
            self._pubs.values(),
            f"no {self.joint_topic} message on ROS 2 domain {node.domain_id} within "
            f"{self.connect_timeout:.1f} s: is the dVRK console running, with the same "
            "ROS_DOMAIN_ID, and does CYCLONEDDS_URI name the interface it is on?",
            f"nobody subscribes to {self._topic('servo_jp')}, {self._topic('hold')} and "
            f"{self._topic('state_command')}: is the arm {self.arm} up?")

    def close(self) -> None:
        super().close()
        self._pubs = {}

    def _write(self, leaf: str, msg: Any) -> None:
        pub = self._pubs.get(leaf)
        if pub is None:
            raise BackendTimeout(f"ros2: the connection to {self.arm} is closed")
        pub.write(msg)

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        want = "ENABLED" if on else "DISABLED"
        t_cmd = self.clock.now()
        t_end = t_cmd + timeout
        cond = self.feedback.cond
        with cond:
            was = self.state == want
        ok = False
        while not ok and self.clock.now() <= t_end:  # resent every 0.1 s until confirmed
            self._write("state_command", M.StringStamped(M.header(time.time()),
                                                         "enable" if on else "disable"))
            with cond:
                ok = cond.wait_for(
                    lambda: self.state == want and (
                        self._t_state > t_cmd or (was and self.clock.now() - t_cmd > 0.05)),
                    0.1)
        if not ok:
            raise BackendTimeout(f"{self.arm} did not report operating_state {want} within "
                                 f"{timeout * 1e3:.0f} ms (it says {self.state!r})")
        if on:
            self.feedback.clear_restart()

    def send_joint_command(self, q: np.ndarray) -> None:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise CommandError(f"ros2: setpoint has shape {arr.shape}, expected ({self.n_joints},)")
        if self.feedback.restarted:
            raise PeerRestartedError(f"{self.arm} restarted (a new measured_js publisher): "
                                     "enable() it again before commanding")
        self._write("servo_jp", M.JointState(M.header(time.time()), position=arr.tolist()))

    def hold(self) -> None:
        self._write("hold", M.Empty())


def dvrk_ros2_factory(adapter_cls, robot, *, clock: Clock, tissue=None, q0=None,
                      arm_name: Optional[str] = None, namespace: str = "/",
                      domain_id: Optional[int] = None, dds_config: Optional[str] = None,
                      wrench_topic: Optional[str] = None, connect_timeout: float = 5.0,
                      **options: Any) -> DvrkRos2Backend:
    """`connect("dvrk_psm", backend="ros2", arm_name="PSM1", namespace="/", domain_id=0,
    dds_config=None, wrench_topic=None, connect_timeout=5.0)`."""
    check_real_arm_options("dvrk_psm", tissue, q0, options, "arm_name, namespace, domain_id, "
                           "dds_config, wrench_topic, connect_timeout", connect_timeout)
    return DvrkRos2Backend(arm_name or adapter_cls.spec.arm_name, namespace=namespace,
                           domain_id=domain_id, dds_config=dds_config,
                           n_joints=robot.nq, period=1.0 / adapter_cls.spec.servo_rate,
                           clock=clock, wrench_topic=wrench_topic,
                           connect_timeout=connect_timeout, tip_radius=robot.tip_radius)

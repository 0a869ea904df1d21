"""dVRK PSM over CRTK topics on ROS 1 (rospy), with the dVRK's own types and frames.

Topics under the arm name (REFERENCE section 10), the types crtk_python_client and the
dVRK console use:

| Backend               | topic                        | type                         | direction |
|-----------------------|------------------------------|------------------------------|-----------|
| read_state / ticks    | /PSM1/measured_js            | sensor_msgs/JointState       | subscribe |
| read_wrench           | `wrench_topic` (/PSM1/measured_cf) | geometry_msgs/WrenchStamped | subscribe |
| measured_cp (info)    | /PSM1/measured_cp            | geometry_msgs/PoseStamped    | subscribe |
| operating state       | /PSM1/operating_state        | crtk_msgs/OperatingState     | subscribe |
| send_joint_command    | /PSM1/servo_jp               | sensor_msgs/JointState       | publish   |
| hold                  | /PSM1/hold                   | std_msgs/Empty               | publish   |
| set_enabled           | /PSM1/state_command          | crtk_msgs/StringStamped ("enable" / "disable") | publish |

The crtk_msgs classes come from an installed crtk_msgs or are generated from its .msg
definitions by genpy (`crtk_types`); never std_msgs stand-ins.

Frames. A dVRK with the Large Needle Driver 400006 reports `measured_cp` in its
tool-tip frame: DH frame 6 times the tool's `tooltip_offset`, a rotation only
(share/tool/LARGE_NEEDLE_DRIVER_400006.json), origin on the wrist-yaw axis. The
project's model (robots.dvrk_psm) has `tool_tip` 10.2 mm further along that frame's z
(the jaw tips) and `tip`, the palpation sphere's centre that `Robot.fk` and the
adapter's `measured_cp` give, `tip_radius` beyond. The conversion is made here, at the
edge: `measured_cp()` returns the `tip` pose (base = RCM frame, as the adapter's),
`measured_cp_dvrk()` the pose as the dVRK sent it; `tip_in_cp(tip_radius)` is the fixed
transform between them (the fake PSM node applies its inverse to publish).

Getters like dvrk_python 2.4 / crtk_python_client: `measured_js()`, `measured_cp()`,
`measured_cf()`, `operating_state()` each return (value, timestamp), the timestamp being
the message's header stamp (ROS time, s); nothing received yet raises BackendTimeout.

Every measured_js message is a tick (the safety layer's force cap and watchdog run on
them); the wrench is the newest one received. Header stamps (ROS time) are mapped onto
the local clock by `timebase.PeerClock`, so a node that stops publishing or publishes
old stamps reads as stale. `set_enabled` resends the state command every 0.1 s until an
operating_state ENABLED / DISABLED received after it confirms (BackendTimeout
otherwise). Reconnect is rospy's own (it re-registers with a restarted master and
reconnects to a restarted publisher); a publisher that comes back with a new time base
resets the clock map.

rospy comes from Debian's python3-rospy (scripts/install-ros.sh); if it is not
importable from the venv, /usr/lib/python3/dist-packages is appended to sys.path when
this backend is built (never at import). One rospy node per process
(`rospy.init_node(..., disable_signals=True)`), on the master `master_uri` (default:
the ROS_MASTER_URI environment variable) and announcing itself as `ros_ip` (ROS_IP).

Registered as `connect("dvrk_psm", backend="ros", master_uri=..., arm_name="PSM1")`
(`palpate run --backend ros --address http://HOST:11311`).
"""
from __future__ import annotations

import os
import sys
import threading
from typing import Any, Optional

import numpy as np
import pinocchio as pin

from robots.dvrk_psm import TOOL_TIP_OFFSET, TOOL_TIP_ROTATION

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, CommandError, SetupError
from ..registry import host_port
from .crtk_types import crtk_classes
from .timebase import PeerClock

DEBIAN_DIST = "/usr/lib/python3/dist-packages"
DEFAULT_MASTER_PORT = 11311


def tip_in_cp(tip_radius: float) -> np.ndarray:
    """4x4 pose of the project's `tip` frame (palpation sphere centre) in the frame of a
    dVRK's measured_cp (LND 400006: frame 6 rotated by the tool's tooltip_offset, no
    translation): the same axes, origin moved along z by the model's jaw length
    (robots.dvrk_psm.TOOL_TIP_OFFSET in frame 6, 10.2 mm) plus `tip_radius` (m)."""
    T = np.eye(4)
    T[:3, 3] = TOOL_TIP_ROTATION.T @ TOOL_TIP_OFFSET + np.array([0.0, 0.0, tip_radius])
    return T


def pose_matrix(p: Any, o: Any) -> np.ndarray:
    """4x4 from a geometry_msgs position and (x, y, z, w) orientation."""
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(o.w, o.x, o.y, o.z).normalized().toRotationMatrix()
    T[:3, 3] = p.x, p.y, p.z
    return T


def import_rospy() -> Any:
    """Import rospy, from Debian's dist-packages if the venv does not have it."""
    try:
        import rospy  # type: ignore
        return rospy
    except ImportError:
        pass
    if os.path.isdir(os.path.join(DEBIAN_DIST, "rospy")) and DEBIAN_DIST not in sys.path:
        sys.path.append(DEBIAN_DIST)
    try:
        import rospy  # type: ignore
    except ImportError as exc:
        raise SetupError("backend 'ros' needs ROS 1 rospy: run scripts/install-ros.sh "
                          "(Debian: ros-core python3-rospy python3-sensor-msgs "
                          "python3-geometry-msgs)") from exc
    return rospy


def master_uri(address: str) -> dict:
    """{"master_uri": "http://HOST:PORT"} from "http://HOST:PORT", "HOST:PORT" or "HOST"
    (port 11311); ValueError saying what is wrong otherwise."""
    text = address.strip()
    if "://" in text:
        scheme, _, text = text.partition("://")
        if scheme != "http":
            raise ValueError(f"a ROS master URI starts with http://, not {scheme}://")
        text = text.rstrip("/")
    host, port = host_port(text, DEFAULT_MASTER_PORT)
    return {"master_uri": f"http://{host}:{port}"}


class DvrkRosBackend:
    """Backend over CRTK ROS 1 topics (see the module docstring). Times s, joints rad / m."""

    name = "dvrk_ros"

    def __init__(self, arm_name: str = "PSM1", *, n_joints: int = 6, period: float = 0.001,
                 clock: Optional[Clock] = None, wrench_topic: Optional[str] = None,
                 node_name: str = "palpate_dvrk", connect_timeout: float = 5.0,
                 master_uri: Optional[str] = None, ros_ip: Optional[str] = None,
                 tip_radius: float = 0.0) -> None:
        self.arm = arm_name.strip("/")
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock if clock is not None and clock.realtime else WallClock()
        self.wrench_topic = wrench_topic or f"/{self.arm}/measured_cf"
        self.node_name = node_name
        self.connect_timeout = float(connect_timeout)
        self.master_uri = master_uri
        self.ros_ip = ros_ip
        self.tip_in_cp = tip_in_cp(tip_radius)
        self.peer_clock = PeerClock()
        self.state = ""           # CRTK operating state, as the arm last reported it
        self.is_homed = False
        self.is_busy = False
        self._t_state = -np.inf
        self._stamp_state = 0.0
        self.n_messages = 0
        self.n_out_of_order = 0
        self._cp: Optional[tuple[np.ndarray, float]] = None   # (dVRK measured_cp, stamp)
        self._stamp_js = 0.0
        self._stamp_cf = 0.0
        self._latest: Optional[Tick] = None
        self._wrench: Optional[WrenchReading] = None
        self._t_stamp_last: Optional[float] = None
        self._cb: Optional[TickCallback] = None
        self._cond = threading.Condition()
        self._subs: list[Any] = []
        self._pubs: dict[str, Any] = {}
        self._rospy: Any = None
        self._open = False

    def _topic(self, leaf: str) -> str:
        return f"/{self.arm}/{leaf}"

    # ---- callbacks (rospy's threads) ------------------------------------------------------
    def _on_js(self, msg: Any) -> None:
        now = self.clock.now()
        stamp = msg.header.stamp.to_sec()
        q = np.asarray(msg.position, dtype=float)
        if q.shape != (self.n_joints,):
            return
        with self._cond:
            if self._t_stamp_last is not None and stamp <= self._t_stamp_last:
                if stamp < self._t_stamp_last - 1.0:
                    self.peer_clock.reset()  # a restarted publisher with a new time base
                else:
                    self.n_out_of_order += 1
                    return
            self._t_stamp_last = stamp
            self._stamp_js = stamp
            qd = np.asarray(msg.velocity, dtype=float) if len(msg.velocity) == self.n_joints \
                else np.zeros(self.n_joints)
            w = self._wrench.wrench if self._wrench is not None else np.zeros(6)
            tick = Tick(self.peer_clock.map(stamp, now), q, qd, w)
            self._latest = tick
            self.n_messages += 1
            self._cond.notify_all()
        cb = self._cb
        if cb is not None:
            cb(tick)

    def _on_cf(self, msg: Any) -> None:
        now = self.clock.now()
        f, t = msg.wrench.force, msg.wrench.torque
        with self._cond:
            self._stamp_cf = msg.header.stamp.to_sec()
            self._wrench = WrenchReading(self.peer_clock.map(msg.header.stamp.to_sec(), now)
                                         if self.peer_clock.offset is not None else now,
                                         np.array([f.x, f.y, f.z, t.x, t.y, t.z]))
            self._cond.notify_all()

    def _on_cp(self, msg: Any) -> None:
        self._cp = (pose_matrix(msg.pose.position, msg.pose.orientation), msg.header.stamp.to_sec())

    def _on_state(self, msg: Any) -> None:
        with self._cond:
            self.state = str(msg.state)
            self.is_homed, self.is_busy = bool(msg.is_homed), bool(msg.is_busy)
            self._stamp_state = msg.header.stamp.to_sec()
            self._t_state = self.clock.now()
            self._cond.notify_all()

    # ---- getters like dvrk_python 2.4: (value, header stamp s) -----------------------------
    def measured_js(self) -> tuple[np.ndarray, float]:
        """(q (6,) rad / m in the dVRK's joint order, stamp s)."""
        r = self._reading(0.0)
        return r.q.copy(), self._stamp_js

    def measured_cp_dvrk(self) -> tuple[np.ndarray, float]:
        """(4x4 measured_cp as the dVRK sent it: its tool-tip frame in the RCM base, stamp s)."""
        if self._cp is None:
            raise BackendTimeout(f"no {self._topic('measured_cp')} received yet")
        T, stamp = self._cp
        return T.copy(), stamp

    def measured_cp(self) -> tuple[np.ndarray, float]:
        """(4x4 pose of the project's `tip` frame (sphere centre) in the RCM base, as the
        adapter's measured_cp, converted from the dVRK's measured_cp; stamp s)."""
        T, stamp = self.measured_cp_dvrk()
        return T @ self.tip_in_cp, stamp

    def measured_cf(self) -> tuple[np.ndarray, float]:
        """(raw wrench (6,) [N; N m] as the sensor topic sent it, stamp s)."""
        return self.read_wrench(0.0).wrench.copy(), self._stamp_cf

    def operating_state(self) -> tuple[str, float]:
        """(CRTK state "DISABLED" / "ENABLED" / "PAUSED" / "FAULT", stamp s)."""
        if not self.state:
            raise BackendTimeout(f"no {self._topic('operating_state')} received yet")
        return self.state, self._stamp_state

    # ---- Backend protocol -------------------------------------------------------------------
    def open(self) -> None:
        if self._open:
            return
        rospy = self._rospy = import_rospy()
        from geometry_msgs.msg import PoseStamped, WrenchStamped  # type: ignore
        from sensor_msgs.msg import JointState  # type: ignore
        from std_msgs.msg import Empty  # type: ignore
        State, Cmd = crtk_classes()
        self._init_node(rospy)
        self._JointState, self._Cmd = JointState, Cmd
        self._subs = [
            rospy.Subscriber(self._topic("measured_js"), JointState, self._on_js,
                             queue_size=1, tcp_nodelay=True),
            rospy.Subscriber(self.wrench_topic, WrenchStamped, self._on_cf, queue_size=1,
                             tcp_nodelay=True),
            rospy.Subscriber(self._topic("measured_cp"), PoseStamped, self._on_cp, queue_size=1),
            rospy.Subscriber(self._topic("operating_state"), State, self._on_state, queue_size=10),
        ]
        self._pubs = {
            "servo_jp": rospy.Publisher(self._topic("servo_jp"), JointState, queue_size=1,
                                        tcp_nodelay=True),
            "hold": rospy.Publisher(self._topic("hold"), Empty, queue_size=1),
            "state_command": rospy.Publisher(self._topic("state_command"), Cmd, queue_size=10),
        }
        self._Empty = Empty
        self._open = True
        with self._cond:
            ok = self._cond.wait_for(lambda: self._latest is not None, self.connect_timeout)
        if not ok:
            self.close()
            raise BackendTimeout(f"no {self._topic('measured_js')} message within "
                                 f"{self.connect_timeout:.1f} s: is the dVRK console running "
                                 "and ROS_MASTER_URI / ROS_IP set?")
        t_end = self.clock.now() + self.connect_timeout
        while any(p.get_num_connections() == 0 for p in self._pubs.values()):
            if self.clock.now() > t_end:
                self.close()
                raise BackendTimeout(f"nobody subscribes to {self._topic('servo_jp')} and "
                                     f"{self._topic('state_command')}: is the arm {self.arm} up?")
            self.clock.sleep(0.01)

    def _init_node(self, rospy: Any) -> None:
        """One node per process, on `master_uri` (or ROS_MASTER_URI) as `ros_ip`."""
        if rospy.core.is_initialized():
            import rosgraph  # type: ignore
            now = rosgraph.get_master_uri()
            if self.master_uri is not None and now.rstrip("/") != self.master_uri:
                raise SetupError(f"this process's ROS node already talks to the master {now}; "
                                 f"one node per process: run the session against {self.master_uri} "
                                 "in a process of its own")
            return
        if self.master_uri is not None:
            os.environ["ROS_MASTER_URI"] = self.master_uri
        if self.ros_ip is not None:
            os.environ["ROS_IP"] = self.ros_ip
        rospy.init_node(self.node_name, anonymous=True, disable_signals=True)

    def close(self) -> None:
        for s in self._subs:
            s.unregister()
        for p in self._pubs.values():
            p.unregister()
        self._subs, self._pubs = [], {}
        self._open = False

    def _command(self, text: str) -> None:
        msg = self._Cmd()
        msg.header.stamp = self._rospy.Time.now()
        msg.string = text
        self._pubs["state_command"].publish(msg)

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        want = "ENABLED" if on else "DISABLED"
        t_cmd = self.clock.now()
        t_end = t_cmd + timeout
        was = self.state == want
        ok = False
        while not ok and self.clock.now() <= t_end:  # resent every 0.1 s until confirmed
            self._command("enable" if on else "disable")
            with self._cond:
                # a state received after the command (a latched old one may arrive late),
                # or the wanted state held since before the command for 50 ms
                ok = self._cond.wait_for(
                    lambda: self.state == want and (
                        self._t_state > t_cmd or (was and self.clock.now() - t_cmd > 0.05)),
                    0.1)
        if not ok:
            raise BackendTimeout(f"{self.arm} did not report operating_state {want} within "
                                 f"{timeout * 1e3:.0f} ms (it says {self.state!r})")

    def send_joint_command(self, q: np.ndarray) -> None:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise CommandError(f"dvrk_ros: setpoint has shape {arr.shape}, expected ({self.n_joints},)")
        msg = self._JointState()
        msg.header.stamp = self._rospy.Time.now()
        msg.position = arr.tolist()
        self._pubs["servo_jp"].publish(msg)

    def hold(self) -> None:
        self._pubs["hold"].publish(self._Empty())

    def _reading(self, timeout: float) -> Tick:
        with self._cond:
            if self._latest is None:
                self._cond.wait_for(lambda: self._latest is not None, timeout)
            if self._latest is None:
                raise BackendTimeout(f"no {self._topic('measured_js')} within {timeout * 1e3:.0f} ms")
            return self._latest

    def read_state(self, timeout: float = 0.1) -> JointReading:
        r = self._reading(timeout)
        return JointReading(r.t, r.q, r.qd)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        with self._cond:
            if self._wrench is None:
                self._cond.wait_for(lambda: self._wrench is not None, timeout)
            if self._wrench is None:
                raise BackendTimeout(f"no {self.wrench_topic} within {timeout * 1e3:.0f} ms: "
                                     "is the force sensor publishing?")
            return self._wrench

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._cb = cb


#: factory options -> meaning (the registry's table; `palpate run` [backend] keys)
OPTIONS = {
    "arm_name": "the arm's namespace (default PSM1)",
    "wrench_topic": "WrenchStamped topic of the force sensor (default /<arm>/measured_cf)",
    "connect_timeout": "s to wait for the first measured_js (default 5)",
    "ros_ip": "this computer's IP address as the robot's computer reaches it (ROS_IP)",
}


def dvrk_ros_factory(adapter_cls, robot, *, clock: Clock, scene=None, tissue=None, seed: int = 0,
                     q0=None, arm_name: Optional[str] = None, wrench_topic: Optional[str] = None,
                     connect_timeout: float = 5.0, master_uri: Optional[str] = None,
                     ros_ip: Optional[str] = None, **options: Any) -> DvrkRosBackend:
    """`connect("dvrk_psm", backend="ros", master_uri=..., arm_name="PSM1", wrench_topic=...)`.
    Checks that rospy can be imported (SetupError naming the install script otherwise)."""
    if tissue is not None or q0 is not None:
        raise SetupError("the ros backend talks to a real arm: do not pass tissue= or q0=")
    if options:
        raise SetupError(f"ros backend: unknown options {sorted(options)}; valid: master_uri, "
                         f"{', '.join(OPTIONS)}")
    if not (isinstance(connect_timeout, (int, float)) and 0 < connect_timeout <= 600):
        raise SetupError(f"ros backend: connect_timeout must be a number of seconds in (0, 600], "
                         f"got {connect_timeout!r}")
    if wrench_topic is not None and not (isinstance(wrench_topic, str) and wrench_topic.startswith("/")):
        raise SetupError(f"ros backend: wrench_topic must be a topic name starting with '/', got "
                         f"{wrench_topic!r}")
    if master_uri is None and not os.environ.get("ROS_MASTER_URI"):
        raise SetupError("backend 'ros': no ROS master given: pass its address (palpate run --address "
                         "http://HOST:11311, or master_uri=) or set ROS_MASTER_URI")
    import_rospy()
    return DvrkRosBackend(arm_name or adapter_cls.spec.arm_name, n_joints=robot.nq,
                          period=1.0 / adapter_cls.spec.servo_rate, clock=clock,
                          wrench_topic=wrench_topic, connect_timeout=connect_timeout,
                          master_uri=master_uri, ros_ip=ros_ip, tip_radius=robot.tip_radius)

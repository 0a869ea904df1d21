"""dVRK PSM over CRTK topics on ROS 1 (rospy).

Topics under the arm name (REFERENCE section 5), ROS 1 message types:

| Backend               | topic                        | type                         | direction |
|-----------------------|------------------------------|------------------------------|-----------|
| read_state / ticks    | /PSM1/measured_js            | sensor_msgs/JointState       | subscribe |
| read_wrench           | `wrench_topic` (/PSM1/measured_cf) | geometry_msgs/WrenchStamped | subscribe |
| tip pose (info)       | /PSM1/measured_cp            | geometry_msgs/PoseStamped    | subscribe |
| send_joint_command    | /PSM1/servo_jp               | sensor_msgs/JointState       | publish   |
| hold                  | /PSM1/hold                   | std_msgs/Empty               | publish   |
| set_enabled           | /PSM1/state_command          | crtk_msgs/StringStamped if importable, else std_msgs/String ("enable" / "disable") | publish |
| operating state       | /PSM1/operating_state        | crtk_msgs/operating_state if importable, else std_msgs/String | subscribe |

Every measured_js message is a tick (the safety layer's force cap and watchdog run on
them); the wrench is the newest one received. Header stamps (ROS time) are mapped onto
the local clock by `timebase.PeerClock`, so a node that stops publishing or publishes
old stamps reads as stale. `set_enabled` resends the state command every 0.1 s until an
operating_state ENABLED / DISABLED received after it confirms (BackendTimeout otherwise). Reconnect is rospy's own (it re-registers with a restarted
master and reconnects to a restarted publisher); a publisher that comes back with a new
time base resets the clock map.

rospy comes from Debian's python3-rospy (scripts/install-ros.sh); if it is not
importable from the venv, /usr/lib/python3/dist-packages is appended to sys.path when
this backend is built (never at import). One rospy node per process
(`rospy.init_node(..., disable_signals=True)`).
"""
from __future__ import annotations

import os
import sys
import threading
from typing import Any, Optional

import numpy as np

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, CommandError, SetupError
from .timebase import PeerClock

DEBIAN_DIST = "/usr/lib/python3/dist-packages"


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
        raise SetupError("backend 'dvrk_ros' needs ROS 1 rospy: run scripts/install-ros.sh "
                          "(Debian: ros-core python3-rospy python3-sensor-msgs "
                          "python3-geometry-msgs)") from exc
    return rospy


def _state_msgs():
    from std_msgs.msg import String  # type: ignore
    try:
        from crtk_msgs.msg import StringStamped, operating_state  # type: ignore
        return StringStamped, operating_state, True
    except ImportError:
        return String, String, False


class DvrkRosBackend:
    """Backend over CRTK ROS 1 topics (see the module docstring). Times s, joints rad / m."""

    name = "dvrk_ros"

    def __init__(self, arm_name: str = "PSM1", *, n_joints: int = 6, period: float = 0.001,
                 clock: Optional[Clock] = None, wrench_topic: Optional[str] = None,
                 node_name: str = "palpate_dvrk", connect_timeout: float = 5.0) -> None:
        self.arm = arm_name.strip("/")
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock if clock is not None and clock.realtime else WallClock()
        self.wrench_topic = wrench_topic or f"/{self.arm}/measured_cf"
        self.node_name = node_name
        self.connect_timeout = float(connect_timeout)
        self.peer_clock = PeerClock()
        self.operating_state = ""
        self._t_state = -np.inf
        self.n_messages = 0
        self.n_out_of_order = 0
        self.measured_cp: Optional[np.ndarray] = None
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
            self._wrench = WrenchReading(self.peer_clock.map(msg.header.stamp.to_sec(), now)
                                         if self.peer_clock.offset is not None else now,
                                         np.array([f.x, f.y, f.z, t.x, t.y, t.z]))
            self._cond.notify_all()

    def _on_cp(self, msg: Any) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.measured_cp = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w])

    def _on_state(self, msg: Any) -> None:
        with self._cond:
            self.operating_state = str(getattr(msg, "state", getattr(msg, "data", "")))
            self._t_state = self.clock.now()
            self._cond.notify_all()

    # ---- Backend protocol -------------------------------------------------------------------
    def open(self) -> None:
        if self._open:
            return
        rospy = self._rospy = import_rospy()
        from geometry_msgs.msg import PoseStamped, WrenchStamped  # type: ignore
        from sensor_msgs.msg import JointState  # type: ignore
        from std_msgs.msg import Empty  # type: ignore
        Cmd, State, self._crtk = _state_msgs()
        if not rospy.core.is_initialized():
            rospy.init_node(self.node_name, anonymous=True, disable_signals=True)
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

    def close(self) -> None:
        for s in self._subs:
            s.unregister()
        for p in self._pubs.values():
            p.unregister()
        self._subs, self._pubs = [], {}
        self._open = False

    def _command(self, text: str) -> None:
        msg = self._Cmd()
        if self._crtk:
            msg.string = text
        else:
            msg.data = text
        self._pubs["state_command"].publish(msg)

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        want = "ENABLED" if on else "DISABLED"
        t_cmd = self.clock.now()
        t_end = t_cmd + timeout
        was = self.operating_state == want
        ok = False
        while not ok and self.clock.now() <= t_end:  # resent every 0.1 s until confirmed
            self._command("enable" if on else "disable")
            with self._cond:
                # a state received after the command (a latched old one may arrive late),
                # or the wanted state held since before the command for 50 ms
                ok = self._cond.wait_for(
                    lambda: self.operating_state == want and (
                        self._t_state > t_cmd or (was and self.clock.now() - t_cmd > 0.05)),
                    0.1)
        if not ok:
            raise BackendTimeout(f"{self.arm} did not report operating_state {want} within "
                                 f"{timeout * 1e3:.0f} ms (it says {self.operating_state!r})")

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


def dvrk_ros_factory(adapter_cls, robot, *, clock: Clock, scene=None, tissue=None, seed: int = 0,
                     q0=None, arm_name: Optional[str] = None, wrench_topic: Optional[str] = None,
                     connect_timeout: float = 5.0, **options: Any) -> DvrkRosBackend:
    """`connect("dvrk_psm", backend="dvrk_ros", arm_name="PSM1", wrench_topic=...)`."""
    if tissue is not None or q0 is not None:
        raise SetupError("dvrk_ros talks to a real arm: do not pass tissue= or q0=")
    if options:
        raise SetupError(f"dvrk_ros: unknown options {sorted(options)}; valid: arm_name, "
                          "wrench_topic, connect_timeout")
    return DvrkRosBackend(arm_name or adapter_cls.spec.arm_name, n_joints=robot.nq,
                          period=1.0 / adapter_cls.spec.servo_rate, clock=clock,
                          wrench_topic=wrench_topic, connect_timeout=connect_timeout)

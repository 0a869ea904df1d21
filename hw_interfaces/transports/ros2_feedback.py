"""The joint and wrench streams of one arm over ROS 2, mapped onto the local clock.

`Feedback` takes sensor_msgs/JointState and geometry_msgs/WrenchStamped messages (from
`Ros2Node.subscribe`'s callbacks) and keeps what the Backend protocol reads:

- every JointState is a tick (`Tick`, passed to the tick callback): header stamps are
  mapped by `timebase.PeerClock`, so a publisher that stalls reads as stale; a stamp not
  newer than the last one is dropped (`n_out_of_order`); a stamp more than 1.5 periods
  after the last counts the missing ticks (`n_lost`);
- joint order: by position (the dVRK's measured_js is in the arm's own order), or by
  name when `joint_names` is given (ur_robot_driver's joint_states lists the joints in
  its own order); a message without all the joints is dropped (`n_malformed`);
- a joint message from a new DDS writer after the first one is a peer restart
  (`n_peer_restarts`; `restarted` stays True until `clear_restart()`): the clock map is
  reset and the backend refuses commands until it is enabled again;
- the wrench is the newest WrenchStamped (raw, sensor frame).
- a tick callback that raises is counted (`n_callback_errors`, `last_callback_error`);
  the next ticks still come.

Tick callbacks run on a thread of their own (`start()` / `stop()`), not on the node's
receive thread: the safety layer holds its lock while it waits for the arm to confirm a
state change, and the receive thread must stay free to read that confirmation.
"""
from __future__ import annotations

import threading
from collections import deque
from typing import Any, Optional, Sequence

import numpy as np

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock
from ..errors import BackendTimeout
from .ros2_msgs import from_time
from .timebase import PeerClock


class Feedback:
    """Latest joint tick and wrench of an arm (see the module docstring). Times s."""

    def __init__(self, n_joints: int, period: float, clock: Clock, *,
                 joint_names: Optional[Sequence[str]] = None) -> None:
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock
        self.joint_names = list(joint_names) if joint_names is not None else None
        self.peer_clock = PeerClock()
        self.n_messages = 0
        self.n_out_of_order = 0
        self.n_lost = 0
        self.n_malformed = 0
        self.n_peer_restarts = 0
        self.n_callback_errors = 0
        self.last_callback_error: Optional[BaseException] = None
        self.restarted = False
        self.latest: Optional[Tick] = None
        self.wrench: Optional[WrenchReading] = None
        self.stamp = 0.0         # header stamp (s) of the latest joint message
        self.wrench_stamp = 0.0  # and of the latest wrench
        self._stamp_last: Optional[float] = None
        self._writer: Optional[int] = None
        self._cb: Optional[TickCallback] = None
        self.cond = threading.Condition()
        self._ticks: deque[Tick] = deque(maxlen=1000)
        self._tick_cond = threading.Condition()
        self._thread: Optional[threading.Thread] = None
        self._running = False

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._cb = cb

    def start(self) -> None:
        """Start the thread that calls the tick callback."""
        if self._thread is None:
            self._running = True
            self._thread = threading.Thread(target=self._dispatch, name="ros2-ticks",
                                            daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop that thread (ticks still queued are dropped)."""
        self._running = False
        with self._tick_cond:
            self._tick_cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None

    def _dispatch(self) -> None:
        while self._running:
            with self._tick_cond:
                if not self._ticks:
                    self._tick_cond.wait(0.05)
                batch = list(self._ticks)
                self._ticks.clear()
            cb = self._cb
            for tick in batch if cb is not None else ():
                try:
                    cb(tick)
                except Exception as exc:  # noqa: BLE001 - the next ticks must still come
                    self.n_callback_errors += 1
                    self.last_callback_error = exc

    def clear_restart(self) -> None:
        with self.cond:
            self.restarted = False

    def _order(self, msg: Any) -> Optional[tuple[np.ndarray, np.ndarray]]:
        q = np.asarray(msg.position, dtype=float)
        qd = np.asarray(msg.velocity, dtype=float)
        if self.joint_names is not None:
            try:
                idx = [list(msg.name).index(n) for n in self.joint_names]
            except ValueError:
                return None
            if max(idx) >= len(q):
                return None
            q = q[idx]
            qd = qd[idx] if len(qd) == len(msg.name) else np.zeros(self.n_joints)
        if q.shape != (self.n_joints,):
            return None
        if qd.shape != (self.n_joints,):
            qd = np.zeros(self.n_joints)
        return q, qd

    def on_joint_state(self, msg: Any, writer: int) -> None:
        """Callback for sensor_msgs/JointState (the node's receive thread)."""
        now = self.clock.now()
        stamp = from_time(msg.header.stamp)
        joints = self._order(msg)
        with self.cond:
            if joints is None:
                self.n_malformed += 1
                return
            if self._writer is not None and writer != self._writer:
                self.n_peer_restarts += 1
                self.restarted = True
                self.peer_clock.reset()
                self._stamp_last = None
            self._writer = writer
            if self._stamp_last is not None:
                if stamp <= self._stamp_last:
                    self.n_out_of_order += 1
                    return
                gap = (stamp - self._stamp_last) / self.period
                if gap > 1.5:
                    self.n_lost += int(round(gap)) - 1
            self._stamp_last = self.stamp = stamp
            q, qd = joints
            w = self.wrench.wrench if self.wrench is not None else np.zeros(6)
            tick = Tick(self.peer_clock.map(stamp, now), q, qd, w)
            self.latest = tick
            self.n_messages += 1
            self.cond.notify_all()
        with self._tick_cond:
            self._ticks.append(tick)
            self._tick_cond.notify()

    def on_wrench(self, msg: Any, writer: int) -> None:
        """Callback for geometry_msgs/WrenchStamped (the node's receive thread)."""
        now = self.clock.now()
        f, t = msg.wrench.force, msg.wrench.torque
        with self.cond:
            stamp = from_time(msg.header.stamp)
            t_local = self.peer_clock.map(stamp, now) if self.peer_clock.offset is not None \
                else now
            self.wrench = WrenchReading(min(t_local, now), np.array([f.x, f.y, f.z,
                                                                     t.x, t.y, t.z]))
            self.wrench_stamp = stamp
            self.cond.notify_all()

    def wait_first(self, timeout: float) -> bool:
        """True once a joint message has arrived (waits up to `timeout` s)."""
        with self.cond:
            return self.cond.wait_for(lambda: self.latest is not None, timeout)

    def read_state(self, timeout: float, topic: str) -> JointReading:
        with self.cond:
            if self.latest is None:
                self.cond.wait_for(lambda: self.latest is not None, timeout)
            r = self.latest
        if r is None:
            raise BackendTimeout(f"no {topic} within {timeout * 1e3:.0f} ms")
        return JointReading(r.t, r.q, r.qd)

    def read_wrench(self, timeout: float, topic: str) -> WrenchReading:
        with self.cond:
            if self.wrench is None:
                self.cond.wait_for(lambda: self.wrench is not None, timeout)
            w = self.wrench
        if w is None:
            raise BackendTimeout(f"no {topic} within {timeout * 1e3:.0f} ms: is the force "
                                 "sensor publishing?")
        return w

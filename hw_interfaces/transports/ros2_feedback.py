"""The joint and wrench streams of one arm over ROS 2, paired by stamp and mapped onto
the local clock.

`Feedback` takes sensor_msgs/JointState and geometry_msgs/WrenchStamped messages (from
`Ros2Node.subscribe`'s callbacks) and keeps what the Backend protocol reads:

- every JointState is a tick (`Tick`, passed to the tick callback), paired with the
  wrench of its instant: the WrenchStamped whose stamp is the newest not later than the
  joint stamp plus half a period. The two are separate DDS streams (two writers, even
  when the arm publishes both from one loop, as the dVRK does), and DDS orders samples
  per writer only: on a loaded machine or a lossy link one stream arrives tens of ms
  after the other, so pairing the newest of each would put a force beside the joints
  of another instant. A joint sample therefore waits until the wrench stream has
  reached its stamp minus half a period (a lost wrench: it goes with the one before);
  after `max_wait` s in vain it goes with the newest wrench (`n_unpaired`), and so do
  the next ones, without waiting, until a wrench comes again (a sensor that stopped:
  its reading ages, which the safety layer's staleness check catches). Wrench stamps
  on another clock than the joints' (offsets to the local clock more than `max_wait`
  apart) are paired by arrival;
- header stamps are mapped by `timebase.PeerClock` (one per stream), so a publisher
  that stalls reads as stale; a stamp not newer than the last one of its stream is
  dropped (`n_out_of_order`); a joint stamp more than 1.5 periods after the last counts
  the missing ticks (`n_lost`);
- `read_state` / `read_wrench` give the latest paired tick's joints and its wrench, so
  that a reader taking one then the other gets one instant;
- joint order: by position (the dVRK's measured_js is in the arm's own order), or by
  name when `joint_names` is given (ur_robot_driver's joint_states lists the joints in
  its own order); a message without all the joints is dropped (`n_malformed`);
- a joint message from a new DDS writer after the first one is a peer restart
  (`n_peer_restarts`; `restarted` stays True until `clear_restart()`): the joint clock
  map is reset, the joint samples still waiting are dropped, and the backend refuses
  commands until it is enabled again; a new wrench writer resets the wrench clock map
  and history;
- a tick callback that raises is counted (`ticks.n_callback_errors`,
  `ticks.last_callback_error`); the next ticks still come.

Tick callbacks run on a thread of their own (`start()` / `stop()`), not on the node's
receive thread: the safety layer holds its lock while it waits for the arm to confirm a
state change, and the receive thread must stay free to read that confirmation.
"""
from __future__ import annotations

import threading
from bisect import bisect_right
from collections import deque
from typing import Any, Optional, Sequence

import numpy as np

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock
from ..errors import BackendTimeout
from .ros2_msgs import from_time
from .tick_dispatch import TickDispatcher
from .timebase import PeerClock

_WAIT = object()  # `_pair`: the wrench of that instant may still come


class Feedback:
    """Joint ticks paired with the wrench of their instant (see the module docstring).
    Times s; `max_wait` s, the longest a joint sample waits for its wrench."""

    def __init__(self, n_joints: int, period: float, clock: Clock, *,
                 joint_names: Optional[Sequence[str]] = None, max_wait: float = 0.1) -> None:
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock
        self.joint_names = list(joint_names) if joint_names is not None else None
        self.max_wait = float(max_wait)
        self.peer_clock = PeerClock()     # joint stamps -> local clock
        self.wrench_clock = PeerClock()   # wrench stamps -> local clock
        self.n_messages = 0
        self.n_out_of_order = 0
        self.n_lost = 0
        self.n_malformed = 0
        self.n_unpaired = 0
        self.n_peer_restarts = 0
        self.restarted = False
        self.latest: Optional[Tick] = None
        self.wrench: Optional[WrenchReading] = None   # the wrench paired with `latest`
        self.stamp = 0.0         # header stamp (s) of the latest tick's joint message
        self.wrench_stamp = 0.0  # and of its wrench
        self._stamp_last: Optional[float] = None
        self._writer: Optional[int] = None
        self._w_writer: Optional[int] = None
        self._w_behind = False   # a joint sample gave up waiting; none waits until a wrench comes
        # joint samples waiting for their wrench: (stamp, arrival, t, q, qd)
        self._pending: deque[tuple[float, float, float, np.ndarray, np.ndarray]] = deque()
        # the recent wrenches, stamps increasing (enough for max_wait at 4 samples a period)
        n_hist = int(4 * self.max_wait / self.period) + 8
        self._w_stamps: deque[float] = deque(maxlen=n_hist)
        self._w_readings: deque[WrenchReading] = deque(maxlen=n_hist)
        self.cond = threading.Condition()
        self.ticks = TickDispatcher("ros2-ticks", maxlen=1000)

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self.ticks.set_callback(cb)

    def start(self) -> None:
        """Start the thread that calls the tick callback."""
        self.ticks.start()

    def stop(self) -> None:
        """Stop that thread (ticks still queued are dropped)."""
        self.ticks.stop()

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
                self._pending.clear()
            self._writer = writer
            if self._stamp_last is not None:
                if stamp <= self._stamp_last:
                    self.n_out_of_order += 1
                    return
                gap = (stamp - self._stamp_last) / self.period
                if gap > 1.5:
                    self.n_lost += int(round(gap)) - 1
            self._stamp_last = stamp
            self._pending.append((stamp, now, self.peer_clock.map(stamp, now), *joints))
            ticks = self._release(now)
        self.ticks.put(*ticks)

    def on_wrench(self, msg: Any, writer: int) -> None:
        """Callback for geometry_msgs/WrenchStamped (the node's receive thread)."""
        now = self.clock.now()
        stamp = from_time(msg.header.stamp)
        f, t = msg.wrench.force, msg.wrench.torque
        with self.cond:
            if self._w_writer is not None and writer != self._w_writer:
                self.wrench_clock.reset()
                self._w_stamps.clear()
                self._w_readings.clear()
            self._w_writer = writer
            if self._w_stamps and stamp <= self._w_stamps[-1]:
                self.n_out_of_order += 1
                return
            self._w_stamps.append(stamp)
            self._w_readings.append(WrenchReading(self.wrench_clock.map(stamp, now),
                                                  np.array([f.x, f.y, f.z, t.x, t.y, t.z])))
            self._w_behind = False
            ticks = self._release(now)
        self.ticks.put(*ticks)

    def _pair(self, stamp: float, now: float, arrived: float) -> Any:
        """(wrench stamp, WrenchReading) for the joint sample `stamp` that arrived at
        `arrived`; None when no wrench has come yet; `_WAIT` while its wrench may still
        come (see the module docstring)."""
        if not self._w_stamps:
            return None
        newest = self._w_stamps[-1], self._w_readings[-1]
        off_j, off_w = self.peer_clock.offset, self.wrench_clock.offset
        if off_j is None or off_w is None or abs(off_w - off_j) > self.max_wait:
            return newest  # the wrench is stamped on another clock: by arrival
        half = 0.5 * self.period
        if newest[0] >= stamp - half:
            i = max(bisect_right(self._w_stamps, stamp + half) - 1, 0)
            return self._w_stamps[i], self._w_readings[i]
        if self._w_behind or now - arrived >= self.max_wait:
            self._w_behind = True  # until the next wrench: the stream may have stopped
            self.n_unpaired += 1
            return newest
        return _WAIT

    def _release(self, now: float) -> list[Tick]:
        """The waiting joint samples whose wrench is known, as ticks, in stamp order
        (under `cond`)."""
        ticks = []
        while self._pending:
            stamp, arrived, t, q, qd = self._pending[0]
            w = self._pair(stamp, now, arrived)
            if w is _WAIT:
                break
            self._pending.popleft()
            if w is not None:
                self.wrench_stamp, self.wrench = w
            tick = Tick(t, q, qd, self.wrench.wrench if self.wrench is not None else np.zeros(6))
            self.latest, self.stamp = tick, stamp
            self.n_messages += 1
            ticks.append(tick)
        if ticks:
            self.cond.notify_all()
        return ticks

    def wait_first(self, timeout: float) -> bool:
        """True once a tick is there (waits up to `timeout` s)."""
        with self.cond:
            return self.cond.wait_for(lambda: self.latest is not None, timeout)

    def read_state(self, timeout: float, topic: str) -> JointReading:
        """The latest tick's joints (BackendTimeout after `timeout` s without one)."""
        with self.cond:
            if self.latest is None:
                self.cond.wait_for(lambda: self.latest is not None, timeout)
            r = self.latest
        if r is None:
            raise BackendTimeout(f"no {topic} within {timeout * 1e3:.0f} ms")
        return JointReading(r.t, r.q, r.qd)

    def read_wrench(self, timeout: float, topic: str) -> WrenchReading:
        """The wrench paired with the latest tick (BackendTimeout after `timeout` s
        without one)."""
        with self.cond:
            if self.wrench is None:
                self.cond.wait_for(lambda: self.wrench is not None, timeout)
            w = self.wrench
        if w is None:
            raise BackendTimeout(f"no {topic} within {timeout * 1e3:.0f} ms: is the force "
                                 "sensor publishing?")
        return w

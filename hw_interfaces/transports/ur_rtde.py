"""UR5-class arm over ur_rtde (SDU's RTDE client; the optional extra `ur`), with the
wrist F/T from an ATI Net F/T sensor (`ati_netft.NetFTClient`).

Mapping onto the Backend protocol (REFERENCE section 6):

| Backend                 | ur_rtde                                                           |
|-------------------------|-------------------------------------------------------------------|
| send_joint_command(q)   | RTDEControlInterface.servoJ(q, speed, acc, time=period, lookahead, gain) |
| hold()                  | servoStop(deceleration)                                           |
| set_enabled(True)       | checks getRobotMode() == 7 (RUNNING), not protective / e-stopped  |
| set_enabled(False)      | servoStop, stopScript (brakes stay a pendant / dashboard matter)  |
| read_state / ticks      | RTDEReceiveInterface getTimestamp, getActualQ, getActualQd, polled at the servo rate |
| read_wrench             | NetFTClient.latest (raw, sensor frame), or getActualTCPForce without one |
| tcp_pose()              | getActualTCPPose ([x, y, z, rx, ry, rz], axis-angle)              |

A poll thread reads the receive interface once per period; a new controller timestamp
makes a tick (timestamps mapped by `timebase.PeerClock`; a frozen timestamp makes no
tick, which the safety layer's stale-data checks catch). Reconnect: a receive or control
interface that reports `isConnected() == False` is reconnected (`reconnect()`), at most
once per `reconnect_interval` s. Real RTDE is untested here (it needs a robot or URSim);
the mapping is tested against a fake of the ur_rtde Python API (tests/fakes/rtde.py).

Registered as `connect("ur5", backend="rtde", host=..., netft_host=...)` (`palpate run
--backend rtde --address ROBOT_IP`, the Net F/T's address as `netft_host` in the
settings' [backend] table).
"""
from __future__ import annotations

import threading
from types import ModuleType
from typing import Any, Optional

import numpy as np

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, CommandError, SetupError, StateError
from .ati_netft import RDT_PORT, NetFTClient
from .errors import TransportError
from .timebase import PeerClock

ROBOT_MODE_RUNNING = 7


def _import_rtde() -> tuple[ModuleType, ModuleType]:
    try:
        import rtde_control  # type: ignore
        import rtde_receive  # type: ignore
    except ImportError as exc:
        raise SetupError("backend 'ur_rtde' needs the ur_rtde package: pip install "
                          "'palpate[ur]' (or pip install ur_rtde)") from exc
    return rtde_control, rtde_receive


class UrRtdeBackend:
    """Backend over ur_rtde (see the module docstring). Times s, joints rad."""

    name = "ur_rtde"

    def __init__(self, host: str, *, n_joints: int = 6, period: float = 0.002,
                 clock: Optional[Clock] = None, netft: Optional[NetFTClient] = None,
                 speed: float = 0.5, acceleration: float = 0.5, lookahead: float = 0.1,
                 gain: float = 300.0, deceleration: float = 2.0,
                 reconnect_interval: float = 0.5, rtde_control: Any = None,
                 rtde_receive: Any = None) -> None:
        if not 0.03 <= lookahead <= 0.2:
            raise SetupError(f"ur_rtde: lookahead {lookahead} s outside ur_rtde's [0.03, 0.2]")
        if not 100 <= gain <= 2000:
            raise SetupError(f"ur_rtde: gain {gain} outside ur_rtde's [100, 2000]")
        if rtde_control is None or rtde_receive is None:
            rtde_control, rtde_receive = _import_rtde()
        self._mod_c, self._mod_r = rtde_control, rtde_receive
        self.host = host
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock if clock is not None and clock.realtime else WallClock()
        self.netft = netft
        self.servo_args = (float(speed), float(acceleration), self.period, float(lookahead),
                           float(gain))
        self.deceleration = float(deceleration)
        self.reconnect_interval = float(reconnect_interval)
        self.peer_clock = PeerClock()
        self.n_reconnects = 0
        self._c: Any = None
        self._r: Any = None
        self._enabled = False
        self._latest: Optional[Tick] = None
        self._t_peer_last: Optional[float] = None
        self._t_reconnect = -np.inf
        self._cb: Optional[TickCallback] = None
        self._cond = threading.Condition()
        self._running = False
        self._thread: Optional[threading.Thread] = None

    # ---- lifetime ------------------------------------------------------------------
    def open(self) -> None:
        if self._running:
            return
        try:
            self._r = self._mod_r.RTDEReceiveInterface(self.host)
            self._c = self._mod_c.RTDEControlInterface(self.host)
        except RuntimeError as exc:  # ur_rtde raises RuntimeError when it cannot connect
            raise BackendTimeout(f"ur_rtde could not connect to {self.host}: {exc}; check the "
                                 "robot's IP, that it is in remote control and that no other "
                                 "RTDE client holds it") from exc
        if self.netft is not None:
            self.netft.open()
        self._running = True
        self._thread = threading.Thread(target=self._poll_loop, name="ur-rtde-poll", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if not self._running:
            return
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        for fn in (lambda: self._c.servoStop(self.deceleration), self._c.stopScript,
                   self._c.disconnect, self._r.disconnect):
            try:
                fn()
            except Exception:  # noqa: BLE001 - close everything we can
                pass
        if self.netft is not None:
            self.netft.close()

    # ---- the poll thread ---------------------------------------------------------------
    def _maybe_reconnect(self, iface: Any) -> None:
        now = self.clock.now()
        if iface.isConnected() or now - self._t_reconnect < self.reconnect_interval:
            return
        self._t_reconnect = now
        self.n_reconnects += 1
        try:
            iface.reconnect()
        except RuntimeError:
            pass

    def _wrench(self) -> Optional[np.ndarray]:
        if self.netft is not None:
            try:
                return self.netft.latest(0.0).wrench
            except BackendTimeout:
                return None  # no F/T sample yet: no tick until there is one
        return np.asarray(self._r.getActualTCPForce(), dtype=float)

    def _poll_once(self) -> None:
        r = self._r
        self._maybe_reconnect(r)
        if not r.isConnected():
            return
        w = self._wrench()
        if w is None:
            return
        t_peer = float(r.getTimestamp())
        if self._t_peer_last is not None and t_peer <= self._t_peer_last:
            return  # no new controller sample: no tick
        if self._t_peer_last is not None and t_peer < self._t_peer_last - 1.0:
            self.peer_clock.reset()  # the controller restarted
        self._t_peer_last = t_peer
        q = np.asarray(r.getActualQ(), dtype=float)
        qd = np.asarray(r.getActualQd(), dtype=float)
        tick = Tick(self.peer_clock.map(t_peer, self.clock.now()), q, qd, w)
        with self._cond:
            self._latest = tick
            self._cond.notify_all()
        cb = self._cb
        if cb is not None:
            cb(tick)

    def _poll_loop(self) -> None:
        t_next = self.clock.now()
        while self._running:
            t_next += self.period
            self.clock.sleep_until(t_next)
            if self.clock.now() - t_next > 10 * self.period:
                t_next = self.clock.now()
            try:
                self._poll_once()
            except RuntimeError:
                pass  # a dropped connection: reconnect on the next period

    # ---- Backend protocol ----------------------------------------------------------------
    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        if on:
            mode = self._r.getRobotMode()
            if mode != ROBOT_MODE_RUNNING:
                raise StateError(f"UR robot mode is {mode}, not RUNNING (7): power it on and "
                                 "release the brakes on the pendant or dashboard, then enable()")
            if self._r.isProtectiveStopped() or self._r.isEmergencyStopped():
                raise StateError("UR is protective- or emergency-stopped: clear the stop on the "
                                 "pendant, then enable()")
            self._enabled = True
        else:
            self._enabled = False
            try:
                self._c.servoStop(self.deceleration)
                self._c.stopScript()
            except RuntimeError as exc:
                raise BackendTimeout(f"ur_rtde: could not stop the servo script: {exc}") from exc

    def send_joint_command(self, q: np.ndarray) -> None:
        if not self._enabled:
            raise StateError("ur_rtde: servoJ while disabled; call enable() first")
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise CommandError(f"ur_rtde: setpoint has shape {arr.shape}, expected ({self.n_joints},)")
        self._maybe_reconnect(self._c)
        if not self._c.servoJ(arr.tolist(), *self.servo_args):
            raise TransportError(f"ur_rtde servoJ refused by {self.host}: is the control "
                                 "script running (remote control, no protective stop)?")

    def hold(self) -> None:
        self._c.servoStop(self.deceleration)

    def _reading(self, timeout: float) -> Tick:
        with self._cond:
            if self._latest is None:
                self._cond.wait_for(lambda: self._latest is not None, timeout)
            if self._latest is None:
                raise BackendTimeout(f"no RTDE sample from {self.host} within "
                                     f"{timeout * 1e3:.0f} ms: check the connection")
            return self._latest

    def read_state(self, timeout: float = 0.1) -> JointReading:
        r = self._reading(timeout)
        return JointReading(r.t, r.q, r.qd)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        if self.netft is not None:
            return self.netft.latest(timeout)  # its own arrival time: stale when it stops
        r = self._reading(timeout)
        return WrenchReading(r.t, r.wrench)

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._cb = cb

    def tcp_pose(self) -> np.ndarray:
        """The controller's TCP pose [x, y, z, rx, ry, rz] (m, axis-angle rad)."""
        return np.asarray(self._r.getActualTCPPose(), dtype=float)


#: factory options -> meaning (the registry's table; `palpate run` [backend] keys)
OPTIONS = {
    "netft_host": "IP address of the ATI Net F/T (none: the controller's TCP force)",
    "netft_port": "its RDT port (default 49152)",
    "counts_per_force": "Net F/T counts per N (its calibration, default 1e6)",
    "counts_per_torque": "Net F/T counts per N m (default 1e6)",
    "netft_rate": "Net F/T streaming rate, Hz (default 1000)",
    "speed": "servoJ speed argument (default 0.5)",
    "acceleration": "servoJ acceleration argument (default 0.5)",
    "lookahead": "servoJ lookahead time, s in [0.03, 0.2] (default 0.1)",
    "gain": "servoJ gain in [100, 2000] (default 300)",
    "deceleration": "servoStop deceleration, rad/s^2 (default 2)",
}


def ur_rtde_factory(adapter_cls, robot, *, clock: Clock, scene=None, tissue=None, seed: int = 0,
                    q0=None, host: str = "", netft_host: Optional[str] = None,
                    netft_port: int = RDT_PORT, counts_per_force: float = 1e6,
                    counts_per_torque: float = 1e6, netft_rate: float = 1000.0,
                    rtde_modules: Optional[tuple[Any, Any]] = None, **servo: Any) -> UrRtdeBackend:
    """`connect("ur5", backend="rtde", host=robot_ip, netft_host=sensor_ip, ...)`;
    `servo`: speed, acceleration, lookahead, gain, deceleration of servoJ / servoStop."""
    if not host:
        raise SetupError("rtde: pass host=<robot IP> (palpate run --address ROBOT_IP)")
    if tissue is not None or q0 is not None:
        raise SetupError("ur_rtde talks to a real arm: do not pass tissue= or q0=")
    unknown = sorted(set(servo) - {"speed", "acceleration", "lookahead", "gain", "deceleration"})
    if unknown:
        raise SetupError(f"rtde: unknown options {unknown}; valid: host, {', '.join(OPTIONS)}")
    wall = clock if clock.realtime else WallClock()
    netft = None
    if netft_host:
        netft = NetFTClient(netft_host, netft_port, counts_per_force=counts_per_force,
                            counts_per_torque=counts_per_torque, rate=netft_rate, clock=wall)
    c, r = rtde_modules if rtde_modules is not None else (None, None)
    return UrRtdeBackend(host, n_joints=robot.nq, period=1.0 / adapter_cls.spec.servo_rate,
                         clock=wall, netft=netft, rtde_control=c, rtde_receive=r, **servo)

"""IREP client transport over our UDP protocol (`irep_proto`; docs/transports.md).

`IrepUdpBackend(host, port)` implements the Backend protocol: commands go out as
SERVO_JP / HOLD / ENABLE datagrams, the server's STATE stream (one per control tick)
comes back on a receive thread; a `tick_dispatch.TickDispatcher` thread feeds the safety
layer's tick callback (so that an ACK is never stuck behind the safety layer's lock).

- time: STATE timestamps are the server's clock mapped onto the local clock
  (`timebase.PeerClock`), so the safety layer's stale-data checks see old samples as old;
- the session (one client at a time, `irep_proto`): the socket is connected to the
  server's address, so the kernel drops datagrams from any other source; HELLO carries a
  fresh nonce, a WELCOME counts only when it echoes it, and every later datagram must
  carry the session token (and, on a keyed link, a valid tag): anything else is dropped
  and counted (`n_rejected`). A server serving another client answers REFUSED: `open()`
  keeps asking until `connect_timeout`, then raises SetupError;
- sequence numbers: a STATE not newer than the last one of the session is dropped
  (`n_out_of_order`); gaps are counted (`n_lost`);
- heart-beat: a HEARTBEAT every `heartbeat_period` s (the server holds the arm when they
  stop); reconnect: while no STATE arrives for `reconnect_after` s the client sends HELLO
  instead, so a restarted server picks the client up again by itself;
- restart: a WELCOME (echoing this client's nonce) that opens a new server session resets
  the time map and makes every command raise PeerRestartedError until `set_enabled(True)`
  (the adapter's `enable()`): a restarted robot is disabled and must be re-armed on purpose;
- timeouts: `open()` (no WELCOME), `set_enabled()` (no ACK) and the first reading raise
  BackendTimeout; a server that stops answering shows up as stale readings.

Registered as `connect(platform, backend="irep_udp", host=..., port=..., key=...)`; without
`key=`, connect() reads the shared key from $IREP_UDP_KEY (hex) when it is set.
"""
from __future__ import annotations

import socket
import sys
import threading
from typing import Optional

import numpy as np

from ..backend import JointReading, Tick, TickCallback, WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, CommandError, SetupError, StateError
from . import irep_proto as P
from .errors import PeerRestartedError, ProtocolError
from .tick_dispatch import TickDispatcher
from .timebase import PeerClock

DEFAULT_PORT = 49200


class IrepUdpBackend:
    """Backend over the IREP UDP protocol (see the module docstring). Times in s.

    `key`: the shared key (bytes, >= 16) of a keyed link, None for an unkeyed one (it must
    match the server's). Never logged or shown in a repr.
    """

    name = "irep_udp"

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, n_joints: int,
                 period: float, clock: Optional[Clock] = None, heartbeat_period: float = 0.02,
                 reconnect_after: float = 0.05, connect_timeout: float = 2.0,
                 key: "bytes | P.Key | None" = None) -> None:
        self.address = (host, int(port))
        self._key = P.shared_key(key)
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock if clock is not None and clock.realtime else WallClock()
        self.heartbeat_period = float(heartbeat_period)
        self.reconnect_after = float(reconnect_after)
        self.connect_timeout = float(connect_timeout)
        self.peer_clock = PeerClock()
        self._nonce = b""  # this client's nonce (per open())
        self.server_nonce: Optional[bytes] = None  # the server's, of the current session
        self._token = 0
        self._mac: Optional[P.Key] = None
        self.server_status = 0
        self.server_ack = 0
        self.server_period: Optional[float] = None
        self.last_error = ""
        self.n_states = 0
        self.n_out_of_order = 0
        self.n_lost = 0
        self.n_malformed = 0
        self.n_peer_restarts = 0
        self.n_rejected = 0
        self._refusal: Optional[tuple[int, str]] = None
        self._seq = 0
        self._peer_seq = 0
        self._restarted = False
        self._latest: Optional[Tick] = None
        self._t_rx = -np.inf
        self._t_hb = -np.inf
        self._acked = 0
        self._welcomed = False
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._sock: Optional[socket.socket] = None
        self._thread: Optional[threading.Thread] = None
        self._ticks = TickDispatcher("irep-udp-ticks")
        self._running = False

    # ---- wire ------------------------------------------------------------------------
    def _send(self, typ: int, payload: bytes = b"") -> int:
        if self._sock is None:
            raise StateError("irep_udp backend is not open; call open() first")
        with self._send_lock:
            self._seq += 1
            seq = self._seq
            if typ == P.HELLO:
                pkt = P.pack(typ, self.n_joints, seq, 0, self.clock.now(), payload, self._key)
            else:
                pkt = P.pack(typ, self.n_joints, seq, self._token, self.clock.now(), payload,
                             self._mac)
            try:
                self._sock.send(pkt)
            except ConnectionRefusedError:
                pass  # an ICMP error of an earlier datagram: nobody listens (yet); retried
        return seq

    def _hello(self) -> None:
        self._send(P.HELLO, P.HELLO_BODY.pack(self._nonce))

    def _rx_loop(self) -> None:
        sock = self._sock
        while self._running:
            try:
                data = sock.recv(4096)
            except (socket.timeout, ConnectionRefusedError):
                data = None  # refused: the server is gone (for now); the reconnect goes on
            except OSError:
                break
            now = self.clock.now()
            if data is not None:
                self._receive(data, now)
                for _ in range(256):  # drain what queued up while this thread waited
                    try:
                        more = sock.recv(4096, socket.MSG_DONTWAIT)
                    except (BlockingIOError, InterruptedError, socket.timeout,
                            ConnectionRefusedError):
                        break
                    except OSError:
                        return
                    self._receive(more, self.clock.now())
            if now - self._t_hb >= self.heartbeat_period and self._running:
                self._t_hb = now
                silent = now - self._t_rx > self.reconnect_after
                try:
                    self._hello() if silent else self._send(P.HEARTBEAT)
                except OSError:
                    pass

    def _receive(self, data: bytes, now: float) -> None:
        try:
            m = P.unpack(data)
        except ProtocolError:
            self.n_malformed += 1
            return
        if m.type == P.WELCOME:
            return self._on_welcome(m, data)
        if m.type == P.REFUSED:
            return self._on_refused(m)
        if m.session != self._token or self._token == 0 or (
                self._mac is not None and not P.verify(data, self._mac)):
            self.n_rejected += 1  # not of this session (forged, or of an older one)
            return
        tick = None
        with self._cond:
            if not P.seq_newer(m.seq, self._peer_seq):
                self.n_out_of_order += 1
                return
            if self._peer_seq:
                self.n_lost += ((m.seq - self._peer_seq) & 0xFFFFFFFF) - 1
            self._peer_seq = m.seq
            if m.type == P.STATE:
                if m.n_joints != self.n_joints:
                    self.last_error = (f"server streams {m.n_joints} joints, this arm has "
                                       f"{self.n_joints}")
                    return
                status, ack, q, qd, w = P.unpack_state(m)
                self.server_status, self.server_ack = status, ack
                t = self.peer_clock.map(m.t, now)
                self._latest = Tick(t, q, qd, w)
                self._t_rx = now
                self.n_states += 1
                tick = self._latest
            elif m.type == P.ACK:
                self.server_status, self._acked = P.ACK_BODY.unpack(m.payload)
            elif m.type == P.ERROR:
                self.last_error = m.payload.decode("utf-8", "replace")
            self._cond.notify_all()
        if tick is not None:
            self._ticks.put(tick)

    def _on_welcome(self, m: P.Message, data: bytes) -> None:
        period, status, echo, ns = P.WELCOME_BODY.unpack(m.payload)
        if echo != self._nonce or (self._key is not None and not P.verify(data, self._key)):
            self.n_rejected += 1  # not an answer to this client's HELLO
            return
        with self._cond:
            if ns != self.server_nonce:  # a new session (the first, or the server restarted)
                if self.server_nonce is not None:
                    self.n_peer_restarts += 1  # new time base, disabled
                    self._restarted = True
                    self.peer_clock.reset()
                self.server_nonce = ns
                self._token = P.session_token(self._nonce, ns)
                self._mac = P.session_key(self._key, self._nonce, ns) if self._key else None
                self._peer_seq = 0
            elif not P.seq_newer(m.seq, self._peer_seq):
                return  # a late copy of a WELCOME of this session
            self._peer_seq = m.seq
            self.server_period, self.server_status = period, status
            self._welcomed = True
            self._welcome_joints = m.n_joints
            self._cond.notify_all()

    def _on_refused(self, m: P.Message) -> None:
        echo, reason, text = P.unpack_refused(m)
        if echo != self._nonce:
            self.n_rejected += 1
            return
        with self._cond:
            self._refusal = (reason, "".join(c for c in text if c.isprintable()))
            self.last_error = f"REFUSED: {self._refusal[1]}"
            self._cond.notify_all()

    def _wait(self, pred, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(pred, timeout)

    # ---- Backend protocol ----------------------------------------------------------------
    def open(self) -> None:
        """Connect a local socket to the server, say HELLO and wait for the WELCOME
        (BackendTimeout if no answer, SetupError if the server refuses this client)."""
        if self._running:
            return
        # a 1 kHz receive thread in CPython needs the GIL handed over often: the default
        # 5 ms switch interval would let a busy servo loop starve it (process-wide setting)
        sys.setswitchinterval(min(sys.getswitchinterval(), 5e-4))
        host, port = self.address
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect(self.address)  # the kernel now drops datagrams from anyone else
        except OSError as e:
            sock.close()
            raise SetupError(f"cannot reach the IREP server at {host}:{port} ({e.strerror or e}):"
                             " check the host name and the network") from None
        sock.settimeout(self.heartbeat_period / 2)
        self._sock = sock
        self._nonce = P.new_nonce()
        self.server_nonce, self._token, self._mac = None, 0, None
        self._welcomed, self._refusal = False, None
        self._running = True
        self._thread = threading.Thread(target=self._rx_loop, name="irep-udp-rx", daemon=True)
        self._thread.start()
        self._ticks.start()  # tick callbacks off the receive thread (tick_dispatch)
        t_end = self.clock.now() + self.connect_timeout
        while not self._welcomed:
            self._hello()
            if self._wait(lambda: self._welcomed or self._refusal is not None, 0.05):
                if self._welcomed:
                    break
                reason, text = self._refusal
                if reason != P.R_BUSY:  # the keys do not match: asking again will not help
                    self.close()
                    raise SetupError(f"the IREP server at {host}:{port} refused this client: "
                                     f"{text}")
                self._wait(lambda: self._welcomed, 0.05)  # busy: ask again, until t_end
            if self.clock.now() > t_end and not self._welcomed:
                refusal = self._refusal
                self.close()
                if refusal is not None:
                    raise SetupError(f"the IREP server at {host}:{port} refused this client "
                                     f"for {self.connect_timeout:.1f} s: {refusal[1]}")
                raise BackendTimeout(
                    f"no IREP server answered at {host}:{port} within "
                    f"{self.connect_timeout:.1f} s: start it (python -m "
                    "hw_interfaces.transports.irep_server) or check host/port")
        if self._welcome_joints != self.n_joints:
            self.close()
            raise SetupError(f"IREP server at {host}:{port} has "
                              f"{self._welcome_joints} joints, this arm {self.n_joints}")
        if abs(self.server_period - self.period) > 1e-9:
            self.close()
            raise SetupError(f"IREP server runs at {self.server_period * 1e3:.3f} ms, the "
                              f"adapter at {self.period * 1e3:.3f} ms: match the servo rates")
        self._restarted = False

    def close(self) -> None:
        """Say BYE (the server disables, holds and frees the arm) and stop the receive
        thread. Idempotent."""
        if not self._running:
            return
        if self._token:
            try:
                self._send(P.BYE)
            except OSError:
                pass
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._ticks.stop(timeout=1.0)
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def set_enabled(self, on: bool, timeout: float = 1.0) -> None:
        """ENABLE on/off, resent until ACKed; BackendTimeout after `timeout` s (0.25 s at
        most when disabling, so that leaving a dead peer does not hang)."""
        if not on:
            timeout = min(timeout, 0.25)
        t_end = self.clock.now() + timeout
        while True:
            seq = self._send(P.ENABLE, P.ENABLE_BODY.pack(1 if on else 0))
            if self._wait(lambda: self._acked >= seq, min(0.05, timeout)):
                break
            if self.clock.now() > t_end:
                raise BackendTimeout(
                    f"IREP server at {self.address[0]}:{self.address[1]} did not acknowledge "
                    f"{'enable' if on else 'disable'} within {timeout * 1e3:.0f} ms: check that "
                    "it runs and the network")
        if on:
            self._restarted = False

    def _check_session(self) -> None:
        if self._restarted:
            raise PeerRestartedError(
                f"the IREP server at {self.address[0]}:{self.address[1]} restarted (new "
                "session; it comes up disabled): call enable() to re-arm")

    def send_joint_command(self, q: np.ndarray) -> None:
        self._check_session()
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise CommandError(f"irep_udp: setpoint has shape {arr.shape}, expected "
                               f"({self.n_joints},)")
        self._send(P.SERVO_JP, arr.astype(">f8").tobytes())

    def hold(self) -> None:
        self._send(P.HOLD)

    def _reading(self, timeout: float) -> Tick:
        with self._cond:
            if self._latest is None:
                self._cond.wait_for(lambda: self._latest is not None, timeout)
            if self._latest is None:
                raise BackendTimeout(
                    f"no STATE from the IREP server at {self.address[0]}:{self.address[1]} "
                    f"within {timeout * 1e3:.0f} ms: is it running, and this client enabled?")
            return self._latest

    def read_state(self, timeout: float = 0.1) -> JointReading:
        r = self._reading(timeout)
        return JointReading(r.t, r.q, r.qd)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        r = self._reading(timeout)
        return WrenchReading(r.t, r.wrench)

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self._ticks.set_callback(cb)

    @property
    def peer_enabled(self) -> bool:
        """The server's own view: brakes off."""
        return bool(self.server_status & P.ST_ENABLED)

    @property
    def peer_held(self) -> bool:
        return bool(self.server_status & P.ST_HELD)


def irep_udp_factory(adapter_cls, robot, *, clock: Clock, scene=None, tissue=None, seed: int = 0,
                     q0=None, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                     connect_timeout: float = 2.0, key: Optional[bytes] = None,
                     **options) -> IrepUdpBackend:
    """`connect(platform, backend="irep_udp", host=..., port=..., key=...)`; without `key`,
    the shared key of $IREP_UDP_KEY (hex) when it is set, else an unkeyed link."""
    if tissue is not None or q0 is not None:
        raise SetupError("irep_udp talks to a real (or separately simulated) arm: the tissue "
                          "and the start pose are on the robot side (irep_server --stiffness); "
                          "do not pass tissue= or q0=")
    if options:
        raise SetupError(f"irep_udp: unknown options {sorted(options)}; valid: host, port, "
                          "connect_timeout, key")
    return IrepUdpBackend(host, port, n_joints=robot.nq, period=1.0 / adapter_cls.spec.servo_rate,
                          clock=clock, connect_timeout=connect_timeout,
                          key=P.shared_key(key) if key is not None else P.key_from_env())

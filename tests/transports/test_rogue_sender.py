"""No one else takes the robot (#16 item 6): a rogue sender on loopback against a lab
client of the simulated IREP (a server process) and of the fake Net F/T.

The rogue is a plain UDP socket on 127.0.0.1 speaking the wire format. It cannot enable,
command, inject state or wrench readings, or take over by faking a server restart; the
lab's session goes on; a takeover works after the lab client says BYE or times out, and
is logged. A sender that also forges the lab client's source address (not possible from
an unprivileged socket, so its datagrams are handed to the receive functions directly)
still needs the session token, and on a keyed link the tag."""
from __future__ import annotations

import os
import secrets
import socket
import threading
import time

import numpy as np
import pytest

import conformance as C
from fakes import FakeNetFT
from wirekit import ServerProcess, tolerant
from hw_interfaces import SetupError, connect, dry_run
from hw_interfaces.transports import IrepUdpBackend, NetFTClient, StaleReadingError
from hw_interfaces.transports import irep_proto as P
from hw_interfaces.transports.ati_netft import pack_response
from hw_interfaces.transports.irep_server import REFUSE_INTERVAL, IrepServer

N = 6  # the IREP's joints
Q_ROGUE = np.full(N, 0.5)  # what the rogue commands or injects (far from where the arm is)
W_ROGUE = np.array([0.0, 0.0, 99.0, 0.0, 0.0, 0.0])  # N: a reading no test here produces


class RawClient:
    """A UDP socket on 127.0.0.1 speaking IREP v2 by hand (the rogue, or a client that
    goes silent). `key`: the shared key it uses (bytes) or None."""

    def __init__(self, port: int, key: "bytes | None" = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.addr = self.sock.getsockname()
        self.server = ("127.0.0.1", port)
        self.key = P.shared_key(key)
        self.nonce = P.new_nonce()
        self.token = 0
        self.mac = None
        self.seq = 0

    def datagram(self, typ: int, payload: bytes = b"", token=None, key="session") -> bytes:
        self.seq += 1
        k = self.mac if key == "session" else key
        return P.pack(typ, N, self.seq, self.token if token is None else token, 0.0, payload, k)

    def send(self, typ: int, payload: bytes = b"", token=None, key="session") -> None:
        self.sock.sendto(self.datagram(typ, payload, token, key), self.server)

    def say_hello(self) -> None:
        self.send(P.HELLO, P.HELLO_BODY.pack(self.nonce), token=0, key=self.key)

    def answer(self, timeout: float = 3.0) -> P.Message:
        """The WELCOME or REFUSED that answers this client's HELLO (sets the session)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            try:
                m = P.unpack(self.sock.recv(4096))
            except socket.timeout:
                continue
            if m.type == P.WELCOME and P.WELCOME_BODY.unpack(m.payload)[2] == self.nonce:
                ns = P.WELCOME_BODY.unpack(m.payload)[3]
                self.token = P.session_token(self.nonce, ns)
                self.mac = P.session_key(self.key, self.nonce, ns) if self.key else None
                return m
            if m.type == P.REFUSED and P.unpack_refused(m)[0] == self.nonce:
                return m
        raise AssertionError("no WELCOME or REFUSED answered the HELLO")

    def hello(self) -> P.Message:
        self.say_hello()
        return self.answer()

    def received(self, seconds: float) -> list[P.Message]:
        """Everything that arrives within `seconds`."""
        out, t_end = [], time.monotonic() + seconds
        self.sock.settimeout(0.02)
        while time.monotonic() < t_end:
            try:
                out.append(P.unpack(self.sock.recv(4096)))
            except socket.timeout:
                pass
        self.sock.settimeout(0.5)
        return out

    def drain(self) -> int:
        """Throw away what is waiting on the socket; how many datagrams that was."""
        n = 0
        while True:
            try:
                self.sock.recv(4096, socket.MSG_DONTWAIT)
            except (BlockingIOError, socket.timeout):
                return n
            n += 1

    def statuses(self, seconds: float) -> list[int]:
        return [P.unpack_state(m)[0] for m in self.received(seconds) if m.type == P.STATE]

    def close(self) -> None:
        self.sock.close()


def _log_text(path) -> str:
    return path.read_text() if path.exists() else ""


@pytest.fixture(scope="module")
def server_log(tmp_path_factory):
    return tmp_path_factory.mktemp("irep") / "server.log"


@pytest.fixture(scope="module")
def server(server_log):
    # a long client timeout: a lab client stalled by a loaded machine is not taken over
    srv = ServerProcess("--stiffness", "800", "--client-timeout", "5", "--log", str(server_log))
    yield srv
    srv.kill()


def _lab(server, tmp_path, **kw):
    return tolerant(connect("irep", backend="irep_udp", port=server.port,
                            log=tmp_path / "log.mcap", **kw))


def _forgeries(rogue: RawClient, lab: IrepUdpBackend) -> list[tuple[bytes, tuple]]:
    """(datagram, destination): every way the rogue tries to drive or fool the lab's session,
    with no token, a random one and the lab's own (as if it had seen the traffic)."""
    server, client = rogue.server, lab._sock.getsockname()
    out = []
    for token in (0, secrets.randbits(64), lab._token):
        for typ, body in ((P.HELLO, P.HELLO_BODY.pack(P.new_nonce())),
                          (P.ENABLE, P.ENABLE_BODY.pack(0)), (P.ENABLE, P.ENABLE_BODY.pack(1)),
                          (P.SERVO_JP, Q_ROGUE.astype(">f8").tobytes()), (P.HOLD, b""),
                          (P.BYE, b""), (P.HEARTBEAT, b"")):
            out.append((rogue.datagram(typ, body, token=token, key=None), server))
        # readings and a faked server restart, sent to the lab client's port
        out.append((P.pack_state(N, 10**6 + rogue.seq, token, 1e3, P.ST_ENABLED, 0, Q_ROGUE,
                                 np.zeros(N), W_ROGUE), client))
        out.append((P.pack(P.WELCOME, N, 10**6 + rogue.seq, token, 0.0,
                           P.WELCOME_BODY.pack(lab.period, 0, lab._nonce, P.new_nonce())), client))
    return out


class Flood(threading.Thread):
    """The rogue sends every forgery again and again while the lab works; it records
    what the lab's backend reports meanwhile."""

    def __init__(self, rogue: RawClient, lab: IrepUdpBackend) -> None:
        super().__init__(daemon=True)
        self.rogue, self.lab = rogue, lab
        self.forgeries = _forgeries(rogue, lab)
        self.stop = threading.Event()
        self.lab_status: list[int] = []  # the lab's status bits, as its backend saw them
        self.n_sent = 0
        self.t_start = self.t_stop = time.monotonic()

    def run(self) -> None:
        self.t_start = time.monotonic()
        while not self.stop.is_set():
            for data, dest in self.forgeries:
                try:
                    self.rogue.sock.sendto(data, dest)
                    self.n_sent += 1
                except OSError:
                    pass
            self.lab_status.append(self.lab.server_status)
            time.sleep(0.005)
        self.t_stop = time.monotonic()


def _watch_ticks(lab: IrepUdpBackend) -> list:
    """Every tick the lab's safety layer is handed, from now on."""
    seen, cb = [], lab._ticks._cb

    def spy(tick):
        seen.append(tick)
        cb(tick)

    lab.set_tick_callback(spy)
    return seen


# ---- over the wire: a rogue socket against a lab session --------------------------------
def test_rogue_cannot_enable_command_or_inject_and_the_lab_run_goes_on(server, server_log,
                                                                        tmp_path):
    rogue = RawClient(server.port)
    try:
        with _lab(server, tmp_path) as arm:
            lab = arm.safety._backend
            assert lab.peer_enabled
            # a second HELLO while the lab client is alive is refused
            m = rogue.hello()
            assert m.type == P.REFUSED and P.unpack_refused(m)[1] == P.R_BUSY
            assert "busy" in P.unpack_refused(m)[2]
            ticks = _watch_ticks(lab)
            n0 = lab.n_states
            flood = Flood(rogue, lab)
            flood.start()
            try:
                r = arm.robot
                q0, _ = arm.measured_js()
                goal = q0 + 0.004 * (r.q_max - r.q_min)
                rep = dry_run(arm, C.quintic_trajectory(q0, goal, r, arm.period, 0.3, hold=0.1))
            finally:
                flood.stop.set()
                flood.join()
            got = rogue.received(0.1)  # all that came back to the rogue
            assert flood.n_sent > 500
            assert rep.ok, rep.stop
            # the arm moved only along the lab's path (tracking depends on the machine's
            # load: the lag is not asserted), never toward Q_ROGUE
            q_seen = np.array([t.q for t in ticks])
            lo, hi = np.minimum(q0, goal) - 5e-4, np.maximum(q0, goal) + 5e-4
            assert np.all((q_seen >= lo) & (q_seen <= hi))
            assert np.linalg.norm(q_seen[-1] - goal) < 0.5 * np.linalg.norm(goal - q0)
            # no ENABLE(0) or BYE took effect (a HOLD would be undone by the lab's next
            # setpoint: the server's log below says it was dropped)
            assert flood.lab_status and all(st & P.ST_ENABLED for st in flood.lab_status)
            assert lab.n_peer_restarts == 0 and lab.n_states - n0 > rep.n_ticks
            # not one reading the safety layer saw was the rogue's
            assert len(ticks) >= rep.n_ticks
            assert np.all(np.abs(q_seen - Q_ROGUE).max(axis=1) > 0.1)
            assert np.all(np.abs(np.array([t.wrench for t in ticks])[:, 2]) < 50.0)
            # the rogue heard nothing of the session: only (rate-limited) REFUSED answers
            assert {m.type for m in got} <= {P.REFUSED}
            assert len(got) <= (flood.t_stop - flood.t_start) / REFUSE_INTERVAL + 2  # no reflector
        rogue_at = f"127.0.0.1:{rogue.addr[1]}"
        log = _log_text(server_log)
        assert f"dropped a datagram from {rogue_at}: HELLO refused: busy" in log
        for name in ("ENABLE", "SERVO_JP", "HOLD", "BYE", "HEARTBEAT"):
            assert f"dropped a datagram from {rogue_at}: {name} from an address that has no " \
                   "session" in log
        assert "takeover:" not in log
    finally:
        rogue.close()


def test_rogue_cannot_enable_a_disabled_arm(server, tmp_path):
    rogue = RawClient(server.port)
    try:
        arm = _lab(server, tmp_path, auto_enable=False)
        try:
            lab = arm.safety._backend
            assert C.wait_until(lambda: lab.n_states > 10, 3.0)
            q0 = lab.read_state().q
            flood = Flood(rogue, lab)
            flood.start()
            time.sleep(0.3)
            flood.stop.set()
            flood.join()
            assert flood.lab_status and not any(st & P.ST_ENABLED for st in flood.lab_status)
            assert np.max(np.abs(lab.read_state().q - q0)) < 1e-3  # it did not move
            assert not lab.peer_enabled
        finally:
            arm.close()
    finally:
        rogue.close()


def test_forged_readings_and_fake_restarts_are_dropped_by_the_client(server, tmp_path):
    """Handed straight to the lab client's receive function (as if the rogue forged the
    server's source address): without the lab's nonce no WELCOME counts, without its
    token no STATE does; the session and its readings stay the lab's."""
    with _lab(server, tmp_path) as arm:
        lab = arm.safety._backend
        token, nonce = lab._token, lab._nonce
        rejected = lab.n_rejected
        now = lab.clock.now()
        lab._receive(P.pack_state(N, 10**6, secrets.randbits(64), 1e3, P.ST_ENABLED, 0, Q_ROGUE,
                                  np.zeros(N), W_ROGUE), now)  # v1's "restart": a new session id
        lab._receive(P.pack(P.WELCOME, N, 10**6, secrets.randbits(64), 0.0,
                            P.WELCOME_BODY.pack(lab.period, 0, P.new_nonce(), P.new_nonce())), now)
        lab._receive(P.pack_refused(N, 0, 0.0, P.new_nonce(), P.R_BUSY, "go away"), now)
        assert lab.n_rejected == rejected + 3
        assert lab.n_peer_restarts == 0 and (lab._token, lab._nonce) == (token, nonce)
        assert np.abs(lab.read_state().q - Q_ROGUE).max() > 0.1
        assert "go away" not in lab.last_error
        arm.servo_jp(arm.measured_js()[0])  # still commanding, no PeerRestartedError


# ---- one client at a time: takeovers after BYE or a timeout, logged -----------------------
def test_takeover_after_bye_is_logged_and_starts_disabled(server, server_log, tmp_path):
    first = IrepUdpBackend(port=server.port, n_joints=N, period=1e-3)
    first.open()
    first.set_enabled(True)
    assert C.wait_until(lambda: first.peer_enabled)
    second = IrepUdpBackend(port=server.port, n_joints=N, period=1e-3, connect_timeout=0.3)
    with pytest.raises(SetupError, match="refused this client .*busy"):
        second.open()  # the first is alive
    first_at = f"127.0.0.1:{first._sock.getsockname()[1]}"
    first.close()  # BYE: the arm is disabled, held and free
    second = IrepUdpBackend(port=server.port, n_joints=N, period=1e-3)
    second.open()
    try:
        second_at = f"127.0.0.1:{second._sock.getsockname()[1]}"
        assert C.wait_until(lambda: second.n_states > 5)
        assert not second.peer_enabled and second.peer_held  # a new session: disabled
        second.set_enabled(True)
        assert C.wait_until(lambda: second.peer_enabled)
    finally:
        second.close()
    assert C.wait_until(lambda: f"client {second_at} connected (the previous client "
                                f"{first_at} said BYE)" in _log_text(server_log), 2.0)
    assert f"client {first_at} said BYE" in _log_text(server_log)


def test_takeover_after_a_timeout_is_logged_and_the_old_client_is_shut_out(tmp_path):
    log = tmp_path / "server.log"
    srv = ServerProcess("--client-timeout", "0.5", "--log", str(log))
    first = RawClient(srv.port)
    try:
        assert first.hello().type == P.WELCOME
        first.send(P.ENABLE, P.ENABLE_BODY.pack(1))
        assert any(st & P.ST_ENABLED for st in first.statuses(0.1))
        # the first client falls silent (crashed): held after the heart-beat timeout, and
        # the second one, which keeps asking, gets the arm once the client timeout ran out
        second = IrepUdpBackend(port=srv.port, n_joints=N, period=1e-3, connect_timeout=10.0)
        second.open()
        try:
            assert C.wait_until(lambda: second.n_states > 5)
            assert not second.peer_enabled and second.peer_held
            # the old client's session is over: its commands are dropped
            first.drain()  # what was streamed to it before the takeover
            first.send(P.ENABLE, P.ENABLE_BODY.pack(1))
            first.send(P.SERVO_JP, Q_ROGUE.astype(">f8").tobytes())
            assert not any(m.type in (P.ACK, P.STATE) for m in first.received(0.2))
            assert not second.peer_enabled
            assert np.abs(second.read_state().q - Q_ROGUE).max() > 0.1
            second_at = f"127.0.0.1:{second._sock.getsockname()[1]}"
        finally:
            second.close()
        text = log.read_text()
        first_at = f"127.0.0.1:{first.addr[1]}"
        assert f"dropped a datagram from {second_at}: HELLO refused: busy" in text
        assert f"takeover: client {second_at} replaces {first_at}, silent for" in text
        assert f"dropped a datagram from {first_at}: ENABLE from an address that has no " \
               "session" in text
    finally:
        first.close()
        srv.kill()


# ---- a sender that forges the lab's source address: token, and keyed, the tag -------------
def _pump(srv: IrepServer) -> None:
    """Hand every datagram waiting on the server's socket to the server (no run loop)."""
    while True:
        try:
            data, addr = srv.sock.recvfrom(2048)
        except BlockingIOError:
            return
        srv._handle(data, addr)


@pytest.mark.parametrize("keyed", [False, True], ids=["unkeyed", "keyed"])
def test_spoofed_source_needs_the_token_and_on_a_keyed_link_the_tag(keyed):
    key = secrets.token_bytes(32) if keyed else None
    srv = IrepServer(key=key, heartbeat_timeout=60.0, client_timeout=60.0)
    lab = RawClient(srv.port, key=key)
    try:
        lab.say_hello()
        _pump(srv)
        assert lab.answer().type == P.WELCOME and srv.client == lab.addr

        def spoof(data: bytes) -> None:  # a datagram with the lab client's source address
            srv._handle(data, lab.addr)

        enable = P.ENABLE_BODY.pack(1)
        n0 = srv.n_rejected
        spoof(lab.datagram(P.ENABLE, enable, token=0, key=None))
        spoof(lab.datagram(P.ENABLE, enable, token=secrets.randbits(64), key=None))
        spoof(lab.datagram(P.HELLO, P.HELLO_BODY.pack(P.new_nonce()), token=0, key=lab.key))
        assert not srv.enabled and srv.n_rejected == n0 + 3 and srv.client_nonce == lab.nonce
        if keyed:  # the token alone (seen on the wire) is not enough: the tag is checked
            wrong = P.shared_key(secrets.token_bytes(32))
            spoof(lab.datagram(P.ENABLE, enable, key=None))
            spoof(lab.datagram(P.ENABLE, enable, key=wrong))
            spoof(lab.datagram(P.ENABLE, enable,
                               key=P.session_key(wrong, lab.nonce, srv.server_nonce)))
            assert not srv.enabled and srv.n_rejected == n0 + 6
        else:  # the limit of an unkeyed link: who sees the token and forges the address wins
            spoof(lab.datagram(P.ENABLE, enable, key=None))
            assert srv.enabled
            spoof(lab.datagram(P.ENABLE, P.ENABLE_BODY.pack(0)))
        assert not srv.enabled
        # the lab's own datagrams work; a replayed one is dropped by its seq
        on = lab.datagram(P.ENABLE, enable)
        spoof(on)
        assert srv.enabled
        spoof(lab.datagram(P.ENABLE, P.ENABLE_BODY.pack(0)))
        spoof(on)
        assert not srv.enabled
        # after BYE and a new session, the old session's datagrams are dropped too
        spoof(lab.datagram(P.BYE))
        old = lab.datagram(P.ENABLE, enable)
        lab.nonce = P.new_nonce()
        lab.say_hello()
        _pump(srv)
        assert lab.answer().type == P.WELCOME
        n1 = srv.n_rejected
        spoof(old)
        assert not srv.enabled and srv.n_rejected == n1 + 1
    finally:
        lab.close()
        srv.sock.close()


# ---- keyed links over the wire -------------------------------------------------------------
@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory):
    key = secrets.token_bytes(32)
    log = tmp_path_factory.mktemp("irep_keyed") / "server.log"
    old = os.environ.get(P.KEY_ENV)
    os.environ[P.KEY_ENV] = key.hex()  # the server process reads it at start-up
    try:
        srv = ServerProcess("--stiffness", "800", "--client-timeout", "5", "--log", str(log))
    finally:
        if old is None:
            del os.environ[P.KEY_ENV]
        else:
            os.environ[P.KEY_ENV] = old
    srv.key, srv.log = key, log
    yield srv
    srv.kill()


def test_keyed_link_runs_and_refuses_other_keys(keyed_server, server, tmp_path, monkeypatch):
    monkeypatch.delenv(P.KEY_ENV, raising=False)
    key = keyed_server.key
    with _lab(keyed_server, tmp_path, key=key) as arm:
        lab = arm.safety._backend
        C.check_readings(arm, window=arm.safety.config.stale_periods * arm.period)
        C.check_move_and_stream(arm, tmp_path / "log.mcap")
        assert lab.n_rejected == 0 and lab.n_malformed == 0
        assert key.hex() not in repr(vars(lab)) and repr(key) not in repr(vars(lab))
    # connect() reads the key from the environment when none is passed
    monkeypatch.setenv(P.KEY_ENV, key.hex())
    (tmp_path / "env").mkdir()
    with _lab(keyed_server, tmp_path / "env") as arm:
        assert arm.safety._backend.peer_enabled
    monkeypatch.delenv(P.KEY_ENV)
    with pytest.raises(SetupError, match="requires the shared key"):
        connect("irep", backend="irep_udp", port=keyed_server.port, connect_timeout=1.0)
    with pytest.raises(SetupError, match="authentication failed"):
        connect("irep", backend="irep_udp", port=keyed_server.port,
                key=secrets.token_bytes(32), connect_timeout=1.0)
    with pytest.raises(SetupError, match="has no shared key"):
        connect("irep", backend="irep_udp", port=server.port, key=key, connect_timeout=1.0)
    assert key.hex() not in keyed_server.log.read_text()


def test_keyed_client_drops_untagged_and_wrongly_tagged_datagrams(keyed_server, tmp_path):
    key = keyed_server.key
    with _lab(keyed_server, tmp_path, key=key) as arm:
        lab = arm.safety._backend
        token, nonce, ns = lab._token, lab._nonce, lab.server_nonce
        wrong = P.shared_key(secrets.token_bytes(32))
        n0 = lab.n_rejected
        now = lab.clock.now()
        forged_state = [P.pack_state(N, 10**6, token, 1e3, P.ST_ENABLED, 0, Q_ROGUE,
                                     np.zeros(N), W_ROGUE, k)
                        for k in (None, wrong, P.session_key(wrong, nonce, ns))]
        welcome = P.WELCOME_BODY.pack(lab.period, 0, nonce, P.new_nonce())  # a fake restart
        forged_welcome = [P.pack(P.WELCOME, N, 10**6, token, 0.0, welcome, k)
                          for k in (None, wrong)]
        for data in forged_state + forged_welcome:
            lab._receive(data, now)
        assert lab.n_rejected == n0 + 5 and lab.n_peer_restarts == 0
        assert lab._token == token and np.abs(lab.read_state().q - Q_ROGUE).max() > 0.1
        arm.servo_jp(arm.measured_js()[0])


def test_bad_keys_are_setup_errors_that_do_not_show_the_key(monkeypatch):
    with pytest.raises(SetupError, match="at least 16 bytes"):
        IrepUdpBackend(port=1, n_joints=N, period=1e-3, key=b"short")
    monkeypatch.setenv(P.KEY_ENV, "not hex at all")
    with pytest.raises(SetupError, match="not a hex string") as e:
        connect("irep", backend="irep_udp", port=1)
    assert "not hex at all" not in str(e.value)
    monkeypatch.setenv(P.KEY_ENV, "00ff")
    with pytest.raises(SetupError, match="holds 2 bytes"):
        connect("irep", backend="irep_udp", port=1)
    assert repr(P.shared_key(b"k" * 32)) == "Key(<hidden>)"


# ---- the Net F/T client ---------------------------------------------------------------------
W_LAB = np.array([1.5, -2.25, 10.0, 0.125, -0.0625, 0.03125])


def test_rogue_cannot_inject_wrench_readings():
    with FakeNetFT(lambda: W_LAB) as sensor, NetFTClient("127.0.0.1", sensor.port) as c:
        c.read(timeout=1.0)
        seen = []
        c.on_sample = seen.append
        port = c._sock.getsockname()[1]
        rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rogue.bind(("127.0.0.1", 0))
        try:
            # fresh-looking sequences ahead of the sensor's, and a fake restart (seq 1)
            for k in range(300):
                for seq in (10**6 + k, 1 + k):
                    rogue.sendto(pack_response(seq, seq, 0, W_ROGUE * 1e6), ("127.0.0.1", port))
                time.sleep(0.001)
        finally:
            rogue.close()
        assert C.wait_until(lambda: len(seen) > 100, 2.0)
        np.testing.assert_allclose(c.read().wrench, W_LAB, atol=1e-6)
        assert all(np.allclose(r.wrench, W_LAB, atol=1e-6) for r in seen)
        assert c.n_restarts == 0 and c.n_malformed == 0
        assert c.last_record.rdt_seq < 10**6


def test_rogue_stealing_the_sensor_stream_reads_stale_not_wrong():
    """RDT itself is unauthenticated: a rogue's start request redirects the sensor's stream
    to it. The lab client then reads stale (a typed error), never a value of the rogue's
    choosing, and takes the stream back by itself after `restart_periods` of silence."""
    from hw_interfaces.transports.ati_netft import CMD_START, pack_request
    with FakeNetFT(lambda: W_LAB) as sensor, \
            NetFTClient("127.0.0.1", sensor.port, stale_periods=10, restart_periods=300) as c:
        c.read(timeout=1.0)
        n_restarts = c.n_restarts
        rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rogue.bind(("127.0.0.1", 0))
        rogue.settimeout(1.0)
        try:
            rogue.sendto(pack_request(CMD_START), ("127.0.0.1", sensor.port))
            assert len(rogue.recv(64)) == 36  # the stream goes to the rogue now
            assert C.wait_until(lambda: c.clock.now() - c.latest().t > 0.02, 3.0)
            with pytest.raises(StaleReadingError, match="ms old"):
                c.read()
        finally:
            rogue.close()
        assert C.wait_until(lambda: c.clock.now() - c.latest().t < 0.005, 5.0)
        np.testing.assert_allclose(c.read().wrench, W_LAB, atol=1e-6)
        assert c.n_restarts == n_restarts  # the same stream, taken back: not a restart

"""IREP over our UDP protocol, against the simulated IREP running as a separate process
(hw_interfaces.transports.irep_server) on 127.0.0.1."""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

import conformance as C
from wirekit import ServerProcess, tolerant
from hw_interfaces import (BackendTimeout, OperatingState, SafetyStop, SetupError,
                           StaleDataStop, StateError, connect, dry_run, read_log)
from hw_interfaces.transports import IrepUdpBackend, PeerRestartedError
from hw_interfaces.transports import irep_proto as P
from hw_interfaces.transports.irep_server import UniformStiffness
from robots import Scene, lift_path


class Peer:
    """The robot side as the client sees it (status bits of the STATE stream)."""

    def __init__(self, arm) -> None:
        self.be = arm.safety._backend

    def enabled(self) -> bool:
        return self.be.peer_enabled

    def held(self) -> bool:
        return self.be.peer_held


def _arm(server, tmp_path, **kw):
    return tolerant(connect("irep", backend="irep_udp", port=server.port,
                            log=tmp_path / "log.mcap", **kw))


# ---- the wire format -------------------------------------------------------------------
def test_datagram_round_trip_and_malformed():
    q, qd, w = np.arange(6.0), -np.arange(6.0), np.linspace(-1, 1, 6)
    token = 0x0123456789ABCDEF
    raw = P.pack_state(6, 7, token, 1.25, P.ST_ENABLED, 5, q, qd, w)
    assert P.HEADER.size == 30 and len(raw) == 30 + 8 + 8 * 18
    m = P.unpack(raw)
    assert (m.type, m.n_joints, m.seq, m.session, m.t) == (P.STATE, 6, 7, token, 1.25)
    st, ack, q2, qd2, w2 = P.unpack_state(m)
    assert (st, ack) == (P.ST_ENABLED, 5)
    np.testing.assert_array_equal(np.r_[q2, qd2, w2], np.r_[q, qd, w])
    assert raw[:4] == b"IREP" and raw[4] == 2  # magic, version; big-endian seq, token:
    assert raw[8:10] == b"\0\0" and raw[10:14] == (7).to_bytes(4, "big")
    assert raw[14:22] == token.to_bytes(8, "big")
    from hw_interfaces.transports import ProtocolError
    v1 = raw[:4] + b"\x01" + raw[5:]
    for bad in (raw[:10], b"XXXX" + raw[4:], raw[:-8], v1):
        with pytest.raises(ProtocolError):
            P.unpack(bad)
    assert P.seq_newer(1, 0xFFFFFFFF) and not P.seq_newer(5, 5) and not P.seq_newer(4, 5)


# ---- conformance -----------------------------------------------------------------------
def test_conformance_states(irep_server, tmp_path):
    holder = {}

    def make(**kw):
        holder["arm"] = _arm(irep_server, tmp_path, **kw)
        return holder["arm"]

    class LazyPeer:
        def enabled(self):
            return holder["arm"].safety._backend.peer_enabled

    C.check_states(make, tmp_path / "log.mcap", LazyPeer())


def test_conformance_readings_move_and_lifted_dry_run(irep_server, tmp_path):
    with _arm(irep_server, tmp_path) as arm:
        C.check_readings(arm, window=arm.safety.config.stale_periods * arm.period)
        C.check_move_and_stream(arm, tmp_path / "log.mcap")
        # a lifted palpation path through the real wire format (server tissue 800 N/m)
        r = arm.robot
        scene = Scene.default(r)
        u, v = scene.surface.extent
        traj = lift_path(r, scene, np.array([[u / 2 - 0.002, v / 2], [u / 2 + 0.002, v / 2]]),
                         depth=0.0005, speed=0.02, approach_height=0.002)
        rep = dry_run(arm, traj)
        be = arm.safety._backend
        assert rep.ok, rep.stop
        assert rep.n_ticks == len(traj.t)
        # tracking depends on how loaded the machine is (a lagging server): not asserted
        assert 0.2 < rep.max_force < r.force_cap  # 0.5 mm into 800 N/m ~ 0.4 N
        assert be.n_states > rep.n_ticks and be.n_malformed == 0
    log = read_log(tmp_path / "log.mcap")
    t = log["/IREP/measured_js"]["t"]
    assert np.all(np.diff(t) > 0)  # ticks arrive in order, on the local clock


def test_conformance_bad_commands_watchdog_estop(irep_server, tmp_path):
    with _arm(irep_server, tmp_path) as arm:
        C.check_bad_commands(arm)
        arm.enable()
        C.check_watchdog(arm)
        arm.enable()
        C.check_estop(arm, Peer(arm))


def test_force_cap_over_the_wire(irep_server, tmp_path):
    with _arm(irep_server, tmp_path) as arm:
        C.check_force_cap(arm, stiffness=800.0)


def test_context_exit_leaves_the_peer_disabled_and_held(irep_server, tmp_path):
    with pytest.raises(RuntimeError):
        with _arm(irep_server, tmp_path) as arm:
            peer = Peer(arm)
            assert peer.enabled()
            raise RuntimeError("planner crashed")
    assert arm.operating_state is OperatingState.DISABLED
    # ask the server directly: a fresh client sees it disabled (BYE held it)
    probe = IrepUdpBackend(port=irep_server.port, n_joints=6, period=1e-3)
    probe.open()
    try:
        assert not (probe.server_status & P.ST_ENABLED) and probe.server_status & P.ST_HELD
    finally:
        probe.close()


# ---- fault injection on the wire ----------------------------------------------------------
def test_server_side_heartbeat_holds_a_silent_client(irep_server):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    addr = ("127.0.0.1", irep_server.port)
    try:
        nonce = P.new_nonce()
        s.sendto(P.pack(P.HELLO, 6, 1, 0, 0.0, P.HELLO_BODY.pack(nonce)), addr)
        m = P.unpack(s.recv(4096))
        assert m.type == P.WELCOME
        token = P.session_token(nonce, P.WELCOME_BODY.unpack(m.payload)[3])
        s.sendto(P.pack(P.ENABLE, 6, 2, token, 0.0, P.ENABLE_BODY.pack(1)), addr)
        statuses = []
        t_end = time.monotonic() + 0.6  # silent for 6 x the 0.1 s heart-beat timeout
        while time.monotonic() < t_end:
            try:
                m = P.unpack(s.recv(4096))
            except socket.timeout:
                break
            if m.type == P.STATE:
                statuses.append(P.unpack_state(m)[0])
        early = statuses[: len(statuses) // 10]
        assert any(st & P.ST_ENABLED and not st & P.ST_HEARTBEAT_LOST for st in early)
        assert statuses[-1] & P.ST_HEARTBEAT_LOST and statuses[-1] & P.ST_HELD
        s.sendto(P.pack(P.BYE, 6, 3, token, 0.0), addr)
    finally:
        s.close()


def test_out_of_order_and_dropped_datagrams(tmp_path):
    srv = ServerProcess("--reorder", "--drop", "0.2")
    try:
        with _arm(srv, tmp_path) as arm:
            r = arm.robot
            q0, _ = arm.measured_js()
            goal = q0 + 0.003 * (r.q_max - r.q_min)
            rep = dry_run(arm, C.quintic_trajectory(q0, goal, r, arm.period, 0.3, hold=0.05))
            be = arm.safety._backend
            assert rep.ok
            assert be.n_out_of_order > 20 and be.n_lost > 20  # reordered pairs, 20 % lost
        t = read_log(tmp_path / "log.mcap")["/IREP/measured_js"]["t"]
        assert np.all(np.diff(t) > 0)  # the older of each swapped pair was dropped
    finally:
        srv.kill()


@pytest.mark.slow
def test_peer_stops_answering_then_restarts(tmp_path):
    srv = ServerProcess()
    try:
        with _arm(srv, tmp_path) as arm:
            # stale: the safety layer's limit (tolerant here) is what trips, with a clear cause
            q0, _ = arm.measured_js()
            traj = C.quintic_trajectory(q0, q0, arm.robot, arm.period, 0.3, hold=4.0)
            srv.stop_answering()
            rep = dry_run(arm, traj)
            assert isinstance(rep.stop, StaleDataStop) and "old" in str(rep.stop)
            assert arm.operating_state is OperatingState.FAULT
            with pytest.raises(StateError, match="FAULT"):
                arm.servo_jp(q0)
            # the peer comes back as a new process on the same port: disabled, new session
            srv.restart()
            be = arm.safety._backend
            assert C.wait_until(lambda: be.n_peer_restarts >= 1, 5.0), vars(be)  # reconnected
            assert not be.peer_enabled
            with pytest.raises(PeerRestartedError, match="restarted"):
                be.send_joint_command(q0)  # even below the safety layer
            # re-arming needs a fresh reading: wait until the new stream reached the layer
            assert C.wait_until(lambda: arm.clock.now() - arm.safety._last_tick.t < 0.05, 5.0)
            arm.enable()  # re-arm on purpose
            assert C.wait_until(lambda: be.peer_enabled)
            arm.move_jp(arm.measured_js()[0]).wait()
            assert arm.operating_state is OperatingState.ENABLED
            srv.kill()  # gone for good: a typed stop, then a safe close
            with pytest.raises(SafetyStop):
                dry_run(arm, traj, raise_on_stop=True)
    finally:
        srv.kill()


def test_no_server_is_a_timeout_and_bad_options():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port nobody answers on
    port = s.getsockname()[1]
    s.close()
    t0 = time.monotonic()
    with pytest.raises(BackendTimeout, match="no IREP server answered"):
        connect("irep", backend="irep_udp", port=port, connect_timeout=0.2)
    assert time.monotonic() - t0 < 2.0
    with pytest.raises(SetupError, match="robot side"):
        connect("irep", backend="irep_udp", port=port, tissue=UniformStiffness(800.0))
    with pytest.raises(SetupError, match="unknown options"):
        connect("irep", backend="irep_udp", port=port, baud=9600)

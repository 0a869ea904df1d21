"""ATI Net F/T RDT client against our fake sensor on 127.0.0.1."""
from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from conformance import wait_until
from fakes import FakeNetFT
from hw_interfaces import BackendTimeout
from hw_interfaces.transports import NetFTClient, ProtocolError, StaleReadingError
from hw_interfaces.transports.ati_netft import (CMD_BIAS, CMD_START, CMD_STOP, pack_request,
                                                pack_response, seq_newer, unpack_request,
                                                unpack_response)

W = np.array([1.5, -2.25, 10.0, 0.125, -0.0625, 0.03125])


def test_wire_format_is_rdt():
    assert pack_request(CMD_START, 0) == bytes.fromhex("1234 0002 00000000")
    assert pack_request(CMD_BIAS) == bytes.fromhex("1234 0042 00000000")
    assert unpack_request(pack_request(CMD_STOP, 7)) == (CMD_STOP, 7)
    raw = pack_response(3, 9, 0, W * 1e6)
    assert len(raw) == 36
    assert raw[:12] == struct.pack(">III", 3, 9, 0)
    assert raw[12:16] == struct.pack(">i", 1_500_000)  # Fx, big-endian int32 counts
    rec = unpack_response(raw)
    np.testing.assert_array_equal(rec.counts / 1e6, W)
    with pytest.raises(ProtocolError, match="36 bytes"):
        unpack_response(raw[:-1])
    with pytest.raises(ProtocolError, match="header"):
        unpack_request(struct.pack(">HHI", 0x4321, 2, 0))
    assert seq_newer(0, 0xFFFFFFFF) and not seq_newer(3, 3) and not seq_newer(2, 3)


@pytest.fixture
def sensor():
    with FakeNetFT(lambda: W, counts_per_force=1e6, counts_per_torque=1e6) as s:
        yield s


def _client(sensor, **kw):
    return NetFTClient("127.0.0.1", sensor.port, **kw)


def test_streams_converts_counts_and_biases(sensor):
    with _client(sensor) as c:
        r = c.read(timeout=1.0)
        np.testing.assert_allclose(r.wrench, W, atol=1e-6)
        assert 0 <= c.clock.now() - r.t < 0.5
        assert wait_until(lambda: c.n_received > 20)
        c.bias()
        assert wait_until(lambda: np.allclose(c.read().wrench, 0.0, atol=1e-6))
    assert (CMD_START, 0) in sensor.requests and (CMD_BIAS, 0) in sensor.requests
    assert wait_until(lambda: sensor.requests[-1] == (CMD_STOP, 0))
    # a different counts-per-unit configuration scales the same wire counts
    sensor.restart()  # clears the software bias, which a sensor keeps across clients
    with _client(sensor, counts_per_force=2e6, counts_per_torque=4e6) as c:
        w = c.read(timeout=1.0).wrench
        np.testing.assert_allclose(w, W / np.r_[2, 2, 2, 4, 4, 4], atol=1e-6)


def test_out_of_order_and_lost_packets(sensor):
    sensor.reorder = True
    sensor.drop_every = 5
    seqs = []
    with _client(sensor, on_sample=lambda r: seqs.append(c.last_record.rdt_seq)) as c:
        assert wait_until(lambda: c.n_out_of_order > 10 and c.n_lost > 10, 3.0)
    assert np.all(np.diff(seqs) > 0)  # what the client accepts is strictly in order


def test_stale_when_the_sensor_stops_answering_then_reconnects(sensor):
    with _client(sensor, stale_periods=10, restart_periods=20) as c:
        c.read(timeout=1.0)
        sensor.paused = True
        time.sleep(0.05)  # 50 periods of silence
        with pytest.raises(StaleReadingError, match="ms old"):
            c.read()
        sensor.paused = False
        sensor.restart()  # rebooted: streaming stopped, sequences start over
        # the client re-requests streaming by itself and accepts the new sequence
        assert wait_until(lambda: c.clock.now() - c.latest().t < 0.005, 2.0)
        assert c.n_restarts >= 1 and c.last_record.rdt_seq < 1000
        np.testing.assert_allclose(c.read().wrench, W, atol=1e-6)


def test_sensor_error_status_reads_nan(sensor):
    sensor.status = 0x80000000
    with _client(sensor) as c:
        assert np.isnan(c.read(timeout=1.0).wrench).all()


def test_no_sensor_is_a_timeout():
    with FakeNetFT() as s:
        s.paused = True
        with NetFTClient("127.0.0.1", s.port) as c:
            with pytest.raises(BackendTimeout, match="no Net F/T sample"):
                c.latest(timeout=0.1)


def test_sensor_absent_then_present():
    """The socket is connected to the sensor: with nothing listening, the kernel reports
    each request as refused; the client shrugs that off and streams once the sensor is up."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # a port nobody listens on
    with NetFTClient("127.0.0.1", port, restart_periods=20) as c:
        assert c._sock.getpeername() == ("127.0.0.1", port)
        with pytest.raises(BackendTimeout, match="no Net F/T sample"):
            c.latest(timeout=0.1)
        with FakeNetFT(lambda: W, port=port):
            assert wait_until(lambda: c.n_received > 10, 3.0)
            np.testing.assert_allclose(c.read().wrench, W, atol=1e-6)

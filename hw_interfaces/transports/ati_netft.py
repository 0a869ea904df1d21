"""ATI Net F/T client over UDP, speaking the Raw Data Transfer protocol (RDT).

Wire format (REFERENCE section 6; UDP port 49152 by default, big-endian):

- request, 8 bytes, `struct ">HHI"`: uint16 header 0x1234, uint16 command
  (0x0000 stop streaming, 0x0002 start real-time streaming, 0x0042 set software bias),
  uint32 sample count (0 = stream until stopped);
- response, 36 bytes, `struct ">III6i"`: uint32 rdt_sequence (per packet sent),
  uint32 ft_sequence (per sensor sample), uint32 status (bit 31 = error),
  int32 Fx, Fy, Fz, Tx, Ty, Tz in counts.

Forces are counts / `counts_per_force` (N), torques counts / `counts_per_torque` (N m);
both are the sensor's configuration values (its web page, "counts per unit"), 1e6 here
by default. The client keeps the newest sample, stamped with the local clock on arrival:

- source filtering: the socket is connected to the sensor's address (`host`, `port`; the
  sensor answers from its RDT port, which is what netft_rdt_driver relies on too), so the
  kernel drops datagrams from any other source: nobody else can inject readings. RDT has
  no authentication: anyone who reaches the sensor can stop its stream, take it over or
  re-bias it (docs/transports.md, "What is protected"), so keep it on a private network;

- out-of-order and duplicate packets (rdt_sequence not newer than the last) are dropped
  and counted; gaps in rdt_sequence are counted as lost packets;
- `read()` raises StaleReadingError when the newest sample is older than
  `stale_periods` sensor periods, BackendTimeout when none came within the timeout;
- a sample whose status has bit 31 set (`status_error_mask`) reads as NaN, which the
  safety layer turns into a SensorFaultStop;
- reconnect: when no packet arrived for `restart_periods` periods the client sends the
  start-streaming request again (a rebooted sensor streams again; the sequence numbers
  then start over and are accepted after that silence). `reconnect()` does it at once.
"""
from __future__ import annotations

import socket
import struct
import threading
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..backend import WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, SetupError, StateError
from .errors import ProtocolError, StaleReadingError

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START = 0x0002
CMD_BIAS = 0x0042
REQUEST = struct.Struct(">HHI")
RESPONSE = struct.Struct(">III6i")
STATUS_ERROR = 0x80000000


def pack_request(command: int, count: int = 0) -> bytes:
    """An 8-byte RDT request."""
    return REQUEST.pack(RDT_HEADER, command, count)


def unpack_request(data: bytes) -> tuple[int, int]:
    """(command, count) of an RDT request; ProtocolError if it is not one."""
    if len(data) != REQUEST.size:
        raise ProtocolError(f"RDT request must be {REQUEST.size} bytes, got {len(data)}")
    header, command, count = REQUEST.unpack(data)
    if header != RDT_HEADER:
        raise ProtocolError(f"RDT request header 0x{header:04x} != 0x{RDT_HEADER:04x}")
    return command, count


@dataclass(frozen=True)
class RdtRecord:
    """One RDT response: sequence numbers, status word and the six raw counts."""

    rdt_seq: int
    ft_seq: int
    status: int
    counts: np.ndarray  # (6,) int


def pack_response(rdt_seq: int, ft_seq: int, status: int, counts: np.ndarray) -> bytes:
    """A 36-byte RDT response (counts are rounded to int32)."""
    c = np.clip(np.rint(np.asarray(counts, dtype=float)), -2**31, 2**31 - 1).astype(np.int64)
    return RESPONSE.pack(rdt_seq & 0xFFFFFFFF, ft_seq & 0xFFFFFFFF, status & 0xFFFFFFFF,
                         *c.tolist())


def unpack_response(data: bytes) -> RdtRecord:
    """Parse a 36-byte RDT response; ProtocolError for any other size."""
    if len(data) != RESPONSE.size:
        raise ProtocolError(f"RDT response must be {RESPONSE.size} bytes, got {len(data)}")
    v = RESPONSE.unpack(data)
    return RdtRecord(v[0], v[1], v[2], np.array(v[3:], dtype=np.int64))


def seq_newer(seq: int, last: int) -> bool:
    """True when uint32 `seq` comes after `last` (wrap-around aware)."""
    d = (seq - last) & 0xFFFFFFFF
    return 0 < d < 0x80000000


class NetFTClient:
    """Streams an ATI Net F/T sensor (see the module docstring).

    `host`, `port`: the sensor's address. `rate` (Hz): the sensor's configured RDT output
    rate (sets the period used by stale detection). `clock`: local time base of the
    timestamps (default a WallClock). `on_sample(reading)`: called from the receive thread
    for every accepted sample.
    """

    def __init__(self, host: str, port: int = RDT_PORT, *, counts_per_force: float = 1e6,
                 counts_per_torque: float = 1e6, rate: float = 1000.0,
                 stale_periods: int = 10, restart_periods: int = 50,
                 status_error_mask: int = STATUS_ERROR, clock: Optional[Clock] = None,
                 on_sample: Optional[Callable[[WrenchReading], None]] = None) -> None:
        if counts_per_force <= 0 or counts_per_torque <= 0 or rate <= 0:
            raise SetupError("NetFTClient: counts_per_force, counts_per_torque and rate must "
                              "be positive (see the sensor's configuration page)")
        self.address = (host, int(port))
        self.scale = np.array([counts_per_force] * 3 + [counts_per_torque] * 3, dtype=float)
        self.period = 1.0 / float(rate)
        self.stale_periods = int(stale_periods)
        self.restart_periods = int(restart_periods)
        self.status_error_mask = int(status_error_mask)
        self.clock = clock or WallClock()
        self.on_sample = on_sample
        self.n_received = 0
        self.n_out_of_order = 0
        self.n_lost = 0
        self.n_malformed = 0
        self.n_restarts = 0
        self.last_record: Optional[RdtRecord] = None
        self._latest: Optional[WrenchReading] = None
        self._t_rx = -np.inf
        self._cond = threading.Condition()
        self._sock: Optional[socket.socket] = None
        self._thread: Optional[threading.Thread] = None
        self._running = False

    # ---- lifetime -----------------------------------------------------------------
    def open(self) -> None:
        """Connect a local UDP socket to the sensor, start the receive thread and request
        streaming."""
        if self._running:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect(self.address)  # datagrams from any other source are dropped
        except OSError as e:
            sock.close()
            raise SetupError(f"cannot reach the Net F/T at {self.address[0]}:{self.address[1]} "
                             f"({e.strerror or e}): check its address and the network") from None
        sock.settimeout(self.period * 5)
        self._sock = sock
        self._running = True
        self._thread = threading.Thread(target=self._rx_loop, name="netft-rx", daemon=True)
        self._thread.start()
        self.start_streaming()

    def close(self) -> None:
        """Stop streaming and the receive thread. Idempotent."""
        if not self._running:
            return
        try:
            self._send(CMD_STOP)
        except OSError:
            pass
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def __enter__(self) -> "NetFTClient":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- commands -----------------------------------------------------------------
    def _send(self, command: int, count: int = 0) -> None:
        if self._sock is None:
            raise StateError("NetFTClient is not open; call open() first")
        try:
            self._sock.send(pack_request(command, count))
        except ConnectionRefusedError:
            pass  # an ICMP error of an earlier request: nothing listens (yet); resent later

    def start_streaming(self, count: int = 0) -> None:
        """Ask for `count` samples (0 = until stopped)."""
        self._send(CMD_START, count)

    def stop_streaming(self) -> None:
        self._send(CMD_STOP)

    def bias(self) -> None:
        """Set the sensor's software bias (it then reads zero at the current load)."""
        self._send(CMD_BIAS)

    def reconnect(self) -> None:
        """Accept a fresh sequence from now on and request streaming again."""
        with self._cond:
            self.last_record = None
            self.n_restarts += 1
        self.start_streaming()

    # ---- receive --------------------------------------------------------------------
    def _rx_loop(self) -> None:
        sock = self._sock
        while self._running:
            try:
                data = sock.recv(64)
            except (socket.timeout, ConnectionRefusedError):
                data = None  # refused: nothing listens at the sensor's port (yet)
            except OSError:
                break
            now = self.clock.now()
            if data is None:
                if now - self._t_rx > self.restart_periods * self.period and self._running:
                    try:
                        self.start_streaming()  # reconnect: the sensor may have rebooted
                    except OSError:
                        pass
                continue
            try:
                rec = unpack_response(data)
            except ProtocolError:
                self.n_malformed += 1
                continue
            self._accept(rec, now)

    def _accept(self, rec: RdtRecord, now: float) -> None:
        with self._cond:
            last = self.last_record
            silent = now - self._t_rx > self.stale_periods * self.period
            if last is not None and not seq_newer(rec.rdt_seq, last.rdt_seq):
                if not silent:
                    self.n_out_of_order += 1
                    return
                self.n_restarts += 1  # a new stream after a silence: the sensor restarted
            elif last is not None:
                self.n_lost += ((rec.rdt_seq - last.rdt_seq) & 0xFFFFFFFF) - 1
            self.last_record = rec
            self.n_received += 1
            w = rec.counts / self.scale
            if rec.status & self.status_error_mask:
                w = np.full(6, np.nan)
            self._latest = WrenchReading(now, w)
            self._t_rx = now
            self._cond.notify_all()
            reading = self._latest
        if self.on_sample is not None:
            self.on_sample(reading)

    # ---- readings -------------------------------------------------------------------
    def latest(self, timeout: float = 0.1) -> WrenchReading:
        """The newest sample with its arrival time (however old); BackendTimeout when no
        sample arrived since open() within `timeout` (s)."""
        with self._cond:
            if self._latest is None:
                self._cond.wait_for(lambda: self._latest is not None, timeout)
            if self._latest is None:
                raise BackendTimeout(
                    f"no Net F/T sample from {self.address[0]}:{self.address[1]} within "
                    f"{timeout * 1e3:.0f} ms: check the sensor's address, that RDT is enabled "
                    "on its configuration page and that UDP port is not firewalled")
            return self._latest

    def read(self, timeout: float = 0.1) -> WrenchReading:
        """The newest sample; StaleReadingError when it is older than `stale_periods`."""
        r = self.latest(timeout)
        age = self.clock.now() - r.t
        if age > self.stale_periods * self.period:
            raise StaleReadingError(
                f"newest Net F/T sample is {age * 1e3:.1f} ms old (> {self.stale_periods} "
                f"periods of {self.period * 1e3:.2f} ms): the sensor stopped streaming or "
                "packets are lost")
        return r

"""A fake ATI Net F/T sensor: an RDT server on loopback (a thread), for tests.

It answers the RDT requests of `hw_interfaces.transports.ati_netft` (start, stop, bias)
and streams 36-byte responses at `rate` Hz to whoever asked. The wrench it reports is
`source()` (N, N m; a callable, e.g. a simulated sensor) minus its software bias, in
counts. Fault knobs, safe to flip from the test thread while it runs:

- `paused = True`: stop answering altogether (no samples, requests ignored);
- `reorder = True`: send every pair of packets in swapped order;
- `drop_every = k`: drop every k-th packet (lost on the wire);
- `status = 0x80000000`: report a sensor error in the status word;
- `restart()`: a reboot: streaming stops, the bias is cleared, sequences start at 1.
"""
from __future__ import annotations

import select
import socket
import threading
import time
from typing import Callable, Optional

import numpy as np

from hw_interfaces.transports.ati_netft import (CMD_BIAS, CMD_START, CMD_STOP, pack_response,
                                                unpack_request)
from hw_interfaces.transports.errors import ProtocolError


class FakeNetFT:
    """RDT server on 127.0.0.1 (`port` 0 = a free port; see `.port`)."""

    def __init__(self, source: Optional[Callable[[], np.ndarray]] = None, *, rate: float = 1000.0,
                 counts_per_force: float = 1e6, counts_per_torque: float = 1e6,
                 port: int = 0) -> None:
        self.source = source or (lambda: np.zeros(6))
        self.period = 1.0 / rate
        self.scale = np.array([counts_per_force] * 3 + [counts_per_torque] * 3)
        self.paused = False
        self.reorder = False
        self.drop_every = 0
        self.status = 0
        self.n_sent = 0
        self.requests: list[tuple[int, int]] = []
        self._bias = np.zeros(6)
        self._client: Optional[tuple[str, int]] = None
        self._remaining = 0  # samples left; -1 = unlimited
        self._rdt_seq = 0
        self._ft_seq = 0
        self._held: Optional[bytes] = None
        self._lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", port))
        self.port = self._sock.getsockname()[1]
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="fake-netft", daemon=True)
        self._thread.start()

    def restart(self) -> None:
        """Simulate a sensor reboot."""
        with self._lock:
            self._client, self._remaining = None, 0
            self._rdt_seq = self._ft_seq = 0
            self._bias = np.zeros(6)
            self._held = None

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> "FakeNetFT":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            cmd, count = unpack_request(data)
        except ProtocolError:
            return
        with self._lock:
            self.requests.append((cmd, count))
            if cmd == CMD_START:
                self._client, self._remaining = addr, (count if count > 0 else -1)
            elif cmd == CMD_STOP:
                self._remaining = 0
            elif cmd == CMD_BIAS:
                self._bias = np.asarray(self.source(), dtype=float).copy()

    def _emit(self) -> None:
        with self._lock:
            if self._client is None or self._remaining == 0:
                return
            self._rdt_seq += 1
            self._ft_seq += 1
            if self._remaining > 0:
                self._remaining -= 1
            w = np.asarray(self.source(), dtype=float) - self._bias
            pkt = pack_response(self._rdt_seq, self._ft_seq, self.status, w * self.scale)
            if self.drop_every and self._rdt_seq % self.drop_every == 0:
                return
            out = [pkt]
            if self.reorder:
                if self._held is None:
                    self._held = pkt
                    return
                out, self._held = [pkt, self._held], None
            client = self._client
        for p in out:
            self._sock.sendto(p, client)
            self.n_sent += 1

    def _loop(self) -> None:
        t_next = time.perf_counter()
        while self._running:
            wait = max(0.0, t_next - time.perf_counter())
            r, _, _ = select.select([self._sock], [], [], wait)
            if r:
                try:
                    data, addr = self._sock.recvfrom(64)
                except OSError:
                    continue
                if not self.paused:
                    self._handle(data, addr)
                continue
            t_next += self.period
            now = time.perf_counter()
            if now - t_next > 10 * self.period:
                t_next = now  # do not burst after a stall
            if not self.paused:
                self._emit()

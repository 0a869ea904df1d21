"""A simulated arm behind the IREP UDP protocol: the "robot side", run as its own process.

    python -m hw_interfaces.transports.irep_server --port 49200 [--platform irep]
        [--stiffness 800] [--seed 0] [--drop 0.0] [--reorder] [--duration 600]

It runs `hw_interfaces.SimBackend` for the platform on wall-clock time at the platform's
servo rate, answers the client datagrams of `irep_proto` and sends one STATE per control
tick to the registered client. Robot-side safety: a client silent for
`--heartbeat-timeout` s is held (status HEARTBEAT_LOST); a restart comes up disabled.
`--stiffness` (N/m) puts a uniform tissue on the platform's default scene (0 = none).
Fault knobs for tests: `--drop P` loses each STATE with probability P, `--reorder`
swaps every pair of STATE datagrams. Prints `READY <port>` once it listens; exits after
`--duration` s or when its parent process goes away.
"""
from __future__ import annotations

import argparse
import os
import random
import select
import socket
import sys
import time
from typing import Optional

import numpy as np

from . import irep_proto as P


class UniformStiffness:
    """Tissue of one stiffness `k` (N/m) everywhere (the `stiffness_at` interface)."""

    def __init__(self, k: float) -> None:
        self.k = float(k)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return np.full(len(np.atleast_2d(uv)), self.k)


class IrepServer:
    """The server loop (see the module docstring); `run()` returns after `duration` s."""

    def __init__(self, platform: str = "irep", host: str = "127.0.0.1", port: int = 0, *,
                 stiffness: float = 0.0, seed: int = 0, drop: float = 0.0,
                 reorder: bool = False, heartbeat_timeout: float = 0.1) -> None:
        from robots import Scene, load_robot

        from ..clock import WallClock
        from ..platforms import PLATFORMS
        from ..sim import SimBackend

        spec = PLATFORMS[platform].spec
        robot = load_robot(platform)
        scene = Scene.default(robot)
        self.clock = WallClock()
        self.period = 1.0 / spec.servo_rate
        self.sim = SimBackend(robot, self.clock, period=self.period, params=spec.sim,
                              mount=spec.mount, scene=scene,
                              tissue=UniformStiffness(stiffness) if stiffness > 0 else None,
                              seed=seed)
        self.sim.open()
        self.sim.set_tick_callback(self._on_tick)
        self.n = robot.nq
        self.session = random.SystemRandom().randrange(1, 2**32)
        self.drop, self.reorder = float(drop), bool(reorder)
        self._rng = np.random.default_rng(seed + 1)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.seq = 0
        self.client: Optional[tuple[str, int]] = None
        self.client_session = 0
        self.client_seq = 0
        self.t_rx = 0.0
        self.enabled = False
        self.held = False
        self.hb_lost = False
        self.refused = False
        self.ack = 0
        self._held_pkt: Optional[bytes] = None

    # ---- sending -------------------------------------------------------------------
    def status(self) -> int:
        return ((P.ST_ENABLED if self.enabled else 0) | (P.ST_HELD if self.held else 0)
                | (P.ST_HEARTBEAT_LOST if self.hb_lost else 0) | (P.ST_REFUSED if self.refused else 0))

    def _send(self, typ: int, payload: bytes = b"", addr=None) -> None:
        addr = addr or self.client
        if addr is None:
            return
        self.seq += 1
        try:
            self.sock.sendto(P.pack(typ, self.n, self.seq, self.session, self.clock.now(),
                                    payload), addr)
        except OSError:
            pass

    def _on_tick(self, tick) -> None:
        if self.client is None or tick.t < self.clock.now() - 20 * self.period:
            return  # no client, or history worked off after a stall: not resent
        self.seq += 1
        pkt = P.pack_state(self.n, self.seq, self.session, tick.t, self.status(), self.ack,
                           tick.q, tick.qd, tick.wrench)
        if self.drop > 0 and self._rng.random() < self.drop:
            return
        out = [pkt]
        if self.reorder:
            if self._held_pkt is None:
                self._held_pkt = pkt
                return
            out, self._held_pkt = [pkt, self._held_pkt], None
        for p in out:
            try:
                self.sock.sendto(p, self.client)
            except OSError:
                pass

    # ---- receiving -----------------------------------------------------------------
    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            m = P.unpack(data)
        except Exception:  # noqa: BLE001 - a bad datagram is dropped
            return
        if m.type == P.HELLO:
            if m.session != self.client_session:
                self.client_seq = 0
            self.client, self.client_session = addr, m.session
            self.t_rx = self.clock.now()
            self.hb_lost = False
            self._send(P.WELCOME, P.WELCOME_BODY.pack(self.period, self.status()), addr)
            return
        if self.client is None or m.session != self.client_session:
            return  # say HELLO first
        if not P.seq_newer(m.seq, self.client_seq):
            return  # reordered or duplicated: dropped
        self.client_seq = m.seq
        self.client = addr
        self.t_rx = self.clock.now()
        self.hb_lost = False
        if m.type == P.ENABLE:
            on = bool(P.ENABLE_BODY.unpack(m.payload)[0])
            self.sim.set_enabled(on)
            self.enabled, self.held, self.refused = on, False, False
            self._send(P.ACK, P.ACK_BODY.pack(self.status(), m.seq))
        elif m.type == P.SERVO_JP:
            q = np.frombuffer(m.payload, dtype=">f8").astype(float)
            if not self.enabled or m.n_joints != self.n or not np.isfinite(q).all():
                self.refused = True
                why = "disabled" if not self.enabled else "bad setpoint"
                self._send(P.ERROR, f"SERVO_JP seq {m.seq} refused: {why}".encode())
                return
            self.sim.send_joint_command(q)
            self.held, self.refused, self.ack = False, False, m.seq
        elif m.type == P.HOLD:
            self.sim.hold()
            self.held = True
        elif m.type == P.BYE:
            self.sim.hold()
            self.held = True
            self.client = None

    def run(self, duration: float = 600.0) -> None:
        t_end = self.clock.now() + duration
        t_next = self.clock.now()
        ppid = os.getppid()
        t_parent = 0.0
        while True:
            now = self.clock.now()
            if now > t_end:
                break
            if now - t_parent > 0.5:
                t_parent = now
                if os.getppid() != ppid:
                    break  # the parent went away
            r, _, _ = select.select([self.sock], [], [], max(0.0, t_next - now))
            if r:
                while True:
                    try:
                        data, addr = self.sock.recvfrom(2048)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    self._handle(data, addr)
            now = self.clock.now()
            if now >= t_next:
                if (self.client is not None and self.enabled and not self.hb_lost
                        and now - self.t_rx > self.heartbeat_timeout):
                    self.sim.hold()  # robot-side safety: the client went silent
                    self.hb_lost = self.held = True
                self.sim.read_state()  # advances the simulation; ticks send STATE
                t_next += self.period
                if now - t_next > 10 * self.period:
                    t_next = now
        self.sock.close()


def main(argv: Optional[list[str]] = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--platform", default="irep")
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--reorder", action="store_true")
    ap.add_argument("--heartbeat-timeout", type=float, default=0.1)
    ap.add_argument("--duration", type=float, default=600.0)
    a = ap.parse_args(argv)
    srv = IrepServer(a.platform, a.host, a.port, stiffness=a.stiffness, seed=a.seed,
                     drop=a.drop, reorder=a.reorder, heartbeat_timeout=a.heartbeat_timeout)
    print(f"READY {srv.port}", flush=True)
    srv.run(a.duration)


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())

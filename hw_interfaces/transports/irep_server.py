"""A simulated arm behind the IREP UDP protocol: the "robot side", run as its own process.

    python -m hw_interfaces.transports.irep_server --port 49200 [--platform irep]
        [--stiffness 800] [--seed 0] [--drop 0.0] [--reorder] [--duration 600]
        [--heartbeat-timeout 0.1] [--client-timeout 1.0] [--log FILE]

It runs `hw_interfaces.SimBackend` for the platform on wall-clock time at the platform's
servo rate, answers the client datagrams of `irep_proto` and sends one STATE per control
tick to its one client. Robot-side safety: a client silent for `--heartbeat-timeout` s is
held (status HEARTBEAT_LOST); a new session comes up disabled and held.

One client at a time: a HELLO from anyone else is REFUSED while the client is alive (heard
from within `--client-timeout` s); a takeover needs the client to say BYE or to fall
silent for that long, and is logged. Datagrams from any other address, or with another
session token, or (keyed) a bad tag, are dropped and logged (rate-limited). The shared
key is read from the environment variable IREP_UDP_KEY (hex), never from the command
line, and is never logged. Events go to `--log FILE` (default stderr).

`--stiffness` (N/m) puts a uniform tissue on the platform's default scene (0 = none).
Fault knobs for tests: `--drop P` loses each STATE with probability P, `--reorder`
swaps every pair of STATE datagrams. Prints `READY <port>` once it listens; exits after
`--duration` s or when its parent process goes away.
"""
from __future__ import annotations

import argparse
import logging
import os
import select
import socket
import sys
from collections import Counter
from typing import Optional

import numpy as np

from ..errors import HardwareError
from . import irep_proto as P

log = logging.getLogger(__name__)

REFUSE_INTERVAL = 0.05  # s between two REFUSED answers (no reflector for a flood)
LOG_INTERVAL = 1.0  # s between two summaries of dropped datagrams


class UniformStiffness:
    """Tissue of one stiffness `k` (N/m) everywhere (the `stiffness_at` interface)."""

    def __init__(self, k: float) -> None:
        self.k = float(k)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return np.full(len(np.atleast_2d(uv)), self.k)


def _addr(a: tuple[str, int]) -> str:
    return f"{a[0]}:{a[1]}"


class IrepServer:
    """The server loop (see the module docstring); `run()` returns after `duration` s.

    `key`: the shared key (bytes, >= 16) of a keyed link, None for an unkeyed one.
    Counters: `n_rejected` (datagrams dropped: wrong address, token or tag, malformed),
    `n_refused` (HELLOs refused), `n_takeovers` (sessions that replaced a silent client).
    """

    def __init__(self, platform: str = "irep", host: str = "127.0.0.1", port: int = 0, *,
                 stiffness: float = 0.0, seed: int = 0, drop: float = 0.0,
                 reorder: bool = False, heartbeat_timeout: float = 0.1,
                 client_timeout: float = 1.0, key: "bytes | P.Key | None" = None) -> None:
        from robots import Scene, load_robot

        from ..clock import WallClock
        from ..platforms import PLATFORMS
        from ..sim import SimBackend

        self.key = P.shared_key(key)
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
        self.drop, self.reorder = float(drop), bool(reorder)
        self._rng = np.random.default_rng(seed + 1)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.client_timeout = float(client_timeout)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        # the session: one client, its address, both nonces, the token and the tag key
        self.client: Optional[tuple[str, int]] = None
        self.client_nonce = b""
        self.server_nonce = b""
        self.token = 0
        self._mac: Optional[P.Key] = None
        self.seq = 0
        self.client_seq = 0
        self.t_rx = 0.0
        self.enabled = False
        self.held = False
        self.hb_lost = False
        self.refused = False
        self.ack = 0
        self._held_pkt: Optional[bytes] = None
        self._previous: Optional[tuple[str, int]] = None  # the last client that said BYE
        self.n_rejected = 0
        self.n_refused = 0
        self.n_takeovers = 0
        self._seen: set[tuple[tuple[str, int], str]] = set()
        self._unlogged: Counter[str] = Counter()
        self._t_log = 0.0
        self._t_refuse = -np.inf

    # ---- sending -------------------------------------------------------------------
    def status(self) -> int:
        return ((P.ST_ENABLED if self.enabled else 0) | (P.ST_HELD if self.held else 0)
                | (P.ST_HEARTBEAT_LOST if self.hb_lost else 0) | (P.ST_REFUSED if self.refused else 0))

    def _send(self, typ: int, payload: bytes = b"", key: Optional[P.Key] = None) -> None:
        if self.client is None:
            return
        self.seq += 1
        try:
            self.sock.sendto(P.pack(typ, self.n, self.seq, self.token, self.clock.now(),
                                    payload, key or self._mac), self.client)
        except OSError:
            pass

    def _on_tick(self, tick) -> None:
        if self.client is None or tick.t < self.clock.now() - 20 * self.period:
            return  # no client, or history worked off after a stall: not resent
        self.seq += 1
        pkt = P.pack_state(self.n, self.seq, self.token, tick.t, self.status(), self.ack,
                           tick.q, tick.qd, tick.wrench, self._mac)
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

    # ---- the log -------------------------------------------------------------------
    def _drop(self, addr: tuple[str, int], why: str) -> None:
        """Count a dropped datagram; log the first of each (source, reason), then summaries."""
        self.n_rejected += 1
        if (addr, why) not in self._seen and len(self._seen) < 1024:
            self._seen.add((addr, why))
            log.warning("dropped a datagram from %s: %s", _addr(addr), why)
        else:
            self._unlogged[why] += 1

    def _flush_log(self, now: float) -> None:
        if now - self._t_log < LOG_INTERVAL:
            return
        if self._unlogged:
            log.warning("dropped %d more datagrams in the last %.1f s: %s",
                        sum(self._unlogged.values()), now - self._t_log,
                        ", ".join(f"{n} {why}" for why, n in self._unlogged.most_common()))
            self._unlogged.clear()
        self._t_log = now

    # ---- the session ---------------------------------------------------------------
    def _refuse(self, addr: tuple[str, int], nonce: bytes, reason: int, text: str) -> None:
        self.n_refused += 1
        self._drop(addr, f"HELLO refused: {text}")
        now = self.clock.now()
        if now - self._t_refuse < REFUSE_INTERVAL:
            return
        self._t_refuse = now
        try:
            self.sock.sendto(P.pack_refused(self.n, 0, now, nonce, reason, text), addr)
        except OSError:
            pass

    def _hello(self, m: P.Message, data: bytes, addr: tuple[str, int]) -> None:
        nonce = P.HELLO_BODY.unpack(m.payload)[0]
        tagged = bool(m.flags & P.F_AUTH)
        if self.key is not None and not tagged:
            return self._refuse(addr, nonce, P.R_KEY_REQUIRED, "this server requires the "
                                f"shared key: pass key= or set {P.KEY_ENV} on the client")
        if self.key is not None and not P.verify(data, self.key):
            return self._refuse(addr, nonce, P.R_BAD_KEY, "authentication failed: the "
                                "client's shared key is not the server's")
        if self.key is None and tagged:
            return self._refuse(addr, nonce, P.R_NO_KEY, "this server has no shared key: "
                                f"start it with {P.KEY_ENV} set, or connect without a key")
        now = self.clock.now()
        if self.client is not None and addr == self.client and nonce == self.client_nonce:
            # the client itself again (its WELCOME was lost, or it heard nothing for a while)
            self.t_rx = now
            return self._welcome()
        silent = now - self.t_rx
        if self.client is not None and silent <= self.client_timeout:
            return self._refuse(addr, nonce, P.R_BUSY, "busy: another client has the arm (a "
                                "takeover needs it to say BYE or to be silent for "
                                f"{self.client_timeout:g} s)")
        self.sim.set_enabled(False)  # a new session starts disabled and held
        if self.client is not None:
            self.n_takeovers += 1
            log.warning("takeover: client %s replaces %s, silent for %.2f s (client timeout "
                        "%g s); the arm is disabled and held", _addr(addr), _addr(self.client),
                        silent, self.client_timeout)
        elif self._previous is not None:
            log.info("client %s connected (the previous client %s said BYE); the arm is "
                     "disabled and held", _addr(addr), _addr(self._previous))
        else:
            log.info("client %s connected; the arm is disabled and held", _addr(addr))
        self.client, self.client_nonce = addr, nonce
        self.server_nonce = P.new_nonce()
        self.token = P.session_token(nonce, self.server_nonce)
        self._mac = P.session_key(self.key, nonce, self.server_nonce) if self.key else None
        self.seq = self.client_seq = self.ack = 0
        self.t_rx = now
        self.enabled, self.held, self.hb_lost, self.refused = False, True, False, False
        self._held_pkt = None
        self._welcome()

    def _welcome(self) -> None:
        self._send(P.WELCOME, P.WELCOME_BODY.pack(self.period, self.status(), self.client_nonce,
                                                  self.server_nonce), self.key)

    # ---- receiving -----------------------------------------------------------------
    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            m = P.unpack(data)
        except HardwareError as e:
            return self._drop(addr, f"malformed ({e})")
        if m.type == P.HELLO:
            return self._hello(m, data, addr)
        if self.client is None or addr != self.client:
            return self._drop(addr, f"{P.NAMES[m.type]} from an address that has no session")
        if m.session != self.token:
            return self._drop(addr, f"{P.NAMES[m.type]} with another session token")
        if self._mac is not None and not P.verify(data, self._mac):
            return self._drop(addr, f"{P.NAMES[m.type]} with a bad tag")
        if not P.seq_newer(m.seq, self.client_seq):
            return  # reordered or duplicated: dropped
        self.client_seq = m.seq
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
            self.sim.set_enabled(False)
            self.enabled, self.held = False, True
            log.info("client %s said BYE; the arm is disabled and held, free for the next "
                     "client", _addr(addr))
            self._previous, self.client, self.token, self._mac = addr, None, 0, None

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
                self._flush_log(now)
        self.sock.close()


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog=f"The shared key (optional) is read from ${P.KEY_ENV} "
                                        "(hex, >= 16 bytes).")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--platform", default="irep")
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--reorder", action="store_true")
    ap.add_argument("--heartbeat-timeout", type=float, default=0.1)
    ap.add_argument("--client-timeout", type=float, default=1.0)
    ap.add_argument("--log", default=None, help="file for the session events (default stderr)")
    ap.add_argument("--duration", type=float, default=600.0)
    a = ap.parse_args(argv)
    handler = logging.FileHandler(a.log) if a.log else logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s irep_server: %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        key = P.key_from_env()
    except HardwareError as e:
        print(f"irep_server: {e}", file=sys.stderr)
        return 2
    srv = IrepServer(a.platform, a.host, a.port, stiffness=a.stiffness, seed=a.seed,
                     drop=a.drop, reorder=a.reorder, heartbeat_timeout=a.heartbeat_timeout,
                     client_timeout=a.client_timeout, key=key)
    log.info("listening on %s:%d (%s link)", a.host, srv.port,
             "keyed" if key is not None else "unkeyed")
    print(f"READY {srv.port}", flush=True)
    srv.run(a.duration)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())

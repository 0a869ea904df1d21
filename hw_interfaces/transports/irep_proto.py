"""The IREP UDP protocol (ours; documented in docs/transports.md), version 2.

Every datagram is a 30-byte header, `struct ">4sBBHHIQd"`, a payload and, on a keyed
link, a 16-byte tag:

    magic b"IREP" | version u8 = 2 | type u8 | n_joints u16 | flags u16 | seq u32 | session u64 | t f64
    | payload | tag (16 bytes, when flags & F_AUTH)

`seq` counts the sender's datagrams (from 1, per session); `session` is the session token
(0 in HELLO and REFUSED); `t` is the sender's clock (s). `flags` bit 0 (F_AUTH): the last
16 bytes are the first 16 bytes of HMAC-SHA256 over everything before them. Payloads
(big-endian; n = n_joints):

| type | name      | from   | payload                                   | meaning |
|-----:|-----------|--------|-------------------------------------------|---------|
| 1    | HELLO     | client | `">16s"` client nonce                     | ask for the arm; answered by WELCOME or REFUSED |
| 2    | HEARTBEAT | client | -                                         | "I am alive"; without one for `heartbeat_timeout` the server holds |
| 3    | ENABLE    | client | `">B"` on (1) / off (0)                   | brakes off / on; answered by ACK |
| 4    | SERVO_JP  | client | `">{n}d"` q (rad, m)                      | position setpoint for the next control tick |
| 5    | HOLD      | client | -                                         | stop where you are |
| 6    | BYE       | client | -                                         | disable, hold and free the arm for the next client |
| 16   | WELCOME   | server | `">dI16s16s"` period (s), status, client nonce (echoed), server nonce | the session is open; STATE follows |
| 17   | STATE     | server | `">II{n}d{n}d6d"` status, ack, q, qd, raw wrench | one per control tick |
| 18   | ACK       | server | `">II"` status, acked seq                 | answer to ENABLE |
| 19   | ERROR     | server | utf-8 text                                | a refused command |
| 20   | REFUSED   | server | `">16sB"` client nonce (echoed), reason, then utf-8 text | a HELLO that opens no session |

The session (one client at a time): the client draws a 16-byte nonce Nc for each `open()`
and says HELLO(Nc); the server draws a nonce Ns for each new session and answers
WELCOME(Nc, Ns). Both sides then put `session_token(Nc, Ns)` (64 bits) in every
datagram, and drop any datagram with another token or from another address: a third party
that saw neither nonce cannot complete the handshake nor speak in the session. A keyed
link (a shared key of >= 16 bytes on both sides) tags every datagram: HELLO and WELCOME
with the shared key, the rest with `session_key(key, Nc, Ns)`, so that datagrams of
another session, or forged by anyone who sees the traffic, fail the tag. The server
answers a HELLO it does not take with REFUSED (reason R_BUSY: another client is alive;
R_KEY_REQUIRED, R_NO_KEY, R_BAD_KEY: the two sides' keys do not match).

`status` bits: 1 ENABLED, 2 HELD, 4 HEARTBEAT_LOST, 8 REFUSED (the last command was
refused). `ack` is the seq of the last command applied. A receiver drops any datagram
whose seq is not newer than the last one of the same session (reordered, duplicated).
Version 1 (24-byte header, 32-bit sender session ids, no handshake) is not accepted.
"""
from __future__ import annotations

import functools
import hashlib
import hmac
import os
import secrets
import struct
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import SetupError
from .errors import ProtocolError

MAGIC = b"IREP"
VERSION = 2
HEADER = struct.Struct(">4sBBHHIQd")
F_AUTH = 1
TAG_SIZE = 16
NONCE_SIZE = 16
MIN_KEY_SIZE = 16
KEY_ENV = "IREP_UDP_KEY"  # hex of the shared key, read by connect() and the server's CLI

HELLO, HEARTBEAT, ENABLE, SERVO_JP, HOLD, BYE = 1, 2, 3, 4, 5, 6
WELCOME, STATE, ACK, ERROR, REFUSED = 16, 17, 18, 19, 20
NAMES = {HELLO: "HELLO", HEARTBEAT: "HEARTBEAT", ENABLE: "ENABLE", SERVO_JP: "SERVO_JP",
         HOLD: "HOLD", BYE: "BYE", WELCOME: "WELCOME", STATE: "STATE", ACK: "ACK",
         ERROR: "ERROR", REFUSED: "REFUSED"}

ST_ENABLED, ST_HELD, ST_HEARTBEAT_LOST, ST_REFUSED = 1, 2, 4, 8
R_BUSY, R_KEY_REQUIRED, R_NO_KEY, R_BAD_KEY = 1, 2, 3, 4

HELLO_BODY = struct.Struct(">16s")
WELCOME_BODY = struct.Struct(">dI16s16s")
REFUSED_HEAD = struct.Struct(">16sB")
ACK_BODY = struct.Struct(">II")
ENABLE_BODY = struct.Struct(">B")


class Key:
    """Key material (the shared key or a session key) that never shows in a repr or log.
    `tag(data)`: the first TAG_SIZE bytes of HMAC-SHA256(key, data), from a keyed state
    computed once (a copy per datagram costs about two thirds of a fresh `hmac.digest`)."""

    __slots__ = ("value", "_hmac")

    def __init__(self, value: bytes) -> None:
        self.value = bytes(value)
        self._hmac = hmac.new(self.value, digestmod=hashlib.sha256)

    def tag(self, data: bytes) -> bytes:
        h = self._hmac.copy()
        h.update(data)
        return h.digest()[:TAG_SIZE]

    def __repr__(self) -> str:
        return "Key(<hidden>)"


def shared_key(key: "bytes | Key | None") -> Optional[Key]:
    """Check a shared key given as bytes (None = an unkeyed link); SetupError if too short."""
    if key is None or isinstance(key, Key):
        return key
    if not isinstance(key, (bytes, bytearray)) or len(key) < MIN_KEY_SIZE:
        raise SetupError(f"the IREP shared key must be bytes of at least {MIN_KEY_SIZE} bytes "
                         "(e.g. secrets.token_bytes(32)); pass the same key to client and server")
    return Key(key)


def key_from_env(name: str = KEY_ENV) -> Optional[Key]:
    """The shared key from environment variable `name` (hex), None when it is unset or empty."""
    text = os.environ.get(name, "").strip()
    if not text:
        return None
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raise SetupError(f"{name} is not a hex string: set it to the shared key in hex, e.g. "
                         "python -c \"import secrets; print(secrets.token_hex(32))\"") from None
    if len(raw) < MIN_KEY_SIZE:
        raise SetupError(f"{name} holds {len(raw)} bytes, at least {MIN_KEY_SIZE} are needed "
                         "(32 hex digits or more)")
    return Key(raw)


def new_nonce() -> bytes:
    """A fresh 16-byte nonce from the OS's cryptographic generator."""
    return secrets.token_bytes(NONCE_SIZE)


def session_token(client_nonce: bytes, server_nonce: bytes) -> int:
    """The 64-bit session token both sides put in every datagram of the session (never 0)."""
    d = hashlib.sha256(b"IREP2 token" + client_nonce + server_nonce).digest()
    return int.from_bytes(d[:8], "big") or 1


def session_key(key: Key, client_nonce: bytes, server_nonce: bytes) -> Key:
    """The per-session tag key of a keyed link."""
    return Key(hmac.digest(key.value, b"IREP2 session" + client_nonce + server_nonce, "sha256"))


@functools.lru_cache(maxsize=8)
def state_body(n: int) -> struct.Struct:
    """Payload struct of a STATE datagram for `n` joints."""
    return struct.Struct(f">II{n}d{n}d6d")


@dataclass(frozen=True)
class Message:
    """A parsed datagram: header fields and the raw payload (the tag is not part of it)."""

    type: int
    n_joints: int
    seq: int
    session: int
    t: float
    payload: bytes
    flags: int = 0


def pack(type_: int, n_joints: int, seq: int, session: int, t: float, payload: bytes = b"",
         key: Optional[Key] = None) -> bytes:
    """One datagram; tagged with `key` (F_AUTH set) when one is given."""
    head = HEADER.pack(MAGIC, VERSION, type_, n_joints, F_AUTH if key is not None else 0,
                       seq & 0xFFFFFFFF, session, t)
    if key is None:
        return head + payload
    body = head + payload
    return body + key.tag(body)


def verify(data: bytes, key: Key) -> bool:
    """`data` carries F_AUTH and a tag that `key` produced."""
    if len(data) < HEADER.size + TAG_SIZE or not data[9] & F_AUTH:  # data[8:10]: flags
        return False
    return hmac.compare_digest(key.tag(data[:-TAG_SIZE]), data[-TAG_SIZE:])


_SIZES = {HELLO: HELLO_BODY.size, ENABLE: ENABLE_BODY.size, WELCOME: WELCOME_BODY.size,
          ACK: ACK_BODY.size}


def unpack(data: bytes) -> Message:
    """Parse a datagram (the tag is stripped, not checked: see `verify`); ProtocolError
    when the magic, version, type or size is wrong."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"IREP datagram of {len(data)} bytes is shorter than the header")
    magic, ver, typ, n, flags, seq, session, t = HEADER.unpack_from(data)
    if magic != MAGIC or ver != VERSION:
        raise ProtocolError(f"not an IREP v{VERSION} datagram (magic {magic!r}, version {ver})")
    if typ not in NAMES:
        raise ProtocolError(f"unknown IREP message type {typ}")
    end = len(data) - (TAG_SIZE if flags & F_AUTH else 0)
    if end < HEADER.size:
        raise ProtocolError("IREP datagram flagged as tagged is too short for its tag")
    payload = data[HEADER.size:end]
    if typ == SERVO_JP:
        want: Optional[int] = 8 * n
    elif typ == STATE:
        want = state_body(n).size
    elif typ in (ERROR, REFUSED):
        want = None
        if typ == REFUSED and len(payload) < REFUSED_HEAD.size:
            raise ProtocolError(f"IREP REFUSED payload has {len(payload)} bytes, expected "
                                f">= {REFUSED_HEAD.size}")
    else:
        want = _SIZES.get(typ, 0)
    if want is not None and len(payload) != want:
        raise ProtocolError(f"IREP {NAMES[typ]} payload has {len(payload)} bytes, expected {want}")
    return Message(typ, n, seq, session, t, payload, flags)


def pack_state(n: int, seq: int, session: int, t: float, status: int, ack: int,
               q: np.ndarray, qd: np.ndarray, wrench: np.ndarray,
               key: Optional[Key] = None) -> bytes:
    body = state_body(n).pack(status, ack & 0xFFFFFFFF, *np.concatenate([q, qd, wrench]).tolist())
    return pack(STATE, n, seq, session, t, body, key)


def unpack_state(m: Message) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """(status, ack, q, qd, wrench) of a STATE message."""
    v = state_body(m.n_joints).unpack(m.payload)
    arr = np.array(v[2:], dtype=float)
    n = m.n_joints
    return v[0], v[1], arr[:n], arr[n:2 * n], arr[2 * n:]


def pack_refused(n: int, seq: int, t: float, client_nonce: bytes, reason: int, text: str) -> bytes:
    """A REFUSED answer to the HELLO that carried `client_nonce` (never tagged)."""
    return pack(REFUSED, n, seq, 0, t, REFUSED_HEAD.pack(client_nonce, reason)
                + text.encode("utf-8")[:200])


def unpack_refused(m: Message) -> tuple[bytes, int, str]:
    """(client nonce, reason, text) of a REFUSED message."""
    nonce, reason = REFUSED_HEAD.unpack_from(m.payload)
    return nonce, reason, m.payload[REFUSED_HEAD.size:].decode("utf-8", "replace")


def seq_newer(seq: int, last: int) -> bool:
    """uint32 `seq` comes after `last` (wrap-around aware)."""
    d = (seq - last) & 0xFFFFFFFF
    return 0 < d < 0x80000000

"""The IREP UDP protocol (ours; documented in docs/transports.md), version 1.

Every datagram is a 24-byte header, `struct ">4sBBHIId"`, then a payload:

    magic b"IREP" | version u8 = 1 | type u8 | n_joints u16 | seq u32 | session u32 | t f64

`seq` counts the sender's datagrams (from 1, per session); `session` is a random id the
sender draws when it starts (a new server session = the server restarted); `t` is the
sender's clock (s). Payloads (big-endian; n = n_joints):

| type | name      | from   | payload                                   | meaning |
|-----:|-----------|--------|-------------------------------------------|---------|
| 1    | HELLO     | client | -                                         | register this address; server answers WELCOME and streams STATE to it |
| 2    | HEARTBEAT | client | -                                         | "I am alive"; without one for `heartbeat_timeout` the server holds |
| 3    | ENABLE    | client | `">B"` on (1) / off (0)                   | brakes off / on; answered by ACK |
| 4    | SERVO_JP  | client | `">{n}d"` q (rad, m)                      | position setpoint for the next control tick |
| 5    | HOLD      | client | -                                         | stop where you are |
| 6    | BYE       | client | -                                         | forget this client (and hold) |
| 16   | WELCOME   | server | `">dI"` period (s), status                | answer to HELLO |
| 17   | STATE     | server | `">II{n}d{n}d6d"` status, ack, q, qd, raw wrench | one per control tick |
| 18   | ACK       | server | `">II"` status, acked seq                 | answer to ENABLE |
| 19   | ERROR     | server | utf-8 text                                | a refused command |

`status` bits: 1 ENABLED, 2 HELD, 4 HEARTBEAT_LOST, 8 REFUSED (the last command was
refused). `ack` is the seq of the last command applied. A receiver drops any datagram
whose seq is not newer than the last one of the same session (reordered, duplicated).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .errors import ProtocolError

MAGIC = b"IREP"
VERSION = 1
HEADER = struct.Struct(">4sBBHIId")

HELLO, HEARTBEAT, ENABLE, SERVO_JP, HOLD, BYE = 1, 2, 3, 4, 5, 6
WELCOME, STATE, ACK, ERROR = 16, 17, 18, 19
NAMES = {HELLO: "HELLO", HEARTBEAT: "HEARTBEAT", ENABLE: "ENABLE", SERVO_JP: "SERVO_JP",
         HOLD: "HOLD", BYE: "BYE", WELCOME: "WELCOME", STATE: "STATE", ACK: "ACK",
         ERROR: "ERROR"}

ST_ENABLED, ST_HELD, ST_HEARTBEAT_LOST, ST_REFUSED = 1, 2, 4, 8

WELCOME_BODY = struct.Struct(">dI")
ACK_BODY = struct.Struct(">II")
ENABLE_BODY = struct.Struct(">B")


def state_body(n: int) -> struct.Struct:
    """Payload struct of a STATE datagram for `n` joints."""
    return struct.Struct(f">II{n}d{n}d6d")


@dataclass(frozen=True)
class Message:
    """A parsed datagram: header fields and the raw payload."""

    type: int
    n_joints: int
    seq: int
    session: int
    t: float
    payload: bytes


def pack(type_: int, n_joints: int, seq: int, session: int, t: float, payload: bytes = b"") -> bytes:
    return HEADER.pack(MAGIC, VERSION, type_, n_joints, seq & 0xFFFFFFFF, session, t) + payload


def unpack(data: bytes) -> Message:
    """Parse a datagram; ProtocolError when the magic, version, type or size is wrong."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"IREP datagram of {len(data)} bytes is shorter than the header")
    magic, ver, typ, n, seq, session, t = HEADER.unpack_from(data)
    if magic != MAGIC or ver != VERSION:
        raise ProtocolError(f"not an IREP v{VERSION} datagram (magic {magic!r}, version {ver})")
    if typ not in NAMES:
        raise ProtocolError(f"unknown IREP message type {typ}")
    payload = data[HEADER.size:]
    want = {ENABLE: ENABLE_BODY.size, SERVO_JP: 8 * n, WELCOME: WELCOME_BODY.size,
            STATE: state_body(n).size, ACK: ACK_BODY.size}.get(typ)
    if want is None and typ != ERROR:
        want = 0
    if want is not None and len(payload) != want:
        raise ProtocolError(f"IREP {NAMES[typ]} payload has {len(payload)} bytes, expected {want}")
    return Message(typ, n, seq, session, t, payload)


def pack_state(n: int, seq: int, session: int, t: float, status: int, ack: int,
               q: np.ndarray, qd: np.ndarray, wrench: np.ndarray) -> bytes:
    body = state_body(n).pack(status, ack & 0xFFFFFFFF, *np.concatenate([q, qd, wrench]).tolist())
    return pack(STATE, n, seq, session, t, body)


def unpack_state(m: Message) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """(status, ack, q, qd, wrench) of a STATE message."""
    v = state_body(m.n_joints).unpack(m.payload)
    arr = np.array(v[2:], dtype=float)
    n = m.n_joints
    return v[0], v[1], arr[:n], arr[n:2 * n], arr[2 * n:]


def seq_newer(seq: int, last: int) -> bool:
    """uint32 `seq` comes after `last` (wrap-around aware)."""
    d = (seq - last) & 0xFFFFFFFF
    return 0 < d < 0x80000000

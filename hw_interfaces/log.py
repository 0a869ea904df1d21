"""MCAP logs of every command, reading and safety event, and a reader back to numpy.

Writing: JSON messages on JSON-schema'd channels (schema encoding "jsonschema", message
encoding "json"), which Foxglove Studio opens directly (poses use the
`foxglove.PoseInFrame` schema, so the 3-D panel shows the tip). Messages are queued by
the caller and written by a background thread, grouped in chunks; a chunk is finished and
the file flushed every `flush_messages` messages (64) or `flush_interval` seconds of wall
time (whichever first), on every safety stop and on close, so a crash (even SIGKILL)
loses at most the chunk in progress and what was queued behind it (~0.1 s).

Topics (arm = "UR5", "PSM1", "IREP"): /arm/measured_js, /arm/measured_cp,
/arm/measured_cf, /arm/servo_jp (commands), /arm/safety (stops), /arm/operating_state.
Every message carries `t` (the backend clock, s) and `timestamp` {sec, nsec} (wall).

Reading: `read_log(path)` returns {topic: {field: np.ndarray}} with nested fields
flattened by dots ("pose.position.x"); it reads every complete record of a truncated
file (no footer, a half-written chunk at the end) and raises `LogFormatError` for a
file that is not MCAP.
"""
from __future__ import annotations

import io
import json
import queue
import threading
import time
from pathlib import Path
from typing import Any, Union

import numpy as np
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .errors import LogFormatError

MCAP_MAGIC = b"\x89MCAP0\r\n"

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_NUMS = {"type": "array", "items": {"type": "number"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "palpate.JointState": {"title": "palpate.JointState", "type": "object", "properties": {
        "timestamp": _TIME, "t": {"type": "number"},
        "name": {"type": "array", "items": {"type": "string"}},
        "position": _NUMS, "velocity": _NUMS}},
    "foxglove.PoseInFrame": {"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "t": {"type": "number"},
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}}},
    "palpate.Wrench": {"title": "palpate.Wrench", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "t": {"type": "number"},
        "force": _VEC3, "torque": _VEC3, "raw": _NUMS}},
    "palpate.JointCommand": {"title": "palpate.JointCommand", "type": "object", "properties": {
        "timestamp": _TIME, "t": {"type": "number"}, "position": _NUMS,
        "source": {"type": "string"}}},
    "palpate.SafetyEvent": {"title": "palpate.SafetyEvent", "type": "object", "properties": {
        "timestamp": _TIME, "t": {"type": "number"}, "cause": {"type": "string"},
        "message": {"type": "string"}, "state": {"type": "string"}}},
    "palpate.OperatingState": {"title": "palpate.OperatingState", "type": "object", "properties": {
        "timestamp": _TIME, "t": {"type": "number"}, "state": {"type": "string"},
        "is_homed": {"type": "boolean"}, "is_busy": {"type": "boolean"}}},
}

_COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}


class McapLog:
    """An MCAP file written incrementally (see the module docstring).

    `write` only queues the message: a writer thread encodes it, adds it to the chunk
    and flushes, so logging costs the servo loop a queue put (~1 us), not a JSON
    encoding. `flush` and `close` wait for the queue to drain. `compression`: "none"
    (default: cheapest per chunk), "lz4" or "zstd".
    """

    def __init__(self, path: Union[str, Path], *, flush_messages: int = 64,
                 flush_interval: float = 0.1, compression: str = "none") -> None:
        if compression not in _COMPRESSION:
            raise LogFormatError(f"unknown compression {compression!r}; use one of "
                                 f"{sorted(_COMPRESSION)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=1 << 30,
                              compression=_COMPRESSION[compression])
        self._writer.start(profile="", library="palpate-hw_interfaces")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._epoch_ns = time.time_ns()
        self.flush_messages = int(flush_messages)
        self.flush_interval = float(flush_interval)
        self._pending = 0
        self._last_flush = time.perf_counter()
        self.n_messages = 0
        self.n_flushed = 0
        self.closed = False
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f"mcap-writer {self.path.name}",
                                        daemon=True)
        self._thread.start()

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self._writer.register_schema(
                    name=schema, encoding="jsonschema",
                    data=json.dumps(SCHEMAS[schema]).encode())
                self._schemas[schema] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, schema: str, t: float, payload: dict[str, Any]) -> None:
        """Log one message: `payload` plus `t` (clock time, s) and a wall `timestamp`.
        The payload must not be modified afterwards (it is encoded later)."""
        if self.closed:
            return
        self._queue.put((topic, schema, t, payload))
        self.n_messages += 1

    def _run(self) -> None:
        """The writer thread: encode, add, flush by count or age; a threading.Event in
        the queue is a flush request, None the end."""
        while True:
            try:
                item = self._queue.get(timeout=self.flush_interval)
            except queue.Empty:
                item = _TICK
            if item is None:
                return
            if isinstance(item, threading.Event):
                self._flush_now()
                item.set()
                continue
            if item is not _TICK:
                topic, schema, t, payload = item
                ns = self._epoch_ns + int(round(t * 1e9))
                payload["t"] = t
                payload["timestamp"] = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
                data = json.dumps(payload, separators=(",", ":"), check_circular=False).encode()
                self._writer.add_message(channel_id=self._channel(topic, schema), log_time=ns,
                                         publish_time=ns, data=data)
                self._pending += 1
            if self._pending and (self._pending >= self.flush_messages
                                  or time.perf_counter() - self._last_flush > self.flush_interval):
                self._flush_now()

    def _flush_now(self) -> None:
        self._writer.flush()  # finishes the chunk and flushes the stream
        self._file.flush()
        self.n_flushed += self._pending
        self._pending = 0
        self._last_flush = time.perf_counter()

    def flush(self, timeout: float = 10.0) -> None:
        """Write every queued message, finish the chunk, push it to the operating system."""
        if self.closed or not self._thread.is_alive():
            return
        done = threading.Event()
        self._queue.put(done)
        done.wait(timeout)

    def close(self) -> None:
        """Write what is queued, the summary and the footer; close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(None)
        self._thread.join()
        self._writer.finish()
        self._file.close()
        self.n_flushed = self.n_messages


_TICK = object()   # the writer thread's "no message, check the flush age" marker


class Log(dict):
    """What `read_log` returns: {topic: {field: array}}, plus `complete` (the file had
    its footer), `n_messages` and `schemas` ({topic: schema name})."""

    complete: bool = False
    n_messages: int = 0
    schemas: dict[str, str]


def _flatten(obj: dict[str, Any], prefix: str, out: dict[str, Any]) -> None:
    for k, v in obj.items():
        key = prefix + k
        if isinstance(v, dict):
            _flatten(v, key + ".", out)
        else:
            out[key] = v


def _complete_prefix(data: bytes) -> tuple[int, bool]:
    """Byte length of the complete records at the start of `data`, and footer seen."""
    off = end = len(MCAP_MAGIC)
    n = len(data)
    while off + 9 <= n:
        op = data[off]
        length = int.from_bytes(data[off + 1:off + 9], "little")
        if off + 9 + length > n:
            break
        off += 9 + length
        end = off
        if op == Opcode.FOOTER:
            return end, end + len(MCAP_MAGIC) <= n and data[end:end + 8] == MCAP_MAGIC
    return end, False


def read_log(path: Union[str, Path]) -> Log:
    """Read an MCAP log written by `McapLog` (or any JSON-encoded MCAP) into numpy.

    Returns {topic: {field: array (N, ...)}} with `t` and `log_time` (ns) per topic.
    A truncated file gives everything up to its last complete record (a chunk cut short
    or failing its CRC is dropped). Raises LogFormatError when the file is not MCAP.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: no such log file")
    data = path.read_bytes()
    if data[:len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise LogFormatError(f"{path}: not an MCAP file (it does not start with the MCAP "
                             f"magic bytes); pass a log written by hw_interfaces")
    end, complete = _complete_prefix(data)
    buf = data[:end + len(MCAP_MAGIC)] if complete else data[:end]
    reader = StreamReader(io.BytesIO(buf), validate_crcs=True)
    channels: dict[int, Channel] = {}
    rows: dict[str, list[dict[str, Any]]] = {}
    schema_names: dict[int, str] = {}
    topic_schema: dict[str, str] = {}
    n = 0
    try:
        for rec in reader.records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schema_names[rec.id] = rec.name
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or ch.message_encoding != "json":
                    continue
                flat: dict[str, Any] = {"log_time": rec.log_time}
                _flatten(json.loads(rec.data), "", flat)
                rows.setdefault(ch.topic, []).append(flat)
                topic_schema[ch.topic] = schema_names.get(ch.schema_id, "")
                n += 1
    except Exception:  # EndOfFile, CRC or decompression errors, a garbled record
        complete = False  # a damaged or partial record: keep what came before it
    out = Log()
    for topic, msgs in rows.items():
        keys = list(msgs[0].keys())
        cols: dict[str, np.ndarray] = {}
        for key in keys:
            vals = [m.get(key) for m in msgs]
            try:
                cols[key] = np.asarray(vals)
            except ValueError:
                cols[key] = np.asarray(vals, dtype=object)
        out[topic] = cols
    out.complete = complete
    out.n_messages = n
    out.schemas = topic_schema
    return out

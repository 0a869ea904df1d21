"""MCAP logs of every command, reading and safety event, and a reader back to numpy.

Writing: JSON messages on JSON-schema'd channels (schema encoding "jsonschema", message
encoding "json"), which Foxglove Studio opens directly (poses use the
`foxglove.PoseInFrame` schema, so the 3-D panel shows the tip). Messages are queued by
the caller and written by a background thread, grouped in chunks; a chunk is finished and
the file flushed every `flush_messages` messages (64) or `flush_interval` seconds of wall
time (whichever first), on every safety stop and on close, so a crash (even SIGKILL)
loses at most the chunk in progress and what was queued behind it (~0.1 s).

The servo loop logs four messages per control tick. They are queued as plain values
(`McapLog.write_values`; the tip pose as its 4x4 array, converted to position and
quaternion by Pinocchio on the writer thread) and encoded by the writer thread with fixed
templates (cheaper than json.dumps: the writer shares the interpreter lock with the servo
loop), then written by mcap's own Writer.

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
import math
import queue
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence, Union

import numpy as np
import pinocchio as pin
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

COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}


def pose_xyzquat(T: np.ndarray) -> list[float]:
    """[x, y, z (m), qx, qy, qz, qw] of a 4x4 pose array: its position and the unit
    quaternion of its rotation (Pinocchio's conversion, exact at half turns too)."""
    return pin.SE3ToXYZQUAT(pin.SE3(T)).tolist()


# ---- JSON templates of the per-tick messages (the writer thread's hot path) -----------
_FORMATS: dict[int, str] = {}


def _numbers(xs: Sequence[float]) -> str:
    """Comma-separated JSON numbers of a float sequence: 17 significant digits (reads back
    to the same double) with a decimal point (reads back as a float, not an int).
    `%#.17g` costs about a third of the shortest repr that json.dumps writes, and floats
    are most of a servo-loop message. Non-finite values (and sums that overflow) go
    through json, which spells them NaN / Infinity."""
    if not math.isfinite(sum(xs)):
        return json.dumps(list(xs), separators=(",", ":"))[1:-1]
    n = len(xs)
    fmt = _FORMATS.get(n)
    if fmt is None:
        fmt = _FORMATS[n] = ",".join(["%#.17g"] * n)
    return fmt % tuple(xs)


_JSON_TEXT: dict[Any, str] = {}


def _json_text(value: Union[str, tuple[str, ...]]) -> str:
    """JSON of a string or a tuple of strings (frame ids, joint names, sources: a few
    distinct values, encoded once)."""
    text = _JSON_TEXT.get(value)
    if text is None:
        text = _JSON_TEXT[value] = json.dumps(
            list(value) if isinstance(value, tuple) else value, separators=(",", ":"))
    return text


def _joint_state(names: Sequence[str], position: Sequence[float],
                 velocity: Sequence[float]) -> str:
    return (f'"name":{_json_text(tuple(names))},"position":[{_numbers(position)}],'
            f'"velocity":[{_numbers(velocity)}]')


def _pose_in_frame(frame_id: str, T: np.ndarray) -> str:
    """T: the 4x4 pose array (position m, orientation as a quaternion)."""
    x, y, z, qx, qy, qz, qw = _numbers(pose_xyzquat(T)).split(",")
    return (f'"frame_id":{_json_text(frame_id)},"pose":{{"position":{{"x":{x},"y":{y},"z":{z}}},'
            f'"orientation":{{"x":{qx},"y":{qy},"z":{qz},"w":{qw}}}}}')


def _wrench(frame_id: str, wrench: Sequence[float], raw: Sequence[float]) -> str:
    fx, fy, fz, tx, ty, tz = _numbers(wrench).split(",")
    return (f'"frame_id":{_json_text(frame_id)},"force":{{"x":{fx},"y":{fy},"z":{fz}}},'
            f'"torque":{{"x":{tx},"y":{ty},"z":{tz}}},"raw":[{_numbers(raw)}]')


def _joint_command(position: Sequence[float], source: str) -> str:
    return f'"position":[{_numbers(position)}],"source":{_json_text(source)}'


_TEMPLATES: dict[str, Callable[..., str]] = {
    "palpate.JointState": _joint_state, "foxglove.PoseInFrame": _pose_in_frame,
    "palpate.Wrench": _wrench, "palpate.JointCommand": _joint_command}


# ---- the file -----------------------------------------------------------------------
class McapLog:
    """An MCAP file written incrementally (see the module docstring).

    `write` and `write_values` only queue the message: a writer thread encodes it, adds
    it to the chunk and flushes, so logging costs the servo loop a queue put (~1 us).
    `flush` and `close` wait for the queue to drain. `compression`: "none" (default:
    cheapest per chunk), "lz4" or "zstd".
    """

    def __init__(self, path: Union[str, Path], *, flush_messages: int = 64,
                 flush_interval: float = 0.1, compression: str = "none") -> None:
        if compression not in COMPRESSIONS:
            raise LogFormatError(f"unknown compression {compression!r}; use one of "
                                 f"{sorted(COMPRESSIONS)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=1 << 30, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library="palpate-hw_interfaces")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._epoch_ns = time.time_ns()
        self._stamp_t: float = math.nan   # the time of the cached ',"t":..,"timestamp":..}'
        self._stamp = ""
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

    @property
    def writer_cpu_time(self) -> float:
        """CPU time (s) the writer thread has used so far, while the log is open (Linux;
        0.0 where there is no per-thread clock, or once closed): what logging costs
        beside the servo loop's own thread."""
        if not self._thread.is_alive():
            return 0.0
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(self._thread.ident))
        except (AttributeError, OSError, TypeError):
            return 0.0

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self._writer.register_schema(name=schema, encoding="jsonschema",
                                                   data=json.dumps(SCHEMAS[schema]).encode())
                self._schemas[schema] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, schema: str, t: float, payload: dict[str, Any]) -> None:
        """Log one message: `payload` plus `t` (clock time, s) and a wall `timestamp`.
        The payload must not be modified afterwards (it is encoded later)."""
        if self.closed:
            return
        self._queue.put((topic, schema, t, payload))
        self.n_messages += 1

    def write_values(self, topic: str, schema: str, t: float, *values: Any) -> None:
        """Log one message of a servo-loop schema from its values, in this order:

        - "palpate.JointState": names, position, velocity;
        - "foxglove.PoseInFrame": frame_id, the 4x4 pose array (encoded by the writer
          thread, so it must not change afterwards: the safety layer's cached `fk`);
        - "palpate.Wrench": frame_id, [f; tau] (6 floats), raw (6 floats);
        - "palpate.JointCommand": position, source.

        Other numbers as Python floats (`ndarray.tolist()`), not modified afterwards. The same
        JSON as `write` with the equivalent payload dict, at a fraction of the cost.
        """
        if self.closed:
            return
        self._queue.put((topic, schema, t, values))
        self.n_messages += 1

    def write_many(self, messages: list[tuple[str, str, float, tuple]]) -> None:
        """Several `write_values` messages, (topic, schema, t, values) each, in one queue
        item (a servo tick's readings: one handoff to the writer thread, not three)."""
        if self.closed:
            return
        self._queue.put(messages)
        self.n_messages += len(messages)

    def _encode(self, schema: str, t: float,
                fields: Union[dict[str, Any], tuple]) -> tuple[int, bytes]:
        """(log time ns, JSON bytes) of one queued message."""
        ns = self._epoch_ns + int(round(t * 1e9))
        sec, nsec = divmod(ns, 1_000_000_000)
        if isinstance(fields, tuple):
            if t != self._stamp_t:  # a tick's messages share their time
                self._stamp_t = t
                self._stamp = (f',"t":{_numbers((t,))},'
                               f'"timestamp":{{"sec":{sec},"nsec":{nsec}}}}}')
            return ns, f"{{{_TEMPLATES[schema](*fields)}{self._stamp}".encode()
        fields["t"] = t
        fields["timestamp"] = {"sec": sec, "nsec": nsec}
        return ns, json.dumps(fields, separators=(",", ":"), check_circular=False).encode()

    def _run(self) -> None:
        """The writer thread: encode, add, flush by count or age. Queue items: a message
        tuple, a list of them, a threading.Event (a flush request) or None (the end)."""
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
            if item is _TICK:
                messages = ()
            elif isinstance(item, list):
                messages = item
            else:
                messages = (item,)
            for topic, schema, t, fields in messages:
                ns, data = self._encode(schema, t, fields)
                self._writer.add_message(channel_id=self._channel(topic, schema), log_time=ns,
                                         data=data, publish_time=ns)
                self._pending += 1
                if self._pending >= self.flush_messages:
                    self._flush_now()
            if self._pending and time.perf_counter() - self._last_flush > self.flush_interval:
                self._flush_now()

    def _flush_now(self) -> None:
        self._writer.flush()   # finishes the chunk in progress and flushes the file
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

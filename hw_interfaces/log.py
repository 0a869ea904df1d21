"""MCAP logs of every command, reading and safety event, a streaming reader, and recovery
of a file cut short.

Writing (`McapLog`): protobuf messages with their schemas in the file (one
FileDescriptorSet per schema), Foxglove's well-known schemas where one fits
(`hw_interfaces.log_messages`), so Foxglove opens a log with no converter. Chunks are
zstd-compressed. Messages are queued by the caller and encoded and written by a
background thread; a chunk is finished and the file flushed every `flush_messages`
messages or `flush_interval` seconds of wall time (whichever first), on every safety stop
and on close, so a crash (even SIGKILL) loses at most the chunk in progress and what was
queued behind it (~0.1 s).

Topics (arm = "UR5", "PSM1", "IREP"; kind -> schema):

    /arm/measured_js       palpate.JointState     -> foxglove.JointStates
    /arm/measured_cp       foxglove.PoseInFrame   -> foxglove.PoseInFrame (tip in the base)
    /arm/measured_cf       palpate.Wrench         -> palpate.Wrench
    /arm/servo_jp          palpate.JointCommand   -> palpate.JointCommand (commands)
    /arm/safety            palpate.SafetyEvent    -> foxglove.Log (stops, recovery)
    /arm/operating_state   palpate.OperatingState -> palpate.OperatingState
    /arm/planned_path, /arm/executed_path   palpate.Path -> foxglove.SceneUpdate (`scene_path`)
    /palpation/stiffness   palpate.Grid           -> foxglove.Grid (`stiffness_grid`)
    /log                   palpate.Note           -> foxglove.Log (the log's own notes)

No message holds a NaN or an infinity: one whose numbers are not all finite is not written
(a note on /log says so, once per topic, and `n_dropped` counts them). Sensor readings
(joints, wrench) are stored rounded to float32 precision (`exact_readings=True` keeps
doubles); poses, commands and times are exact. Every message's log time (and its
`timestamp`) is the file's epoch (wall time at creation, in the "palpate" metadata record)
plus `t`, the backend clock (s), to the nanosecond.

Reading: `LogStream(path)` iterates the messages one chunk at a time (memory stays flat
however long the log); `read_log(path)` returns {topic: {field: np.ndarray}}. Both read
every complete record of a truncated file (no footer, a half-written chunk at the end)
and raise `LogFormatError` for a file that is not MCAP. Old logs with JSON channels read
the same way. `recover_log(src, dst)` rewrites what a cut file holds as a complete,
indexed MCAP (what `mcap recover` does), for tools that need the summary section.
"""
from __future__ import annotations

import io
import json
import math
import os
import queue
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Sequence, Union

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from .errors import LogFormatError
from .log_messages import SCHEMA_COLUMNS, Kind, SafetyEventKind, flatten, make_kinds, pose_xyzquat

__all__ = ["McapLog", "LogStream", "Log", "read_log", "recover_log", "pose_xyzquat", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"

COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}

#: name of the metadata record that holds the file's clock epoch
META = "palpate"
#: channel metadata key naming the record kind (hw_interfaces.log_messages)
KIND_KEY = "palpate_kind"

_GRID, _PATH, _NOTE = "palpate.Grid", "palpate.Path", "palpate.Note"
_PLANNED, _EXECUTED = (0.2, 0.8, 0.2, 1.0), (0.1, 0.45, 1.0, 1.0)   # path colours, RGBA


# ---- the file -----------------------------------------------------------------------
class McapLog:
    """An MCAP file written incrementally (see the module docstring).

    `write` and `write_values` only queue the message: a writer thread encodes it, adds
    it to the chunk and flushes, so logging costs the servo loop a queue put (~1 us).
    `flush` and `close` wait for the queue to drain. `compression`: "zstd" (default),
    "lz4" or "none". `exact_readings`: keep joint and wrench readings as doubles.
    `grid_interval` (s of the log's clock): stiffness grids closer in time than this to
    the one held replace it (a belief updated many times at one instant logs once).
    """

    def __init__(self, path: Union[str, Path], *, flush_messages: int = 1000,
                 flush_interval: float = 0.1, compression: str = "zstd",
                 exact_readings: bool = False, grid_interval: float = 0.05) -> None:
        if compression not in COMPRESSIONS:
            raise LogFormatError(f"unknown compression {compression!r}; use one of "
                                 f"{sorted(COMPRESSIONS)}")
        if not (flush_messages >= 1 and flush_interval > 0 and grid_interval >= 0):
            raise LogFormatError(f"flush_messages must be >= 1, flush_interval > 0 s and grid_interval "
                                 f">= 0 s; got {flush_messages!r}, {flush_interval!r}, {grid_interval!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._kinds: dict[str, Kind] = make_kinds(exact_readings)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=1 << 30, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library="palpate-hw_interfaces")
        self._epoch_ns = time.time_ns()
        self._writer.add_metadata(META, {"clock_epoch_ns": str(self._epoch_ns),
                                         "t": "log_time - clock_epoch_ns, s: the backend clock"})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_messages = int(flush_messages)
        self.flush_interval = float(flush_interval)
        self.grid_interval = float(grid_interval)
        self._held: dict[str, tuple[float, tuple]] = {}   # topic -> (first t, the latest grid)
        self._paths: dict[str, int] = {}                  # topic -> entities kept so far
        self._pending = 0
        self._last_flush = time.perf_counter()
        self.n_messages = 0
        self.n_flushed = 0
        self.n_dropped: dict[str, int] = {}   # topic -> messages not written (a number not finite)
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

    # -- queueing (the caller's thread)
    def _kind(self, kind: str) -> Kind:
        k = self._kinds.get(kind)
        if k is None:
            raise LogFormatError(f"unknown log record kind {kind!r}; use one of {sorted(self._kinds)}")
        return k

    def write(self, topic: str, kind: str, t: float, payload: dict[str, Any]) -> None:
        """Log one message of `kind` (module docstring) at clock time `t` (s) from a payload
        dict with the kind's fields, e.g. {"state", "is_homed", "is_busy"} for
        "palpate.OperatingState", {"cause", "message", "state"} for "palpate.SafetyEvent"."""
        k = self._kind(kind)
        try:
            values = k.values(payload)
        except KeyError as e:
            raise LogFormatError(f"a {kind} payload needs the field {e.args[0]!r}; it has "
                                 f"{sorted(payload)}") from None
        if isinstance(k, SafetyEventKind):
            k.check(values)
        self.write_values(topic, kind, t, *values)

    def write_values(self, topic: str, kind: str, t: float, *values: Any) -> None:
        """Log one message of a servo-loop kind from its values, in this order:

        - "palpate.JointState": names, position, velocity;
        - "foxglove.PoseInFrame": frame_id, the 4x4 pose array (encoded by the writer
          thread, so it must not change afterwards: the safety layer's cached `fk`);
        - "palpate.Wrench": frame_id, [f; tau] (6 floats), raw (6 floats);
        - "palpate.JointCommand": position, source.

        Other numbers as Python floats (`ndarray.tolist()`), not modified afterwards.
        Raises LogFormatError for an unknown kind (a message that cannot be encoded later
        is not written, and noted on /log)."""
        if self.closed:
            return
        if kind not in self._kinds:
            self._kind(kind)
        self._queue.put((topic, kind, t, values))
        self.n_messages += 1

    def write_many(self, messages: list[tuple[str, str, float, tuple]]) -> None:
        """Several `write_values` messages, (topic, kind, t, values) each, in one queue
        item (a servo tick's readings: one handoff to the writer thread, not three)."""
        if self.closed:
            return
        for m in messages:
            if m[1] not in self._kinds:
                self._kind(m[1])
        self._queue.put(messages)
        self.n_messages += len(messages)

    def stiffness_grid(self, t: float, x: np.ndarray, y: np.ndarray, stiffness: np.ndarray,
                       sd: Optional[np.ndarray] = None, *, topic: str = "/palpation/stiffness",
                       frame_id: str = "chart") -> None:
        """Log a stiffness map as a foxglove.Grid: `stiffness` (and its `sd`), N/m, shape
        (ny, nx) over the evenly spaced chart nodes `x` (nx,) and `y` (ny,) (m, the organ's
        surface chart, frame `frame_id`). Copied now; grids within `grid_interval` of the
        one held replace it. Raises LogFormatError for shapes that do not match or nodes
        that are not evenly spaced."""
        if self.closed:
            return
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        maps = {"stiffness": stiffness} if sd is None else {"stiffness": stiffness, "sd": sd}
        for name, v in maps.items():
            if np.shape(v) != (len(y), len(x)):
                raise LogFormatError(f"stiffness grid: {name} has shape {np.shape(v)}, the nodes "
                                     f"give (ny, nx) = ({len(y)}, {len(x)})")
        spacing = []
        for name, nodes in (("x", x), ("y", y)):
            d = np.diff(nodes)
            if len(nodes) < 2 or not np.all(d > 0) or np.ptp(d) > 1e-3 * d.mean():
                raise LogFormatError(f"stiffness grid: the {name} nodes must be 2 or more, "
                                     "increasing and evenly spaced (a rectangular chart grid)")
            spacing.append(float(d.mean()))
        data = np.stack([np.asarray(v, "<f4") for v in maps.values()], axis=-1).tobytes()
        values = (frame_id, (float(x[0]), float(y[0])), tuple(spacing), len(x), tuple(maps), data)
        self._queue.put((topic, _GRID, t, values))
        self.n_messages += 1

    def scene_path(self, t: float, topic: str, points: np.ndarray, frame_id: str, *,
                   keep: bool = False, spacing: float = 2e-4, thickness: float = 1e-3,
                   color: Optional[tuple[float, float, float, float]] = None) -> None:
        """Log a polyline (points (N, 3), m, in `frame_id`) as a foxglove.SceneUpdate line
        strip on `topic`. keep=False: it replaces the topic's previous one (a plan);
        keep=True: a new entity, all of them stay (what was executed). Points closer than
        `spacing` (m) along the line to the last kept one are thinned out (ends kept).
        Colour: green for a plan, blue for kept paths, unless given (RGBA, 0..1)."""
        if self.closed:
            return
        p = np.array(points, dtype=float).reshape(-1, 3)
        if len(p) > 2 and spacing > 0:
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            kept = [0]
            while (j := int(np.searchsorted(s, s[kept[-1]] + spacing))) < len(p) - 1:
                kept.append(j)
            p = p[kept + [len(p) - 1]]
        if keep:
            n = self._paths[topic] = self._paths.get(topic, 0) + 1
            entity = f"{n}"
        else:
            entity = "plan"
        rgba = color if color is not None else (_EXECUTED if keep else _PLANNED)
        self._queue.put((topic, _PATH, t, (frame_id, entity, p, tuple(rgba), float(thickness))))
        self.n_messages += 1

    # -- the writer thread
    def _channel(self, topic: str, kind: Kind) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            schema = kind.message.DESCRIPTOR.full_name
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self._writer.register_schema(
                    name=schema, encoding="protobuf",
                    data=build_file_descriptor_set(kind.message).SerializeToString())
                self._schemas[schema] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="protobuf",
                                                schema_id=sid, metadata={KIND_KEY: kind.name})
            self._channels[topic] = cid
        return cid

    def _add(self, item: tuple) -> None:
        """Encode and add one message; hold a grid (see grid_interval); release held grids
        once the log's clock has passed their window."""
        topic, kind, t, values = item
        if kind == _GRID:
            held = self._held.get(topic)
            if held is not None and t - held[0] < self.grid_interval:
                self._held[topic] = (held[0], item)
                return
            if held is not None:
                self._encode_add(held[1])
            self._held[topic] = (t, item)
            return
        self._encode_add(item)
        if self._held:
            for top, (t0, it) in list(self._held.items()):
                if t - t0 >= self.grid_interval:
                    del self._held[top]
                    self._encode_add(it)

    def _release_held(self) -> None:
        for it in [it for _, it in self._held.values()]:
            self._encode_add(it)
        self._held.clear()

    def _encode_add(self, item: tuple) -> None:
        topic, kind, t, values = item
        k = self._kinds[kind]
        data, why = None, "held a number that is not finite (NaN or infinity)"
        if math.isfinite(t):
            ns = self._epoch_ns + int(round(t * 1e9))
            try:
                data = k.encode(ns, *values)
            except (TypeError, ValueError, AttributeError) as e:   # values of the wrong form
                why = f"could not be encoded as {k.message.DESCRIPTOR.full_name} ({e})"
        if data is None:
            self._dropped(topic, t, why)
            return
        self._writer.add_message(channel_id=self._channel(topic, k), log_time=ns, data=data,
                                 publish_time=ns)
        self._pending += 1
        if self._pending >= self.flush_messages:
            self._flush_now()

    def _dropped(self, topic: str, t: float, why: str) -> None:
        n = self.n_dropped[topic] = self.n_dropped.get(topic, 0) + 1
        if n == 1 and topic != "/log":
            when = f"t={t:.4f} s" if math.isfinite(t) else f"t={t}"
            self._encode_add(("/log", _NOTE, t if math.isfinite(t) else 0.0, (
                "WARNING", "hw_interfaces.log",
                f"{topic}: a message at {when} {why} and was not written; later ones on this "
                "topic are counted, not noted")))

    def _run(self) -> None:
        """The writer thread: encode, add, flush by count or age. Queue items: a message
        tuple, a list of them, a threading.Event (a flush request) or None (the end)."""
        while True:
            try:
                item = self._queue.get(timeout=self.flush_interval)
            except queue.Empty:
                item = _TICK
            if item is None:
                self._release_held()
                return
            if isinstance(item, threading.Event):
                self._release_held()
                self._flush_now()
                item.set()
                continue
            if item is _TICK:
                self._release_held()
            elif isinstance(item, list):
                for message in item:
                    self._add(message)
            else:
                self._add(item)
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
        """Write what is queued, the summary and the footer; close the file (idempotent).
        A note on /log counts the messages not written, per topic."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(None)
        self._thread.join()
        many = {k: n for k, n in self.n_dropped.items() if n > 1 and k != "/log"}
        if many:
            t = (time.time_ns() - self._epoch_ns) * 1e-9
            self._encode_add(("/log", _NOTE, t, ("WARNING", "hw_interfaces.log", "messages not written: "
                              + ", ".join(f"{k} {n}" for k, n in many.items()))))
        self._writer.finish()
        self._file.close()
        self.n_flushed += self._pending
        self._pending = 0


_TICK = object()   # the writer thread's "no message, check the flush age" marker


# ---- reading ------------------------------------------------------------------------
@dataclass
class Topic:
    """A channel of a log as the reader sees it: topic, schema name, our record kind ("" for
    another writer's), message encoding, and `columns(data) -> dict` (None when the
    encoding cannot be decoded here)."""

    topic: str
    schema: str
    kind: str
    encoding: str
    columns: Optional[Callable[[bytes], dict[str, Any]]] = field(default=None, repr=False)


class LogStream:
    """The complete messages of an MCAP file in file order, read one record (a chunk at
    most) at a time: `for topic, msg in LogStream(path)` gives a `Topic` and the mcap
    Message record (`log_time` ns, `data`); `stream.t(msg.log_time)` is the backend clock
    (s); `topic.columns(msg.data)` decodes. Reading stops at the first incomplete or
    damaged record (a file cut short); `complete` then says whether the footer was reached.
    `position` / `size`: bytes read so far / in the file (a progress figure). Raises
    LogFormatError for a missing file or one that is not MCAP."""

    def __init__(self, path: Union[str, Path]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise LogFormatError(f"{self.path}: no such log file")
        with open(self.path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFormatError(f"{self.path}: not an MCAP file (it does not start with the MCAP "
                                 f"magic bytes); pass a log written by hw_interfaces")
        self.size = self.path.stat().st_size
        self.position = 0
        self.complete = False
        self.epoch_ns = 0
        self.topics: dict[int, Topic] = {}

    def t(self, log_time: int) -> float:
        """Backend clock time (s) of a log time (ns)."""
        return (log_time - self.epoch_ns) * 1e-9

    def records(self) -> Iterator[Any]:
        """Every complete record (Schema, Channel, Metadata, Message, Footer) in file order,
        chunks opened, index and summary records skipped; stops at the first record that
        is cut short or damaged (no exception)."""
        self.complete = False
        with open(self.path, "rb") as f:
            f.seek(len(MCAP_MAGIC))
            while True:
                head = f.read(_RECORD.size)
                if len(head) < _RECORD.size:
                    break
                op, length = _RECORD.unpack(head)
                body = f.read(length) if length <= self.size else b""
                if len(body) < length:
                    break
                try:
                    recs = _records(op, body)
                except Exception:  # noqa: BLE001 - CRC, decompression, a garbled record
                    break          # a damaged record: keep what came before it
                self.position = f.tell()
                yield from recs
                if op == Opcode.FOOTER:
                    self.complete = f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
                    break

    def __iter__(self) -> Iterator[tuple[Topic, Message]]:
        schemas: dict[int, Schema] = {}
        factory = DecoderFactory()
        epoch_known = False
        for rec in self.records():
            if isinstance(rec, Message):
                top = self.topics.get(rec.channel_id)
                if top is None:
                    continue
                if not epoch_known:    # a JSON log of old: its first message's `t` gives it
                    epoch_known = True
                    t = json.loads(rec.data).get("t") if top.encoding == "json" else None
                    if isinstance(t, (int, float)) and math.isfinite(t):
                        self.epoch_ns = rec.log_time - int(round(t * 1e9))
                yield top, rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                if rec.id not in self.topics:
                    self.topics[rec.id] = _topic(rec, schemas.get(rec.schema_id), factory)
            elif isinstance(rec, Metadata) and rec.name == META:
                self.epoch_ns = int(rec.metadata.get("clock_epoch_ns", 0))
                epoch_known = True


_RECORD = struct.Struct("<BQ")          # opcode, length
_MESSAGE = struct.Struct("<HIQQ")       # channel id, sequence, log time, publish time


def _records(op: int, body: bytes) -> Sequence[Any]:
    """The records a top-level record holds: a chunk's messages, schemas and channels; a
    Schema, Channel, Metadata, Message or Footer itself; nothing for the index and summary
    records (the reader needs none). Raises for a record that does not parse."""
    if op == Opcode.CHUNK:
        return _chunk_records(Chunk.read(ReadDataStream(io.BytesIO(body))))
    if op == Opcode.MESSAGE:
        return (Message.read(ReadDataStream(io.BytesIO(body)), len(body)),)
    cls = _TOP.get(op)
    return (cls.read(ReadDataStream(io.BytesIO(body))),) if cls is not None else ()


_TOP = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
        Opcode.FOOTER: Footer}


def _chunk_records(chunk: Chunk) -> list[Any]:
    """The records of a chunk (Message, Schema, Channel), all or none: raises for a chunk
    that fails its CRC or does not parse. mcap's own `breakup_chunk` reads a message field
    by field (~13 us); this unpacks each message header at once (~1 us), which is most of
    the time to stream a servo-rate log."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise LogFormatError(f"unknown chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogFormatError("a chunk fails its CRC")
    out: list[Any] = []
    off, n = 0, len(data)
    while off < n:
        op, length = _RECORD.unpack_from(data, off)
        off += 9
        if off + length > n:
            raise LogFormatError("a record runs past the end of its chunk")
        if op == Opcode.MESSAGE:
            cid, seq, log_time, publish_time = _MESSAGE.unpack_from(data, off)
            out.append(Message(channel_id=cid, sequence=seq, log_time=log_time,
                               publish_time=publish_time, data=data[off + 22:off + length]))
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            body = ReadDataStream(io.BytesIO(data[off:off + length]))
            out.append(Schema.read(body) if op == Opcode.SCHEMA else Channel.read(body))
        off += length
    return out


def _topic(ch: Channel, schema: Optional[Schema], factory: DecoderFactory) -> Topic:
    name = schema.name if schema is not None else ""
    kind = ch.metadata.get(KIND_KEY, "")
    top = Topic(ch.topic, name, kind, ch.message_encoding)
    if ch.message_encoding == "json":
        top.columns = _json_columns
    elif ch.message_encoding == "protobuf" and schema is not None:
        try:
            decode = factory.decoder_for("protobuf", schema)
        except Exception:  # noqa: BLE001 - a schema this protobuf cannot load: not decoded
            decode = None
        if decode is not None:
            view = _KIND_COLUMNS.get(kind) or SCHEMA_COLUMNS.get(name) or flatten
            top.columns = lambda data: view(decode(data))
    return top


_KIND_COLUMNS = {name: k.columns for name, k in make_kinds().items()}


def _json_columns(data: bytes) -> dict[str, Any]:
    """Flat fields of a JSON message (the logs this package wrote before protobuf)."""
    out: dict[str, Any] = {}
    _flatten_json(json.loads(data), "", out)
    return out


def _flatten_json(obj: dict[str, Any], prefix: str, out: dict[str, Any]) -> None:
    for k, v in obj.items():
        key = prefix + k
        if isinstance(v, dict):
            _flatten_json(v, key + ".", out)
        else:
            out[key] = v


class Log(dict):
    """What `read_log` returns: {topic: {field: array}}, plus `complete` (the file had
    its footer), `n_messages` and `schemas` ({topic: schema name})."""

    complete: bool = False
    n_messages: int = 0
    schemas: dict[str, str]


def _column(vals: list) -> np.ndarray:
    try:
        return np.asarray(vals)
    except ValueError:          # ragged (paths of different lengths)
        out = np.empty(len(vals), dtype=object)
        out[:] = [None] * len(vals)
        for i, v in enumerate(vals):
            out[i] = v
        return out


def read_log(path: Union[str, Path], topics: Optional[Sequence[str]] = None) -> Log:
    """Read an MCAP log (written by `McapLog`, or any protobuf or JSON MCAP) into numpy.

    Returns {topic: {field: array (N, ...)}} with `t` (backend clock, s) and `log_time`
    (ns) per topic, only `topics` when given. A truncated file gives everything up to its
    last complete record. Raises LogFormatError when the file is not MCAP."""
    stream = LogStream(path)
    want = None if topics is None else set(topics)
    rows: dict[str, dict[str, list]] = {}
    schemas: dict[str, str] = {}
    n = 0
    for top, msg in stream:
        if top.columns is None or (want is not None and top.topic not in want):
            continue
        row = {"log_time": msg.log_time, "t": stream.t(msg.log_time), **top.columns(msg.data)}
        cols = rows.get(top.topic)
        if cols is None:           # the first message's fields name the columns
            cols = rows[top.topic] = {k: [] for k in row}
            schemas[top.topic] = top.schema
        for k, col in cols.items():
            col.append(row.get(k))
        n += 1
    out = Log()
    for topic, cols in rows.items():
        out[topic] = {k: _column(v) for k, v in cols.items()}
    out.complete = stream.complete
    out.n_messages = n
    out.schemas = schemas
    return out


def recover_log(src: Union[str, Path], dst: Union[str, Path]) -> int:
    """Rewrite the complete records of `src` (a log cut short: no summary, no footer) as a
    complete, indexed MCAP file `dst` (zstd chunks), what `mcap recover` does. Returns the
    number of messages. Raises LogFormatError when `src` is not MCAP or `dst` is `src`;
    `dst` is written whole or not at all."""
    src, dst = Path(src), Path(dst)
    stream = LogStream(src)
    if dst.exists() and dst.resolve() == src.resolve():
        raise LogFormatError(f"{dst}: the recovered log must go to another file than {src}")
    tmp = dst.with_name(dst.name + ".part")
    n = 0
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="palpate-hw_interfaces recover_log")
            sids: dict[int, int] = {}
            cids: dict[int, int] = {}
            for rec in stream.records():
                if isinstance(rec, Schema) and rec.id not in sids:
                    sids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel) and rec.id not in cids:
                    cids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                      sids.get(rec.schema_id, 0), rec.metadata)
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, rec.metadata)
                elif isinstance(rec, Message) and rec.channel_id in cids:
                    w.add_message(cids[rec.channel_id], rec.log_time, rec.data, rec.publish_time,
                                  rec.sequence)
                    n += 1
            w.finish()
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)
    return n

"""The protobuf messages of the MCAP logs (`hw_interfaces.log`), one record kind each.

Foxglove's well-known schemas (foxglove-schemas-protobuf) where one fits, so that Foxglove
shows them without a converter: joint states as `foxglove.JointStates`, the tip pose as
`foxglove.PoseInFrame`, the stiffness estimate as `foxglove.Grid`, planned and executed
paths as `foxglove.SceneUpdate` line strips, safety events and the log's own notes as
`foxglove.Log`. Three of our own where Foxglove has none, built here from descriptors (no
generated code; every file carries its schemas as a FileDescriptorSet, so any protobuf
reader decodes them):

    message palpate.Wrench         { Timestamp timestamp; string frame_id;
                                     foxglove.Vector3 force, torque; repeated double raw; }
    message palpate.JointCommand   { Timestamp timestamp; repeated double position; string source; }
    message palpate.OperatingState { Timestamp timestamp; string state; bool is_homed, is_busy; }

A kind turns the values a caller queues into a message (`encode`; None when a number is not
finite: such a message is never written) and a decoded message back into flat fields
(`columns`, what `read_log` returns; nested fields joined by dots).
"""
from __future__ import annotations

import math
import struct
from typing import Any, Callable, Sequence

import numpy as np
import pinocchio as pin
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.timestamp_pb2 import Timestamp

from .errors import LogFormatError


# ---- our own messages ----------------------------------------------------------------
def _own_messages() -> dict[str, type]:
    """palpate.Wrench, palpate.JointCommand, palpate.OperatingState (module docstring),
    proto3, added to the default descriptor pool beside Foxglove's."""
    F = descriptor_pb2.FieldDescriptorProto
    f = descriptor_pb2.FileDescriptorProto(
        name="palpate/log.proto", package="palpate", syntax="proto3",
        dependency=[Timestamp.DESCRIPTOR.file.name, Vector3.DESCRIPTOR.file.name])
    kinds = {"double": F.TYPE_DOUBLE, "string": F.TYPE_STRING, "bool": F.TYPE_BOOL}
    specs = {
        "Wrench": [("timestamp", ".google.protobuf.Timestamp"), ("frame_id", "string"),
                   ("force", ".foxglove.Vector3"), ("torque", ".foxglove.Vector3"),
                   ("raw", "repeated double")],
        "JointCommand": [("timestamp", ".google.protobuf.Timestamp"),
                         ("position", "repeated double"), ("source", "string")],
        "OperatingState": [("timestamp", ".google.protobuf.Timestamp"), ("state", "string"),
                           ("is_homed", "bool"), ("is_busy", "bool")],
    }
    for name, fields in specs.items():
        m = f.message_type.add(name=name)
        for number, (fname, ftype) in enumerate(fields, start=1):
            repeated = ftype.startswith("repeated ")
            ftype = ftype.removeprefix("repeated ")
            fd = m.field.add(name=fname, number=number,
                             label=F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL)
            if ftype.startswith("."):
                fd.type, fd.type_name = F.TYPE_MESSAGE, ftype
            else:
                fd.type = kinds[ftype]
    pool = descriptor_pool.Default()
    pool.Add(f)
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"palpate.{name}"))
            for name in specs}


_OWN = _own_messages()
Wrench, JointCommand, OperatingState = _OWN["Wrench"], _OWN["JointCommand"], _OWN["OperatingState"]


# ---- helpers --------------------------------------------------------------------------
def finite(xs: Sequence[float]) -> bool:
    """True when every number of `xs` is finite (one sum on the fast path; a sum that
    overflows is checked number by number)."""
    if math.isfinite(sum(xs)):
        return True
    return all(math.isfinite(x) for x in xs)


_F32: dict[int, struct.Struct] = {}


def as_float32(xs: Sequence[float]) -> tuple[float, ...] | None:
    """`xs` rounded to the nearest float32 (a 24-bit mantissa: 6e-8 relative), or None when
    a value is not finite or too large for a float32. Sensor readings are stored so: the
    zeroed low bytes compress, and they are 100x finer than a joint encoder (a UR5's
    2^-19 turn, 1.2e-5 rad) or a force sensor's resolution (an ATI Nano17's 3 mN)."""
    s = _F32.get(len(xs))
    if s is None:
        s = _F32[len(xs)] = struct.Struct(f"<{len(xs)}f")
    try:
        out = s.unpack(s.pack(*xs))
    except OverflowError:
        return None
    return out if finite(out) else None


def readings(exact: bool, *seqs: Sequence[float]) -> tuple | None:
    """Sensor readings as stored: each sequence as it is (`exact`) or rounded to float32
    (`as_float32`); None when a value is not finite."""
    if exact:
        return seqs if all(finite(x) for x in seqs) else None
    out = tuple(as_float32(x) for x in seqs)
    return None if any(x is None for x in out) else out


def pose_xyzquat(T: np.ndarray) -> list[float]:
    """[x, y, z (m), qx, qy, qz, qw] of a 4x4 pose array: its position and the unit
    quaternion of its rotation (Pinocchio's conversion, exact at half turns too)."""
    return pin.SE3ToXYZQUAT(pin.SE3(T)).tolist()


def _stamp(m: Any, ns: int) -> None:
    m.timestamp.seconds, m.timestamp.nanos = divmod(ns, 1_000_000_000)


def flatten(m: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every field of a protobuf message (set or not, so rows line up) as {dotted name:
    value}: nested messages joined by dots, repeated scalars as lists, enums by name,
    repeated messages as lists of flat dicts. Timestamps are left out (`t` and
    `log_time` carry the time)."""
    out = {} if out is None else out
    for fd in m.DESCRIPTOR.fields:
        v = getattr(m, fd.name)
        key = prefix + fd.name
        if fd.type == FieldDescriptor.TYPE_MESSAGE:
            if fd.message_type.full_name == "google.protobuf.Timestamp":
                continue
            if fd.is_repeated:
                out[key] = [flatten(x) for x in v]
            else:
                flatten(v, key + ".", out)
        elif fd.type == FieldDescriptor.TYPE_ENUM:
            names = fd.enum_type.values_by_number
            out[key] = [names[x].name for x in v] if fd.is_repeated \
                else names[v].name if v in names else v
        else:
            out[key] = list(v) if fd.is_repeated else v
    return out


# ---- the kinds --------------------------------------------------------------------------
class Kind:
    """One record kind of the log: `name` (what callers pass), `message` (the protobuf
    class written), `encode(ns, *values) -> bytes | None`, `values(payload dict) -> tuple`
    (the `McapLog.write` form) and `columns(decoded message) -> dict`."""

    name: str = ""
    message: type = Log

    def encode(self, ns: int, *values: Any) -> bytes | None:
        raise NotImplementedError

    def values(self, payload: dict[str, Any]) -> tuple:
        raise LogFormatError(f"{self.name} records are not written from a payload dict; use "
                             "McapLog.stiffness_grid or McapLog.scene_path")

    def columns(self, m: Any) -> dict[str, Any]:
        return flatten(m)


class JointStateKind(Kind):
    """Joint readings as foxglove.JointStates. Values: names, position (rad or m),
    velocity; sensor readings, stored at float32 precision unless `exact`."""

    name, message = "palpate.JointState", JointStates

    def __init__(self, exact: bool = False) -> None:
        self.exact = exact

    def encode(self, ns: int, names: Sequence[str], position: Sequence[float],
               velocity: Sequence[float]) -> bytes | None:
        r = readings(self.exact, position, velocity)
        if r is None:
            return None
        position, velocity = r
        m = JointStates()
        _stamp(m, ns)
        for n, p, v in zip(names, position, velocity):
            j = m.joints.add()
            j.name, j.position, j.velocity = n, p, v
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        return tuple(payload["name"]), payload["position"], payload["velocity"]

    def columns(self, m: Any) -> dict[str, Any]:
        js = m.joints
        return {"name": [j.name for j in js], "position": [j.position for j in js],
                "velocity": [j.velocity for j in js]}


class PoseKind(Kind):
    """The tip pose as foxglove.PoseInFrame. Values: frame_id, the 4x4 pose array
    (metres; converted to position and quaternion here, on the writer thread)."""

    name, message = "foxglove.PoseInFrame", PoseInFrame

    def encode(self, ns: int, frame_id: str, T: Any) -> bytes | None:
        xyzq = T if isinstance(T, (list, tuple)) else pose_xyzquat(T)
        if not finite(xyzq):
            return None
        m = PoseInFrame(frame_id=frame_id)
        _stamp(m, ns)
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = xyzq
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        p, o = payload["pose"]["position"], payload["pose"]["orientation"]
        return payload["frame_id"], [p["x"], p["y"], p["z"], o["x"], o["y"], o["z"], o["w"]]

    def columns(self, m: Any) -> dict[str, Any]:
        p, o = m.pose.position, m.pose.orientation
        return {"frame_id": m.frame_id, "pose.position.x": p.x, "pose.position.y": p.y,
                "pose.position.z": p.z, "pose.orientation.x": o.x, "pose.orientation.y": o.y,
                "pose.orientation.z": o.z, "pose.orientation.w": o.w}


class WrenchKind(Kind):
    """The wrench as palpate.Wrench. Values: frame_id, [f (N); tau (N m)], raw (the
    sensor's own six numbers); sensor readings, stored at float32 precision unless `exact`."""

    name, message = "palpate.Wrench", Wrench

    def __init__(self, exact: bool = False) -> None:
        self.exact = exact

    def encode(self, ns: int, frame_id: str, wrench: Sequence[float],
               raw: Sequence[float]) -> bytes | None:
        r = readings(self.exact, wrench, raw)
        if r is None:
            return None
        wrench, raw = r
        m = Wrench(frame_id=frame_id, raw=raw)
        _stamp(m, ns)
        f, tau = m.force, m.torque
        f.x, f.y, f.z, tau.x, tau.y, tau.z = wrench
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        f, tau = payload["force"], payload["torque"]
        return (payload["frame_id"], [f["x"], f["y"], f["z"], tau["x"], tau["y"], tau["z"]],
                payload["raw"])

    def columns(self, m: Any) -> dict[str, Any]:
        f, tau = m.force, m.torque
        return {"frame_id": m.frame_id, "force.x": f.x, "force.y": f.y, "force.z": f.z,
                "torque.x": tau.x, "torque.y": tau.y, "torque.z": tau.z, "raw": list(m.raw)}


class CommandKind(Kind):
    """A joint command as palpate.JointCommand (exact doubles). Values: position, source."""

    name, message = "palpate.JointCommand", JointCommand

    def encode(self, ns: int, position: Sequence[float], source: str) -> bytes | None:
        if not finite(position):
            return None
        m = JointCommand(position=position, source=source)
        _stamp(m, ns)
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        return payload["position"], payload["source"]

    def columns(self, m: Any) -> dict[str, Any]:
        return {"position": list(m.position), "source": m.source}


class OperatingStateKind(Kind):
    """The CRTK operating state as palpate.OperatingState. Values: state, is_homed, is_busy."""

    name, message = "palpate.OperatingState", OperatingState

    def encode(self, ns: int, state: str, is_homed: bool, is_busy: bool) -> bytes | None:
        m = OperatingState(state=state, is_homed=bool(is_homed), is_busy=bool(is_busy))
        _stamp(m, ns)
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        return payload["state"], payload["is_homed"], payload["is_busy"]


class SafetyEventKind(Kind):
    """A safety event as foxglove.Log (Foxglove's Log panel lists them): `name` the cause
    ("force_cap", ...), `message` the text, `level` the state the arm is left in (ERROR:
    FAULT, WARNING: RECOVERING, INFO: ENABLED). Values: cause, message, state. Reads back
    as cause, message, state, level."""

    name, message = "palpate.SafetyEvent", Log
    LEVELS = {"FAULT": Log.ERROR, "RECOVERING": Log.WARNING, "ENABLED": Log.INFO}
    STATES = {v: k for k, v in LEVELS.items()}

    def check(self, values: tuple) -> None:
        """Raise LogFormatError for a state that has no level (before anything is queued)."""
        if values[2] not in self.LEVELS:
            raise LogFormatError(f"safety event state {values[2]!r} has no log level; use one of "
                                 f"{sorted(self.LEVELS)}")

    def encode(self, ns: int, cause: str, message: str, state: str) -> bytes | None:
        m = Log(level=self.LEVELS[state], message=message, name=cause)
        _stamp(m, ns)
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        return payload["cause"], payload["message"], payload["state"]

    def columns(self, m: Any) -> dict[str, Any]:
        return {"cause": m.name, "message": m.message, "state": self.STATES.get(m.level, ""),
                "level": Log.Level.Name(m.level)}


class NoteKind(Kind):
    """A line of the log's own (a dropped message, ...) as foxglove.Log. Values: level
    ("INFO", "WARNING", ...), name, message."""

    name, message = "palpate.Note", Log

    def encode(self, ns: int, level: str, name: str, message: str) -> bytes | None:
        m = Log(level=Log.Level.Value(level), name=name, message=message)
        _stamp(m, ns)
        return m.SerializeToString()

    def values(self, payload: dict[str, Any]) -> tuple:
        return payload["level"], payload["name"], payload["message"]


class GridKind(Kind):
    """A map over a rectangular chart grid as foxglove.Grid: float32 cells, one field per
    map, rows along y. Values: frame_id, (x0, y0) the first node (m), (dx, dy) the node
    spacing (m), nx, field names, data (bytes, (ny, nx, fields) float32 little-endian).
    The grid's corner is half a cell before the first node, so each cell is centred on
    its node. Reads back as {name: (ny, nx) array} per field, plus the origin and spacing."""

    name, message = "palpate.Grid", Grid

    def encode(self, ns: int, frame_id: str, origin: tuple[float, float],
               spacing: tuple[float, float], nx: int, names: tuple[str, ...],
               data: bytes) -> bytes | None:
        if not (finite(origin + spacing) and np.isfinite(np.frombuffer(data, "<f4")).all()):
            return None
        m = Grid(frame_id=frame_id, column_count=nx, cell_stride=4 * len(names),
                 row_stride=4 * len(names) * nx, data=data)
        _stamp(m, ns)
        m.cell_size.x, m.cell_size.y = spacing
        p = m.pose.position
        p.x, p.y = origin[0] - 0.5 * spacing[0], origin[1] - 0.5 * spacing[1]
        m.pose.orientation.w = 1.0
        for i, n in enumerate(names):
            m.fields.add(name=n, offset=4 * i, type=PackedElementField.FLOAT32)
        return m.SerializeToString()

    def columns(self, m: Any) -> dict[str, Any]:
        nf = len(m.fields)
        cells = np.frombuffer(m.data, "<f4").reshape(-1, m.column_count, nf) if nf else np.zeros((0, 0, 0))
        out: dict[str, Any] = {"frame_id": m.frame_id, "cell_size.x": m.cell_size.x,
                               "cell_size.y": m.cell_size.y,
                               "x0": m.pose.position.x + 0.5 * m.cell_size.x,
                               "y0": m.pose.position.y + 0.5 * m.cell_size.y}
        for i, f in enumerate(m.fields):
            out[f.name] = cells[:, :, i].astype(float)
        return out


class PathKind(Kind):
    """A polyline as a foxglove.SceneUpdate with one entity holding one line strip.
    Values: frame_id, entity id, points ((N, 3) array, m), (r, g, b, a), thickness (m).
    An entity lives until replaced by one with the same id. Reads back as id, frame_id,
    points ((N, 3) array)."""

    name, message = "palpate.Path", SceneUpdate

    def encode(self, ns: int, frame_id: str, entity: str, points: np.ndarray,
               color: tuple[float, float, float, float], thickness: float) -> bytes | None:
        if not np.isfinite(points).all():
            return None
        m = SceneUpdate()
        e = m.entities.add(frame_id=frame_id, id=entity, frame_locked=True)
        _stamp(e, ns)
        line = e.lines.add(type=LinePrimitive.LINE_STRIP, thickness=thickness)
        line.pose.orientation.w = 1.0
        line.color.r, line.color.g, line.color.b, line.color.a = color
        for x, y, z in points.tolist():
            p = line.points.add()
            p.x, p.y, p.z = x, y, z
        return m.SerializeToString()

    def columns(self, m: Any) -> dict[str, Any]:
        e = m.entities[0] if m.entities else None
        pts = [(p.x, p.y, p.z) for p in e.lines[0].points] if e is not None and e.lines else []
        return {"id": e.id if e is not None else "", "frame_id": e.frame_id if e is not None else "",
                "points": np.array(pts, dtype=float).reshape(-1, 3)}


def make_kinds(exact_readings: bool = False) -> dict[str, Kind]:
    """{kind name: Kind} of a log; `exact_readings` keeps sensor readings as doubles."""
    kinds: list[Kind] = [JointStateKind(exact_readings), PoseKind(), WrenchKind(exact_readings),
                         CommandKind(), OperatingStateKind(), SafetyEventKind(), NoteKind(),
                         GridKind(), PathKind()]
    return {k.name: k for k in kinds}


#: how a decoded message of a schema reads back when its channel names no kind of ours
SCHEMA_COLUMNS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "foxglove.JointStates": JointStateKind().columns, "foxglove.PoseInFrame": PoseKind().columns,
    "foxglove.Grid": GridKind().columns}

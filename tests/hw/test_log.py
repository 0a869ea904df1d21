"""MCAP logs: protobuf messages that mcap's own reader decodes with the schemas in the file,
no NaN or infinity anywhere, float32 readings, grids and scene paths, truncation, SIGKILL
and recovery, streaming memory, bad input."""
from __future__ import annotations

import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from hw_interfaces import (LogFormatError, McapLog, StateError, VelocityLimitStop, connect,
                           read_log)
from hw_interfaces.log import LogStream, recover_log
from hw_interfaces.log_messages import pose_xyzquat

from hwkit import UniformTissue

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")


def _f32(xs) -> list[float]:
    """The float32 nearest each value, as doubles (numpy's rounding, not the log's)."""
    return np.asarray(xs, dtype=np.float32).astype(float).tolist()


def _servo_log(path: Path, n: int, *, nan_at: tuple[int, ...] = (), **kw) -> dict:
    """A servo-rate log of `n` ticks (joint state, tip pose, wrench, command each), smooth
    signals plus sensor noise; NaN in the wrench at the ticks `nan_at`. Returns what was
    queued: {"t", "q", "qd", "w", "raw", "T"}."""
    rng = np.random.default_rng(0)
    t = np.arange(n) * 2e-3
    q = 0.3 * np.sin(np.outer(t, np.arange(1, 7)) * 0.5) + 1e-5 * rng.normal(size=(n, 6))
    qd = np.gradient(q, t, axis=0) if n > 1 else np.zeros((n, 6))
    w = np.column_stack([np.sin(t), np.cos(t), 2 + np.sin(3 * t), 0.1 * np.sin(t), 0.1 * np.cos(t),
                         np.zeros(n)]) + 1e-3 * rng.normal(size=(n, 6))
    raw = w[:, ::-1] * 1.5
    w[list(nan_at), 2] = np.nan
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = q[:, :3] * 0.1 + [0.4, 0.1, 0.2]
    log = McapLog(path, **kw)
    for k in range(n):
        log.write_many([("/A/measured_js", "palpate.JointState", t[k], (NAMES, q[k].tolist(), qd[k].tolist())),
                        ("/A/measured_cp", "foxglove.PoseInFrame", t[k], ("A_base", T[k])),
                        ("/A/measured_cf", "palpate.Wrench", t[k], ("A_base", w[k].tolist(), raw[k].tolist()))])
        log.write_values("/A/servo_jp", "palpate.JointCommand", t[k], q[k].tolist(), "user")
        if k == n // 2:
            log.write("/A/safety", "palpate.SafetyEvent", t[k],
                      {"cause": "force_cap", "message": "too hard", "state": "FAULT"})
            log.write("/A/operating_state", "palpate.OperatingState", t[k],
                      {"state": "FAULT", "is_homed": True, "is_busy": False})
    log.close()
    return {"t": t, "q": q, "qd": qd, "w": w, "raw": raw, "T": T, "log": log}


def _non_finite(msg) -> list[str]:
    """Names of the float fields of a decoded protobuf message (recursively, and the
    float32 cells of a foxglove.Grid) that hold a NaN or an infinity."""
    bad = []
    for fd, v in msg.ListFields():
        vals = v if fd.is_repeated else [v]
        for x in vals:
            if fd.type == fd.TYPE_MESSAGE:
                bad += [f"{fd.name}.{b}" for b in _non_finite(x)]
            elif fd.type in (fd.TYPE_DOUBLE, fd.TYPE_FLOAT) and not math.isfinite(x):
                bad.append(fd.name)
    if msg.DESCRIPTOR.full_name == "foxglove.Grid" and msg.data:
        if not np.isfinite(np.frombuffer(msg.data, "<f4")).all():
            bad.append("data")
    return bad


def _decode_all(path: Path) -> dict[str, list]:
    """{topic: [decoded message]} by mcap's indexed reader with mcap-protobuf-support's
    decoder factory: every message must decode with the schemas in the file."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            out.setdefault(channel.topic, []).append(msg)
    return out


def test_every_message_decodes_with_its_schema_and_matches_read_log(tmp_path):
    path = tmp_path / "a.mcap"
    src = _servo_log(path, 300)
    ref = _decode_all(path)
    assert {k: len(v) for k, v in ref.items()} == {
        "/A/measured_js": 300, "/A/measured_cp": 300, "/A/measured_cf": 300, "/A/servo_jp": 300,
        "/A/safety": 1, "/A/operating_state": 1}
    assert [m.DESCRIPTOR.full_name for m in (ref["/A/measured_js"][0], ref["/A/measured_cp"][0],
            ref["/A/safety"][0])] == ["foxglove.JointStates", "foxglove.PoseInFrame", "foxglove.Log"]
    log = read_log(path)
    assert log.complete and log.n_messages == 1202
    np.testing.assert_array_equal(log["/A/measured_js"]["position"],
                                  [[j.position for j in m.joints] for m in ref["/A/measured_js"]])
    np.testing.assert_array_equal(log["/A/servo_jp"]["position"], src["q"])   # commands: exact
    assert log["/A/measured_js"]["name"][0].tolist() == list(NAMES)
    # t is the backend clock to the nanosecond: log time minus the file's epoch
    np.testing.assert_allclose(log["/A/measured_cf"]["t"], src["t"], rtol=0, atol=1e-9)
    stamp = ref["/A/measured_cf"][7].timestamp
    assert stamp.seconds * 10**9 + stamp.nanos == log["/A/measured_cf"]["log_time"][7]
    ev = log["/A/safety"]
    assert (ev["cause"].tolist(), ev["state"].tolist(), ev["level"].tolist()) == \
        (["force_cap"], ["FAULT"], ["ERROR"])
    assert log.schemas["/A/servo_jp"] == "palpate.JointCommand"


def test_readings_are_float32_and_poses_exact(tmp_path):
    src = _servo_log(tmp_path / "a.mcap", 50)
    log = read_log(tmp_path / "a.mcap")
    js, cf, cp = log["/A/measured_js"], log["/A/measured_cf"], log["/A/measured_cp"]
    np.testing.assert_array_equal(js["position"], _f32(src["q"]))
    np.testing.assert_array_equal(js["velocity"], _f32(src["qd"]))
    assert np.abs(js["position"] - src["q"]).max() <= 6e-8 * np.abs(src["q"]).max()
    np.testing.assert_array_equal(np.column_stack([cf[f"force.{k}"] for k in "xyz"]), _f32(src["w"][:, :3]))
    np.testing.assert_array_equal(cf["raw"], _f32(src["raw"]))
    np.testing.assert_array_equal(np.column_stack([cp[f"pose.position.{k}"] for k in "xyz"]),
                                  src["T"][:, :3, 3])
    exact = _servo_log(tmp_path / "b.mcap", 50, exact_readings=True)
    js = read_log(tmp_path / "b.mcap")["/A/measured_js"]
    np.testing.assert_array_equal(js["position"], exact["q"])


def test_no_nan_or_infinity_is_written(tmp_path):
    path = tmp_path / "a.mcap"
    src = _servo_log(path, 40, nan_at=(5, 6, 30))
    log = McapLog(tmp_path / "b.mcap")
    log.write_values("/A/servo_jp", "palpate.JointCommand", 0.0, [0.0, math.inf], "user")
    log.write_values("/A/servo_jp", "palpate.JointCommand", math.nan, [0.0, 1.0], "user")
    log.write_values("/A/measured_js", "palpate.JointState", 0.0, ("a",), [1e39], [0.0])  # > float32
    log.stiffness_grid(0.0, [0.0, 1.0], [0.0, 1.0], [[1.0, np.nan], [1.0, 1.0]])
    log.scene_path(0.0, "/A/planned_path", [[0, 0, 0], [1, np.inf, 0]], "A_base")
    log.close()
    for p in (path, tmp_path / "b.mcap"):
        for topic, msgs in _decode_all(p).items():
            for m in msgs:
                assert _non_finite(m) == [], (p.name, topic)
    a = read_log(path)
    assert len(a["/A/measured_cf"]["t"]) == 37 and len(a["/A/measured_js"]["t"]) == 40
    np.testing.assert_allclose(a["/A/measured_cf"]["t"], np.delete(src["t"], [5, 6, 30]), atol=1e-9)
    notes = a["/log"]["message"].tolist()
    assert len(notes) == 2 and "/A/measured_cf" in notes[0] and "t=0.0100 s" in notes[0]
    assert notes[1].endswith("/A/measured_cf 3") and src["log"].n_dropped == {"/A/measured_cf": 3}
    b = read_log(tmp_path / "b.mcap")
    assert set(b) == {"/log"} and log.n_dropped == {
        "/A/servo_jp": 2, "/A/measured_js": 1, "/palpation/stiffness": 1, "/A/planned_path": 1}


def test_stiffness_grid_layout_and_coalescing(tmp_path):
    x, y = np.linspace(0.0, 0.08, 5), np.linspace(0.0, 0.06, 4)
    k = np.add.outer(100.0 * y, x) + 300.0          # (ny, nx), N/m
    path = tmp_path / "g.mcap"
    log = McapLog(path)
    for i in range(3):                              # one instant: the last replaces the others
        log.stiffness_grid(1.0, x, y, k + i, sd=np.full_like(k, 0.5 + i))
    log.stiffness_grid(2.0, x, y, 2 * k)            # later than grid_interval: its own grid
    log.close()
    g = _decode_all(path)["/palpation/stiffness"]
    assert len(g) == 2
    m = g[0]
    assert (m.column_count, m.cell_stride, m.row_stride) == (5, 8, 40)
    assert [(f.name, f.offset, f.type) for f in m.fields] == [("stiffness", 0, 7), ("sd", 4, 7)]
    assert (m.cell_size.x, m.cell_size.y) == pytest.approx((0.02, 0.02))
    # the grid's corner is half a cell before the first node: each cell centred on its node
    assert (m.pose.position.x, m.pose.position.y, m.pose.orientation.w) == pytest.approx((-0.01, -0.01, 1.0))
    cells = struct.unpack(f"<{5 * 4 * 2}f", m.data)
    assert cells[0::2][5 * 2 + 3] == pytest.approx(k[2, 3] + 2) and cells[1] == 2.5   # row iy=2, ix=3
    grids = read_log(path)["/palpation/stiffness"]
    np.testing.assert_array_equal(grids["stiffness"][0], _f32(k + 2))
    np.testing.assert_array_equal(grids["stiffness"][1], _f32(2 * k))
    assert grids["t"].tolist() == pytest.approx([1.0, 2.0]) and grids["x0"][0] == pytest.approx(0.0)


def test_scene_paths_thinned_kept_and_replaced(tmp_path):
    path = tmp_path / "p.mcap"
    s = np.arange(0.0, 0.01 + 1e-12, 5e-5)                     # 10 mm at 0.05 mm
    line = np.column_stack([s, np.zeros_like(s), np.full_like(s, 0.1)])
    log = McapLog(path)
    log.scene_path(0.5, "/A/planned_path", line, "A_base")
    log.scene_path(1.0, "/A/executed_path", line, "A_base", keep=True)
    log.scene_path(2.0, "/A/executed_path", line[::-1], "A_base", keep=True)
    log.scene_path(2.5, "/A/planned_path", line[:3], "A_base")
    log.close()
    msgs = _decode_all(path)
    ents = [m.entities[0] for m in msgs["/A/executed_path"]]
    assert [e.id for e in ents] == ["1", "2"] and all(e.frame_id == "A_base" for e in ents)
    assert [m.entities[0].id for m in msgs["/A/planned_path"]] == ["plan", "plan"]  # replaces
    assert ents[0].lines[0].type == 0 and ents[0].lifetime.seconds == 0            # a strip, kept
    pts = read_log(path)["/A/executed_path"]["points"][0]
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)       # a straight line: gap = arc length
    assert np.allclose(pts[[0, -1]], line[[0, -1]])            # the ends stay
    assert gaps[:-1].min() >= 2e-4 - 1e-12 and gaps.max() < 2e-4 + 5e-5 + 1e-12   # the first sample past 0.2 mm


def test_truncated_files_give_a_prefix(tmp_path):
    path = tmp_path / "a.mcap"
    _servo_log(path, 100, flush_messages=50, flush_interval=1e9)
    data = path.read_bytes()
    full = read_log(path)
    counts = []
    for cut in np.linspace(9, len(data) - 1, 25).astype(int):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        log = read_log(p)
        assert not log.complete
        counts.append(log.n_messages)
        if "/A/measured_js" in log:
            k = len(log["/A/measured_js"]["t"])
            np.testing.assert_array_equal(log["/A/measured_js"]["position"], full["/A/measured_js"]["position"][:k])
    assert counts == sorted(counts) and counts[0] == 0
    # chunks of 50 messages: a cut loses at most the chunk in progress (+ the index/footer)
    assert max(counts) >= 402 - 50


def test_a_damaged_chunk_ends_the_readable_part(tmp_path):
    """A flipped byte inside a chunk's data: the reader keeps the chunks before it (counted
    here by mcap's own stream reader on the intact file) and stops there."""
    path = tmp_path / "a.mcap"
    _servo_log(path, 100, flush_messages=100, flush_interval=1e9)
    chunks, counts, off = [], [], 0
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                chunks.append(rec)
                counts.append(sum(isinstance(r, Message) for r in breakup_chunk(rec)))
    assert len(chunks) >= 3
    data = bytearray(path.read_bytes())
    off = data.index(chunks[2].data)                 # the third chunk's compressed records
    data[off + len(chunks[2].data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert not log.complete and log.n_messages == counts[0] + counts[1]


def test_bad_input(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_text("joint,state\n1,2\n")
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        read_log(bad)
    with pytest.raises(LogFormatError, match="no such log file"):
        read_log(tmp_path / "missing.mcap")
    with pytest.raises(LogFormatError, match="compression"):
        McapLog(tmp_path / "y.mcap", compression="gzip")
    with pytest.raises(LogFormatError, match="flush_messages must be >= 1"):
        McapLog(tmp_path / "y.mcap", flush_messages=0)
    assert not (tmp_path / "y.mcap").exists()          # refused before the file is made
    log = McapLog(tmp_path / "z.mcap")
    with pytest.raises(LogFormatError, match="unknown log record kind 'palpate.Twist'"):
        log.write_values("/A/x", "palpate.Twist", 0.0, [1.0])
    with pytest.raises(LogFormatError, match="needs the field 'state'"):
        log.write("/A/s", "palpate.SafetyEvent", 0.0, {"cause": "c", "message": "m"})
    with pytest.raises(LogFormatError, match="state 'HOLDING' has no log level"):
        log.write("/A/s", "palpate.SafetyEvent", 0.0, {"cause": "c", "message": "m", "state": "HOLDING"})
    with pytest.raises(LogFormatError, match=r"shape \(2, 2\)"):
        log.stiffness_grid(0.0, [0, 1, 2], [0, 1], np.ones((2, 2)))
    with pytest.raises(LogFormatError, match="evenly spaced"):
        log.stiffness_grid(0.0, [0, 1, 3], [0, 1], np.ones((2, 3)))
    with pytest.raises(LogFormatError, match="use McapLog.stiffness_grid or McapLog.scene_path"):
        log.write("/A/g", "palpate.Grid", 0.0, {"stiffness": [[1.0]]})
    log.write_values("/A/servo_jp", "palpate.JointCommand", 0.0, "not numbers", "user")  # later: noted
    log.close()
    notes = read_log(tmp_path / "z.mcap")["/log"]["message"].tolist()
    assert len(notes) == 1 and "could not be encoded as palpate.JointCommand" in notes[0]


def test_a_safety_stop_flushes_the_log_before_close(tmp_path):
    path = tmp_path / "log.mcap"
    arm = connect("ur5", tissue=UniformTissue(500.0), log=path)
    with arm:
        q, _ = arm.measured_js()
        q_jump = q.copy()
        q_jump[5] += 0.1  # wrist roll: the tip stays in the box, the step is too fast
        with pytest.raises(VelocityLimitStop):
            arm.servo_jp(q_jump)
        live = read_log(path)  # the file is still open: no footer yet
        assert not live.complete
        assert live["/UR5/safety"]["cause"].tolist() == ["velocity_limit"]
        with pytest.raises(StateError):
            arm.servo_jp(q)


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    import numpy as np
    from hw_interfaces import connect, McapLog
    log = McapLog({path!r}, flush_messages=200, flush_interval=1e9)
    arm = connect("dvrk_psm", log=log)
    arm.__enter__()
    q0, _ = arm.measured_js()
    k = 0
    while True:
        q = q0.copy()
        q[0] += 1e-4 * np.sin(k * 1e-3)
        arm.servo_jp(q)
        arm.clock.sleep(arm.period)
        k += 1
        if k % 100 == 0:
            print(log.n_flushed, flush=True)
""")


def test_sigkill_mid_run_leaves_a_readable_and_recoverable_log(tmp_path):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT), path=str(path))],
                            stdout=subprocess.PIPE, text=True, env=env)
    flushed = 0
    try:
        for line in proc.stdout:
            flushed = int(line)
            if flushed >= 2000:
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with open(path, "rb") as f:  # the standard reader needs the summary: the file has none
        with pytest.raises(Exception):
            list(make_reader(f).iter_messages())
    log = read_log(path)
    assert not log.complete
    assert log.n_messages >= flushed  # everything flushed before the kill is there
    js = log["/PSM1/measured_js"]
    assert js["position"].shape[1] == 6 and np.all(np.diff(js["t"]) > 0)
    assert len(log["/PSM1/servo_jp"]["t"]) > 100
    # re-indexed, mcap's own indexed reader reads every message the stream reader read
    fixed = tmp_path / "fixed.mcap"
    assert recover_log(path, fixed) == log.n_messages
    assert read_log(fixed).complete
    with open(fixed, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary().statistics.message_count == log.n_messages
        cf = [m.force.z for _, ch, _, m in reader.iter_decoded_messages(topics=["/PSM1/measured_cf"])]
    np.testing.assert_array_equal(cf, log["/PSM1/measured_cf"]["force.z"])
    with pytest.raises(LogFormatError, match="another file"):
        recover_log(fixed, fixed)


def test_recover_log_writes_nothing_for_a_non_mcap_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        recover_log(bad, tmp_path / "out.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


def test_write_values_encodes_what_write_encodes(tmp_path):
    """The servo loop's value-queued messages read back to the same values (and types) as
    the same messages written as payload dicts."""
    rng = np.random.default_rng(1)
    q, qd, w, raw = (rng.normal(size=6).tolist() for _ in range(4))
    qd = [0.0] * 6  # zeros (absent in proto3) still read back as floats
    T = np.eye(4)
    T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1, 1, -1]
    T[:3, :3] *= np.sign(np.linalg.det(T[:3, :3]))
    T[:3, 3] = rng.normal(size=3)
    qx, qy, qz, qw = pose_xyzquat(T)[3:]
    paths = {"dict": tmp_path / "dict.mcap", "values": tmp_path / "values.mcap"}
    for kind, path in paths.items():
        log = McapLog(path)
        for k in range(3):
            t = 0.001 * k + 1 / 3
            if kind == "dict":
                log.write("/A/measured_js", "palpate.JointState", t,
                          {"name": NAMES, "position": q, "velocity": qd})
                log.write("/A/measured_cp", "foxglove.PoseInFrame", t, {
                    "frame_id": "A_base", "pose": {
                        "position": dict(zip("xyz", T[:3, 3].tolist())),
                        "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}})
                log.write("/A/measured_cf", "palpate.Wrench", t, {
                    "frame_id": "A_base", "force": dict(zip("xyz", w[:3])),
                    "torque": dict(zip("xyz", w[3:])), "raw": raw})
                log.write("/A/servo_jp", "palpate.JointCommand", t,
                          {"position": q, "source": "user"})
            else:
                log.write_values("/A/measured_js", "palpate.JointState", t, NAMES, q, qd)
                log.write_values("/A/measured_cp", "foxglove.PoseInFrame", t, "A_base", T)
                log.write_values("/A/measured_cf", "palpate.Wrench", t, "A_base", w, raw)
                log.write_values("/A/servo_jp", "palpate.JointCommand", t, q, "user")
        log.close()
    a, b = read_log(paths["dict"]), read_log(paths["values"])
    assert a.keys() == b.keys() and b.schemas == a.schemas and len(a) == 4
    for topic in a:
        assert a[topic].keys() == b[topic].keys()
        for field, col in a[topic].items():
            if field == "log_time":
                continue  # wall-clock epochs of two logs
            assert b[topic][field].dtype == col.dtype, (topic, field)
            np.testing.assert_array_equal(b[topic][field], col)
    assert b["/A/measured_js"]["velocity"].dtype == float


def test_a_servo_log_is_compact(tmp_path):
    """Four messages a tick (joints, pose, wrench, command): zstd chunks of protobuf with
    float32 readings, about 260 bytes a tick with mcap's message index (the JSON logs of
    before took ~1,600)."""
    n = 5000
    _servo_log(tmp_path / "a.mcap", n)
    assert os.path.getsize(tmp_path / "a.mcap") / n < 300


def test_streaming_memory_does_not_grow_with_the_log(tmp_path):
    """LogStream holds one chunk at a time: the peak of Python allocations while reading a
    log 8 times as long is about the same."""
    peaks = []
    for n in (1000, 8000):
        path = tmp_path / f"{n}.mcap"
        _servo_log(path, n)
        tracemalloc.start()
        count = 0
        for top, msg in LogStream(path):
            count += 1
            top.columns(msg.data)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert count == 4 * n + 2
    assert peaks[1] < 1.5 * peaks[0] and peaks[1] < 5e6


def _rotation_of_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The textbook rotation matrix of a unit quaternion (Hamilton, scalar last):
    R = I + 2 w [v]x + 2 [v]x^2, v = (x, y, z)."""
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + 2.0 * w * K + 2.0 * K @ K


def _half_turn(axis) -> np.ndarray:
    """Rotation by exactly pi about `axis`: 2 n n^T - I (no trigonometry, no rounding of pi)."""
    n = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return 2.0 * np.outer(n, n) - np.eye(3)


@pytest.mark.parametrize("R", [
    np.eye(3), _half_turn([1, 0, 0]), _half_turn([0, 1, 0]), _half_turn([0, 0, 1]),
    _half_turn([1, -1, 0]), _half_turn([1, -2, 3]), _half_turn([-3, 1, 2]),
], ids=["identity", "pi_x", "pi_y", "pi_z", "pi_xy_skew", "pi_skew", "pi_skew2"])
def test_logged_quaternion_maps_back_to_the_rotation(R, tmp_path):
    """The measured_cp orientation is a unit quaternion of R itself, also at half turns,
    where the rotation's antisymmetric part vanishes and carries no sign."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.1, -0.2, 0.3]
    xyzquat = pose_xyzquat(T)
    assert xyzquat[:3] == [0.1, -0.2, 0.3]
    q = np.array(xyzquat[3:])
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    np.testing.assert_allclose(_rotation_of_quaternion(*q), R, atol=1e-12)
    log = McapLog(tmp_path / "pose.mcap")
    log.write_values("/A/measured_cp", "foxglove.PoseInFrame", 0.0, "A_base", T)
    log.close()
    o = read_log(tmp_path / "pose.mcap")["/A/measured_cp"]
    q = [float(o[f"pose.orientation.{k}"][0]) for k in "xyzw"]
    np.testing.assert_allclose(_rotation_of_quaternion(*q), R, atol=1e-12)

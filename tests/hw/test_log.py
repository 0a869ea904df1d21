"""MCAP logs: the reader against mcap's own reader, truncation, SIGKILL, bad files."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hw_interfaces import (LogFormatError, McapLog, StateError, VelocityLimitStop, connect,
                           read_log)

from hwkit import UniformTissue

ROOT = Path(__file__).resolve().parents[2]


def _write(path: Path, n: int = 300, flush_messages: int = 50) -> None:
    log = McapLog(path, flush_messages=flush_messages, flush_interval=1e9)
    for i in range(n):
        log.write("/A/x", "palpate.JointCommand", i * 1e-3, {"position": [i, 2.0 * i], "source": "user"})
        if i % 3 == 0:
            log.write("/A/s", "palpate.SafetyEvent", i * 1e-3,
                      {"cause": "c", "message": f"m{i}", "state": "FAULT"})
    log.close()


def test_reader_agrees_with_the_mcap_reader(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    log = read_log(path)
    assert log.complete and log.n_messages == 400
    with open(path, "rb") as f:
        ref = {}
        for schema, channel, msg in make_reader(f).iter_messages():
            ref.setdefault(channel.topic, []).append(msg)
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    assert {k: len(v) for k, v in ref.items()} == {"/A/x": 300, "/A/s": 100}
    np.testing.assert_array_equal(log["/A/x"]["position"], np.c_[np.arange(300), 2.0 * np.arange(300)])
    np.testing.assert_array_equal(log["/A/x"]["log_time"], [m.log_time for m in ref["/A/x"]])
    assert log["/A/s"]["message"][-1] == "m297"
    assert log.schemas["/A/x"] == "palpate.JointCommand"


def test_truncated_files_give_a_prefix(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    data = path.read_bytes()
    full = read_log(path)
    counts = []
    for cut in np.linspace(9, len(data) - 1, 25).astype(int):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        log = read_log(p)
        assert not log.complete
        counts.append(log.n_messages)
        if "/A/x" in log:
            k = len(log["/A/x"]["t"])
            np.testing.assert_array_equal(log["/A/x"]["position"], full["/A/x"]["position"][:k])
    assert counts == sorted(counts) and counts[-1] > 0 and counts[0] == 0
    # chunks of 50 messages: a cut loses at most the chunk in progress (+ the index/footer)
    assert max(counts) >= 400 - 50


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_text("joint,state\n1,2\n")
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        read_log(bad)
    with pytest.raises(LogFormatError, match="no such log file"):
        read_log(tmp_path / "missing.mcap")
    with pytest.raises(LogFormatError, match="compression"):
        McapLog(tmp_path / "y.mcap", compression="gzip")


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


def test_sigkill_mid_run_leaves_a_readable_log(tmp_path):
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


def test_write_values_encodes_what_write_encodes(tmp_path):
    """The servo loop's template-encoded messages read back to the same values (and
    types) as the same messages written as payload dicts."""
    rng = np.random.default_rng(1)
    q, qd, w, raw = (rng.normal(size=6).tolist() for _ in range(4))
    qd = [0.0] * 6  # integral values still read back as floats
    raw[4] = float("nan")  # non-finite values are spelled the JSON way
    T = np.eye(4)
    T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1, 1, -1]
    T[:3, :3] *= np.sign(np.linalg.det(T[:3, :3]))
    T[:3, 3] = rng.normal(size=3)
    from hw_interfaces.log import pose_xyzquat
    qx, qy, qz, qw = pose_xyzquat(T)[3:]
    names = ["j1", "j2", "j3", "j4", "j5", "j6"]
    paths = {"dict": tmp_path / "dict.mcap", "values": tmp_path / "values.mcap"}
    for kind, path in paths.items():
        log = McapLog(path)
        for k in range(3):
            t = 0.001 * k + 1 / 3
            if kind == "dict":
                log.write("/A/measured_js", "palpate.JointState", t,
                          {"name": names, "position": q, "velocity": qd})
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
                log.write_values("/A/measured_js", "palpate.JointState", t, tuple(names), q, qd)
                log.write_values("/A/measured_cp", "foxglove.PoseInFrame", t, "A_base", T)
                log.write_values("/A/measured_cf", "palpate.Wrench", t, "A_base", w, raw)
                log.write_values("/A/servo_jp", "palpate.JointCommand", t, q, "user")
        log.close()
    a, b = read_log(paths["dict"]), read_log(paths["values"])
    assert a.keys() == b.keys() and b.schemas == a.schemas
    for topic in a:
        assert a[topic].keys() == b[topic].keys()
        for field, col in a[topic].items():
            if field == "log_time" or field.startswith("timestamp"):
                continue  # wall-clock epochs of two logs
            assert b[topic][field].dtype == col.dtype, (topic, field)
            np.testing.assert_array_equal(b[topic][field], col)
    with open(paths["values"], "rb") as f:  # a valid, indexed file for mcap's own reader
        assert sum(1 for _ in make_reader(f).iter_messages(topics=["/A/measured_cf"])) == 3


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
    from hw_interfaces.log import pose_xyzquat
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

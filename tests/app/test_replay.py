"""`palpate replay` and the log of a session: every message decodes with the protobuf
schemas in the file and holds no NaN, the stiffness grids and the paths are there, the
streamed summary agrees with the whole-file reader, cut logs, the progress bar, old JSON logs."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

import palpation as pp
from hw_interfaces import read_log
from palpation.app.replay import replay_summary
from palpation.errors import ConfigError


def _floats(msg):
    """Every float of a decoded protobuf message, recursively (and a Grid's float32 cells)."""
    for fd, v in msg.ListFields():
        for x in (v if fd.is_repeated else [v]):
            if fd.type == fd.TYPE_MESSAGE:
                yield from _floats(x)
            elif fd.type in (fd.TYPE_DOUBLE, fd.TYPE_FLOAT):
                yield x
    if msg.DESCRIPTOR.full_name == "foxglove.Grid":
        yield from np.frombuffer(msg.data, "<f4").tolist()


def test_a_session_log_decodes_with_its_schemas_and_holds_no_nan(ur5_run):
    path = ur5_run.run_dir / "log.mcap"
    types: dict[str, str] = {}
    grids = []
    n = 0
    with open(path, "rb") as f:
        for schema, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            assert all(math.isfinite(x) for x in _floats(msg)), channel.topic
            types[channel.topic] = msg.DESCRIPTOR.full_name
            if channel.topic == "/palpation/stiffness":
                grids.append(msg)
            n += 1
    assert n == read_log(path).n_messages
    assert {k: types[k] for k in ("/UR5/measured_js", "/UR5/measured_cp", "/UR5/measured_cf",
                                  "/UR5/planned_path", "/UR5/executed_path", "/palpation/stiffness")} == {
        "/UR5/measured_js": "foxglove.JointStates", "/UR5/measured_cp": "foxglove.PoseInFrame",
        "/UR5/measured_cf": "palpate.Wrench", "/UR5/planned_path": "foxglove.SceneUpdate",
        "/UR5/executed_path": "foxglove.SceneUpdate", "/palpation/stiffness": "foxglove.Grid"}
    # one grid per instant the belief was updated, the last one the session's final estimate (N/m)
    assert 1 <= len(grids) <= ur5_run.summary["measurements"]
    scale = pp.Phantom.load(ur5_run.summary["phantom"]).stiffness_scale
    last = read_log(path, topics=["/palpation/stiffness"])["/palpation/stiffness"]
    est = ur5_run.search.estimate * scale
    np.testing.assert_array_equal(last["stiffness"][-1], est.astype(np.float32))
    np.testing.assert_allclose(last["sd"][-1], np.sqrt(ur5_run.search.variance) * scale, rtol=1e-6)
    assert last["x0"][-1] == pytest.approx(ur5_run.search.grid.x[0], abs=1e-9)
    assert last["cell_size.x"][-1] == pytest.approx(np.diff(ur5_run.search.grid.x).mean())


def test_the_executed_paths_follow_the_measured_tip(ur5_run):
    log = read_log(ur5_run.run_dir / "log.mcap")
    ex, cp = log["/UR5/executed_path"], log["/UR5/measured_cp"]
    assert set(ex["frame_id"].tolist()) == {"UR5_base"} and len(set(ex["id"].tolist())) == len(ex["id"])
    tip = np.column_stack([cp[f"pose.position.{k}"] for k in "xyz"])
    for pts in ex["points"]:
        # each kept point is a measured tip position (to the float32 readings' rounding)
        d = np.min(np.linalg.norm(pts[:, None, :] - tip[None, ::5, :], axis=2), axis=1)
        assert d.max() < 2e-3
    # each plan starts where one of the executed paths starts (transfers are executed too)
    starts = np.array([pts[0] for pts in ex["points"]])
    for plan in log["/UR5/planned_path"]["points"]:
        assert np.linalg.norm(starts - plan[0], axis=1).min() < 2e-3


def test_replay_streams_what_read_log_reads(ur5_run):
    path = ur5_run.run_dir / "log.mcap"
    info = replay_summary(path)
    log = read_log(path)
    assert info["complete"] and info["samples"] == {k: len(v["t"]) for k, v in sorted(log.items())}
    f = np.column_stack([log["/UR5/measured_cf"][f"force.{k}"] for k in "xyz"])
    assert info["max_force_N"] == pytest.approx(np.linalg.norm(f, axis=1).max(), rel=1e-12)
    t = np.concatenate([v["t"] for v in log.values()])
    assert info["duration_s"] == pytest.approx(t.max() - t.min(), abs=1e-9)
    np.testing.assert_array_equal(info["q_last"], log["/UR5/measured_js"]["position"][-1])
    cp = log["/UR5/measured_cp"]
    tip = np.column_stack([cp[f"pose.position.{k}"] for k in "xyz"])[::10]
    assert len(info["tip"]) >= 2 and all(np.any(np.all(tip == p, axis=1)) for p in info["tip"])
    assert info["arm"] == "UR5" and info["safety_events"] == []


def test_replay_of_a_cut_log(ur5_run, tmp_path):
    data = (ur5_run.run_dir / "log.mcap").read_bytes()
    full = replay_summary(ur5_run.run_dir / "log.mcap")["samples"]
    seen = []
    for cut in (len(data) // 3, len(data) // 2, len(data) - 100):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        info = replay_summary(p)
        assert not info["complete"] and "TRUNCATED" in info["text"]
        assert all(n <= full[k] for k, n in info["samples"].items())
        seen.append(sum(info["samples"].values()))
    assert seen == sorted(seen) and seen[0] > 0
    p = tmp_path / "head.mcap"
    p.write_bytes(data[:60])
    with pytest.raises(ConfigError, match="holds no messages"):
        replay_summary(p)


def test_replay_shows_a_progress_bar(ur5_run, capsys):
    replay_summary(ur5_run.run_dir / "log.mcap", progress=True)
    err = capsys.readouterr().err
    assert "reading log" in err and "B/s" in err          # a bar in bytes of the file
    replay_summary(ur5_run.run_dir / "log.mcap", progress=False)
    assert capsys.readouterr().err == ""


def test_old_json_logs_still_read(tmp_path):
    """Logs written before the protobuf encoding: JSON channels, `t` in each message."""
    path = tmp_path / "old.mcap"
    epoch = 1_700_000_000_000_000_000
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("palpate.Wrench", "jsonschema", b"{}")
        cid = w.register_channel("/PSM1/measured_cf", "json", sid)
        for k in range(20):
            t = 1.5 + 0.001 * k
            msg = {"frame_id": "PSM1_base", "force": {"x": 0.0, "y": 3.0, "z": 4.0 * k / 19},
                   "torque": {"x": 0.0, "y": 0.0, "z": 0.0}, "raw": [0.0] * 6, "t": t}
            w.add_message(cid, epoch + round(t * 1e9), json.dumps(msg).encode(), epoch + round(t * 1e9))
        w.finish()
    log = read_log(path)
    assert log.complete and log["/PSM1/measured_cf"]["t"][0] == 1.5
    info = replay_summary(path)
    assert info["max_force_N"] == pytest.approx(5.0) and info["duration_s"] == pytest.approx(0.019)
    assert "t = 1.500 .. 1.519 s" in info["text"] and info["arm"] == "PSM1"


def test_render_with_a_damaged_executed_npz_falls_back_to_the_default_scene(ur5_run, tmp_path, capsys):
    """The viewer's error points at `palpate replay --render` as the way back, so that must
    render from the log alone, with one line saying what it skipped."""
    import shutil

    from palpation.app.replay import render_replay

    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(ur5_run.run_dir / "log.mcap", run / "log.mcap")
    (run / "executed.npz").write_bytes((ur5_run.run_dir / "executed.npz").read_bytes()[:200])
    out = render_replay(run / "log.mcap")
    assert out.is_file() and out.stat().st_size > 0
    err = capsys.readouterr().err
    assert "executed.npz is damaged" in err and "default scene" in err

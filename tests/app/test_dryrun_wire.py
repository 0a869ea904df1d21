"""`palpate dryrun` over each real transport against its loopback peer: a whole short
search (three guarded probes of AAS) through the adapter, the safety layer and the wire,
checked like a sim run: every measurement taken, no safety event, no joint-limit or
collision violation, the force under the cap, the stiffness measured over the wire equal
to the phantom's at the measured point, a recall, and a complete log whose force
maximum is the summary's.

| backend | peer                                                        | process          |
|---------|-------------------------------------------------------------|------------------|
| ros     | roscore + the fake PSM node (`fakes.psm_node --phantom`)    | two of their own; `palpate` in a third |
| udp     | the IREP UDP server on the session's organ (`fakes.irep_peer`) | its own        |
| rtde    | the fake ur_rtde API (`fakes.FakeRtde`) + the Net F/T over UDP | this one (ur_rtde is a C++ client of the UR controller) |

The peers simulate the phantom on the organ the session places (`fakes.world`). The
wire runs on the wall clock on a shared 2-core machine, so the settings allow 2000 control
periods of silence and 500 without a command (tests/transports/conftest.py says why);
everything else is the platform's.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import palpation as pp
from fakes import FakeNetFT, FakeRtde
from fakes.ros import ROOT, RosCore, ensure_ros
from fakes.world import session_world
from hw_interfaces import read_log
from hw_interfaces.platforms import IndustrialArm
from palpation.app import cli
from palpation.app.replay import replay_summary

PH = pp.Phantom.load("2tumors")
TOLERANT = "reach_grid = [5, 5]\nseed = 0\n\n[backend]\nstale_periods = 2000\nwatchdog_periods = 500\n"
ARM = {"dvrk_psm": "PSM1", "ur5": "UR5", "irep": "IREP"}


def _config(tmp_path: Path, extra: str = "") -> Path:
    cfg = tmp_path / "wire.toml"
    cfg.write_text(TOLERANT + extra)
    return cfg


def _run_dir(out: Path) -> Path:
    return (out / "latest").resolve()


def check_wire_run(run_dir: Path, robot: str, backend: str, budget: int = 3) -> dict:
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["robot"] == robot and s["backend"] == backend
    assert s["measurements"] == budget, s["failed_actions"]
    assert s["n_safety_events"] == 0, s["safety_events"]
    assert s["joint_limit_violations"] == 0 and s["collision_violations"] == 0
    assert 0 < s["max_force_N"] < s["force_cap_N"]
    assert s["servo_ticks"] > 1000 and s["servo_rate_Hz"] > 0
    # the stiffness measured over the wire is the phantom's at the measured point: the
    # sensor noise (0.03 N) over a >= 0.9 mm press gives < 0.15 relative units
    with open(run_dir / "recall.csv") as f:
        rows = list(csv.DictReader(f))
    pts = np.array([[float(r["u_m"]), float(r["v_m"])] for r in rows])
    vals = np.array([float(r["stiffness"]) for r in rows])
    assert np.max(np.abs(vals - PH.value_at(pts))) < 0.15, (vals, PH.value_at(pts))
    assert s["recall"] > 0 and s["precision"] == 1.0, (s["recall"], s["precision"])
    log = read_log(run_dir / "log.mcap")
    assert log.complete
    t = np.asarray(log[f"/{ARM[robot]}/measured_js"]["t"])    # the ticks received, the whole session
    assert np.all(np.diff(t) > 0) and t[-1] - t[0] >= 0.9 * s["robot_time_s"]
    info = replay_summary(run_dir / "log.mcap")
    assert info["max_force_N"] == pytest.approx(s["max_force_N"], rel=0.05)
    st = (run_dir / "settings.toml").read_text()
    assert f'name = "{backend}"' in st and "stale_periods = 2000" in st
    print(json.dumps({k: s[k] for k in ("robot", "backend", "recall", "precision", "measurements", "max_force_N",
                                        "robot_time_s", "servo_ticks", "servo_rate_Hz", "period_error_p99_s",
                                        "period_error_max_s")}))
    return s


def _passed(out: str) -> None:
    assert "dry run passed over" in out, out
    assert "servo loop:" in out


def test_dryrun_over_ros_against_the_fake_psm_node(tmp_path):
    ensure_ros()
    ros = RosCore(tmp_path / "ros")
    try:
        ros.start_node("--phantom", "2tumors", duration=240)
        env = {k: v for k, v in ros.env.items() if k != "ROS_MASTER_URI"}   # the address says where
        out = tmp_path / "runs"
        r = subprocess.run([sys.executable, "-m", "palpation.app.cli", "dryrun", "--robot", "dvrk_psm",
                            "--backend", "ros", "--address", ros.uri, "--config", str(_config(tmp_path)),
                            "--out", str(out)], env=env, cwd=str(tmp_path), capture_output=True, text=True,
                           timeout=300)
    finally:
        ros.close()
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    _passed(r.stdout)
    check_wire_run(_run_dir(out), "dvrk_psm", "ros")


def test_dryrun_over_udp_against_the_irep_server(tmp_path, capsys):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    peer = subprocess.Popen([sys.executable, "-m", "fakes.irep_peer", "--phantom", "2tumors", "--duration", "240"],
                            env=env, cwd=str(ROOT), stdout=subprocess.PIPE, text=True)
    try:
        line = peer.stdout.readline()
        assert line.startswith("READY"), line
        port = int(line.split()[1])
        out = tmp_path / "runs"
        code = cli.main(["dryrun", "--robot", "irep", "--backend", "udp", "--address", f"127.0.0.1:{port}",
                         "--config", str(_config(tmp_path)), "--out", str(out)])
    finally:
        peer.kill()
        peer.wait(timeout=5)
    cap = capsys.readouterr()
    assert code == 0, cap.out + cap.err
    _passed(cap.out)
    check_wire_run(_run_dir(out), "irep", "udp")


def test_dryrun_over_rtde_against_the_fake_controller(tmp_path, capsys, monkeypatch):
    robot, scene, tissue = session_world("ur5", "2tumors")
    spec = IndustrialArm.spec
    fake = FakeRtde(robot, scene=scene, tissue=tissue, params=spec.sim, mount=spec.mount,
                    period=1.0 / spec.servo_rate)
    monkeypatch.setitem(sys.modules, "rtde_control", fake.rtde_control)   # what `import rtde_control` finds
    monkeypatch.setitem(sys.modules, "rtde_receive", fake.rtde_receive)
    with FakeNetFT(fake.raw_wrench, rate=1000.0) as ft:
        out = tmp_path / "runs"
        cfg = _config(tmp_path, f'name = "rtde"\nnetft_host = "127.0.0.1"\nnetft_port = {ft.port}\n')
        code = cli.main(["dryrun", "--robot", "ur5", "--backend", "rtde", "--address", "127.0.0.1",
                         "--config", str(cfg), "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.out + cap.err
    _passed(cap.out)
    check_wire_run(_run_dir(out), "ur5", "rtde")
    assert ("RTDEControlInterface", ("127.0.0.1",)) in fake.calls and len(fake.servo_calls()) > 1000

"""`palpate` subcommands through cli.main: help, a short run, view, replay, and bad input
(one line on stderr, exit code 2, no traceback)."""
import json

import pytest

from hw_interfaces.registry import backends_for
from palpation.app import cli


def _bad(capsys, argv, *needles):
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("cmd", [[], ["demo"], ["run"], ["dryrun"], ["view"], ["replay"]])
def test_help(cmd, capsys):
    assert cli.main(cmd + ["--help"]) == 0
    assert "usage: palpate" in capsys.readouterr().out


def test_unknown_robot(capsys):
    _bad(capsys, ["run", "--robot", "puma560", "--budget", "2"], "'puma560'", "ur5")


def test_misspelt_settings_key(tmp_path, capsys):
    cfg = tmp_path / "settings.toml"
    cfg.write_text('robot = "ur5"\nbudjet = 5\n')
    _bad(capsys, ["run", "--config", str(cfg)], "budjet", "did you mean 'budget'")
    cfg.write_text('robot = "ur5"\n[planner]\nv_maks = 0.01\n')
    _bad(capsys, ["run", "--config", str(cfg)], "planner.v_maks", "planner.v_max")
    cfg.write_text('budget = "ten"\n')
    _bad(capsys, ["run", "--config", str(cfg)], "'budget'", "whole number")


def test_phantom_out_of_reach(tmp_path, capsys):
    cfg = tmp_path / "far.toml"
    cfg.write_text('robot = "ur5"\nbudget = 2\norgan_offset = [0.0, 0.0, 1.5]\nreach_grid = [3, 3]\n')
    _bad(capsys, ["run", "--config", str(cfg), "--out", str(tmp_path)], "out of reach", "organ_offset")


def test_missing_phantom_file(tmp_path, capsys):
    _bad(capsys, ["run", "--phantom", str(tmp_path / "nope.csv"), "--budget", "2"], "nope.csv")


def test_a_map_in_metres_is_one_line_and_nothing_else(tmp_path, capsys):
    """The map is checked before the session's header is printed or anything is written."""
    csv = tmp_path / "metres.csv"
    csv.write_text("x_mm,y_mm,stiffness\n0,0,0.5\n0.05,0,0.5\n0,0.05,0.5\n0.05,0.05,2\n")
    code = cli.main(["run", "--phantom", str(csv), "--budget", "2", "--out", str(tmp_path / "runs")])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert [ln for ln in err.splitlines() if ln.strip()] == [err.strip()] and "millimetres" in err
    assert not (tmp_path / "runs").exists()


def test_corrupted_mcap(tmp_path, capsys):
    bad = tmp_path / "log.mcap"
    bad.write_bytes(b"this is not an mcap file at all" * 10)
    _bad(capsys, ["replay", str(bad)], "not an MCAP file")
    _bad(capsys, ["replay", str(tmp_path / "missing.mcap")], "no such log file")


def test_view_not_a_run_dir(tmp_path, capsys):
    _bad(capsys, ["view", str(tmp_path)], "not a finished run directory")


def test_run_writes_a_report(tmp_path, capsys):
    code = cli.main(["run", "--robot", "ur5", "--mode", "discrete", "--budget", "2", "--seed", "3",
                     "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    report = [ln.split("report:")[1].strip() for ln in out.splitlines() if "report:" in ln][0]
    run_dir = tmp_path / report.split("/")[-2]
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["robot"] == "ur5" and s["mode"] == "discrete" and s["measurements"] == 2
    st = json.loads((run_dir / "settings.json").read_text())
    assert st["session"]["seed"] == 3


def test_view_and_replay_of_a_run(ur5_run, capsys):
    d = ur5_run.run_dir
    (d / "scene.html").unlink()
    assert cli.main(["view", str(d)]) == 0
    assert capsys.readouterr().out.strip().endswith("scene.html") and (d / "scene.html").is_file()
    assert cli.main(["replay", str(d / "log.mcap"), "--render"]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/UR5/measured_cf" in out and "safety events: 0" in out
    assert (d / "replay.html").is_file()
    # the log's force maximum is the one the run reported (both are |measured_cf|)
    from palpation.app.replay import replay_summary
    info = replay_summary(d / "log.mcap")
    assert info["max_force_N"] == pytest.approx(ur5_run.summary["max_force_N"], rel=0.05)
    assert info["duration_s"] == pytest.approx(ur5_run.summary["duration_s"], abs=0.1)


def test_demo_short(tmp_path, capsys):
    assert cli.main(["demo", "--budget", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "palpate demo: AAS continuous" in out and "ur5" in out and "report:" in out
    run_dir = next(tmp_path.iterdir())
    for name in ("settings.json", "log.mcap", "stiffness_map.png", "recall.csv", "summary.json",
                 "scene.html", "report.html"):
        assert (run_dir / name).is_file()
    s = json.loads((run_dir / "summary.json").read_text())
    held = round(s["final_recall"] * s["true_regions"])       # the final map's claim, within the search's
    assert s["final_flagged_regions"] <= s["flagged_regions"] and s["final_recall"] <= s["recall"]
    assert f"the final map holds {held} of them and {s['final_flagged_regions'] - held} false alarm(s)" in out


def test_settings_from_toml_and_flags(tmp_path):
    from palpation.app.settings import Settings
    cfg = tmp_path / "s.toml"
    cfg.write_text('robot = "irep"\nbudget = 12\norgan_offset = [0.0, 0.001, 0.0]\n'
                   '[search]\nlengthscale = 0.01\n[planner]\nv_max = 0.01\n')
    st = Settings.from_toml(cfg, budget=7, robot=None)
    assert st.robot == "irep" and st.budget == 7 and st.organ_offset == (0.0, 0.001, 0.0)
    assert st.search == {"lengthscale": 0.01} and st.planner == {"v_max": 0.01}
    # the round trip through as_dict keeps every value
    assert Settings.from_dict(st.as_dict()).as_dict() == st.as_dict()


@pytest.mark.parametrize("data,needle", [
    ({"robot": "ur6"}, "did you mean 'ur5'"),
    ({"mode": "continous"}, "did you mean 'continuous'"),
    ({"depth": -0.001}, "'depth'"),
    ({"reach_grid": [1, 5]}, "'reach_grid'"),
    ({"search": {"lengthscal": 0.01}}, "search.lengthscale"),
    ({"organ_offset": [0, 0]}, "'organ_offset'"),
    ({"acquisition": {"reopn": True}}, "did you mean 'acquisition.reopen'"),
    ({"acquisition": {"exploration": 2.0}}, "exploration must be in"),
    ({"acquisition": {"reopen": "no"}}, "reopen must be true or false"),
    ({"acquisition": {"tau": 0.5}}, "acquisition.tau"),
    ({"algorithm": "unc", "acquisition": {"reopen": True}}, "takes no options"),
])
def test_settings_errors_name_the_key(data, needle):
    from palpation.errors import ConfigError
    from palpation.app.settings import Settings
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        Settings.from_dict(data)


def test_usage_error_is_one_line(capsys):
    _bad(capsys, ["run", "--budget", "many"], "--budget", "invalid int value")


# ---- bad input caught before anything is written (#16 item 5) -------------------------------
def _nothing_written(out):
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


@pytest.mark.parametrize("argv,needles", [
    (["demo", "--budget", "0"], ["'budget'", ">= 1", "got 0"]),
    (["demo", "--budget", "1000000"], ["1000000 measurements", "max_budget = 2000", "raise max_budget"]),
    (["run", "--budget", "1000000"], ["max_budget = 2000", "--max-budget"]),
    (["run", "--time-budget", "86400"], ["max_time_budget = 600", "--max-time-budget"]),
    (["run", "--robot", "dvrk_psm", "--backend", "rtde"], ["'rtde' drives ur5 only", "for dvrk_psm use one of: "
                                                           + ", ".join(backends_for("dvrk_psm"))]),
    (["run", "--robot", "ur5", "--backend", "ros", "--address", "10.0.0.5"], ["'ros' drives dvrk_psm only"]),
    (["run", "--backend", "sim", "--address", "10.0.0.5"], ["'sim' takes no address"]),
    (["run", "--robot", "irep", "--backend", "udp", "--address", "10.0.0.5:99999"], ["'address'", "99999",
                                                                                     "HOST[:PORT]"]),
    (["run", "--robot", "dvrk_psm", "--backend", "ros", "--address", "ftp://10.0.0.5"], ["http://"]),
    (["run", "--backend", "rose"], ["unknown backend 'rose'", "did you mean 'ros'"]),
    (["dryrun", "--robot", "ur5", "--backend", "rtde"], ["pass host=", "--address"]),
])
def test_bad_flags_one_line_nothing_written(argv, needles, tmp_path, capsys):
    out = tmp_path / "runs"
    _bad(capsys, argv + ["--out", str(out)], *needles)
    _nothing_written(out)


def test_a_larger_cap_is_accepted_on_purpose():
    from palpation.app.settings import Settings
    assert Settings(budget=1_000_000, max_budget=2_000_000).budget == 1_000_000
    assert Settings(time_budget=3600.0, budget=None, max_time_budget=7200.0).time_budget == 3600.0


def test_ros_without_a_master_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ROS_MASTER_URI", raising=False)
    out = tmp_path / "runs"
    _bad(capsys, ["run", "--robot", "dvrk_psm", "--backend", "ros", "--out", str(out)], "no ROS master",
         "--address")
    _nothing_written(out)


def test_a_peer_that_does_not_answer_is_refused_before_anything_is_written(tmp_path, capsys):
    import socket
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))                    # a port nobody answers on (held, so it stays free of peers)
    cfg = tmp_path / "s.toml"
    cfg.write_text('robot = "irep"\nbudget = 2\n[backend]\nname = "udp"\nconnect_timeout = 0.3\n')
    out = tmp_path / "runs"
    try:
        _bad(capsys, ["run", "--config", str(cfg), "--address", f"127.0.0.1:{sock.getsockname()[1]}",
                      "--out", str(out)], "127.0.0.1")
    finally:
        sock.close()
    _nothing_written(out)


@pytest.mark.parametrize("toml,needles", [
    ("[planner]\nv_min = 0.02\n", ["[planner]", "v_min", "v_max"]),
    ("time_budget = 20\n[planner]\nv_min = 0.02\n", ["[planner]", "v_min", "v_max"]),   # the dense preset
    ("[planner]\nmeasure_rate = 0\n", ["planner.measure_rate"]),
    ("[planner]\nprimitive_duration = 0\n", ["planner.primitive_duration"]),
    ("[planner]\nw_max = 0\n", ["planner.w_max"]),
    ("robot = \"dvrk_psm\"\n[backend]\nname = \"ros\"\narm_nam = \"PSM2\"\n",
     ["backend.arm_nam", "did you mean 'backend.arm_name'"]),
    ("[backend]\nnetft_host = \"10.0.0.2\"\n", ["backend.netft_host", "option of backend 'rtde'"]),
    ("[backend]\nstale_periods = 0\n", ["backend.stale_periods", ">= 1"]),
    ("address = \"x\"\n[backend]\nname = \"udp\"\naddress = \"y\"\n", ["'address' is given twice"]),
])
def test_bad_settings_file_one_line_in_its_own_key_names(toml, needles, tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text('robot = "irep"\nbudget = 2\n' + toml if "robot" not in toml else toml)
    out = tmp_path / "runs"
    line = _bad(capsys, ["run", "--config", str(cfg), "--out", str(out)], *needles)
    assert "PlannerOptions" not in line and "primitive_duration=" not in line
    _nothing_written(out)


def test_out_and_config_errors_say_what_to_fix(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    _bad(capsys, ["run", "--out", str(afile)], "is a file, not a directory", "give a directory")
    _bad(capsys, ["run", "--out", str(afile / "sub")], f"is under {afile}, a file", "give a directory")
    assert afile.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    _bad(capsys, ["run", "--config", str(tmp_path)], "is a directory", "settings.toml")
    for line in capsys.readouterr():
        assert "Errno" not in line


# ---- a newcomer's path (#16 item 7) ---------------------------------------------------------
def test_settings_toml_round_trip():
    import tomllib
    from palpation.app.settings import Settings
    cases = [Settings(),
             Settings(robot="irep", budget=None, time_budget=20.0, backend="udp", address="10.0.0.2:5000",
                      stale_periods=100, backend_options={"connect_timeout": 1.5}, search={"tau": 0.4},
                      planner={"v_max": 0.01}, acquisition={"reopen": True, "exploration": 0.25}, depth=0.001,
                      organ_offset=(0.0, 0.001, -0.002)),
             Settings(robot="dvrk_psm", backend="ros", address="http://10.0.0.5:11311",
                      backend_options={"arm_name": "PSM2"}, out="/tmp/a \"quoted\" dir", phantom="my map.csv")]
    for st in cases:
        text = st.to_toml()
        back = Settings.from_dict(tomllib.loads(text))
        assert back == st, text
    import re
    assert "[backend]" in cases[1].to_toml() and not re.search(r"^budget =", cases[1].to_toml(), re.M)


def test_run_then_repeat_from_its_settings_toml(tmp_path, capsys):
    """A run directory's settings.toml repeats the run: the same settings, and on the
    simulated (seeded) robot the same measurements."""
    out1, out2 = tmp_path / "a", tmp_path / "b"
    cfg = tmp_path / "first.toml"
    cfg.write_text('robot = "ur5"\nmode = "discrete"\nbudget = 2\nseed = 4\nreach_grid = [5, 5]\n'
                   '[search]\nlengthscale = 0.012\n')
    assert cli.main(["run", "--config", str(cfg), "--out", str(out1)]) == 0
    first = (out1 / "latest").resolve()
    assert f"repeat: palpate run --config {out1}/" in capsys.readouterr().out
    assert cli.main(["run", "--config", str(first / "settings.toml"), "--out", str(out2)]) == 0
    second = (out2 / "latest").resolve()
    st1 = json.loads((first / "settings.json").read_text())["session"]
    st2 = json.loads((second / "settings.json").read_text())["session"]
    assert st1 == {**st2, "out": str(out1)} and st1["search"] == {"lengthscale": 0.012}
    rows = [(d / "recall.csv").read_text() for d in (first, second)]
    assert rows[0] == rows[1]
    s1, s2 = (json.loads((d / "summary.json").read_text()) for d in (first, second))
    assert "found_regions" not in s1 and s1["flagged_regions"] == s2["flagged_regions"]


def test_interrupted_run_leaves_a_summary_and_says_where(tmp_path):
    """Ctrl-C (SIGINT) as soon as the run directory exists: exit 130, the path on stderr,
    and the directory holds settings.toml and a summary.json saying why it ended."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "runs"
    def as_from_a_terminal():
        """SIGINT unblocked and at its default, as a shell starts a command: a mask or an
        ignore inherited from the test process (a library that blocked it) would hide it."""
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen([sys.executable, "-m", "palpation.app.cli", "run", "--mode", "discrete", "--budget", "50",
                          "--out", str(out)], cwd=str(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(root)),
                         preexec_fn=as_from_a_terminal)
    t_end = time.monotonic() + 240
    while not (out / "latest" / "log.mcap").exists():
        assert p.poll() is None and time.monotonic() < t_end, p.communicate()
        time.sleep(0.05)
    status = [x for x in Path(f"/proc/{p.pid}/status").read_text().splitlines() if x.startswith(("SigBlk", "SigIgn"))]
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, (status, err)
    run_dir = (out / "latest").resolve()
    assert err.strip().splitlines()[-1].endswith(f"interrupted; what was measured is in {run_dir}"), err
    s = json.loads((run_dir / "summary.json").read_text())
    assert "interrupted by the user" in s["ended_early"] and s["measurements"] < 50
    assert (run_dir / "settings.toml").is_file()


def _readme_blocks(lang: str) -> list[str]:
    import re
    from pathlib import Path
    return re.findall(rf"```{lang}\n(.*?)```", (Path(__file__).resolve().parents[2] / "README.md").read_text(), re.S)


def test_readme_commands_work_as_written_after_a_demo(tmp_path, capsys, monkeypatch):
    """After a demo (short here) in a fresh directory, the README's `palpate` lines parse
    as written, those on runs/latest run as written, and the venv puts `palpate` on the PATH."""
    import shlex
    import shutil
    import sys
    from pathlib import Path
    block = next(b for b in _readme_blocks("sh") if "palpate view" in b)
    lines = [ln.split("#")[0].strip() for ln in block.splitlines() if ln.strip()]
    assert lines[0] == "source .venv/bin/activate"
    assert shutil.which("palpate", path=str(Path(sys.executable).parent))   # the venv's bin holds it
    commands = [shlex.split(ln) for ln in lines[1:]]
    assert all(c[0] == "palpate" for c in commands)
    parser = cli.build_parser()
    for c in commands:
        parser.parse_args(c[1:])
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "--budget", "2"]) == 0
    for c in commands:
        if any("runs/latest" in a for a in c):
            assert cli.main(c[1:]) == 0, (c, capsys.readouterr().err)
    assert len([d for d in Path("runs").iterdir() if not d.is_symlink()]) == 2     # demo + its repeat


def test_readme_settings_example_is_valid():
    import tomllib
    from palpation.app.settings import Settings
    (block,) = _readme_blocks("toml")
    st = Settings.from_dict(tomllib.loads(block))
    assert st.robot == "dvrk_psm" and st.backend == "sim" and st.planner == {"v_max": 0.01}

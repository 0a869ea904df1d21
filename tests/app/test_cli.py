"""`palpate` subcommands through cli.main: help, a short run, view, replay, and bad input
(one line on stderr, exit code 2, no traceback)."""
import json

import pytest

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


@pytest.mark.parametrize("cmd", [[], ["demo"], ["run"], ["view"], ["replay"]])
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
])
def test_settings_errors_name_the_key(data, needle):
    from palpation.errors import ConfigError
    from palpation.app.settings import Settings
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        Settings.from_dict(data)


def test_usage_error_is_one_line(capsys):
    _bad(capsys, ["run", "--budget", "many"], "--budget", "invalid int value")

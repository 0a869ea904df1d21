"""Studies: tidy results equal to direct run_search calls, identical serial / local pool /
Dask LocalCluster numbers, resume without redoing finished runs, refusal of a changed
spec, validation before anything is written, summary statistics by hand."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

import palpation as pp
from palpation.app import study
from palpation.app.cli import main
from palpation.errors import ConfigError
from palpation.app.study import path_length_at, read_results, run_study, summarise, summarise_time
from palpation.app.study_spec import load_spec, protocol_spec, spec_from_dict
from robots import load_robot

BUDGET, RUNS, ALGS = 8, 3, ["aas", "lse"]
_REAL_EXECUTE = study.execute_job


def tiny(**kw):
    return protocol_spec("paper-discrete", runs=RUNS, algorithms=ALGS, budget=BUDGET, **kw)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "study"
    res = run_study(tiny(), out, workers=1, progress=False)
    return out, res


def test_rows_equal_direct_run_search_calls(serial):
    out, res = serial
    assert res.executed == len(ALGS) * RUNS and res.reused == 0
    rows = read_results(out / "results.csv")
    assert len(rows) == len(ALGS) * RUNS * BUDGET
    assert set(rows[0]) == set(study.COLUMNS)
    for alg in ALGS:
        for run in range(RUNS):
            ref = pp.run_search(pp.Phantom.random(run), alg, budget=BUDGET, seed=run, lengthscale=0.015)
            mine = sorted((r for r in rows if r["algorithm"] == alg and r["run"] == run),
                          key=lambda r: r["measurement"])
            assert [r["measurement"] for r in mine] == list(range(1, BUDGET + 1))
            assert all(r["seed"] == run and r["phantom"] == "random" and r["mode"] == "discrete"
                       and r["study"] == "paper-discrete" for r in mine)
            np.testing.assert_array_equal([r["recall"] for r in mine], ref.recall)
            np.testing.assert_array_equal([r["precision"] for r in mine], ref.precision)


def test_local_pool_identical_to_serial(serial, tmp_path):
    out, _ = serial
    run_study(tiny(), tmp_path / "pool", workers=2, progress=False)
    assert (tmp_path / "pool" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()
    assert (tmp_path / "pool" / "summary.csv").read_bytes() == (out / "summary.csv").read_bytes()


def test_dask_local_cluster_identical_to_serial(serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = run_study(tiny(), tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert res.executed == len(ALGS) * RUNS
    assert (tmp_path / "dask" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


def _counting(monkeypatch, fail_after: int | None = None) -> list:
    calls = []
    real = _REAL_EXECUTE

    def counted(job):
        if fail_after is not None and len(calls) >= fail_after:
            raise KeyboardInterrupt
        calls.append((job.algorithm, job.run))
        return real(job)
    monkeypatch.setattr(study, "execute_job", counted)
    return calls


def test_interrupted_study_resumes_without_redoing(serial, tmp_path, monkeypatch):
    out_ref, _ = serial
    out = tmp_path / "s"
    calls = _counting(monkeypatch, fail_after=2)
    with pytest.raises(KeyboardInterrupt):
        run_study(tiny(), out, workers=1, progress=False)
    files = sorted(p.name for p in (out / "runs").iterdir())
    assert len(files) == 2 and not any(".tmp" in f for f in files)    # finished runs only
    assert not (out / "results.csv").exists()                         # no half table
    calls = _counting(monkeypatch)
    res = run_study(tiny(), out, workers=1, progress=False)
    assert res.executed == len(calls) == len(ALGS) * RUNS - 2 and res.reused == 2
    assert {f"random__{a}__{r:05d}.json" for a, r in calls}.isdisjoint(files)
    assert (out / "results.csv").read_bytes() == (out_ref / "results.csv").read_bytes()
    calls = _counting(monkeypatch)                                    # a third start: nothing to do
    assert run_study(tiny(), out, workers=1, progress=False).executed == 0 and calls == []


def test_truncated_or_stale_run_files_are_redone(serial, tmp_path, monkeypatch):
    out = tmp_path / "s"
    run_study(tiny(), out, workers=1, progress=False)
    (out / "runs" / "random__lse__00001.json").write_text('{"recall": [0.1')   # torn write
    (out / "runs" / ".random__aas__00000.json.tmp-999").write_text("junk")      # leftover temp
    calls = _counting(monkeypatch)
    run_study(tiny(), out, workers=1, progress=False)
    assert calls == [("lse", 1)]
    assert not list((out / "runs").glob(".*tmp*"))
    assert (out / "results.csv").read_bytes() == (serial[0] / "results.csv").read_bytes()


def test_resume_with_a_different_spec_is_refused(serial, tmp_path):
    out = tmp_path / "s"
    run_study(tiny(), out, workers=1, progress=False)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    other = protocol_spec("paper-discrete", runs=RUNS, algorithms=ALGS, budget=BUDGET + 1)
    with pytest.raises(ConfigError, match=r"different spec.*budget"):
        run_study(other, out, workers=1, progress=False)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'"):
        run_study(tiny(), out, scheduler="tcp://127.0.0.1:1", connect_timeout=1.0, progress=False)
    assert time.monotonic() - t0 < 30     # generous bound: the point is that it does not hang
    assert not out.exists()
    rc = main(["study", "--protocol", "paper-discrete", "--runs", "2", "--out", str(out),
               "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot reach the Dask scheduler" in err[0]
    assert not out.exists()


GOOD = """
name = "t"
budget = 4
runs = 2
phantoms = ["2tumors"]
algorithms = ["aas"]
[parameters]
force_noise_sd = 0.0
"""


@pytest.mark.parametrize("edit, message", [
    (("runs = 2", "runs = 2\nbudgett = 5"), r"unknown study key\(s\) \['budgett'\]; valid keys are \['name'"),
    (('["aas"]', '["aas", "ucb"]'), r"unknown algorithm 'ucb'; valid algorithms are \['aas', 'lse', 'unc', 'ei'"),
    (("force_noise_sd", "force_noise"), r"unknown parameter 'force_noise'; valid parameters are \["),
    (('["2tumors"]', '["3tumors"]'), r"unknown phantom '3tumors': valid phantoms are \['random', 'inclusions', "),
    (("budget = 4", 'mode = "spiral"'), r"unknown mode 'spiral'; valid modes are \['discrete', 'continuous'\]"),
    (("budget = 4", "budget = 0"), r"'budget' must be a positive whole number, got 0"),
    (("force_noise_sd = 0.0", "theta = 2.0"), r"theta"),
    (("force_noise_sd = 0.0", "obstacles = []"), r"parameter 'obstacles' cannot be set in a study"),
    (("runs = 2", "runs = 2\nseeds = [1]"), r"either 'runs'.*or 'seeds'"),
    (("[parameters]", "[parameters"), r"not valid TOML"),
    (("budget = 4", 'budget = 4\nrobot = "ur6"'),
     r"unknown robot 'ur6'; valid robots are \['ur5', 'dvrk_psm', 'irep'\]"),
    (("budget = 4", "time_budget = -1.0"), r"time_budget must be a positive number of seconds"),
    (('["2tumors"]', '["suite:gp30:2000"]'), r"a study draws a suite phantom from each run's seed; give suite:gp30"),
    (('["2tumors"]', '["suite:nope"]'),
     r"unknown suite family 'nope' in 'suite:nope'; valid families are \['suite:gp8'"),
    (("[parameters]\n", 'robot = "ur5"\n[parameters]\ntime_model = {probe_cycle = 1.0}\n'),
     r"give 'robot' \(its time model\) or the parameter 'time_model', not both"),
])
def test_bad_study_files_name_the_problem_and_write_nothing(tmp_path, capsys, edit, message):
    f = tmp_path / "study.toml"
    f.write_text(GOOD.replace(*edit))
    with pytest.raises(ConfigError, match=message):
        load_spec(f)
    out = tmp_path / "out"
    assert main(["study", "--config", str(f), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("palpate study: error:")
    assert not out.exists()


@pytest.mark.parametrize("flags, budgets", [(["--budget", "3"], {"budget": 3, "time_budget": None}),
                                           (["--time-budget", "6"], {"budget": None, "time_budget": 6.0})])
def test_cli_config_study_and_overrides(tmp_path, capsys, flags, budgets):
    """--budget replaces the file's count; --time-budget alone replaces it with robot time."""
    f = tmp_path / "study.toml"
    f.write_text(GOOD)
    out = tmp_path / "out"
    assert main(["study", "--config", str(f), "--out", str(out), "--no-progress", "--workers", "1", *flags]) == 0
    spec = json.loads((out / "spec.json").read_text())
    assert spec["seeds"] == [0, 1] and spec["parameters"] == {"force_noise_sd": 0.0}
    assert spec["budget"] == budgets["budget"] and spec.get("time_budget") == budgets["time_budget"]
    rows = read_results(out / "results.csv")
    assert {r["phantom"] for r in rows} == {"2tumors"}
    ref = pp.run_search(pp.Phantom.load("2tumors"), "aas", seed=1, force_noise_sd=0.0, **budgets)
    mine = [r for r in rows if r["run"] == 1]
    np.testing.assert_array_equal([r["recall"] for r in mine], ref.recall)
    np.testing.assert_array_equal([r["t_s"] for r in mine], ref.t)
    assert "| aas |" in capsys.readouterr().out
    assert main(["study", "--out", str(out)]) == 2          # neither --protocol nor --config
    assert main(["study", "--protocol", "paper-discrete", "--time-budget", "5", "--out", str(tmp_path / "p")]) == 2
    assert not (tmp_path / "p").exists()


def test_csv_phantom_is_keyed_by_content(tmp_path):
    src = Path(pp.__file__).parent / "data" / "phantom_2tumors" / "stiffness_map.csv"
    (tmp_path / "m.csv").write_bytes(src.read_bytes())
    d = {"phantoms": ["m.csv"], "algorithms": ["unc"], "runs": 1, "budget": 2}
    spec = spec_from_dict(d, tmp_path)
    assert spec.phantoms[0].kind == "csv" and spec.phantoms[0].key.startswith("m-")
    run_study(spec, tmp_path / "out", workers=1, progress=False)
    lines = (tmp_path / "m.csv").read_text().splitlines()
    head, first = lines[0], lines[1].split(",")
    first[2] = str(float(first[2]) + 1.0)                      # the map changed on disk
    (tmp_path / "m.csv").write_text("\n".join([head, ",".join(first), *lines[2:]]) + "\n")
    with pytest.raises(ConfigError, match="different spec"):
        run_study(spec_from_dict(d, tmp_path), tmp_path / "out", workers=1, progress=False)


def test_summary_mean_and_standard_error_by_hand(serial):
    out, res = serial
    rows = read_results(out / "results.csv")
    summ = {(s["algorithm"], s["measurement"]): s for s in res.summary}
    assert sorted({k for _, k in summ}) == [BUDGET]               # 10/20/30/60 exceed the budget
    for alg in ALGS:
        r = [x["recall"] for x in rows if x["algorithm"] == alg and x["measurement"] == BUDGET]
        mean = sum(r) / len(r)
        se = math.sqrt(sum((v - mean) ** 2 for v in r) / (len(r) - 1)) / math.sqrt(len(r))
        assert summ[(alg, BUDGET)]["recall_mean"] == pytest.approx(mean, abs=1e-15)
        assert summ[(alg, BUDGET)]["recall_se"] == pytest.approx(se, abs=1e-15)
    md = (out / "summary.md").read_text()
    assert f"{summ[('aas', BUDGET)]['recall_mean']:.3f} ± {summ[('aas', BUDGET)]['recall_se']:.3f}" in md
    assert (out / "recall.png").stat().st_size > 1000
    assert {s["measurement"] for s in summarise(rows, at=(2, 5, 99))} == {2, 5, BUDGET}


def test_path_length_closed_form():
    # an L: 3 m along u, then 4 m along v; measurements at 0, 1.5, 3 (corner), 5, 7
    path = np.array([[0, 0], [1, 0], [3, 0], [3, 2], [3, 4]], float)
    pts = np.array([[0, 0], [1.5, 0], [3, 0], [3, 2], [3, 4]], float)
    np.testing.assert_allclose(path_length_at(path, pts), [0, 1.5, 3, 5, 7], atol=1e-12)
    # a loop that passes (1, 0) twice: the second visit is the later arc length
    loop = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, -1]], float)
    pts = np.array([[1, 0], [1, 1], [1, 0], [1, -1]], float)
    np.testing.assert_allclose(path_length_at(loop, pts), [1, 4, 5, 6], atol=1e-12)


def test_continuous_study_has_path_length(tmp_path):
    spec = spec_from_dict({"mode": "continuous", "phantoms": ["2tumors"], "algorithms": ["unc"],
                           "runs": 1, "budget": 6})
    run_study(spec, tmp_path / "c", workers=1, progress=False)
    rows = read_results(tmp_path / "c" / "results.csv")
    ref = pp.run_search(pp.Phantom.load("2tumors"), "unc", mode="continuous", budget=6, seed=0)
    np.testing.assert_array_equal([r["recall"] for r in rows], ref.recall)
    pl = np.array([r["path_length_m"] for r in rows])
    assert pl[0] == 0 and np.all(np.diff(pl) > 0)
    total = np.sum(np.linalg.norm(np.diff(ref.path, axis=0), axis=1))
    assert pl[-1] == pytest.approx(total, rel=1e-9)


def test_a_running_study_locks_its_directory(serial, tmp_path):
    import os
    import subprocess
    import sys
    out = tmp_path / "s"
    out.mkdir()
    (out / ".lock").write_text(str(os.getpid()))               # a live process holds it
    with pytest.raises(ConfigError, match=rf"another process \(pid {os.getpid()}\) is running the study"):
        run_study(tiny(), out, workers=1, progress=False)
    assert not (out / "runs").exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".lock").write_text(str(dead.pid))                   # left behind by a dead process
    run_study(tiny(), out, workers=1, progress=False)
    assert not (out / ".lock").exists()
    assert (out / "results.csv").read_bytes() == (serial[0] / "results.csv").read_bytes()


def test_run_all_collects_figures_judges_targets_and_tolerates_broken_benchmarks(tmp_path):
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[2]
    b = tmp_path / "benchmarks"
    b.mkdir()
    # one verdict met, one whose own "pass" flag contradicts its figures (run_all judges it)
    verdicts = [{"target": "step time", "value": 0.01, "op": "<=", "bound": 0.012, "unit": "s", "pass": True},
                {"target": "ratio", "value": 4.0, "op": ">=", "bound": 5.0, "unit": "x", "pass": True}]
    (b / "step_time.py").write_text(
        "import json, sys\nassert sys.argv[1:] == ['--quick']\nprint('aas 0.01 s')\n"
        f"print(json.dumps({{'benchmark': 'aas_step', 'ours': 0.01, 'anchor': 0.2, 'unit': 's', "
        f"'ratio': 20.0, 'target': '>= 10', 'verdicts': {verdicts!r}, 'pass': True}}))\n")
    (b / "recall_discrete.py").write_text("import json\nprint(json.dumps({'benchmark': 'recall_discrete', "
                                          "'runs': 5, 'aas@10': 0.4, 'aas@30': 0.9, 'pass': False}))\n")
    (b / "plan_time.py").write_text("import sys\nprint('boom', file=sys.stderr)\nsys.exit(3)\n")
    (b / "ik_step.py").write_text("print('no json here')\n")
    # a study outside the suite: run only with --all
    (b / "long_study.py").write_text("import json, pathlib\npathlib.Path(__file__).with_suffix('.ran').touch()\n"
                                     "print(json.dumps({'benchmark': 'long_study', 'pass': True}))\n")
    out = tmp_path / "bench.md"
    out.write_text("# old\n\n## Notes\n\nhand-written study timing\n")
    cmd = [sys.executable, str(root / "benchmarks" / "run_all.py"), "--quick", "--dir", str(b), "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert summary["ok"] == 2 and summary["total"] == 11 and summary["targets"] == 2
    assert set(summary["not_ok"]) == {"plan_time", "coverage_score", "ik_step", "belief_growth",
                                      "recall_continuous", "ik_success", "lift_path", "servo_loop", "growth"}
    assert summary["missed"] == ["aas_step: ratio", "recall_discrete"] and summary["inconsistent"] == ["step_time"]
    assert "MISSED aas_step: ratio" in p.stdout
    doc = out.read_text()
    assert "| aas_step | 0.01 | 0.2 | 20 | s | >= 10 | MISSED (inconsistent) | ok |" in doc
    assert "| aas_step | step time | 0.01 s | <= 0.012 | met |" in doc
    assert "| aas_step | ratio | 4 x | >= 5 | MISSED |" in doc and "| INCONSISTENT |" in doc
    assert f"| recall_discrete | 0.9 | 0.933 | {0.9 / 0.933:.4g} | aas@30 vs paper" in doc
    assert "MISSED (self-reported)" in doc
    assert "failed (exit 3): boom" in doc and "no JSON line printed" in doc and "| missing |" in doc
    assert "model name" not in doc and "- nproc: " in doc and "- numpy: " in doc
    assert doc.rstrip().endswith("hand-written study timing") and "# old" not in doc
    # a second run replaces only what lies between the markers: hand-written text around them stays
    out.write_text(doc.replace("<!-- run_all: begin -->", "Read me first.\n\n<!-- run_all: begin -->")
                   .replace("no JSON line printed", "stale"))
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc2 = out.read_text()
    assert "Read me first." in doc2 and "stale" not in doc2 and "no JSON line printed" in doc2
    assert doc2.count("<!-- run_all: begin -->") == 1 and doc2.rstrip().endswith("hand-written study timing")
    assert not (b / "long_study.ran").exists() and "long_study" not in doc2
    p = subprocess.run(cmd[:-2] + ["--all", "--no-write"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (b / "long_study.ran").exists() and json.loads(p.stdout.strip().splitlines()[-1])["total"] == 12
    assert out.read_text() == doc2


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host-without-port"])
def test_malformed_scheduler_address(tmp_path, address):
    with pytest.raises(ConfigError, match=r"bad Dask scheduler address .*tcp://host:port"):
        run_study(tiny(), tmp_path / "x", scheduler=address, progress=False)
    assert not (tmp_path / "x").exists()


def test_inclusions_phantom_is_a_new_ground_truth_per_seed(tmp_path):
    spec = spec_from_dict({"phantoms": ["inclusions"], "algorithms": ["ei"], "seeds": [4, 9], "budget": 3})
    run_study(spec, tmp_path / "i", workers=1, progress=False)
    rows = read_results(tmp_path / "i" / "results.csv")
    assert [r["run"] for r in rows] == [0] * 3 + [1] * 3 and [r["seed"] for r in rows] == [4] * 3 + [9] * 3
    for seed in (4, 9):
        ref = pp.run_search(pp.Phantom.random_inclusions(seed), "ei", budget=3, seed=seed)
        np.testing.assert_array_equal([r["recall"] for r in rows if r["seed"] == seed], ref.recall)


def test_bad_run_options_are_refused_before_writing(tmp_path):
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        run_study(tiny(), tmp_path / "w", workers=0, progress=False)
    with pytest.raises(ConfigError, match=r"unknown table format 'xlsx'"):
        run_study(tiny(), tmp_path / "w", table_format="xlsx", progress=False)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match="parquet format needs pyarrow"):
            run_study(tiny(), tmp_path / "w", table_format="parquet", progress=False)
    assert not (tmp_path / "w").exists()
    with pytest.raises(ConfigError, match=r"unknown protocol 'paper'; valid protocols are \['paper-discrete'"):
        protocol_spec("paper")


@pytest.mark.parametrize("edit, message", [
    ("acquisition = {exploration = 2.0}", r"phantom '2tumors' with algorithm 'aas': exploration must be in \[0, 1\]"),
    ("start = [0.5, 0.5]", r"phantom '2tumors' with algorithm 'aas': start must be a chart point inside"),
    ("regions = [1000, 1000]", r"phantom '2tumors' with algorithm 'aas': regions \(1000, 1000\) .* GB of memory"),
])
def test_a_parameter_only_the_search_checks_is_refused_before_writing_and_the_fix_runs(
        tmp_path, capsys, edit, message):
    """Parameters SearchOptions accepts but a search refuses (they depend on the algorithm
    or the phantom) fail before spec.json exists, and the corrected study then runs in the
    same directory."""
    f = tmp_path / "study.toml"
    f.write_text(GOOD.replace("force_noise_sd = 0.0", edit))
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=message):
        run_study(load_spec(f), out, workers=2, progress=False)
    assert not out.exists()
    assert main(["study", "--config", str(f), "--out", str(out), "--no-progress", "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("palpate study: error: phantom '2tumors' with algorithm 'aas'")
    assert not out.exists()
    f.write_text(GOOD)
    assert main(["study", "--config", str(f), "--out", str(out), "--no-progress", "--workers", "2"]) == 0
    assert len(list((out / "runs").glob("*.json"))) == 2


def test_a_study_that_finished_no_run_gives_way_to_the_corrected_one(tmp_path, monkeypatch):
    """A study that failed inside its first runs (spec.json written, no run finished) does
    not lock its directory to the failed spec; one with a finished run still does."""
    out = tmp_path / "s"

    def broken(job):
        raise ConfigError("simulated failure inside a worker")

    monkeypatch.setattr(study, "execute_job", broken)
    with pytest.raises(ConfigError, match="simulated failure"):
        run_study(tiny(), out, workers=1, progress=False)
    assert (out / "spec.json").exists() and not list((out / "runs").glob("*.json"))
    monkeypatch.setattr(study, "execute_job", _REAL_EXECUTE)
    fixed = protocol_spec("paper-discrete", runs=RUNS, algorithms=ALGS, budget=BUDGET + 1)
    res = run_study(fixed, out, workers=1, progress=False)
    assert res.executed == RUNS * len(ALGS)
    assert json.loads((out / "spec.json").read_text()) == fixed.to_json()
    with pytest.raises(ConfigError, match=r"different spec.*budget"):
        run_study(tiny(), out, workers=1, progress=False)


def test_a_continuous_planner_that_does_not_fit_the_chart_is_refused_before_writing(tmp_path):
    spec = spec_from_dict({"phantoms": ["2tumors"], "algorithms": ["unc"], "mode": "continuous", "budget": 3,
                           "parameters": {"planner": {"measure_rate": 0.1}}})   # 5 x 1 s plans: 0.5 samples
    with pytest.raises(ConfigError, match=r"phantom '2tumors' with algorithm 'unc': measure_rate 0.1 gives no"):
        run_study(spec, tmp_path / "c", workers=1, progress=False)
    assert not (tmp_path / "c").exists()


def test_a_spec_without_robot_time_keeps_the_json_it_had():
    """Directories written before time budgets resume: the new keys appear only when set."""
    assert not {"time_budget", "robot", "time_models"} & set(tiny().to_json())


def test_a_timed_suite_study_runs_the_benchmarks_search(tmp_path):
    """suite:tumours under the UR5's time model for 20 s of robot time: each run's recall
    and robot times equal the search time_to_find runs (the family's recommended options,
    the robot's chart time model, the dense preset at its palpation speed); a second start
    reuses every run."""
    from dataclasses import asdict

    from palpation.app.timemodel import chart_time_model
    from palpation.suite import recommended_options, suite_phantom

    spec = spec_from_dict({"mode": "continuous", "time_budget": 20, "robot": "ur5", "seeds": [2000, 2001],
                           "phantoms": ["suite:tumours"], "algorithms": ["aas"]})
    assert spec.budget is None and spec.time_budget == 20.0
    res = run_study(spec, tmp_path / "t", workers=1, progress=False)
    rows = read_results(tmp_path / "t" / "results.csv")
    for seed in (2000, 2001):
        ph = suite_phantom("tumours", seed)
        tm = asdict(chart_time_model("ur5", ph.extent)[0])
        ref = pp.run_search(ph, "aas", "continuous", None, seed, time_budget=20.0, time_model=tm,
                            planner={"preset": "dense", "v_max": tm["palpation_speed"]},
                            **recommended_options("tumours", ph))
        mine = [r for r in rows if r["seed"] == seed]
        np.testing.assert_array_equal([r["recall"] for r in mine], ref.recall)
        np.testing.assert_array_equal([r["t_s"] for r in mine], ref.t)
    assert [s["t_s"] for s in res.summary] == [20.0]
    assert "time to recall 0.9" in (tmp_path / "t" / "summary.md").read_text()
    again = run_study(spec, tmp_path / "t", workers=1, progress=False)
    assert again.executed == 0 and again.reused == 2


def test_timed_summary_by_hand():
    """Two runs written out: recall and precision collected by 30 s and at the budget (40
    s), the time to recall 0.9 (one run never: counted at 40 s)."""
    runs = {0: ([5.0, 20.0, 31.0], [0.5, 0.9, 1.0], [1.0, 0.5, 0.6]), 1: ([12.0, 35.0], [0.2, 0.6], [0.0, 1.0])}
    rows = [{"phantom": "p", "algorithm": "aas", "run": i, "t_s": t, "recall": r, "precision": q}
            for i, (ts, rs, qs) in runs.items() for t, r, q in zip(ts, rs, qs)]
    out = {s["t_s"]: s for s in summarise_time(rows, 40.0)}
    assert sorted(out) == [30.0, 40.0]
    assert out[30.0]["recall_mean"] == pytest.approx((0.9 + 0.2) / 2)
    assert out[30.0]["recall_se"] == pytest.approx(abs(0.9 - 0.2) / 2)        # sd / sqrt(2) of two values
    assert out[30.0]["precision_mean"] == pytest.approx((0.5 + 0.0) / 2)
    assert out[40.0]["recall_mean"] == pytest.approx((1.0 + 0.6) / 2)
    assert out[40.0]["t90_median_s"] == pytest.approx((20.0 + 40.0) / 2) and out[40.0]["t90_reached"] == 1
    early = {s["t_s"]: s for s in summarise_time(rows, 4.0)}                 # before any measurement
    assert early[4.0]["recall_mean"] == 0.0 and early[4.0]["precision_mean"] == 1.0


def test_the_docs_timed_study_file_is_valid(tmp_path):
    """The TOML example of docs/studies.md's robot-time section reads as written, with
    the dVRK's time model resolved per phantom."""
    text = (Path(__file__).parents[2] / "docs" / "studies.md").read_text()
    block = text.split("## Robot time", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "s.toml").write_text(block)
    spec = load_spec(tmp_path / "s.toml")
    assert spec.robot == "dvrk_psm" and spec.time_budget == 120.0 and spec.budget is None
    assert set(spec.time_models) == {p.key for p in spec.phantoms}
    assert spec.time_models["suite-tumours"]["palpation_speed"] == pytest.approx(load_robot("dvrk_psm").palpation_speed)

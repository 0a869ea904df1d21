"""Run the benchmark suite (EXPECTED), judge every target, and write the verdicts into
docs/benchmarks.md.

The suite is the per-commit benchmarks, about 20 minutes in all. The other scripts in
benchmarks/ are studies (time_to_find, discrete_defaults, lengthscale_auto, ...) that take
from minutes to hours and report in docs/ by hand; `--all` appends them, `--only` picks any.

Each benchmark script runs as its own subprocess (one BLAS thread) and ends by printing
one JSON line; this script reads that line and
- prints a table of the headline figures (benchmark, ours, anchor, ratio, target, pass);
- judges every target itself: a benchmark's "verdicts" (``_verdict.check`` dicts: value,
  op, bound) are re-evaluated here, so a flag that disagrees with its own figures is
  reported as inconsistent; a benchmark without verdicts but with a "pass" flag is shown
  as self-reported; a missed target is printed as MISSED;
- writes the generated part of docs/benchmarks.md between the markers
  ``<!-- run_all: begin -->`` and ``<!-- run_all: end -->`` (the machine, the table, the
  verdicts and every benchmark's JSON line); everything outside the markers is kept as
  written by hand (a report without markers: its "## Notes" section onwards is kept).
A benchmark that is missing, fails, times out or prints no JSON line is reported as such;
the others still run.

    python benchmarks/run_all.py [--quick] [--only step_time,ik_step | --all] [--timeout 3600]
                                 [--out docs/benchmarks.md | --no-write] [--dir benchmarks]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import datetime
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

from _verdict import evaluate

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- run_all: begin -->", "<!-- run_all: end -->"
#: the suite in reading order; `--all` appends every other benchmarks/*.py found
EXPECTED = ("step_time", "recall_discrete", "plan_time", "coverage_score", "belief_growth", "recall_continuous",
            "ik_step", "ik_success", "lift_path", "servo_loop", "growth")
#: benchmarks without an "ours"/"anchor" pair: name -> (headline figure from the JSON, its
#: label, the published anchor or None, the anchor's source)
HEADLINE = {
    "recall_discrete": (lambda j: j.get("aas@30"), "aas@30", 0.933, "paper Fig. 4 (AAS recall @30, 100 runs)"),
    "recall_continuous": (lambda j: j.get("aas@30"), "aas@30", None, None),
    "lift_path": (lambda j: max((j[r] for r in ("ur5", "dvrk_psm", "irep") if r in j), default=None),
                  "s to lift the path, worst robot", None, None),
    "growth": (lambda j: (j.get("aas_n") or {}).get("slope", {}).get("last"),
               "log-log slope of the AAS step vs n (largest two n)", None, None),
}


def run_one(script: Path, quick: bool, timeout: float) -> dict:
    """Run one benchmark script; returns {"name", "status", "seconds", "json"?, "stderr"?}."""
    name = script.stem
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, str(script), *(["--quick"] if quick else [])], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"name": name, "status": f"timed out after {timeout:g} s", "seconds": timeout}
    dt = time.perf_counter() - t0
    last = None
    for line in reversed(p.stdout.strip().splitlines()):
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict):
            last = obj
            break
    err = (p.stderr.strip().splitlines() or [""])[-1][:200]
    if p.returncode != 0:
        return {"name": name, "status": f"failed (exit {p.returncode}): {err}", "seconds": dt, "json": last}
    if last is None:
        return {"name": name, "status": "no JSON line printed", "seconds": dt}
    return {"name": name, "status": "ok", "seconds": dt, "json": last}


def judge(result: dict) -> tuple[list[dict], object, str]:
    """(the benchmark's verdicts, each with "pass" recomputed here; overall pass: True, False
    or None for no verdict; how it was judged: "judged", "inconsistent", "self-reported",
    "no target" or "not run")."""
    j = result.get("json")
    if result["status"] != "ok" or not j:
        return [], None, "not run"
    vs = j.get("verdicts")
    if isinstance(vs, list) and vs:
        judged = []
        consistent = True
        for v in vs:
            ok = evaluate(v)
            consistent &= v.get("pass") is ok
            judged.append(dict(v, pass_=ok))
        overall = all(v["pass_"] for v in judged)
        consistent &= j.get("pass") is overall
        return judged, overall, "judged" if consistent else "inconsistent"
    if isinstance(j.get("pass"), bool):
        return [], j["pass"], "self-reported"
    return [], None, "no target"


def _num(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float)):
        return f"{x:.4g}"
    return str(x)


def _verdict_word(ok) -> str:
    return {True: "met", False: "MISSED", None: "-"}[ok]


def row(result: dict) -> dict:
    """Table row of one result: ours, anchor, ratio, unit, target, pass, status."""
    j = result.get("json") or {}
    name = j.get("benchmark", result["name"])
    _, overall, how = judge(result)
    r = {"benchmark": name, "script": result["name"], "status": result["status"],
         "seconds": result.get("seconds"), "pass": overall, "judged": how}
    if "ours" in j:
        r.update(ours=j.get("ours"), anchor=j.get("anchor"), ratio=j.get("ratio"), unit=j.get("unit", ""),
                 target=j.get("target", ""))
        return r
    if result["name"] in HEADLINE:
        get, label, anchor, source = HEADLINE[result["name"]]
        ours = get(j) if j else None
    else:                                                 # the first numeric figure we find
        label = next((k for k, v in j.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                      and k not in ("runs", "seconds")), None)
        ours, anchor, source = (j.get(label) if label else None), None, None
    ratio = (ours / anchor) if isinstance(ours, (int, float)) and anchor else None
    r.update(ours=ours, anchor=anchor, ratio=ratio, unit=(label or "") + (f" vs {source}" if source else ""),
             target=j.get("target", ""))
    return r


def table(rows: list[dict]) -> str:
    """Markdown table of the rows."""
    out = ["| benchmark | ours | anchor | ratio | unit / figure | target | pass | status | wall (s) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        verdict = _verdict_word(r.get("pass")) + ("" if r.get("judged") in ("judged", "not run", "no target")
                                                  else f" ({r['judged']})")
        out.append(f"| {r['benchmark']} | {_num(r.get('ours'))} | {_num(r.get('anchor'))} | "
                   f"{_num(r.get('ratio'))} | {r.get('unit', '')} | {r.get('target', '')} | {verdict} | "
                   f"{r['status']} | {_num(r.get('seconds'))} |")
    return "\n".join(out)


def verdict_table(results: list[dict]) -> str:
    """Markdown table of every judged target: benchmark, target, figure, bound, verdict."""
    out = ["| benchmark | target | figure | bound | verdict |", "|---|---|---|---|---|"]
    for res in results:
        vs, overall, how = judge(res)
        name = (res.get("json") or {}).get("benchmark", res["name"])
        if not vs:
            if how == "self-reported":
                out.append(f"| {name} | {(res['json'] or {}).get('target', '')} | (self-reported) | | "
                           f"{_verdict_word(overall)} |")
            continue
        for v in vs:
            note = f" ({v['note']})" if v.get("note") else ""
            out.append(f"| {name} | {v.get('target', '')}{note} | {_num(v.get('value'))} {v.get('unit', '')} | "
                       f"{v.get('op', '')} {_num(v.get('bound'))} | {_verdict_word(v['pass_'])} |")
        if how == "inconsistent":
            out.append(f"| {name} | the benchmark's own pass flags disagree with its figures | | | INCONSISTENT |")
    return "\n".join(out)


def machine() -> dict:
    """What the figures were measured on."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import numpy
        np_version = numpy.__version__
    except ImportError:  # pragma: no cover
        np_version = "not installed"
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(), "numpy": np_version,
            "platform": platform.platform(), "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "commit": commit, "load_average_1min": round(os.getloadavg()[0], 2)}


def generated(rows: list[dict], results: list[dict], info: dict, quick: bool) -> str:
    """The generated part of the report (between the markers)."""
    lines = [BEGIN, "", "Written by `benchmarks/run_all.py`" + (" --quick (smoke settings: few repetitions / "
                                                               "runs, figures are indicative only)" if quick else
                                                               " (full settings)") + ". Each benchmark ran as its "
             "own subprocess with one BLAS thread; ours and the anchor come from the same run (ratio = anchor / "
             "ours for times; for recall, ours / published). Every target is judged here from the figures the "
             "benchmark printed (value, comparison, bound); a missed target reads MISSED.", "",
             "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    lines += ["", "## Results", "", table(rows), "", "## Verdicts", "", verdict_table(results), "",
              "## Raw JSON lines", ""]
    for r in results:
        lines.append(f"- `{r['name']}`: " + (f"`{json.dumps(r['json'])}`" if r.get("json") else r["status"]))
    lines += ["", END]
    return "\n".join(lines)


def write_doc(path: Path, body: str) -> None:
    """Replace the generated part of the report at `path` by `body`, keeping the rest."""
    try:
        text = path.read_text()
    except OSError:
        text = ""
    i, j = text.find(BEGIN), text.find(END)
    if i >= 0 and j > i:
        new = text[:i] + body + text[j + len(END):]
    else:                                                # no markers yet: keep "## Notes" onwards
        k = text.find("\n## Notes")
        kept = text[k + 1:] if k >= 0 else ""
        new = "# Benchmarks\n\n" + body + ("\n\n" + kept if kept else "\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(new if new.endswith("\n") else new + "\n")
    os.replace(tmp, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="pass --quick to every benchmark (smoke run)")
    ap.add_argument("--only", default=None, help="comma-separated benchmark names")
    ap.add_argument("--all", action="store_true", help="the suite and then every other script in --dir "
                    "(the studies: hours)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per benchmark (default 300 quick, 3600)")
    ap.add_argument("--dir", default=str(ROOT / "benchmarks"), help="where the benchmark scripts are")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"), help="the Markdown report")
    ap.add_argument("--no-write", action="store_true", help="print only, do not write the report")
    args = ap.parse_args(argv)
    bdir = Path(args.dir)
    timeout = args.timeout or (300.0 if args.quick else 3600.0)
    found = {p.stem: p for p in sorted(bdir.glob("*.py")) if p.stem != "run_all" and not p.stem.startswith("_")}
    names = list(EXPECTED) + ([n for n in found if n not in EXPECTED] if args.all else [])
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
    results = []
    for name in names:
        if name not in found:
            results.append({"name": name, "status": "missing", "seconds": None})
        else:
            print(f"running {name}{' --quick' if args.quick else ''} ...", file=sys.stderr, flush=True)
            results.append(run_one(found[name], args.quick, timeout))
        print(f"  {name}: {results[-1]['status']}", file=sys.stderr, flush=True)
    rows = [row(r) for r in results]
    info = machine()
    print(table(rows))
    print()
    print(verdict_table(results))
    missed = [f"{(r.get('json') or {}).get('benchmark', r['name'])}: {v['target']}"
              for r in results for v in judge(r)[0] if not v["pass_"]]
    missed += [r["name"] for r in results if judge(r)[2] == "self-reported" and judge(r)[1] is False]
    for m in missed:
        print(f"MISSED {m}")
    print(f"\n{info['nproc']} x {info['cpu']}; python {info['python']}, numpy {info['numpy']}; {info['date']}")
    if not args.no_write:
        write_doc(Path(args.out), generated(rows, results, info, args.quick))
        print(f"wrote {args.out}")
    print(json.dumps({"benchmark": "run_all", "quick": args.quick,
                      "ok": sum(r["status"] == "ok" for r in results), "total": len(results),
                      "not_ok": [r["name"] for r in results if r["status"] != "ok"],
                      "targets": sum(len(judge(r)[0]) for r in results), "missed": missed,
                      "inconsistent": [r["name"] for r in results if judge(r)[2] == "inconsistent"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

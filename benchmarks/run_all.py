"""Run every benchmark in benchmarks/ and collect one table of our figures against the anchors.

Each benchmark script runs as its own subprocess (one BLAS thread) and ends by printing
one JSON line; this script reads that line, prints a table (benchmark, ours, anchor,
ratio, target, status) and writes docs/benchmarks.md with the table, every benchmark's
full JSON line, and the machine it ran on (a "## Notes" section already in the report is
kept as it is). A benchmark that is missing, fails, times
out or prints no JSON line is reported as such; the others still run.

    python benchmarks/run_all.py [--quick] [--only step_time,ik_step] [--timeout 3600]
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

ROOT = Path(__file__).resolve().parents[1]
#: the suite in reading order; any other benchmarks/*.py found is appended
EXPECTED = ("step_time", "recall_discrete", "plan_time", "belief_growth", "recall_continuous", "ik_step",
            "lift_path", "servo_loop")
#: benchmarks without an "ours"/"anchor" pair: name -> (headline figure from the JSON, its
#: label, the published anchor or None, the anchor's source)
HEADLINE = {
    "recall_discrete": (lambda j: j.get("aas@30"), "aas@30", 0.933, "paper Fig. 4 (AAS recall @30, 100 runs)"),
    "recall_continuous": (lambda j: j.get("aas@30"), "aas@30", None, None),
    "lift_path": (lambda j: max((j[r] for r in ("ur5", "dvrk_psm", "irep") if r in j), default=None),
                  "s to lift the path, worst robot", None, None),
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


def _num(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float)):
        return f"{x:.4g}"
    return str(x)


def row(result: dict) -> dict:
    """Table row of one result: ours, anchor, ratio, unit, target, status."""
    j = result.get("json") or {}
    name = j.get("benchmark", result["name"])
    r = {"benchmark": name, "script": result["name"], "status": result["status"],
         "seconds": result.get("seconds"), "pass": j.get("pass")}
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
        out.append(f"| {r['benchmark']} | {_num(r.get('ours'))} | {_num(r.get('anchor'))} | "
                   f"{_num(r.get('ratio'))} | {r.get('unit', '')} | {r.get('target', '')} | {_num(r.get('pass'))} | "
                   f"{r['status']} | "
                   f"{_num(r.get('seconds'))} |")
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


def write_doc(path: Path, rows: list[dict], results: list[dict], info: dict, quick: bool,
              extra: str = "") -> None:
    """docs/benchmarks.md: the machine, the table, and every benchmark's JSON line."""
    lines = ["# Benchmarks", "",
             "Written by `benchmarks/run_all.py`" + (" --quick (smoke settings: few repetitions / runs, "
                                                    "figures are indicative only)" if quick else
                                                    " (full settings)") + ". Each benchmark ran as its own "
             "subprocess with one BLAS thread; ours and the anchor come from the same run "
             "(ratio = anchor / ours for times; for recall, ours / published). \"pass\" is the "
             "benchmark's own verdict on its target where it prints one.", "",
             "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    lines += ["", "## Results", "", table(rows), "", "## Raw JSON lines", ""]
    for r in results:
        lines.append(f"- `{r['name']}`: " + (f"`{json.dumps(r['json'])}`" if r.get("json") else r["status"]))
    if extra:
        lines += ["", extra.rstrip()]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def kept_notes(path: Path) -> str:
    """The hand-written part of an existing report: from its "## Notes" heading to the end."""
    try:
        text = path.read_text()
    except OSError:
        return ""
    i = text.find("\n## Notes")
    return text[i + 1:] if i >= 0 else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="pass --quick to every benchmark (smoke run)")
    ap.add_argument("--only", default=None, help="comma-separated benchmark names")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per benchmark (default 300 quick, 3600)")
    ap.add_argument("--dir", default=str(ROOT / "benchmarks"), help="where the benchmark scripts are")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"), help="the Markdown report")
    ap.add_argument("--no-write", action="store_true", help="print only, do not write the report")
    args = ap.parse_args(argv)
    bdir = Path(args.dir)
    timeout = args.timeout or (300.0 if args.quick else 3600.0)
    found = {p.stem: p for p in sorted(bdir.glob("*.py")) if p.stem != "run_all" and not p.stem.startswith("_")}
    names = list(EXPECTED) + [n for n in found if n not in EXPECTED]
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
    print(f"\n{info['nproc']} x {info['cpu']}; python {info['python']}, numpy {info['numpy']}; {info['date']}")
    if not args.no_write:
        write_doc(Path(args.out), rows, results, info, args.quick, kept_notes(Path(args.out)))
        print(f"wrote {args.out}")
    print(json.dumps({"benchmark": "run_all", "quick": args.quick,
                      "ok": sum(r["status"] == "ok" for r in results), "total": len(results),
                      "not_ok": [r["name"] for r in results if r["status"] != "ok"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

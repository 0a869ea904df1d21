"""Studies: many searches (phantoms x algorithms x seeds), run in parallel on the local
cores or on a Dask cluster, persisted run by run so that an interrupted study resumes,
and summarised as a tidy table, a recall figure and a mean ± standard-error table.

    from palpation.app.study import run_study
    from palpation.app.study_spec import protocol_spec
    out = run_study(protocol_spec("paper-discrete", runs=100), "studies/paper-discrete")

A study directory holds::

    spec.json              the study's spec; a resume with another spec is refused
    runs/<phantom>__<algorithm>__<run>.json   one finished run each (written atomically)
    results.csv            tidy: one row per (phantom, algorithm, run, measurement count)
    summary.csv / .md      mean ± standard error of recall (and precision) at 10/20/30/60
                           measurements; with a time budget at 30/60/120/300 s of robot
                           time, and the time to recall 0.9 (median, quartiles)
    recall.png             mean recall ± one standard error vs measurements (or robot
                           time), per phantom

Each run is seeded only by its own seed (the phantom of a "random" study is
`Phantom.random(seed)`, the start point is drawn from `seed`), and every worker pins
BLAS to one thread, so results do not depend on where or in which order runs execute.
Local workers die with the study process, also when it is killed (`parent_watch`).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
from matplotlib.figure import Figure      # no pyplot: no global backend state
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from ..errors import ConfigError
from ..search import run_search
from .parent_watch import die_with_parent
from ..metrics import recall_at_time, time_to_recall
from .study_spec import PROTOCOLS, PhantomSpec, StudySpec, check_cells, load_spec, protocol_spec

__all__ = ["Job", "StudyResult", "run_study", "execute_job", "read_results", "summarise", "summarise_time",
           "register", "path_length_at"]

COLUMNS = ("study", "algorithm", "mode", "phantom", "run", "seed", "measurement", "recall", "precision", "t_s")
SUMMARY_AT = (10, 20, 30, 60)             # measurements
SUMMARY_AT_S = (30.0, 60.0, 120.0, 300.0)  # s of robot time, in a study with a time budget
FOUND = 0.9                                # the recall whose robot time a timed study reports


@dataclass(frozen=True)
class Job:
    """One run of a study: `algorithm` on `phantom` with `seed`; `run` is the seed's index;
    `parameters` the study's options for this phantom (`StudySpec.parameters_for`)."""

    study: str
    mode: str
    budget: int | None
    phantom: PhantomSpec
    algorithm: str
    run: int
    seed: int
    parameters: dict
    time_budget: float | None = None

    @property
    def filename(self) -> str:
        return f"{self.phantom.key}__{self.algorithm}__{self.run:05d}.json"


@dataclass
class StudyResult:
    """What `run_study` did: the output directory, runs executed now / found finished."""

    out: Path
    executed: int
    reused: int
    results_csv: Path
    summary: list[dict]
    seconds: float


def _init_worker(parent_pid: int) -> None:
    """A local worker: it dies with the study process (even after a SIGKILL of it) and
    uses one BLAS thread (two cores: OpenBLAS threads oversubscribe)."""
    die_with_parent(parent_pid)
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    threadpool_limits(1)


def _execute_one_thread(job: Job) -> dict:
    """`execute_job` with BLAS limited to one thread for its duration (serial and Dask)."""
    with threadpool_limits(1):
        return execute_job(job)


def path_length_at(path: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Arc length (m) along the executed polyline `path` (m, 2) up to each measurement of
    `points` (n, 2), measurements in execution order: each point is projected on the
    path, searching forward from the previous measurement's position."""
    path = np.asarray(path, dtype=float)
    points = np.asarray(points, dtype=float)
    if len(path) < 2:
        return np.zeros(len(points))
    a, b = path[:-1], path[1:]
    d = b - a
    seg = np.linalg.norm(d, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    out = np.empty(len(points))
    j0 = 0
    for i, p in enumerate(points):
        t = np.clip(np.einsum("ij,ij->i", p - a[j0:], d[j0:]) / dd[j0:], 0.0, 1.0)
        dist = np.linalg.norm(a[j0:] + t[:, None] * d[j0:] - p, axis=1)
        on = np.flatnonzero(dist <= max(1e-9, 1e-6 * cum[-1]))
        k = int(on[0]) if on.size else int(np.argmin(dist))
        j0 += k
        out[i] = cum[j0] + t[k] * seg[j0]
    return out


def execute_job(job: Job) -> dict:
    """Run one search; returns the run record (recall, precision and robot time per
    measurement, and the path length along the executed path for continuous runs)."""
    t0 = time.perf_counter()
    phantom = job.phantom.make(job.seed)
    res = run_search(phantom, job.algorithm, mode=job.mode, budget=job.budget, seed=job.seed,
                     time_budget=job.time_budget, **job.phantom.search_options(phantom, job.parameters))
    rec = {"study": job.study, "algorithm": job.algorithm, "mode": job.mode, "phantom": job.phantom.key,
           "run": job.run, "seed": job.seed, "budget": job.budget, "time_budget": job.time_budget,
           "recall": [float(x) for x in res.recall], "precision": [float(x) for x in res.precision],
           "t": [float(x) for x in res.t]}
    if job.mode == "continuous" and res.path is not None:
        rec["path_length_m"] = [float(x) for x in path_length_at(res.path, res.points)]
    rec["seconds"] = time.perf_counter() - t0
    return rec


def _jobs(spec: StudySpec) -> list[Job]:
    return [Job(spec.name, spec.mode, spec.budget, ph, alg, i, s, spec.parameters_for(ph), spec.time_budget)
            for ph in spec.phantoms for alg in spec.algorithms for i, s in enumerate(spec.seeds)]


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _finished(path: Path, job: Job) -> bool:
    """A run file counts as finished if it parses and belongs to the job (a run under a
    time budget: the same budgets; else its measurement count is the budget)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if rec.get("algorithm") != job.algorithm or rec.get("seed") != job.seed:
        return False
    if job.time_budget is not None:
        return rec.get("time_budget") == job.time_budget and rec.get("budget") == job.budget
    return len(rec.get("recall", ())) == job.budget


class _Lock:
    """DIR/.lock holding this process's pid, so that two processes never run one study
    directory at once; a lock left by a dead process is taken over."""

    def __init__(self, out: Path):
        self.path = out / ".lock"

    def __enter__(self) -> "_Lock":
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ConfigError(f"another process (pid {pid}) is running the study in {self.path.parent}; "
                                      f"wait for it, or remove {self.path} if that process is gone") from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise ConfigError(f"cannot lock {self.path}; remove it if no study is running there")

    def __exit__(self, *exc: Any) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _prepare_dir(spec: StudySpec, out: Path, write: bool = True) -> None:
    """Check that `out` is new or holds a study with this spec; if `write`, create
    runs/ and spec.json and clear temp files left by an interrupted write."""
    want = spec.to_json()
    f = out / "spec.json"
    replace = not f.exists()
    if f.exists():
        finished = any((out / "runs").glob("*.json"))
        try:
            have = json.loads(f.read_text())
        except ValueError:
            if finished:
                raise ConfigError(f"{f} is not valid JSON; remove the study directory {out} or use another "
                                  "--out") from None
            have = None
        if have != want:
            if finished:
                diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
                raise ConfigError(f"{out} holds a study with a different spec (differs in {diff}); "
                                  f"resume with the same settings, or choose another --out")
            replace = True       # a study that finished no run (it failed at once): nothing to keep
    elif out.exists() and any(p.name != ".lock" for p in out.iterdir()):
        raise ConfigError(f"{out} exists and is not a study directory (no spec.json); choose another --out")
    if not write:
        return
    (out / "runs").mkdir(parents=True, exist_ok=True)
    if replace:
        _write_atomic(f, json.dumps(want, indent=1) + "\n")
    for stale in (out / "runs").glob(".*.tmp-*"):
        stale.unlink(missing_ok=True)


def _connect(address: str, timeout: float):
    """A dask.distributed Client on `address`, or ConfigError within about `timeout` s."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask is a pinned dependency
        raise ConfigError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    from distributed.comm.addressing import get_address_host_port
    if not isinstance(address, str) or not address.startswith("inproc://"):
        try:
            get_address_host_port(address)
        except (ValueError, TypeError) as e:
            raise ConfigError(f"bad Dask scheduler address {address!r} ({e}); give it as tcp://host:port, "
                              "e.g. tcp://10.0.0.5:8786") from None
    if not timeout > 0:
        raise ConfigError(f"connect timeout must be > 0 s, got {timeout!r}")
    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise ConfigError(f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s "
                          f"({type(e).__name__}: {e}); check the address (tcp://host:8786) and "
                          "that the scheduler is running, or drop --scheduler to run on local cores") from None


def _local_results(jobs: list[Job], workers: int) -> Iterator[dict]:
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            yield _execute_one_thread(job)
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), initializer=_init_worker,
                             initargs=(os.getpid(),)) as pool:
        pending = {pool.submit(execute_job, j) for j in jobs}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def _dask_results(client, jobs: list[Job]) -> Iterator[dict]:
    from distributed import as_completed
    futures = client.map(_execute_one_thread, jobs, pure=False)
    try:
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        client.cancel(futures)


def run_study(spec: StudySpec, out: str | Path, workers: int | None = None, scheduler: str | None = None,
              connect_timeout: float = 5.0, progress: bool = True, table_format: str = "csv",
              echo: Callable[[str], Any] | None = None) -> StudyResult:
    """Run (or resume) `spec` into directory `out`; returns what was done.

    Args:
        spec: the study (see `palpation.app.study_spec`).
        out: study directory; created, or resumed if it holds the same spec.
        workers: local processes (default os.cpu_count(); 1 = serial, in this process).
        scheduler: a dask.distributed scheduler address (tcp://host:8786); runs go there.
        connect_timeout: seconds to wait for the scheduler before a ConfigError.
        progress: show a tqdm bar over runs (stderr).
        table_format: "csv" (default) or "parquet" (needs pyarrow) for the tidy table.
        echo: where the summary table is printed (default: not printed).

    Raises:
        ConfigError: a parameter a cell's search refuses (`check_cells`), a different study
        in `out` (one that finished no run is replaced), an unreachable scheduler, a bad
        format (before anything is written).
    """
    t0 = time.perf_counter()
    if table_format not in ("csv", "parquet"):
        raise ConfigError(f"unknown table format {table_format!r}; valid formats are ['csv', 'parquet']")
    if table_format == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError("the parquet format needs pyarrow (pip install pyarrow); or use csv") from None
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    check_cells(spec)
    out = Path(out)
    client = _connect(scheduler, connect_timeout) if scheduler else None
    try:
        _prepare_dir(spec, out, write=False)        # refuse a foreign directory before touching it
        out.mkdir(parents=True, exist_ok=True)
        with _Lock(out):
            _prepare_dir(spec, out)
            jobs = _jobs(spec)
            runs_dir = out / "runs"
            todo = [j for j in jobs if not _finished(runs_dir / j.filename, j)]
            n = _execute(todo, runs_dir, client, workers,
                         _bar(progress, len(jobs), len(jobs) - len(todo), spec.name))
            rows = list(_rows(spec, runs_dir))
            table = _write_table(rows, out, table_format, spec.mode == "continuous")
            summary = summarise(rows) if spec.time_budget is None else summarise_time(rows, spec.time_budget)
            _write_summary(summary, out)
            _figure(rows, out, spec)
    finally:
        if client is not None:
            client.close()
    if echo is not None:
        echo(summary_markdown(summary))
    return StudyResult(out, n, len(jobs) - len(todo), table, summary, time.perf_counter() - t0)


def _bar(progress: bool, total: int, initial: int, name: str):
    if not progress:
        return None
    return tqdm(total=total, initial=initial, unit="run", desc=name, file=sys.stderr, dynamic_ncols=True)


def _execute(todo: list[Job], runs_dir: Path, client, workers: int, bar) -> int:
    """Run `todo` (on the Dask client, or local workers) and persist each finished run."""
    by_key = {(j.phantom.key, j.algorithm, j.run): j for j in todo}
    results = _dask_results(client, todo) if client is not None else _local_results(todo, workers)
    n = 0
    try:
        for rec in results:
            job = by_key[(rec["phantom"], rec["algorithm"], rec["run"])]
            _write_atomic(runs_dir / job.filename, json.dumps(rec) + "\n")
            n += 1
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return n


def _rows(spec: StudySpec, runs_dir: Path) -> Iterator[dict]:
    """The tidy rows, assembled from the run files in the spec's order."""
    for job in _jobs(spec):
        rec = json.loads((runs_dir / job.filename).read_text())
        pl, t = rec.get("path_length_m"), rec.get("t")       # t: absent in runs written before it
        for m, (r, p) in enumerate(zip(rec["recall"], rec["precision"]), start=1):
            row = {"study": spec.name, "algorithm": job.algorithm, "mode": spec.mode, "phantom": job.phantom.key,
                   "run": job.run, "seed": job.seed, "measurement": m, "recall": r, "precision": p}
            if t is not None:
                row["t_s"] = t[m - 1]
            if pl is not None:
                row["path_length_m"] = pl[m - 1]
            yield row


def _write_table(rows: list[dict], out: Path, table_format: str, continuous: bool) -> Path:
    cols = list(COLUMNS) + (["path_length_m"] if continuous else [])
    if table_format == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq
        path = out / "results.parquet"
        tmp = path.with_name(".results.parquet.tmp")
        pq.write_table(pa.Table.from_pydict({c: [r.get(c) for r in rows] for c in cols}), tmp)
        os.replace(tmp, path)
        return path
    path = out / "results.csv"
    tmp = path.with_name(".results.csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)
    return path


def read_results(path: str | Path) -> list[dict]:
    """Read a results.csv back (numbers as int / float; an empty t_s, a run written before
    robot time was recorded, is left out)."""
    ints, floats = ("run", "seed", "measurement"), ("recall", "precision", "t_s", "path_length_m")
    with open(path, newline="") as f:
        return [{k: int(v) if k in ints else float(v) if k in floats else v for k, v in r.items() if v != ""}
                for r in csv.DictReader(f)]


def _groups(rows: Iterable[dict]) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """(phantom, algorithm) -> {"recall": (runs, budget), "precision": ..., ["path_length_m"]}."""
    acc: dict[tuple[str, str], dict[int, dict[str, list]]] = {}
    for r in rows:
        runs = acc.setdefault((r["phantom"], r["algorithm"]), {})
        d = runs.setdefault(r["run"], {})
        for k in ("recall", "precision", "path_length_m"):
            if k in r:
                d.setdefault(k, []).append(r[k])
    return {g: {k: np.array([runs[i][k] for i in sorted(runs)]) for k in next(iter(runs.values()))}
            for g, runs in acc.items()}


def _mean_se(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = a.mean(axis=0)
    se = a.std(axis=0, ddof=1) / math.sqrt(len(a)) if len(a) > 1 else np.full_like(m, np.nan)
    return m, se


def summarise(rows: Iterable[dict], at: tuple[int, ...] = SUMMARY_AT) -> list[dict]:
    """Mean and standard error (std / sqrt(runs)) of recall and precision at the
    measurement counts `at` (those within the budget, plus the budget itself), per
    (phantom, algorithm)."""
    out = []
    for (ph, alg), g in _groups(rows).items():
        budget = g["recall"].shape[1]
        ks = sorted({k for k in at if k <= budget} | {budget})
        rm, rse = _mean_se(g["recall"])
        pm, pse = _mean_se(g["precision"])
        for k in ks:
            row = {"phantom": ph, "algorithm": alg, "measurement": k, "runs": len(g["recall"]),
                   "recall_mean": float(rm[k - 1]), "recall_se": float(rse[k - 1]),
                   "precision_mean": float(pm[k - 1]), "precision_se": float(pse[k - 1])}
            if "path_length_m" in g:
                row["path_length_m_mean"] = float(g["path_length_m"][:, k - 1].mean())
            out.append(row)
    return out


def _timed_runs(rows: Iterable[dict]) -> dict[tuple[str, str], list[dict[str, np.ndarray]]]:
    """(phantom, algorithm) -> per run (in run order) {"t", "recall", "precision"} arrays."""
    acc: dict[tuple[str, str], dict[int, dict[str, list]]] = {}
    for r in rows:
        d = acc.setdefault((r["phantom"], r["algorithm"]), {}).setdefault(r["run"], {})
        for k in ("t_s", "recall", "precision"):
            d.setdefault(k, []).append(r[k])
    return {g: [{"t": np.array(runs[i]["t_s"]), "recall": np.array(runs[i]["recall"]),
                 "precision": np.array(runs[i]["precision"])} for i in sorted(runs)]
            for g, runs in acc.items()}


def summarise_time(rows: Iterable[dict], time_budget: float, at: tuple[float, ...] = SUMMARY_AT_S) -> list[dict]:
    """Per (phantom, algorithm) and robot time (s) in `at` within `time_budget` (and the
    budget itself): mean and standard error of the recall and precision collected by then
    (recall 0 and precision 1 before a run's first measurement), and the robot time to
    recall FOUND (median and quartiles, a run that never got there counted at the
    budget; `t90_reached` runs did)."""
    out = []
    for (ph, alg), runs in _timed_runs(rows).items():
        ts = sorted({float(c) for c in at if c <= time_budget} | {float(time_budget)})
        rec = np.array([recall_at_time(r["t"], r["recall"], ts) for r in runs])
        prec = 1.0 - np.array([recall_at_time(r["t"], 1.0 - r["precision"], ts) for r in runs])  # 1 before any
        found = [time_to_recall(r["t"], r["recall"], FOUND) for r in runs]
        t90 = np.array([time_budget if f is None else min(f, time_budget) for f in found])
        q1, med, q3 = np.percentile(t90, [25, 50, 75])
        rm, rse = _mean_se(rec)
        pm, pse = _mean_se(prec)
        for i, t in enumerate(ts):
            out.append({"phantom": ph, "algorithm": alg, "t_s": t, "runs": len(runs),
                        "recall_mean": float(rm[i]), "recall_se": float(rse[i]),
                        "precision_mean": float(pm[i]), "precision_se": float(pse[i]),
                        "t90_median_s": float(med), "t90_q1_s": float(q1), "t90_q3_s": float(q3),
                        "t90_reached": sum(f is not None for f in found)})
    return out


def summary_markdown(summary: list[dict]) -> str:
    """Mean recall ± standard error per algorithm (rows) and measurement count or robot
    time (columns; then also the time to recall FOUND), one table per phantom."""
    lines = []
    timed = bool(summary) and "t_s" in summary[0]
    at = "t_s" if timed else "measurement"
    for ph in dict.fromkeys(r["phantom"] for r in summary):
        rs = [r for r in summary if r["phantom"] == ph]
        ks = sorted({r[at] for r in rs})
        algs = list(dict.fromkeys(r["algorithm"] for r in rs))
        cell = {(r["algorithm"], r[at]): r for r in rs}
        heads = [f"@{k:g} s" if timed else f"@{k}" for k in ks] + [f"precision@{ks[-1]:g}"]
        heads += [f"time to recall {FOUND:g}: median [quartiles], reached"] if timed else []
        lines += [f"phantom {ph}: mean recall ± standard error over {rs[0]['runs']} runs", "",
                  "| algorithm | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
        for a in algs:
            c = [cell[(a, k)] for k in ks]
            row = [f"{x['recall_mean']:.3f} ± {x['recall_se']:.3f}" for x in c] + [f"{c[-1]['precision_mean']:.3f}"]
            if timed:
                x = c[-1]
                row.append(f"{x['t90_median_s']:.1f} s [{x['t90_q1_s']:.1f}, {x['t90_q3_s']:.1f}], "
                           f"{x['t90_reached']}/{x['runs']}")
            lines.append(f"| {a} | " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines)


def _write_summary(summary: list[dict], out: Path) -> None:
    cols = list(summary[0]) if summary else ["phantom", "algorithm", "measurement"]
    tmp = out / ".summary.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        w.writerows(summary)
    os.replace(tmp, out / "summary.csv")
    _write_atomic(out / "summary.md", summary_markdown(summary) + "\n")


def _figure(rows: list[dict], out: Path, spec: StudySpec) -> None:
    """recall.png: mean recall vs measurements (a time-budgeted study: vs robot time) with
    ± one standard-error bands, per phantom."""
    timed = spec.time_budget is not None
    if timed:
        x_t = np.linspace(0.0, spec.time_budget, 241)
        groups = {g: np.array([recall_at_time(r["t"], r["recall"], x_t) for r in runs])
                  for g, runs in _timed_runs(rows).items()}
    else:
        groups = {g: d["recall"] for g, d in _groups(rows).items()}
    phantoms = list(dict.fromkeys(ph for ph, _ in groups))
    fig = Figure(figsize=(5.2 * len(phantoms), 4))
    axes = fig.subplots(1, len(phantoms), squeeze=False)
    for ax, ph in zip(axes[0], phantoms):
        for alg in spec.algorithms:
            g = groups.get((ph, alg))
            if g is None:
                continue
            m, se = _mean_se(g)
            x = x_t if timed else np.arange(1, m.size + 1)
            (line,) = ax.plot(x, m, label=alg.upper() if alg != "random" else "random", lw=1.6)
            if len(g) > 1:
                ax.fill_between(x, m - se, m + se, color=line.get_color(), alpha=0.25, lw=0)
        ax.set(xlabel="robot time (s)" if timed else "measurements", ylabel="recall", ylim=(0, 1.02),
               xlim=(0, spec.time_budget) if timed else (1, spec.budget),
               title=f"{spec.name}: {ph} ({len(spec.seeds)} runs, {spec.mode})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize="small")
    fig.tight_layout()
    tmp = out / ".recall.png.tmp.png"
    fig.savefig(tmp, dpi=120)
    os.replace(tmp, out / "recall.png")


# -- command line ------------------------------------------------------------------------
def _cli(args: argparse.Namespace) -> int:
    if (args.protocol is None) == (args.config is None):
        raise ConfigError("give exactly one of --protocol NAME or --config study.toml")
    algs = args.algorithms.split(",") if args.algorithms else None
    if args.protocol is not None:
        if args.time_budget is not None:
            raise ConfigError("--time-budget applies to a study file (--config); the paper's protocols count "
                              "measurements")
        spec = protocol_spec(args.protocol, runs=100 if args.runs is None else args.runs,
                             algorithms=algs, budget=args.budget)
    else:
        spec = load_spec(args.config, runs=args.runs, budget=args.budget, time_budget=args.time_budget,
                         algorithms=algs)
    out = Path(args.out) if args.out else Path("studies") / spec.name
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else \
        f"{args.workers or os.cpu_count()} local worker(s)"
    print(f"palpate study {spec.name}: {spec.n_runs} runs ({len(spec.phantoms)} phantom(s) x "
          f"{len(spec.algorithms)} algorithm(s) x {len(spec.seeds)} seeds), {spec.mode}, "
          f"{_budgets(spec)} each, on {where} -> {out}/")
    res = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                    connect_timeout=args.connect_timeout, progress=not args.no_progress,
                    table_format=args.format, echo=print)
    print(f"{res.executed} runs executed, {res.reused} reused from an earlier start, "
          f"{res.seconds:.1f} s; wrote {res.results_csv.name}, summary.csv, summary.md, recall.png")
    return 0


def _budgets(spec: StudySpec) -> str:
    """'60 measurements', '120 s of robot time (dvrk_psm)' or both."""
    parts = ([f"{spec.budget} measurements"] if spec.budget is not None else []) + \
        ([f"{spec.time_budget:g} s of robot time"] if spec.time_budget is not None else [])
    return " or ".join(parts) + (f" ({spec.robot}'s time model)" if spec.robot else "")


def register(sub: Any) -> None:
    """Add the `study` subcommand to the `palpate` subparsers `sub`."""
    s = sub.add_parser("study", help="many searches (a paper protocol or a study file), resumable, parallel",
                       description="Run a study: the paper's protocols or a TOML study file; "
                                   "resumes an interrupted study in the same --out.")
    s.add_argument("--protocol", choices=list(PROTOCOLS), help="one of the paper's protocols")
    s.add_argument("--config", help="a study file (TOML); see examples/study.toml")
    s.add_argument("--runs", type=int, default=None, help="seeds 0..runs-1 (protocols: default 100)")
    s.add_argument("--out", default=None, help="study directory (default studies/<name>)")
    s.add_argument("--scheduler", default=None, help="dask.distributed scheduler address, tcp://host:8786")
    s.add_argument("--connect-timeout", type=float, default=5.0, help="seconds to reach the scheduler")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    s.add_argument("--algorithms", default=None, help="comma-separated subset, e.g. aas,lse")
    s.add_argument("--budget", type=int, default=None, help="measurements per run (protocols: 60)")
    s.add_argument("--time-budget", type=float, default=None,
                   help="seconds of robot time per run (a study file; replaces its budget unless --budget)")
    s.add_argument("--format", choices=("csv", "parquet"), default="csv", help="tidy table format")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_cli)

"""How cost grows: log-log curves of the hot paths, their slopes, the dominant term, and
where memory runs out on this machine.

Curves (medians, one BLAS thread, ours only: the anchors are in the other benchmarks):
1. AAS step (fold one observation in, score every candidate; default acquisition:
   gamma 0.5, averaged predictive) vs observations n = 100 ... 5000, at 10^4 candidates
   and 100 regions; split into the belief (GP + grid and region posteriors), the
   acquisition's own update (C and the averaged predictive) and the scoring. The belief
   is filled in blocks of 50 observations (GaussianProcess.add_many and the posteriors'
   apply_many, C -= W^T Q, the predictive's observe_many: the same state as one at a
   time, to rounding; checked at the first n against a belief filled one by one), so
   that n = 5000 is reached in minutes. Memory: the process RSS and peak RSS after each
   n, a quadratic fitted to them, and the n at which it reaches the machine's memory.
2. AAS step vs candidates N = 10^3 ... 10^5 (square grids) at n = 200.
3. CE plan (TrajectoryPlanner.plan, cold, 1000 samples x 10 iterations) vs horizon:
   m = 2 ... 40 primitives of 1 s, scored 10 times a second; split into the cost
   evaluations (roll-out, map look-up, feasibility) and the CE itself (sampling, EM).
4. lift_path vs path length: UR5 lawnmowers of 0.05 ... 0.8 m at 10 mm/s.
5. MCAP log writing vs rate: a servo tick's messages (joint state, tip pose, wrench,
   command: what the safety layer logs) at 100 ... 10,000 ticks a second for a fixed
   wall time; the writer thread's CPU per second and per tick, and the caller's.

Printed and written: the points, the log-log slope of each curve (least squares over
all points, and between the two largest), a PNG of all curves (docs/img/growth.png,
--plot to change), and one JSON line. No targets: these are the figures behind the
others' (docs/benchmarks.md says which term dominates).

    python benchmarks/growth.py [--quick] [--plot docs/img/growth.png] [--only aas_n,aas_N,ce,lift,log]
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from _timing import load_average
from _verdict import finish
from palpation.aas import ActiveAreaSearch
from palpation.belief import Belief
from palpation.grid import Grid
from palpation.phantom import Phantom
from palpation.regions import Regions

ROOT = Path(__file__).resolve().parents[1]
EXTENT, LS, SF, SN, TAU, THETA = (0.15, 0.15), 0.015, 1.0, 0.01, 1.0, 0.8
MEMORY = 24e9
BLOCK = 50


def slopes(x, y) -> dict:
    """Log-log slope by least squares over all points, and between the two largest x."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return {"all": float(np.polyfit(lx, ly, 1)[0]), "last": float((ly[-1] - ly[-2]) / (lx[-1] - lx[-2]))}


def memory_status() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process, bytes (Linux)."""
    f = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    return float(f["VmRSS"].split()[0]) * 1024, float(f["VmHWM"].split()[0]) * 1024


# -- 1, 2: the AAS step ---------------------------------------------------------------------------

def new_search(N: int) -> ActiveAreaSearch:
    side = int(round(np.sqrt(N)))
    belief = Belief(Grid.over(EXTENT, (side, side)), Regions.tile(EXTENT, (10, 10)), LS, SF, SN)
    return ActiveAreaSearch(belief, TAU, THETA)


def fill(acq: ActiveAreaSearch, X: np.ndarray, y: np.ndarray) -> None:
    """Fold observations in by blocks of BLOCK: the belief's block updates, C -= W^T Q, the
    averaged predictive's observe_many, regions found so far reported."""
    b = acq.belief
    for i in range(0, len(y), BLOCK):
        Xb, yb = X[i:i + BLOCK], y[i:i + BLOCK]
        u = b.gp.add_many(Xb, yb, 0.0)
        Q = b.post.apply_many(u)
        W = b.region_post.apply_many(u)
        acq.C -= W.T @ Q
        if acq.predictive is not None:
            acq.predictive.observe_many(Xb, yb, 0.0)
        acq.reported |= b.region_post.found(acq.tau, acq.theta, acq.sign)
        acq.n_seen = b.n


def step_parts(acq: ActiveAreaSearch, x: np.ndarray, yv: float) -> tuple[float, float, float]:
    """Wall s of (belief.observe, acquisition.observe, scores) for one observation."""
    t0 = time.perf_counter()
    obs = acq.belief.observe(x, yv)
    t1 = time.perf_counter()
    acq.observe(obs)
    t2 = time.perf_counter()
    acq.scores()
    return t1 - t0, t2 - t1, time.perf_counter() - t2


def time_steps(acq, X, y, reps: int) -> dict:
    parts = np.array([step_parts(acq, X[i], y[i]) for i in range(reps)])
    med = np.median(parts, axis=0)
    return {"step": float(np.median(parts.sum(axis=1))), "belief": float(med[0]), "acquisition": float(med[1]),
            "scoring": float(med[2]), "models": len(acq.predictive.hyper) if acq.predictive else 0}


def check_fill(n: int = 200) -> float:
    """Max |scores difference| (relative to the largest) between a block-filled and a
    one-by-one AAS at n observations on 10^4 candidates; raises if the predictive keeps a
    different set of models."""
    rng = np.random.default_rng(1)
    X = rng.uniform(0, EXTENT[0], (n, 2))
    y = Phantom.random(1).value_at(X)
    a, b = new_search(10_000), new_search(10_000)
    fill(a, X, y)
    for xi, yi in zip(X, y):
        b.observe(b.belief.observe(xi, yi))
    ha, hb = a.predictive.hyper, b.predictive.hyper
    if len(ha) != len(hb) or not all(np.allclose(la, lb) and sa == sb for (la, sa), (lb, sb) in zip(ha, hb)):
        raise SystemExit(f"block filling kept {len(a.predictive.hyper)} predictive models, one by one "
                         f"{len(b.predictive.hyper)}: the growth curve would time a different state")
    sa, sb = a.scores(), b.scores()
    return float(np.max(np.abs(sa - sb)) / max(np.max(np.abs(sb)), 1e-300))


def aas_vs_n(sizes, reps: int) -> dict:
    rng = np.random.default_rng(0)
    n_max = max(sizes) + reps * len(sizes)
    X = rng.uniform(0, EXTENT[0], (n_max, 2))
    y = Phantom.random(0).value_at(X)
    acq = new_search(10_000)
    rows, k = [], 0
    for n in sizes:
        if n > k:
            fill(acq, X[k:n], y[k:n])
            k = n
        r = time_steps(acq, X[k:k + reps], y[k:k + reps], reps)
        k += reps
        rss, peak = memory_status()
        rows.append(dict(r, n=n, rss=rss, peak=peak))
        print(f"  n = {n:5d}: step {r['step'] * 1e3:8.2f} ms (belief {r['belief'] * 1e3:7.2f}, acquisition "
              f"{r['acquisition'] * 1e3:7.2f}, scoring {r['scoring'] * 1e3:6.2f}; {r['models']} predictive "
              f"model(s)); RSS {rss / 1e6:7.0f} MB, peak {peak / 1e6:7.0f} MB", flush=True)
    ns = np.array([r["n"] for r in rows], float)
    peak = np.array([r["peak"] for r in rows])
    c = np.polyfit(ns, peak, 2) if len(ns) >= 3 else np.polyfit(ns, peak, 1)
    roots = [float(r.real) for r in np.roots(np.r_[c[:-1], c[-1] - MEMORY]) if abs(r.imag) < 1e-9 and r.real > 0]
    n_out = min(roots) if roots else None
    out = {"points": rows, "slope": slopes(ns, [r["step"] for r in rows]),
           "slope_parts": {p: slopes(ns, [r[p] for r in rows]) for p in ("belief", "acquisition", "scoring")},
           "dominant_at_max": max(("belief", "acquisition", "scoring"), key=lambda p: rows[-1][p]),
           "memory_fit_bytes": [float(v) for v in c], "n_at_24GB": n_out}
    reach = f"{n_out:,.0f}" if n_out else "never (fit not increasing)"
    print(f"  slope {out['slope']['all']:.2f} (last two {out['slope']['last']:.2f}); parts "
          + ", ".join(f"{p} {s['all']:.2f}/{s['last']:.2f}" for p, s in out["slope_parts"].items())
          + f"; dominant at n = {rows[-1]['n']}: {out['dominant_at_max']}; the peak-memory fit reaches "
          f"{MEMORY / 1e9:g} GB at n ~ {reach}")
    return out


def aas_vs_N(cands, reps: int) -> dict:
    rng = np.random.default_rng(0)
    X = rng.uniform(0, EXTENT[0], (200 + reps, 2))
    y = Phantom.random(0).value_at(X)
    rows = []
    for N in cands:
        acq = new_search(N)
        fill(acq, X[:200], y[:200])
        r = time_steps(acq, X[200:], y[200:], reps)
        N_real = len(acq.belief.grid)
        rows.append(dict(r, N=N_real))
        print(f"  N = {N_real:6d}: step {r['step'] * 1e3:8.2f} ms (belief {r['belief'] * 1e3:7.2f}, acquisition "
              f"{r['acquisition'] * 1e3:7.2f}, scoring {r['scoring'] * 1e3:6.2f})", flush=True)
        del acq
    Ns = [r["N"] for r in rows]
    out = {"points": rows, "slope": slopes(Ns, [r["step"] for r in rows]),
           "slope_parts": {p: slopes(Ns, [r[p] for r in rows]) for p in ("belief", "acquisition", "scoring")},
           "dominant_at_max": max(("belief", "acquisition", "scoring"), key=lambda p: rows[-1][p])}
    print(f"  slope {out['slope']['all']:.2f} (last two {out['slope']['last']:.2f}); dominant at N = {Ns[-1]}: "
          f"{out['dominant_at_max']}")
    return out


# -- 3: CE plan vs horizon -------------------------------------------------------------------------

def ce_vs_horizon(ms, reps: int) -> dict:
    from palpation.cem import CEMOptions
    from palpation.dubins import UnicycleModel
    from palpation.trajectory import TrajectoryPlanner
    from plan_time import aas_map, random_start
    _, amap = aas_map(0)
    start = random_start(amap, np.random.default_rng(1000))
    rows = []
    for m in ms:
        pl = TrajectoryPlanner(EXTENT, model=UnicycleModel(n_primitives=m, duration=1.0), cem=CEMOptions(),
                               score_rate=10.0, seed=0)
        Z = pl.model.lower + (pl.model.upper - pl.model.lower) * np.random.default_rng(0).random((1000, 2 * m))
        pl.plan(amap, start, rng=0)
        plan, cost = [], []
        for r in range(reps):
            pl.reset()
            t0 = time.perf_counter()
            pl.plan(amap, start, rng=r)
            plan.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for _ in range(pl.cem_options.n_iterations):
                pl.cost(Z, amap, start)
            cost.append(time.perf_counter() - t0)
        p, c = float(np.median(plan)), float(np.median(cost))
        rows.append({"m": m, "horizon_s": float(m), "samples": int(pl.score_times.size), "plan": p, "cost": c,
                     "ce": max(p - c, 0.0)})
        print(f"  m = {m:3d} ({pl.score_times.size:4d} score samples): plan {p * 1e3:8.1f} ms, of which cost "
              f"evaluations {c * 1e3:8.1f} ms", flush=True)
    hs = [r["horizon_s"] for r in rows]
    out = {"points": rows, "slope": slopes(hs, [r["plan"] for r in rows]),
           "slope_cost": slopes(hs, [r["cost"] for r in rows]),
           "slope_ce": slopes(hs, [max(r["ce"], 1e-6) for r in rows]),
           "dominant_at_max": "cost" if rows[-1]["cost"] >= rows[-1]["ce"] else "ce"}
    print(f"  slope {out['slope']['all']:.2f} (last two {out['slope']['last']:.2f}); cost evaluations "
          f"{out['slope_cost']['all']:.2f}, CE machinery {out['slope_ce']['all']:.2f}; dominant at m = {ms[-1]}: "
          f"{out['dominant_at_max']}")
    return out


# -- 4: lift_path vs length ------------------------------------------------------------------------

def lift_vs_length(lengths, reps: int) -> dict:
    from lift_path import lawnmower
    from robots.lift import lift_path
    from robots.load import load_robot
    from robots.scene import Scene
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    rows = []
    for L in lengths:
        uv = lawnmower(ext, L)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            tr = lift_path(robot, scene, uv, depth=0.003, speed=0.01)
            ts.append(time.perf_counter() - t0)
        rows.append({"length_m": L, "lift_s": float(np.median(ts)), "trajectory_s": float(tr.duration),
                     "samples": len(tr)})
        print(f"  path {L:5.2f} m: lift_path {rows[-1]['lift_s']:7.3f} s for a {tr.duration:6.1f} s trajectory "
              f"({len(tr)} samples)", flush=True)
    out = {"points": rows, "slope": slopes(lengths, [r["lift_s"] for r in rows])}
    print(f"  slope {out['slope']['all']:.2f} (last two {out['slope']['last']:.2f})")
    return out


# -- 5: log writing vs rate ------------------------------------------------------------------------

def log_vs_rate(rates, seconds: float) -> dict:
    from hw_interfaces.log import McapLog
    names = [f"joint_{i}" for i in range(6)]
    pose = np.eye(4)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for rate in rates:
            log = McapLog(Path(d) / f"r{rate}.mcap")
            q, w = [0.1] * 6, [0.0] * 6
            n = int(rate * seconds)
            per_ms = rate / 1000.0
            w0, c0, t0 = log.writer_cpu_time, time.thread_time(), time.perf_counter()
            k, due = 0, 0.0
            while k < n:
                due += per_ms
                while k < min(n, int(due)):
                    t = k / rate
                    log.write_many([("/arm/measured_js", "palpate.JointState", t, (names, q, q)),
                                    ("/arm/measured_cp", "foxglove.PoseInFrame", t, ("base", pose)),
                                    ("/arm/measured_cf", "palpate.Wrench", t, ("base", w, w))])
                    log.write_values("/arm/servo_jp", "palpate.JointCommand", t, q, "user")
                    k += 1
                rest = t0 + (k / rate) - time.perf_counter()
                if rest > 0:
                    time.sleep(rest)
            caller = time.thread_time() - c0
            log.flush()
            wall = time.perf_counter() - t0
            writer = log.writer_cpu_time - w0
            log.close()
            size = (Path(d) / f"r{rate}.mcap").stat().st_size
            rows.append({"rate_hz": rate, "writer_cpu_per_s": writer / wall, "writer_cpu_per_tick": writer / n,
                         "caller_cpu_per_tick": caller / n, "bytes_per_s": size / wall})
            print(f"  {rate:6d} ticks/s: writer {writer / wall * 100:5.1f} % of a core ({writer / n * 1e6:6.1f} us a "
                  f"tick), caller {caller / n * 1e6:5.1f} us a tick (pacing included), {size / wall / 1e6:6.2f} MB/s",
                  flush=True)
    out = {"points": rows, "slope": slopes(rates, [r["writer_cpu_per_s"] for r in rows])}
    print(f"  writer CPU per second: slope {out['slope']['all']:.2f} (last two {out['slope']['last']:.2f})")
    return out


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter
    panels = [k for k in ("aas_n", "aas_N", "ce", "lift", "log") if k in res]
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(4.6 * cols, 3.8 * rows), layout="constrained")
    grid = fig.subplots(rows, cols, squeeze=False)
    axes = grid.ravel()
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    spec = {"aas_n": ("n", "observations n", [("step", "step"), ("belief", "belief"), ("acquisition", "acq. update"),
                                              ("scoring", "scoring")], "AAS step vs n (10^4 candidates)", 1e3, "ms"),
            "aas_N": ("N", "candidates N", [("step", "step"), ("belief", "belief"), ("acquisition", "acq. update"),
                                            ("scoring", "scoring")], "AAS step vs N (n = 200)", 1e3, "ms"),
            "ce": ("horizon_s", "horizon (s)", [("plan", "plan"), ("cost", "cost evaluations"), ("ce", "CE")],
                   "CE plan vs horizon", 1e3, "ms"),
            "lift": ("length_m", "path length (m)", [("lift_s", "lift_path")], "lift_path vs length (UR5)", 1.0, "s"),
            "log": ("rate_hz", "ticks per second", [("writer_cpu_per_s", "writer CPU share")],
                    "MCAP log vs rate", 100.0, "% of a core")}
    for ax, key in zip(axes, panels):
        xk, xl, series, title, scale, unit = spec[key]
        pts = res[key]["points"]
        x = [p[xk] for p in pts]
        for yk, label in series:
            yv = [max(p[yk], 1e-9) * scale for p in pts]
            ax.loglog(x, yv, "o-", label=f"{label} (slope {slopes(x, yv)['all']:.2f})")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xl)
        ax.set_ylabel(unit)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, few repetitions (smoke run)")
    ap.add_argument("--plot", default=str(ROOT / "docs" / "img" / "growth.png"), help="the PNG ('' for none)")
    ap.add_argument("--only", default="aas_n,aas_N,ce,lift,log")
    args = ap.parse_args()
    only = set(args.only.split(","))
    q = args.quick
    t0 = time.perf_counter()
    res: dict = {}
    print(f"load average {load_average()} on {os.cpu_count()} cores; one BLAS thread")
    if "aas_n" in only:
        diff = check_fill()
        print(f"1. AAS step vs observations (10^4 candidates, 100 regions); block filling equals one by one to "
              f"{diff:.1e} (relative score difference)")
        res["aas_n"] = aas_vs_n((100, 200, 500, 1000) if q else (100, 200, 500, 1000, 2000, 5000), 3 if q else 7)
        res["aas_n"]["fill_check_rel_diff"] = diff
    if "aas_N" in only:
        print("2. AAS step vs candidates (n = 200, 100 regions)")
        res["aas_N"] = aas_vs_N((1000, 3000, 10_000) if q else (1000, 3000, 10_000, 30_000, 100_000), 3 if q else 7)
    if "ce" in only:
        print("3. CE plan vs horizon (1000 samples x 10 iterations, 10 score samples a second)")
        res["ce"] = ce_vs_horizon((2, 5, 10) if q else (2, 5, 10, 20, 40), 2 if q else 5)
    if "lift" in only:
        print("4. lift_path vs path length (UR5 lawnmower, 10 mm/s)")
        res["lift"] = lift_vs_length((0.05, 0.1) if q else (0.05, 0.1, 0.2, 0.4, 0.8), 1 if q else 3)
    if "log" in only:
        print("5. MCAP log writing vs tick rate (4 messages a tick)")
        res["log"] = log_vs_rate((100, 1000) if q else (100, 300, 1000, 3000, 10_000), 0.3 if q else 2.0)
    if args.plot:
        plot(res, Path(args.plot))
        print(f"wrote {args.plot}")
    out = {"benchmark": "growth", "quick": q, "load_average": load_average(),
           "seconds": round(time.perf_counter() - t0, 1)}
    for k, v in res.items():
        out[k] = {kk: vv for kk, vv in v.items()}
    finish(out, [])


if __name__ == "__main__":
    main()

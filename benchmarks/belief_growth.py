"""Benchmark: the belief update plus re-planning keeps up with the robot as the belief grows (#14).

Continuous AAS in the "dense" planner preset (5 x 2 s primitives, 5 measurements a second,
whole plans executed: replan_every None, so one map and one plan per 10 s of palpation)
on phantoms of palpation.suite (validation seed 2000 of "tumours": 81 x 81 candidates;
the bundled measured map: 51 x 51), with the candidates, regions and options a user gets
by default (`prepare_search` with the family's `recommended_options` under a time budget).
The belief is filled along one long random palpation path at the preset's speeds and turn
rates (5 samples a second, reflected at the chart edges; values through the simulated
indenter with position and force noise), and at n = 100 ... 5000 measurements the wall
time (median, one BLAS thread, warm-up first) of

  (a) folding one more measurement in: SearchState.record (Belief.observe + the AAS's
      observe, the averaged predictive included, + the found/recall bookkeeping),
  (b) one acquisition map: acquisition.normalised(),
  (c) one CE plan: TrajectoryPlanner.plan from palpation.loop.make_planner,

gives the compute per second of palpation = measure_rate (a) + ((b) + (c)) / plan
duration (s per s). Target: <= 1 s per s at n = 2000. Printed: each term, the log-log
slope of each term vs n (least squares over all n, and between the two largest n), the
process RSS and peak RSS (VmRSS, VmHWM) at each n, a model of the memory the belief holds
checked against them, and the n at which it would reach 24 GB.

Anchor (same run, interleaved with (a)): the exact full recompute from the n measurements,
numpy/scipy: Cholesky of the n x n kernel matrix, z = L^-1 y, Q = L^-1 k(X, grid), the grid
and region posteriors and the AAS C = Omega* - W^T Q from scratch, and the same for every
model the averaged predictive still holds (and its weights). Its outputs are checked equal
to the incremental ones (max abs difference <= 1e-8) before timing. Its compute per second
refits once per plan, the cheapest exact schedule (the map only needs the belief when it
plans): (full recompute + (b) + (c)) / plan duration.

    python benchmarks/belief_growth.py [--quick] [--sizes 100,200,500,1000,2000,5000]
                                       [--phantoms tumours,bundled]

--quick stops at n = 2000 with fewer repetitions. Ends with one JSON line.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.linalg import cholesky, solve_triangular

from palpation.executor import Measurements
from palpation.kernel import SEKernel
from palpation.loop import SearchState, make_planner
from palpation.search import prepare_search
from palpation.sensing import Indenter
from palpation.suite import recommended_options, suite_phantom

SIZES = (100, 200, 500, 1000, 2000, 5000)
TARGET_N, TARGET_S = 2000, 1.0      # measurements, s of compute per s of palpation
MEMORY = 24e9                       # bytes of the machine
TOL = 1e-8                          # max abs difference, incremental vs full recompute
MARGIN = 0.002                      # m, the fill path keeps this far from the chart edge


# -- the belief, filled cheaply -------------------------------------------------------------

def search_state(family: str) -> SearchState:
    """A continuous AAS search state on the suite phantom of `family` (validation seed
    2000), as run_search builds it under a time budget (the dense preset)."""
    ph = suite_phantom(family, 2000)
    state, _ = prepare_search(ph, "aas", "continuous", None, 0, time_budget=1e9,
                              **recommended_options(family, ph))
    return state


def palpation_path(state: SearchState, n: int, rng: np.random.Generator) -> np.ndarray:
    """n measurement points (n, 2) m along a random unicycle path at the planner's speeds
    and turn rates (one (v, w) per primitive, measured measure_rate times a second),
    folded into the chart minus MARGIN (reflecting edges)."""
    p = state.options.planner
    per = int(round(p.primitive_duration * p.measure_rate))
    k = -(-n // per)
    step = np.repeat(rng.uniform(p.v_min, p.v_max, k), per)[:n] / p.measure_rate
    heading = rng.uniform(-np.pi, np.pi) + np.cumsum(np.repeat(rng.uniform(-p.w_max, p.w_max, k), per)[:n]
                                                     / p.measure_rate)
    span = np.asarray(state.phantom.extent) - 2 * MARGIN
    raw = rng.uniform(0, 1, 2) * span + np.cumsum(step[:, None] * np.column_stack([np.cos(heading),
                                                                                   np.sin(heading)]), axis=0)
    return MARGIN + span - np.abs(span - np.mod(raw, 2 * span))


def sensed(state: SearchState, pts: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Values (phantom units) the simulated indenter measures at pts (n, 2) m: the press
    lands within the search's position sd, force noise as the options say."""
    o, ph = state.options, state.phantom
    actual = np.clip(pts + state.position_sd * rng.standard_normal(pts.shape), 0.0, ph.extent)
    k = ph.stiffness_at(actual)
    ind = Indenter(depth=o.depth, force_noise_sd=o.force_noise_sd)
    return np.array([ind.measure(float(ki), rng) for ki in k]) / ph.stiffness_scale


def measurements(state: SearchState, pts: np.ndarray, vals: np.ndarray, i0: int, i1: int) -> Measurements:
    """Measurements i0..i1-1 of the path, at t = i / measure_rate s."""
    rate = state.options.planner.measure_rate
    k = i1 - i0
    return Measurements(pts[i0:i1], vals[i0:i1], np.full(k, state.position_sd), np.arange(i0, i1) / rate,
                        k / rate)


# -- the anchor: exact full recompute ---------------------------------------------------------

def _refit(kernel: SEKernel, noise_sd: float, X: np.ndarray, y: np.ndarray, s: np.ndarray,
           points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """L = chol(k(X, X) + sn^2 I) (same-point entries sf^2 + sn^2), z = L^-1 y, Q = L^-1 k(X, points)."""
    K = kernel(X, X, s, s)
    K[np.diag_indices(len(X))] = kernel.variance + noise_sd ** 2
    L = cholesky(K, lower=True, overwrite_a=True, check_finite=False)
    z = solve_triangular(L, y, lower=True, check_finite=False)
    Q = solve_triangular(L, kernel(X, points, s, 0.0), lower=True, overwrite_b=True, check_finite=False)
    return L, z, Q


def full_recompute(state: SearchState) -> dict[str, np.ndarray]:
    """The belief's and the AAS's state from the n measurements, from scratch."""
    b, acq = state.belief, state.acquisition
    gp, r, pts = b.gp, b.regions, b.grid.points
    X, y, s, k = gp.X, gp.y, gp.position_sd, gp.kernel
    L, z, Q = _refit(k, gp.noise_sd, X, y, s, pts)
    W = solve_triangular(L, k.region_cov(r.lo, r.hi, X, s).T, lower=True, check_finite=False)
    out = {"mean": Q.T @ z, "var": np.maximum(k.variance - np.einsum("ij,ij->j", Q, Q), 0.0),
           "mu": W.T @ z, "beta2": np.maximum(k.region_var(r.lo, r.hi) - np.einsum("ij,ij->j", W, W), 1e-300),
           "C": k.region_cov(r.lo, r.hi, pts) - W.T @ Q}
    p = acq.predictive
    if p is not None:
        means, var, lml = [], [], []
        for ls, sf in p.hyper:
            km = SEKernel(ls, sf)
            Lm, zm, Qm = _refit(km, p.noise_sd, X, y, s, pts)
            means.append(Qm.T @ zm)
            var.append(np.maximum(km.variance - np.einsum("ij,ij->j", Qm, Qm), 0.0))
            lml.append(-0.5 * zm @ zm - np.log(np.diag(Lm)).sum() - 0.5 * len(y) * np.log(2 * np.pi))
        w = np.exp(np.array(lml) - max(lml))
        w /= w.sum()
        mean = w @ np.array(means)
        out |= {"weights": w, "pred_mean": mean,
                "pred_var": np.maximum(w @ (np.array(var) + np.array(means) ** 2) - mean ** 2, 0.0)
                + p.noise_sd ** 2}
    return out


def incremental(state: SearchState) -> dict[str, np.ndarray]:
    """The same quantities as the incremental belief and AAS hold them."""
    b, acq = state.belief, state.acquisition
    out = {"mean": b.post.mean, "var": b.post.var, "mu": b.region_post.mu, "beta2": b.region_post.beta2,
           "C": acq.C}
    if acq.predictive is not None:
        p = acq.predictive
        out |= {"weights": p.weights, "pred_mean": p.mean, "pred_var": p.var}
    return out


def max_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    return max(float(np.max(np.abs(a[k] - b[k]))) for k in a)


# -- memory -----------------------------------------------------------------------------------

def memory_status() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process, bytes."""
    f = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    return float(f["VmRSS"].split()[0]) * 1024, float(f["VmHWM"].split()[0]) * 1024


def reset_peak() -> None:
    """Reset VmHWM to the current RSS (Linux clear_refs 5); no-op where not allowed."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _capacity(n: int, first: int) -> int:
    """The buffer rows a doubling buffer that starts at `first` rows has for n rows."""
    return first * 2 ** max(0, int(np.ceil(np.log2(max(n, 1) / first))))


def memory_model(n: int, candidates: int, models: int, base: float) -> tuple[float, float]:
    """(held, peak) bytes the search holds at n measurements with `models` GPs (the reporting
    GP plus the averaged predictive's survivors), each with a GridPosterior: Q buffers of
    64 x 2^k rows of `candidates` float64, and the first n rows of each GP's L buffer
    (256 x 2^k square; numpy asks for transparent huge pages, so a row's zero tail is
    resident once its first entries are written); base = RSS before the first
    measurement. Peak adds the larger transient: the n x n copy of L the triangular
    solve makes, or the old Q buffer while one doubles."""
    cq, cl = _capacity(n, 64), _capacity(n, 256)
    held = base + models * 8.0 * (candidates * cq + cl * n)
    return held, held + max(8.0 * n * n, 8.0 * candidates * cq / 2)


def memory_limit(candidates: int, models: int, base: float, scale: float = 1.0) -> int:
    """The first n (to 1 %) at which the modelled peak times `scale` exceeds MEMORY."""
    n = 1000
    while scale * memory_model(n, candidates, models, base)[1] < MEMORY:
        n = int(n * 1.01) + 1
    return n


# -- timing -----------------------------------------------------------------------------------

def timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def slope(n: np.ndarray, t: np.ndarray) -> float:
    """Least-squares slope of log t vs log n."""
    return float(np.polyfit(np.log(n), np.log(t), 1)[0])


def run_phantom(family: str, sizes: tuple[int, ...], rounds: int, per_round: int, map_reps: int,
                plan_reps: int, seed: int = 0) -> dict:
    """The growth curve of one phantom: per n the terms (s), the anchor (s), RSS (bytes)."""
    state = search_state(family)
    p = state.options.planner
    rate, horizon = p.measure_rate, p.n_primitives * p.primitive_duration
    planner = make_planner(state)
    rng = np.random.default_rng(seed)
    total = max(sizes) + (1 + rounds * per_round) * len(sizes) + 10
    pts = palpation_path(state, total, rng)
    vals = sensed(state, pts, rng)
    acq = state.acquisition
    base = memory_status()[0]
    i, rows = 0, []

    def fold() -> None:
        nonlocal i
        state.record(measurements(state, pts, vals, i, i + 1))
        i += 1

    for n in sizes:
        reset_peak()
        if n > i:
            state.record(measurements(state, pts, vals, i, n))
            i = n
        rss, peak = memory_status()
        models = 1 + (len(acq.predictive.gps) if acq.predictive is not None else 0)
        fold()                                      # warm-up of (a), then the anchor checks it
        diff = max_difference(incremental(state), full_recompute(state))
        if diff > TOL:
            print(f"  WARNING {family} n={state.n}: incremental and full recompute differ by {diff:.3g}")
        ours_a, anchor_a = [], []
        for _ in range(rounds if n <= TARGET_N else min(rounds, 3)):   # per_round folds, one full recompute
            ours_a += [timed(fold) for _ in range(per_round)]
            anchor_a.append(timed(lambda: full_recompute(state)))
        acq.normalised()
        t_map = [timed(acq.normalised) for _ in range(map_reps)]
        acq_map = acq.normalised()
        d = pts[i - 1] - pts[i - 2]
        pose = (pts[i - 1, 0], pts[i - 1, 1], float(np.arctan2(d[1], d[0])))

        def plan() -> None:
            planner.plan(acq_map, pose, i / rate, state.rng)

        plan()
        t_plan = [timed(plan) for _ in range(plan_reps)]
        a, b, c, fa = (float(np.median(v)) for v in (ours_a, t_map, t_plan, anchor_a))
        row = {"n": n, "a": a, "b": b, "c": c, "per_s": rate * a + (b + c) / horizon, "anchor_a": fa,
               "anchor_per_s": (fa + b + c) / horizon, "rss": rss, "peak": peak, "models": models,
               "model": memory_model(n, len(state.belief.grid), models, base), "diff": diff}
        row["dominant"] = max((("(a) fold", rate * a), ("(b) map", b / horizon), ("(c) plan", c / horizon)),
                              key=lambda kv: kv[1])[0]
        rows.append(row)
        print(f"  n={n:5d}  (a) {a * 1e3:7.2f} ms  anchor {fa * 1e3:9.1f} ms  x{fa / a:7.0f}  (b) {b * 1e3:6.2f} ms"
              f"  (c) {c * 1e3:6.1f} ms  -> {row['per_s']:.3f} s/s (anchor {row['anchor_per_s']:.3f})  "
              f"RSS {rss / 1e6:6.0f} MB  peak {peak / 1e6:6.0f} MB  models {models}  |diff| {diff:.1e}",
              flush=True)
    return {"family": family, "candidates": len(state.belief.grid), "regions": len(state.belief.regions),
            "rate": rate, "horizon": horizon, "base": base, "rows": rows}


def report(res: dict) -> dict:
    """Print the table of one phantom; returns its summary (JSON-ready)."""
    rows, rate, T = res["rows"], res["rate"], res["horizon"]
    n = np.array([r["n"] for r in rows], dtype=float)
    print(f"\n{res['family']}: {res['candidates']} candidates, {res['regions']} regions; {rate:g} measurements/s, "
          f"one map + plan per {T:g} s; compute per s = {rate:g} (a) + ((b) + (c)) / {T:g}")
    print("     n |  (a) ms | anchor (a) ms |  ratio | (b) ms | (c) ms | ours s/s | anchor s/s |  ratio |"
          " RSS MB | peak MB | model peak MB | dominant")
    for r in rows:
        print(f" {r['n']:5d} | {r['a'] * 1e3:7.2f} | {r['anchor_a'] * 1e3:13.1f} | {r['anchor_a'] / r['a']:6.0f} |"
              f" {r['b'] * 1e3:6.2f} | {r['c'] * 1e3:6.1f} | {r['per_s']:8.3f} | {r['anchor_per_s']:10.3f} |"
              f" {r['anchor_per_s'] / r['per_s']:6.1f} | {r['rss'] / 1e6:6.0f} | {r['peak'] / 1e6:7.0f} |"
              f" {r['model'][1] / 1e6:13.0f} | {r['dominant']}")
    terms = {"a": "(a) fold", "b": "(b) map", "c": "(c) plan", "per_s": "compute per s", "anchor_a": "anchor (a)"}
    slopes = {}
    for k, label in terms.items():
        t = np.array([r[k] for r in rows])
        slopes[k] = (slope(n, t), slope(n[-2:], t[-2:]) if len(n) > 1 else float("nan"))
        print(f"  log-log slope of {label:14s}: {slopes[k][0]:5.2f} over all n, {slopes[k][1]:5.2f} from n = "
              f"{int(n[-2])} to {int(n[-1])}")
    last = rows[-1]
    scale = max(1.0, last["peak"] / last["model"][1])
    limit = memory_limit(res["candidates"], last["models"], res["base"], scale)
    s_last = slopes["per_s"][1]
    n_1s = int(last["n"] * (TARGET_S / last["per_s"]) ** (1 / s_last)) if s_last > 0 else None
    print(f"  memory: the modelled peak x {scale:.2f} (measured / modelled peak at n = {last['n']}) reaches "
          f"{MEMORY / 1e9:g} GB at n ~ {limit} ({limit / rate / 60:.0f} min of palpation, {last['models']} "
          f"model(s)); compute reaches {TARGET_S:g} s/s at n ~ {n_1s} "
          f"(extrapolated with the last slope)")
    at = next((r for r in rows if r["n"] == TARGET_N), None)
    return {"candidates": res["candidates"], "models": last["models"],
            "per_s": {r["n"]: round(r["per_s"], 4) for r in rows},
            "a_ms": {r["n"]: round(r["a"] * 1e3, 3) for r in rows},
            "b_ms": {r["n"]: round(r["b"] * 1e3, 3) for r in rows},
            "c_ms": {r["n"]: round(r["c"] * 1e3, 2) for r in rows},
            "anchor_a_ms": {r["n"]: round(r["anchor_a"] * 1e3, 1) for r in rows},
            "anchor_per_s": {r["n"]: round(r["anchor_per_s"], 3) for r in rows},
            "rss_mb": {r["n"]: round(r["rss"] / 1e6) for r in rows},
            "peak_mb": {r["n"]: round(r["peak"] / 1e6) for r in rows},
            "slopes": {k: round(v[0], 2) for k, v in slopes.items()},
            "slopes_last": {k: round(v[1], 2) for k, v in slopes.items()},
            "dominant_at_target": at and at["dominant"], "max_diff": max(r["diff"] for r in rows),
            "memory_scale": round(scale, 3), "n_at_24GB": limit, "n_at_1s_per_s": n_1s,
            "at_target": at and {"per_s": at["per_s"], "anchor_per_s": at["anchor_per_s"]}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="up to n = 2000, fewer repetitions")
    ap.add_argument("--sizes", default=None, help="comma-separated n (default 100,...,5000; --quick to 2000)")
    ap.add_argument("--phantoms", default="tumours,bundled", help="suite families (seed 2000)")
    args = ap.parse_args()
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else \
        tuple(s for s in SIZES if not args.quick or s <= TARGET_N)
    rounds, per_round, map_reps, plan_reps = (3, 5, 5, 3) if args.quick else (5, 5, 11, 7)
    t0 = time.perf_counter()
    out: dict = {"benchmark": "belief_growth"}
    summaries = {}
    for fam in args.phantoms.split(","):
        print(f"{fam}: filling the belief along a random dense-preset path", flush=True)
        summaries[fam] = report(run_phantom(fam, sizes, rounds, per_round, map_reps, plan_reps))
    at = {f: s["at_target"] for f, s in summaries.items() if s["at_target"]}
    if at:
        worst = max(at, key=lambda f: at[f]["per_s"])
        ours, anchor = at[worst]["per_s"], at[worst]["anchor_per_s"]
        out |= {"ours": round(ours, 4), "anchor": round(anchor, 3), "ratio": round(anchor / ours, 1),
                "unit": f"s compute per s of palpation at n={TARGET_N} ({worst})"}
    out |= {"target": f"<= {TARGET_S:g} s per s of palpation at n = {TARGET_N}",
            "pass": bool(at) and all(v["per_s"] <= TARGET_S for v in at.values()),
            "exact": all(s["max_diff"] <= TOL for s in summaries.values()),
            "phantoms": summaries, "seconds": round(time.perf_counter() - t0, 1),
            "load_average_1min": round(os.getloadavg()[0], 2)}
    print(f"\nload average (1 min) at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

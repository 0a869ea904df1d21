"""Robot time to find the inclusions: continuous AAS, discrete AAS and a raster scan.

Per robot (ur5, dvrk_psm, irep; the IREP on its own 2 x 2 cm patch, the phantom mapped
onto it) and per phantom family of the suite (palpation.suite, VALIDATION seeds; the
raster's line spacing is chosen per family on the DEVELOPMENT seeds, the best median
time to recall 0.9), every search runs the one loop on the simulated tissue with the
robot's own time model (palpation.app.timemodel.chart_time_model: the probe cycle,
transfer speed and overhead, palpation speed and per-plan overhead come out of the code
that moves that robot, within 10 % of the simulated adapter's clock). Printed per robot
and family: the robot time to reach recall 0.9 (median and quartiles; a run that never reaches it
counts as the full budget and is counted), recall at 30, 60, 120 and 300 s, and the
ratios continuous / discrete and continuous / raster of the median times (target <= 0.5;
the discrete anchor is the better median of its two probe choices: "discrete", the score
per second of robot time, run_search's default under a time budget, and "discrete_gain",
the paper's argmax of the score);
paired over the seeds, the geometric mean of the per-seed ratios with its standard
error and the share of seeds at or under 0.5 (`paired_ratio`).
Beside each median: the same median had the robot waited for the loop's compute between
actions (SearchResult.t_waiting: folding in, choosing the next probe, planning the next
path; wall time on this machine with --workers searches at once, capped at the budget),
which the simulated clock leaves out and a robot pays unless planning overlaps motion.

    python benchmarks/time_to_find.py [--robots ur5] [--families bundled,tumours] [--seeds 20]
                                      [--budget 300] [--workers 2] [--methods discrete] [--quick]

--methods runs a subset (e.g. one method's column again after its defaults changed); the
ratios and the verdict ("pass": null) need all four. `--methods ...,oracle` adds a
reference that is told the true regions: a tour through them (their centres, or a U of
two lines in each box, chosen per family on the development seeds as the raster's
spacing is) at the palpation speed, measured like the raster. Its time to recall 0.9 is
what knowing the answer buys; where it is not under half the raster's, a search that
must find the regions itself is not likely to be either (the tour is a heuristic, not a
proven bound: 2-opt over the centres, and the GP can find a box without entering it).

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np

CHECKPOINTS = (30.0, 60.0, 120.0, 300.0)
SPACINGS = (0.004, 0.006, 0.008, 0.012, 0.016, 0.020, 0.024)   # m, raster line spacings tried on dev seeds
METHODS = ("continuous", "discrete", "discrete_gain", "raster")
DISCRETE = ("discrete", "discrete_gain")   # score per second of robot time (the default), the paper's argmax
ORACLE = "oracle"       # told the true regions: a tour through them (not a method to beat, a bound to read)
ORACLE_TOURS = ("centres", "sweeps")                  # chosen per family on dev seeds, as the raster's spacing


def _mapped(pool: ProcessPoolExecutor, jobs: list[tuple], what: str) -> list[dict]:
    """`_run` over `jobs` on `pool`, in order, with a progress bar on stderr (searches)."""
    from tqdm import tqdm
    return list(tqdm(pool.map(_run, jobs), total=len(jobs), desc=what, unit="search", leave=False))


def _run(job: tuple) -> dict:
    """One search; one that raises never reaches recall 0.9 (counted at the budget) and says why."""
    try:
        return _search(job)
    except Exception as e:                     # noqa: BLE001 - reported, counted as a miss
        method, family, seed, _, _, spacing = job
        return {"method": method, "family": family, "seed": seed, "spacing": spacing, "t90": None,
                "recall_at": [0.0] * sum(c <= job[4] for c in CHECKPOINTS), "n": 0, "error": f"{type(e).__name__}: {e}"}


def _search(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.metrics import recall_at_time, time_to_recall
    from palpation.raster import RasterPlanner
    from palpation.search import prepare_search
    from palpation.suite import recommended_options, suite_phantom

    method, family, seed, tm, budget, spacing = job
    ph = suite_phantom(family, seed)
    opts = dict(recommended_options(family, ph), time_model=tm)
    if method in DISCRETE:
        choice = "gain" if method == "discrete_gain" else None
        res = pp.run_search(ph, "aas", "discrete", None, seed, time_budget=budget, probe_choice=choice, **opts)
    elif method == "continuous":
        res = pp.run_search(ph, "aas", "continuous", None, seed, time_budget=budget,
                            planner={"preset": "dense", "v_max": tm["palpation_speed"]}, **opts)
    elif method == "raster":
        planner = {"kind": "raster", "line_spacing": spacing, "v_max": tm["palpation_speed"], "measure_rate": 5.0}
        res = pp.run_search(ph, "unc", "continuous", None, seed, time_budget=budget, planner=planner,
                            start=RasterPlanner(ph.extent, spacing).first_point, **opts)
    else:                                      # the oracle: a tour through the true regions it is told
        state, _ = prepare_search(ph, "unc", "continuous", None, seed, time_budget=budget, **opts)
        reg = state.meta["regions"]
        tour = oracle_tour(reg.lo[state.truth], reg.hi[state.truth], spacing)
        planner = {"kind": "waypoints", "waypoints": tour, "v_max": tm["palpation_speed"], "measure_rate": 5.0}
        res = pp.run_search(ph, "unc", "continuous", None, seed, time_budget=budget, planner=planner,
                            start=tour[0], **opts)
    at = recall_at_time(res.t, res.recall, [c for c in CHECKPOINTS if c <= budget]).tolist()
    return {"method": method, "family": family, "seed": seed, "spacing": spacing,
            "t90": time_to_recall(res.t, res.recall), "recall_at": at, "n": int(len(res.values)),
            "t90_waiting": time_to_recall(res.t_waiting(), res.recall)}


def oracle_tour(lo: np.ndarray, hi: np.ndarray, kind: str) -> np.ndarray:
    """(K, 2) m: waypoints through the boxes [lo, hi] (K, 2) m, in the order of the shortest
    open path found through their centres (nearest neighbour from every centre, then
    2-opt). kind "centres": through each centre (a lone box gets a second point 2 mm, at
    most a quarter of its width, along u); "sweeps": in each box two lines along u a
    quarter of its height in from its sides, joined (a U), from the corner nearest the
    last point."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    c = 0.5 * (lo + hi)
    d = np.linalg.norm(c[:, None] - c[None], axis=2)

    def two_opt(s0: int) -> list[int]:
        order, left = [s0], set(range(len(c))) - {s0}
        while left:                             # nearest neighbour from s0
            order.append(min(left, key=lambda j: d[order[-1], j]))
            left.remove(order[-1])
        improved = True
        while improved:                         # 2-opt on the open path: reverse order[i:j + 1]
            improved = False
            for i in range(1, len(order) - 1):
                for j in range(i + 1, len(order)):
                    a, b = order[i - 1], order[i]
                    delta = -d[a, b] + d[a, order[j]]
                    if j + 1 < len(order):
                        delta += d[b, order[j + 1]] - d[order[j], order[j + 1]]
                    if delta < -1e-12:
                        order[i:j + 1] = order[i:j + 1][::-1]
                        improved = True
        return order

    best = min((two_opt(s0) for s0 in range(len(c))), key=lambda o: float(d[o[:-1], o[1:]].sum()))
    if kind == "centres":
        if len(c) == 1:
            return np.vstack([c, c + [min(2e-3, 0.25 * (hi[0, 0] - lo[0, 0])), 0.0]])
        return c[best]
    if kind != "sweeps":
        raise ValueError(f"oracle tour kind must be 'centres' or 'sweeps', got {kind!r}")
    pts, last = [], c[best[0]]
    for k in best:
        q = 0.25 * (hi[k] - lo[k])
        corner = {(i, j): np.array([lo[k, 0] + q[0] if i == 0 else hi[k, 0] - q[0],
                                    lo[k, 1] + q[1] if j == 0 else hi[k, 1] - q[1]]) for i in (0, 1) for j in (0, 1)}
        i, j = min(corner, key=lambda ij: np.linalg.norm(corner[ij] - last))
        pts += [corner[i, j], corner[1 - i, j], corner[1 - i, 1 - j], corner[i, 1 - j]]
        last = pts[-1]
    return np.array(pts)


def paired_ratio(a: np.ndarray, b: np.ndarray) -> dict:
    """Per-seed ratios a_i / b_i of two methods' times to recall 0.9 (s, the same seeds in
    the same order): their geometric mean, its standard error as a factor (exp of the SE
    of the mean log ratio; nan for one seed) and the share of seeds at or under 0.5."""
    lr = np.log(np.asarray(a, dtype=float) / np.asarray(b, dtype=float))
    se = float(lr.std(ddof=1) / np.sqrt(lr.size)) if lr.size > 1 else float("nan")
    return {"geo_mean": round(float(np.exp(lr.mean())), 3), "se_factor": round(float(np.exp(se)), 3),
            "share_le_half": round(float(np.mean(lr <= np.log(0.5) + 1e-12)), 3)}


def _t90(rows: list[dict], budget: float, key: str = "t90") -> np.ndarray:
    """(runs,) s to recall 0.9, a run that never got there at the budget (key "t90_waiting":
    with the robot waiting for the loop's compute, which may then pass the budget)."""
    return np.array([budget if r.get(key) is None else min(r[key], budget) for r in rows])


def main() -> None:
    from palpation.app.timemodel import chart_time_model
    from palpation.suite import DEV_SEEDS, FAMILIES, VAL_SEEDS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="ur5,dvrk_psm,irep")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=20, help="validation seeds per family (>= 20 for the claim)")
    ap.add_argument("--dev-seeds", type=int, default=6, help="development seeds per spacing for the raster")
    ap.add_argument("--budget", type=float, default=300.0, help="s of robot time per search")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default=",".join(METHODS),
                    help="a subset of continuous,discrete,discrete_gain,raster (the ratios need all four), and "
                         "oracle: a tour through the true regions' centres, told the truth")
    ap.add_argument("--quick", action="store_true", help="ur5, 2 families, 3 seeds, 120 s")
    args = ap.parse_args()
    methods = [m for m in (*METHODS, ORACLE) if m in args.methods.split(",")]
    if not methods or set(args.methods.split(",")) - {*METHODS, ORACLE}:
        ap.error(f"--methods must name some of {','.join((*METHODS, ORACLE))}, got {args.methods!r}")
    robots = ["ur5"] if args.quick else args.robots.split(",")
    families = ["bundled", "tumours"] if args.quick else args.families.split(",")
    n_val, n_dev = (3, 2) if args.quick else (args.seeds, args.dev_seeds)
    budget = 120.0 if args.quick else args.budget
    t0 = time.perf_counter()
    out: dict = {"benchmark": "time_to_find", "budget_s": budget, "robots": {}}
    ok = True
    with ProcessPoolExecutor(args.workers) as pool:
        for robot in robots:
            model, scale = chart_time_model(robot, (0.08, 0.08))
            tm = asdict(model)
            print(f"\n{robot}: time model (phantom chart) probe {tm['probe_cycle']:.2f} s, transfer "
                  f"{tm['transfer_speed'] * 1e3:.1f} mm/s (+{tm['transfer_overhead']:.2f} s), palpation "
                  f"{tm['palpation_speed'] * 1e3:.1f} mm/s, plan overhead {tm['plan_overhead']:.2f} s "
                  f"(+{tm['contact_overhead']:.2f} s out of contact); chart scale {scale:.2f}")
            out["robots"][robot] = {}
            for fam in families:
                val = list(VAL_SEEDS[:n_val])       # the bundled map too: seeds move its start and noise
                dev = list(DEV_SEEDS[:1] if fam == "bundled" else DEV_SEEDS[:n_dev])
                best = None
                if "raster" in methods:
                    tuned = _mapped(pool, [("raster", fam, s, tm, budget, sp) for sp in SPACINGS for s in dev],
                                    f"{robot} {fam}: raster spacings (dev)")
                    med = {sp: float(np.median(_t90([r for r in tuned if r["spacing"] == sp], budget)))
                           for sp in SPACINGS}
                    best = min(SPACINGS, key=lambda sp: med[sp])
                tour = None
                if ORACLE in methods:
                    tuned = _mapped(pool, [(ORACLE, fam, s, tm, budget, k) for k in ORACLE_TOURS for s in dev],
                                    f"{robot} {fam}: oracle tours (dev)")
                    med = {k: float(np.median(_t90([r for r in tuned if r["spacing"] == k], budget)))
                           for k in ORACLE_TOURS}
                    tour = min(ORACLE_TOURS, key=lambda k: med[k])
                jobs = [(m, fam, s, tm, budget, tour if m == ORACLE else best) for m in methods for s in val]
                rows = _mapped(pool, jobs, f"{robot} {fam}: searches (validation)")
                cell = {"raster_spacing_m": best, **({"oracle_tour": tour} if tour else {})}
                spacing = (f"raster spacing {best * 1e3:.0f} mm on dev" if best else "no raster") + \
                    (f", oracle tour {tour} on dev" if tour else "")
                print(f"  {fam:16s} ({spacing})  t(recall 0.9) median [q1, q3], "
                      f"never; recall @ {', '.join(f'{c:.0f}' for c in CHECKPOINTS if c <= budget)} s")
                for m in methods:
                    rs = [r for r in rows if r["method"] == m]
                    t90 = _t90(rs, budget)
                    q1, q2, q3 = np.percentile(t90, [25, 50, 75])
                    never = sum(r["t90"] is None for r in rs)
                    rec = np.mean([r["recall_at"] for r in rs], axis=0)
                    waiting = float(np.median(_t90(rs, budget, "t90_waiting")))
                    cell[m] = {"t90_median_s": round(float(q2), 1), "t90_q1_s": round(float(q1), 1),
                               "t90_q3_s": round(float(q3), 1), "never": never, "runs": len(rs),
                               "recall_at": [round(float(x), 3) for x in rec],
                               "t90_waiting_median_s": round(waiting, 1)}
                    errors = [f"{r['seed']}: {r['error']}" for r in rs if "error" in r]
                    if errors:
                        cell[m]["errors"] = errors
                    print(f"    {m:13s} {q2:6.1f} s [{q1:6.1f}, {q3:6.1f}]  never {never}/{len(rs)}   "
                          + "  ".join(f"{x:.3f}" for x in rec) + f"   waiting for compute {waiting:6.1f} s"
                          + (f"   {len(errors)} raised: {errors[0]}" if errors else ""))
                def by_seed(m: str) -> np.ndarray:
                    return _t90(sorted((r for r in rows if r["method"] == m), key=lambda r: r["seed"]), budget)

                for m in (*DISCRETE, "raster"):
                    if "continuous" in methods and m in methods:
                        pr = cell[f"continuous_over_{m}_per_seed"] = paired_ratio(by_seed("continuous"), by_seed(m))
                        print(f"    continuous / {m} per seed: geometric mean {pr['geo_mean']:.2f} (SE x/ "
                              f"{pr['se_factor']:.2f}), {pr['share_le_half']:.0%} of seeds <= 0.5")
                if ORACLE in cell and "raster" in cell:
                    o, r = cell[ORACLE]["t90_median_s"], cell["raster"]["t90_median_s"]
                    cell["oracle_over_raster"] = round(o / r, 3)
                    print(f"    oracle / raster {o / r:.2f}: a search that must find the regions itself reaches "
                          f"0.5 x raster only if the oracle tour, told where they are, does ({o:.1f} against "
                          f"{0.5 * r:.1f} s)")
                if not set(METHODS) <= set(methods):
                    out["robots"][robot][fam] = cell
                    continue
                c, r = cell["continuous"]["t90_median_s"], cell["raster"]["t90_median_s"]
                anchor = cell["discrete_anchor"] = min(DISCRETE, key=lambda m: cell[m]["t90_median_s"])
                d = cell[anchor]["t90_median_s"]                        # the anchor: discrete at its best
                cell["continuous_over_discrete"] = round(c / d, 3)
                cell["continuous_over_raster"] = round(c / r, 3)
                cell["pass"] = bool(c <= 0.5 * d and c <= 0.5 * r)
                ok &= cell["pass"]
                print(f"    continuous / discrete {c / d:.2f} (anchor {anchor}), continuous / raster {c / r:.2f} (target <= 0.5): "
                      f"{'pass' if cell['pass'] else 'MISSED'}")
                out["robots"][robot][fam] = cell
    out.update({"target": "continuous t90 <= 0.5 x discrete and <= 0.5 x raster, every robot and family",
                "methods": methods, "pass": bool(ok) if set(METHODS) <= set(methods) else None,
                "seconds": round(time.perf_counter() - t0, 1)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()

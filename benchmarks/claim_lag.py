"""Where a continuous search's time goes: reaching the true regions, or confirming them.

For every true region of a run, two robot times: when the search first *reached* it (its
first measurement inside the region's box, or the region's claim if that came first: the
GP can claim a box from measurements beside it) and when it *claimed* it (first held
P(f_g > tau) > theta, the collected set). Per run, t_reach90 is when 90 % of the true
regions had been reached and t90 when 90 % had been claimed (the time_to_find figure);
t90 - t_reach90 is what confirming cost beyond getting there. Continuous AAS, the
"dense" preset under a robot's time model (as benchmarks/time_to_find.py), the suite's
validation seeds. Printed per family: regions, the share claimed before the search
entered their box, the share never reached within the budget, the lag claim - entry
(median and 90th percentile over regions claimed after entry), and the medians of
t_reach90 and t90 over runs (a run that never gets there counts as the budget). A
diagnostic: no default is chosen here, and there is no anchor.

    python benchmarks/claim_lag.py [--robot ur5] [--seeds 20] [--budget 120] [--workers 2]
        [--families tumours,edge,...] [--raster 6] [--quick]

--raster MM runs the raster baseline at that line spacing instead (time_to_find's raster,
measured the same way), for the same figures.

Ends with one JSON line.
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np

from _study import parse_study, study_parser

LEVEL = 0.9


def region_times(points: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 claimed_at: dict) -> tuple[np.ndarray, np.ndarray]:
    """(entry, claim) robot times (s; nan = never) of the boxes [lo, hi] (G, 2) m: the first
    measurement of `points` (n, 2) m at times `t` (n,) s inside each box, and
    `claimed_at[k]` for box k (absent: never claimed)."""
    inside = np.all((points[:, None, :] >= lo[None]) & (points[:, None, :] <= hi[None]), axis=2)   # (n, G)
    first = np.argmax(inside, axis=0)
    entry = np.where(inside.any(axis=0), t[first], np.nan)
    claim = np.array([claimed_at.get(k, np.nan) for k in range(len(lo))], dtype=float)
    return entry, claim


def time_to_share(times: np.ndarray, level: float, budget: float) -> float:
    """The robot time (s) by which a share `level` of the events `times` (nan = never) had
    happened, or `budget` if they never did."""
    need = int(np.ceil(level * len(times) - 1e-9))
    done = np.sort(times[np.isfinite(times)])
    return float(done[need - 1]) if need and len(done) >= need else (0.0 if not need else budget)


def _run(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.suite import recommended_options, suite_phantom

    family, seed, tm, budget, raster = job
    ph = suite_phantom(family, seed)
    claimed_at: dict[int, float] = {}

    def note_claims(state) -> None:
        for g in np.flatnonzero(state.claimed):
            claimed_at.setdefault(int(g), state.t[-1])

    if raster:                                 # the raster as time_to_find runs it, at `raster` m spacing
        from palpation.raster import RasterPlanner
        how = {"algorithm": "unc", "start": RasterPlanner(ph.extent, raster).first_point,
               "planner": {"kind": "raster", "line_spacing": raster, "v_max": tm["palpation_speed"],
                           "measure_rate": 5.0}}
    else:
        how = {"algorithm": "aas", "planner": {"preset": "dense", "v_max": tm["palpation_speed"]}}
    res = pp.run_search(ph, mode="continuous", seed=seed, time_budget=budget, time_model=tm, callback=note_claims,
                        **how, **recommended_options(family, ph))
    true = np.flatnonzero(res.truth)
    entry, claim = region_times(res.points, res.t, res.regions.lo[true], res.regions.hi[true],
                                {i: claimed_at[g] for i, g in enumerate(true) if g in claimed_at})
    reach = np.fmin(entry, claim)
    return {"family": family, "seed": seed, "entry": entry.tolist(), "claim": claim.tolist(),
            "t_reach90": time_to_share(reach, LEVEL, budget), "t90": time_to_share(claim, LEVEL, budget)}


def summary(rows: list[dict]) -> dict:
    """Per-family figures (module docstring) of the runs `rows`."""
    entry = np.concatenate([r["entry"] for r in rows]) if rows else np.zeros(0)
    claim = np.concatenate([r["claim"] for r in rows]) if rows else np.zeros(0)
    before = np.isfinite(claim) & ~(entry <= claim)          # claimed, not entered before (or never)
    reach = np.fmin(entry, claim)
    lag = (claim - entry)[np.isfinite(claim) & (entry <= claim)]
    pct = lambda q: round(float(np.percentile(lag, q)), 1) if lag.size else None   # noqa: E731
    return {"runs": len(rows), "regions": int(len(claim)),
            "claimed_before_entry": round(float(before.mean()), 3) if len(claim) else None,
            "never_reached": round(float((~np.isfinite(reach)).mean()), 3) if len(claim) else None,
            "lag_median": pct(50), "lag_p90": pct(90),
            "t_reach90_median": round(float(np.median([r["t_reach90"] for r in rows])), 1),
            "t90_median": round(float(np.median([r["t90"] for r in rows])), 1)}


def main() -> None:
    from palpation.suite import VAL_SEEDS
    from palpation.app.timemodel import chart_time_model

    ap = study_parser(__doc__)
    ap.add_argument("--raster", type=float, default=None, help="mm: the raster at this line spacing instead")
    args = parse_study(ap)
    raster = None if args.raster is None else args.raster * 1e-3
    tm = asdict(chart_time_model(args.robot, (0.08, 0.08))[0])
    families = args.families.split(",")
    jobs = [(f, s, tm, args.budget, raster) for f in families for s in VAL_SEEDS[:args.seeds]]
    t0 = time.perf_counter()
    from tqdm import tqdm
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(tqdm(pool.map(_run, jobs), total=len(jobs), desc="searches", unit="search", leave=False))
    out = {"benchmark": "claim_lag", "split": "val", "robot": args.robot, "budget_s": args.budget,
           "seeds": args.seeds, "raster_spacing_m": raster, "families": {}}
    what = "continuous AAS" if raster is None else f"raster at {raster * 1e3:g} mm"
    print(f"{what}, {args.robot} time model, {args.budget:g} s, "
          f"validation seeds {VAL_SEEDS[0]}-{VAL_SEEDS[args.seeds - 1]}")
    print(f"  {'family':16s} regions | claimed before entry | never reached | lag claim - entry median / p90 (s) "
          f"| t_reach90 / t90 median (s)")
    for f in families + ["all"]:
        s = summary([r for r in rows if f in ("all", r["family"])])
        out["families"][f] = s
        print(f"  {f:16s} {s['regions']:7d} | {s['claimed_before_entry']:20.2f} | {s['never_reached']:13.2f} | "
              f"{s['lag_median']} / {s['lag_p90']:<27} | {s['t_reach90_median']} / {s['t90_median']}")
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

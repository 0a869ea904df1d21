"""What the final map holds against what the search collected, validation seeds.

A search reports a region found once its belief says P(f_g > tau) > theta, and keeps it
(`SearchResult.found`, the paper's collected set: `recall` and `precision` per
measurement). A region held found for a while and then not, often a box beside a true
one, counts there. `SearchResult.final_found` is what the belief holds at the end. This
script runs continuous AAS (the "dense" preset under a robot's time model, as
benchmarks/time_to_find.py) on the suite's validation seeds and prints, per family, the
recall and precision of both sets and their paired differences (mean +- standard error).
No default is chosen here.

    python benchmarks/final_map.py [--robot ur5] [--seeds 20] [--budget 120] [--workers 2]
        [--families tumours,gp8,...] [--quick]

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

FAMILIES = ("bundled", "tumours", "gp8", "gp15", "gp30", "artery", "artery_tumours", "marginal_artery", "edge")


def _run(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.suite import recommended_options, suite_phantom

    family, seed, tm, budget = job
    ph = suite_phantom(family, seed)
    res = pp.run_search(ph, "aas", "continuous", None, seed, time_budget=budget, time_model=tm,
                        planner={"preset": "dense", "v_max": tm["palpation_speed"]},
                        **recommended_options(family, ph))
    return {"family": family, "seed": seed, "collected": [float(res.recall[-1]), float(res.precision[-1])],
            "final": [res.final_recall, res.final_precision]}


def _mean_se(d: np.ndarray) -> tuple[float, float]:
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")


def main() -> None:
    from palpation.suite import VAL_SEEDS
    from time_to_find import time_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="ur5", help="time model")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--budget", type=float, default=120.0, help="s of robot time")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="2 seeds, 30 s")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.budget = 2, 30.0
    tm, _ = time_model(args.robot, (0.08, 0.08))
    families = args.families.split(",")
    jobs = [(f, s, tm, args.budget) for f in families for s in VAL_SEEDS[:args.seeds]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_run, jobs))
    out = {"benchmark": "final_map", "split": "val", "robot": args.robot, "budget_s": args.budget,
           "seeds": args.seeds, "families": {}}
    print(f"continuous AAS, {args.robot} time model, {args.budget:g} s, validation seeds "
          f"{VAL_SEEDS[0]}-{VAL_SEEDS[args.seeds - 1]} (the bundled map: seeded starts)")
    print(f"  {'family':16s} collected recall / precision | final map recall / precision | "
          "final - collected, recall / precision")
    for f in families + ["all"]:
        rs = [r for r in rows if f in ("all", r["family"])]
        c, fi = np.array([r["collected"] for r in rs]), np.array([r["final"] for r in rs])
        dr, dp = _mean_se(fi[:, 0] - c[:, 0]), _mean_se(fi[:, 1] - c[:, 1])
        out["families"][f] = {"runs": len(rs), "collected": c.mean(0).round(3).tolist(),
                              "final": fi.mean(0).round(3).tolist(), "recall_diff": [round(x, 3) for x in dr],
                              "precision_diff": [round(x, 3) for x in dp]}
        print(f"  {f:16s} {c[:, 0].mean():.3f} / {c[:, 1].mean():.3f}              | "
              f"{fi[:, 0].mean():.3f} / {fi[:, 1].mean():.3f}              | "
              f"{dr[0]:+.3f} +- {dr[1]:.3f} / {dp[0]:+.3f} +- {dp[1]:.3f}")
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

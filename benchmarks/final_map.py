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
        [--families tumours,gp8,...] [--reopen] [--quick]

--reopen also runs AAS with reopen=True (a region the belief lets go is sought again) on
the same cases and prints its paired differences from the default: the final map's recall
and precision, and the collected set's recall at 30 s and time to recall 0.9 (a run that
never gets there counts as the budget).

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
from _verdict import mean_se


def _run(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.suite import recommended_options, suite_phantom

    family, seed, tm, budget, reopen = job
    ph = suite_phantom(family, seed)
    res = pp.run_search(ph, "aas", "continuous", None, seed, time_budget=budget, time_model=tm,
                        planner={"preset": "dense", "v_max": tm["palpation_speed"]},
                        acquisition={"reopen": True} if reopen else None, **recommended_options(family, ph))
    from palpation.metrics import recall_at_time, time_to_recall

    t90 = time_to_recall(res.t, res.recall)
    return {"family": family, "seed": seed, "reopen": reopen,
            "collected": [float(res.recall[-1]), float(res.precision[-1])],
            "final": [res.final_recall, res.final_precision], "t90": budget if t90 is None else t90,
            "recall30": float(recall_at_time(res.t, res.recall, 30.0))}


def _print_reopen(rows: list, variants: list, families: list, out: dict) -> None:
    """Paired reopen - default per family: final recall, final precision, recall @ 30 s, t90."""
    print("  reopen - default, paired:  final recall | final precision | recall @ 30 s | t90 (s)")
    out["reopen_minus_default"] = {}
    for f in families + ["all"]:
        a = [r for r in rows if f in ("all", r["family"])]
        b = [r for r in variants if f in ("all", r["family"])]
        figures = lambda r: [r["final"][0], r["final"][1], r["recall30"], r["t90"]]   # noqa: E731
        diff = np.array([figures(y) for y in b]) - np.array([figures(x) for x in a])
        d = {k: mean_se(diff[:, j]) for j, k in enumerate(("final_recall", "final_precision", "recall30", "t90"))}
        out["reopen_minus_default"][f] = {k: [round(v, 3) for v in mse] for k, mse in d.items()}
        print(f"  {f:16s} " + " | ".join(f"{m:+.3f} +- {e:.3f}" for m, e in d.values()))


def main() -> None:
    from palpation.suite import VAL_SEEDS
    from palpation.app.timemodel import chart_time_model

    ap = study_parser(__doc__)
    ap.add_argument("--reopen", action="store_true", help="AAS seeks again a region the belief lets go")
    args = parse_study(ap)
    tm = asdict(chart_time_model(args.robot, (0.08, 0.08))[0])
    families = args.families.split(",")
    jobs = [(f, s, tm, args.budget, r) for r in ((False, True) if args.reopen else (False,))
            for f in families for s in VAL_SEEDS[:args.seeds]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_run, jobs))
    variants = [r for r in rows if r["reopen"]]
    rows = [r for r in rows if not r["reopen"]]
    out = {"benchmark": "final_map", "split": "val", "robot": args.robot, "budget_s": args.budget,
           "reopen": args.reopen, "seeds": args.seeds, "families": {}}
    print(f"continuous AAS, {args.robot} time model, {args.budget:g} s, "
          f"validation seeds {VAL_SEEDS[0]}-{VAL_SEEDS[args.seeds - 1]} (the bundled map: seeded starts)")
    print(f"  {'family':16s} collected recall / precision | final map recall / precision | "
          "final - collected, recall / precision")
    for f in families + ["all"]:
        rs = [r for r in rows if f in ("all", r["family"])]
        c, fi = np.array([r["collected"] for r in rs]), np.array([r["final"] for r in rs])
        dr, dp = mean_se(fi[:, 0] - c[:, 0]), mean_se(fi[:, 1] - c[:, 1])
        out["families"][f] = {"runs": len(rs), "collected": c.mean(0).round(3).tolist(),
                              "final": fi.mean(0).round(3).tolist(), "recall_diff": [round(x, 3) for x in dr],
                              "precision_diff": [round(x, 3) for x in dp]}
        print(f"  {f:16s} {c[:, 0].mean():.3f} / {c[:, 1].mean():.3f}              | "
              f"{fi[:, 0].mean():.3f} / {fi[:, 1].mean():.3f}              | "
              f"{dr[0]:+.3f} +- {dr[1]:.3f} / {dp[0]:+.3f} +- {dp[1]:.3f}")
    if variants:
        _print_reopen(rows, variants, families, out)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

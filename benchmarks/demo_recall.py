"""`palpate demo` over seeds 0-9: recall within its 90 s of robot time, and what it cost.

Each seed runs the demo's own settings (palpation.app.cli.DEMO: the simulated UR5,
continuous AAS, the bundled phantom, 90 s of robot time) through run_session, the
closed loop with the robot in it (lifted paths, safety layer, force guard, F/T sensor
model, stiffness estimated from force and indentation along the path). Printed per
seed: recall and precision at the end, the robot time at which recall first reached
0.9, measurements, maximum force against the cap, joint-limit and collision
violations, safety events, and the final map's recall and precision (the regions the
belief holds at the end, `SearchResult.final_found`; no target); then the mean recall
with its standard error.

Targets (#14): recall >= 0.95 at seed 0 and on average over seeds 0-9; 0 joint-limit or
collision violations and the force under the cap in every run.

    python benchmarks/demo_recall.py [--seeds 10] [--workers 2]

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

from _verdict import check, finish, mean_se

RECALL_TARGET = 0.95


def _demo(seed: int) -> dict:
    """One demo run (no run directory); its summary figures."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from palpation.app.cli import DEMO
    from palpation.app.session import run_session
    from palpation.app.settings import Settings

    res = run_session(Settings(**DEMO, seed=seed))
    s = res.summary
    return {"seed": seed, "recall": s["recall"], "precision": s["precision"], "t90": s["time_to_recall_0.9_s"],
            "measurements": s["measurements"], "max_force": s["max_force_N"], "force_cap": s["force_cap_N"],
            "limit": s["joint_limit_violations"], "collision": s["collision_violations"],
            "events": s["n_safety_events"], "robot_time": s["robot_time_s"],
            "final": [s["final_recall"], s["final_precision"]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(tqdm(pool.map(_demo, range(args.seeds)), total=args.seeds, desc="demo runs", unit="run",
                         leave=False))
    print(f"palpate demo (ur5 sim, continuous AAS, bundled phantom, 90 s of robot time), seeds 0-{args.seeds - 1}")
    print("  seed  recall  precision  t(recall 0.9)  measurements  max force (cap)  limit/collision  events  "
          "final map recall / precision")
    for r in rows:
        t90 = f"{r['t90']:6.1f} s" if r["t90"] is not None else " never "
        print(f"  {r['seed']:4d}  {r['recall']:6.2f}  {r['precision']:9.2f}  {t90:>13s}  {r['measurements']:12d}  "
              f"{r['max_force']:5.2f} N ({r['force_cap']:g} N)  {r['limit']:>7d} / {r['collision']:<7d} {r['events']:6d}"
              f"  {r['final'][0]:.2f} / {r['final'][1]:.2f}")
    m, se = mean_se([r["recall"] for r in rows])
    print(f"  mean recall {m:.3f} ± {se:.3f} (se); t(recall 0.9) median "
          f"{np.median([r['t90'] if r['t90'] is not None else 90.0 for r in rows]):.1f} s (a miss counts as 90 s)")
    fm, fse = mean_se([r["final"][0] for r in rows])
    print(f"  final map: mean recall {fm:.3f} ± {fse:.3f} (se), precision "
          f"{np.mean([r['final'][1] for r in rows]):.3f}")
    seed0 = next(r for r in rows if r["seed"] == 0)
    verdicts = [check("recall at seed 0", seed0["recall"], ">=", RECALL_TARGET),
                check(f"mean recall, seeds 0-{args.seeds - 1}", m, ">=", RECALL_TARGET, note=f"se {se:.2g}"),
                check("joint-limit and collision violations, all runs",
                      sum(r["limit"] + r["collision"] for r in rows), "<=", 0),
                check("max force / cap, worst run", max(r["max_force"] / r["force_cap"] for r in rows), "<", 1.0)]
    finish({"benchmark": "demo_recall", "ours": m, "unit": "recall", "runs": rows, "recall_se": se,
            "seconds": round(time.perf_counter() - t0, 1),
            "target": f"recall >= {RECALL_TARGET} at seed 0 and on average over the seeds; no violation; "
                      "force under the cap"}, verdicts)


if __name__ == "__main__":
    main()

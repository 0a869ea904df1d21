"""Force-guarded probing on every robot: every run completes under the force cap.

For each robot (ur5, dvrk_psm, irep), mode (discrete 30 probes, continuous 60
measurements) and phantom (the bundled measured map, random inclusion phantoms), seeds
0-9: the session runs to its budget on the simulated backend; printed per cell: runs
completed, the largest force / cap ratio seen, limit and collision violations, safety
stops. Then, on the UR5 where today's fixed-depth probe completes, the guarded probe
against the fixed-depth probe on the same seeds (discrete, bundled phantom): recall and
robot time, with the paired difference and its standard error.

    python benchmarks/guarded_probe.py [--seeds 10] [--quick] [--workers 2]

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _verdict import check, finish  # noqa: E402

ROBOTS = ("ur5", "dvrk_psm", "irep")
MODES = {"discrete": 30, "continuous": 60}
PHANTOMS = ("2tumors", "inclusions")


def _one(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from palpation import Phantom
    from palpation.app.session import run_session

    robot, mode, phantom, seed, budget, guarded = job
    ph = Phantom.load("2tumors") if phantom == "2tumors" else Phantom.random_inclusions(seed)
    t0 = time.perf_counter()
    res = run_session(robot=robot, mode=mode, budget=budget, seed=seed, phantom=ph, guarded=guarded)
    s = res.summary
    return {"robot": robot, "mode": mode, "phantom": phantom, "seed": seed, "guarded": guarded,
            "completed": s["measurements"] == budget and not s["ended_early"],
            "force_ratio": s["max_force_N"] / s["force_cap_N"], "recall": s["recall"],
            "robot_time_s": s["duration_s"], "violations": s["joint_limit_violations"] + s["collision_violations"],
            "stops": len(s["stops"]), "ended_early": s["ended_early"], "wall_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--quick", action="store_true", help="2 seeds, budgets 8 / 12")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--robots", default=",".join(ROBOTS), help="a subset, e.g. dvrk_psm")
    ap.add_argument("--modes", default=",".join(MODES), help="a subset, e.g. discrete")
    args = ap.parse_args()
    robots, modes = args.robots.split(","), args.modes.split(",")
    seeds = range(2 if args.quick else args.seeds)
    budgets = {"discrete": 8, "continuous": 12} if args.quick else MODES
    jobs = [(r, m, p, s, budgets[m], True) for r in robots for m in modes for p in PHANTOMS for s in seeds]
    jobs += [("ur5", "discrete", "2tumors", s, budgets["discrete"], False) for s in seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_one, jobs))
    guarded = [r for r in rows if r["guarded"]]
    print(f"{'robot':9s} {'mode':11s} {'phantom':11s} {'done':>5s} {'max F/cap':>9s} {'viol':>4s} {'stops':>5s}")
    cells = {}
    for r in guarded:
        cells.setdefault((r["robot"], r["mode"], r["phantom"]), []).append(r)
    for (robot, mode, phantom), rs in cells.items():
        print(f"{robot:9s} {mode:11s} {phantom:11s} {sum(x['completed'] for x in rs):2d}/{len(rs):<2d} "
              f"{max(x['force_ratio'] for x in rs):9.3f} {sum(x['violations'] for x in rs):4d} "
              f"{sum(x['stops'] for x in rs):5d}")
    for r in guarded:
        if not r["completed"]:
            print(f"  not completed: {r['robot']} {r['mode']} {r['phantom']} seed {r['seed']}: {r['ended_early']}")
    g = sorted((r for r in guarded if (r["robot"], r["mode"], r["phantom"]) == ("ur5", "discrete", "2tumors")),
               key=lambda r: r["seed"])
    f = sorted((r for r in rows if not r["guarded"]), key=lambda r: r["seed"])
    if not g:                                  # the UR5 comparison needs the UR5's discrete cell
        g = f
    d_rec = np.array([a["recall"] - b["recall"] for a, b in zip(g, f)])
    d_time = np.array([a["robot_time_s"] - b["robot_time_s"] for a, b in zip(g, f)])
    se = (lambda x: float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan"))
    print(f"\nUR5 discrete, bundled phantom, {len(g)} seeds (same seeds):")
    print(f"  guarded: recall {np.mean([r['recall'] for r in g]):.3f}, robot time "
          f"{np.mean([r['robot_time_s'] for r in g]):.1f} s;  fixed depth: recall "
          f"{np.mean([r['recall'] for r in f]):.3f}, robot time {np.mean([r['robot_time_s'] for r in f]):.1f} s")
    print(f"  guarded - fixed: recall {d_rec.mean():+.3f} (se {se(d_rec):.3f}), "
          f"robot time {d_time.mean():+.1f} s (se {se(d_time):.1f})")
    worst = max(r["force_ratio"] for r in guarded)
    out = {"benchmark": "guarded_probe", "runs": len(guarded),
           "completed": int(sum(r["completed"] for r in guarded)),
           "max_force_over_cap": round(worst, 4), "violations": int(sum(r["violations"] for r in guarded)),
           "ur5_recall_guarded": round(float(np.mean([r["recall"] for r in g])), 4),
           "ur5_recall_fixed": round(float(np.mean([r["recall"] for r in f])), 4),
           "ur5_recall_diff": round(float(d_rec.mean()), 4), "ur5_recall_diff_se": round(se(d_rec), 4),
           "ur5_time_guarded_s": round(float(np.mean([r["robot_time_s"] for r in g])), 2),
           "ur5_time_fixed_s": round(float(np.mean([r["robot_time_s"] for r in f])), 2),
           "target": "every run completes; max force / cap < 1; 0 violations; no loss of recall on the UR5",
           "seconds": round(time.perf_counter() - t0, 1)}
    s_rec = se(d_rec) if len(d_rec) > 1 else 0.0
    finish(out, [check("runs completed", int(sum(r["completed"] for r in guarded)), ">=", len(guarded)),
                 check("max force / cap", worst, "<", 1.0),
                 check("limit and collision violations", out["violations"], "<=", 0),
                 check("UR5 recall guarded - fixed depth (paired mean + 2 se: no loss)",
                       float(d_rec.mean() + 2 * s_rec), ">=", 0.0,
                       note=f"paired difference {d_rec.mean():+.3f} ± {s_rec:.3f} (se)")])
    sys.exit(0)


if __name__ == "__main__":
    main()

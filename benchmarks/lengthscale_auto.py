"""lengthscale="auto" against the family's true length-scale, paired, per suite family.

Per family of palpation.suite.FAMILIES and per seed, the same search is run twice with
the family's recommended options (palpation.suite.recommended_options: tau, theta,
regions, and the phantom's lengthscale_hint, the truth's own length-scale), once as
given ("true") and once with lengthscale="auto" (palpation.hyper: the GP length-scale
learned online). Both have the same ground truth (the hint's). Searches: discrete AAS
(recall at 30 and 60 probes) and continuous AAS under a 120 s time budget (run_search
plans with the "dense" preset; recall at 60 and 120 s of robot time, default time
model). Printed per family and checkpoint: mean recall auto and true, the paired
difference auto - true and its standard error, the median final fitted length-scale
beside the hint. Target (#14): auto - true >= -0.03 in every cell (auto no more than
0.03 below the search given the true length-scale; above it counts as met).

The prior and schedule constants of palpation.hyper were chosen on the DEVELOPMENT
seeds (--split dev); the figures to report are on the VALIDATION seeds (the default).

    python benchmarks/lengthscale_auto.py [--families tumours,gp8] [--seeds 40] [--modes discrete,continuous]
                                          [--split val] [--workers 1] [--quick]

--quick: 3 families (gp15, tumours, marginal_artery), 5 seeds, discrete only (~1 min).
A full run (9 families, 40 seeds, both modes: ~1300 searches) takes hours on one core.
Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

CHECKPOINTS = {"discrete": (30, 60), "continuous": (60.0, 120.0)}   # probes; s of robot time
TARGET = -0.03


def _run(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.suite import recommended_options, suite_phantom

    family, seed, mode, auto = job
    ph = suite_phantom(family, seed)
    opts = {**recommended_options(family, ph), "lengthscale": ph.lengthscale_hint}   # the true one
    if auto:
        opts["lengthscale"] = "auto"
    t0 = time.perf_counter()
    if mode == "discrete":
        res = pp.run_search(ph, "aas", "discrete", max(CHECKPOINTS["discrete"]), seed, **opts)
        at = [float(res.recall[min(c, len(res.recall)) - 1]) for c in CHECKPOINTS["discrete"]]
    else:
        res = pp.run_search(ph, "aas", "continuous", None, seed, time_budget=max(CHECKPOINTS["continuous"]), **opts)
        at = [float(res.recall[np.searchsorted(res.t, c, side="right") - 1]) if res.t.size and res.t[0] <= c
              else 0.0 for c in CHECKPOINTS["continuous"]]
    return {"family": family, "seed": seed, "mode": mode, "auto": auto, "recall_at": at,
            "lengthscale": res.extra.get("lengthscale_final", float(ph.lengthscale_hint)),
            "hint": float(ph.lengthscale_hint), "seconds": time.perf_counter() - t0}


def _cells(rows: list[dict], family: str, mode: str) -> dict:
    """Per checkpoint: mean auto, mean true, paired difference and its SE, pass."""
    pick = lambda auto: sorted((r for r in rows if r["family"] == family and r["mode"] == mode
                                and r["auto"] == auto), key=lambda r: r["seed"])
    a, t = pick(True), pick(False)
    A, T = np.array([r["recall_at"] for r in a]), np.array([r["recall_at"] for r in t])
    D = A - T
    se = D.std(axis=0, ddof=1) / np.sqrt(len(D)) if len(D) > 1 else np.full(D.shape[1], np.nan)
    out = {}
    for i, c in enumerate(CHECKPOINTS[mode]):
        d = float(D[:, i].mean())
        out[f"{mode}@{c:g}"] = {"auto": round(float(A[:, i].mean()), 3), "true": round(float(T[:, i].mean()), 3),
                                "diff": round(d, 3), "se": None if np.isnan(se[i]) else round(float(se[i]), 3),
                                "n": len(D), "pass": bool(d >= TARGET)}
    out[f"{mode}_lengthscale_mm"] = {"auto_median": round(1e3 * float(np.median([r["lengthscale"] for r in a])), 2),
                                     "hint_median": round(1e3 * float(np.median([r["hint"] for r in a])), 2)}
    out[f"{mode}_seconds"] = {"auto": round(float(np.mean([r["seconds"] for r in a])), 2),
                              "true": round(float(np.mean([r["seconds"] for r in t])), 2)}
    return out


def main() -> None:
    from palpation.suite import FAMILIES, SPLITS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=40, help="seeds per family (the bundled map has one)")
    ap.add_argument("--modes", default="discrete,continuous")
    ap.add_argument("--split", default="val", choices=sorted(SPLITS), help="val: report; dev: choose constants")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="gp15, tumours, marginal_artery; 5 seeds; discrete")
    args = ap.parse_args()
    families = ["gp15", "tumours", "marginal_artery"] if args.quick else args.families.split(",")
    modes = ["discrete"] if args.quick else args.modes.split(",")
    n_seeds = 5 if args.quick else args.seeds
    seeds = SPLITS[args.split]
    jobs = [(f, s, m, auto) for f in families for s in (seeds[:1] if f == "bundled" else seeds[:n_seeds])
            for m in modes for auto in (False, True)]
    t0 = time.perf_counter()
    bar = dict(total=len(jobs), desc="searches", unit="search", leave=False)      # on stderr
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(tqdm(pool.map(_run, jobs), **bar))
    else:
        rows = [_run(j) for j in tqdm(jobs, **bar)]
    out: dict = {"benchmark": "lengthscale_auto", "split": args.split, "seeds_per_family": n_seeds,
                 "target": f"auto - true >= {TARGET} recall in every cell", "families": {}}
    ok = True
    print(f"{args.split} seeds, AAS; recall auto / true, paired diff auto - true (SE); target diff >= {TARGET}")
    for fam in families:
        cell: dict = {}
        for mode in modes:
            cell.update(_cells(rows, fam, mode))
        out["families"][fam] = cell
        for mode in modes:
            ls = cell[f"{mode}_lengthscale_mm"]
            sec = cell[f"{mode}_seconds"]
            for c in CHECKPOINTS[mode]:
                v = cell[f"{mode}@{c:g}"]
                ok &= v["pass"]
                se = "  n/a" if v["se"] is None else f"{v['se']:.3f}"
                unit = "probes" if mode == "discrete" else "s"
                print(f"  {fam:16s} {mode:10s} @{c:>4g} {unit:6s} n={v['n']:2d}  {v['auto']:.3f} / {v['true']:.3f}  "
                      f"{v['diff']:+.3f} ({se})  {'pass' if v['pass'] else 'MISSED'}")
            print(f"  {'':16s} {mode:10s} final l median {ls['auto_median']:.1f} mm (hint {ls['hint_median']:.1f} mm); "
                  f"wall {sec['auto']:.1f} s auto vs {sec['true']:.1f} s true per search")
    out.update({"pass": bool(ok), "seconds": round(time.perf_counter() - t0, 1)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""Benchmark: continuous palpation recall, the paper's randomized protocol (issue 3).

100 random ground truths (Phantom.random(seed), REFERENCE section 1) x 4 acquisitions
(aas, lse, unc, ei), run_search(mode="continuous", budget=60): mean recall and standard
error after 10 / 20 / 30 / 60 measurements and the path length per measurement. Then
AAS again with random restricted discs covering about 15 % of the domain (tip radius
2.5 mm): recall drop and violations (executed path samples within the tip radius of a
region or outside the domain).

Verdicts: AAS above each other acquisition at 30 and 60 measurements, as paired
differences over the same ground truths judged at mean - 1 se > 0; the drop with
restricted regions as a paired difference judged at mean + 1 se <= 0.05; 0 violations.
Every recall figure carries its standard error.

    python benchmarks/recall_continuous.py [--runs N] [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import sys
import time
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from _verdict import check, claim, finish, paired

ALGS = ("aas", "lse", "unc", "ei")
AT = (10, 20, 30, 60)
TIP = 0.0025


def one_run(args):
    seed, alg, with_obstacles, budget = args
    import palpation as pp
    from palpation.obstacles import random_discs, restricted_fraction

    ph = pp.Phantom.random(seed=seed)
    kw = {}
    frac = 0.0
    if with_obstacles:
        obs = random_discs(ph.extent, 0.15, np.random.default_rng(10_000 + seed), radius_range=(0.006, 0.012))
        frac = restricted_fraction(obs, ph.extent)
        kw = dict(obstacles=obs, tip_radius=TIP)
    res = pp.run_search(ph, algorithm=alg, mode="continuous", budget=budget, seed=seed, **kw)
    path = res.path
    viol = 0
    if with_obstacles:
        clear = np.min([o.signed_distance(path) for o in kw["obstacles"]], axis=0) - TIP
        viol = int(np.sum(clear < 0))
    viol += int(np.sum((path < 0) | (path > np.asarray(ph.extent))))
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    rec = np.asarray(res.recall)
    return alg, with_obstacles, rec, length / len(res.points), viol, frac, seed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="4 runs, budget 30 (smoke)")
    args = ap.parse_args()
    runs, budget = (4, 30) if args.quick else (args.runs, 60)
    at = [a for a in AT if a <= budget]
    jobs = [(s, a, False, budget) for a in ALGS for s in range(runs)] + [(s, "aas", True, budget) for s in range(runs)]
    t0 = time.perf_counter()
    with Pool(2) as pool:
        out = pool.map(one_run, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    table = {}
    for key in [(a, False) for a in ALGS] + [("aas", True)]:
        rows = sorted((o for o in out if (o[0], o[1]) == key), key=lambda o: o[6])
        R = np.array([o[2] for o in rows])
        table[key] = dict(R=R, mean=R.mean(0), se=R.std(0, ddof=1) / np.sqrt(len(R)) if len(R) > 1 else 0 * R[0],
                          per_meas=float(np.mean([o[3] for o in rows])), viol=int(sum(o[4] for o in rows)),
                          frac=float(np.mean([o[5] for o in rows])))
    print(f"continuous search, {runs} random ground truths, budget {budget}, wall {wall:.0f} s")
    print("algorithm         " + "".join(f"   @{a:<2d} (se)    " for a in at) + " path/meas (mm)")
    for (alg, ob), t in table.items():
        name = alg + (" +15% regions" if ob else "")
        cells = "".join(f"  {t['mean'][a - 1]:.3f} ({t['se'][a - 1]:.3f})" for a in at)
        print(f"{name:<18}{cells}   {t['per_meas'] * 1e3:6.2f}")
    aas, aob = table[("aas", False)], table[("aas", True)]
    drop = {a: paired(aas["R"][:, a - 1], aob["R"][:, a - 1]) for a in at}
    best = {a: max(ALGS, key=lambda g: table[(g, False)]["mean"][a - 1]) for a in at}
    print(f"restricted fraction {aob['frac']:.3f}; AAS drop (paired) "
          + ", ".join(f"@{a}: {d['diff']:+.3f} ± {d['se']:.3f}" for a, d in drop.items())
          + f"; violations {aob['viol']}")
    print("best at " + ", ".join(f"{a}: {b}" for a, b in best.items()))
    res = {"benchmark": "recall_continuous", "runs": runs, "budget": budget}
    for alg in ALGS:
        for a in at:
            res[f"{alg}@{a}"] = round(float(table[(alg, False)]["mean"][a - 1]), 4)
            res[f"{alg}@{a}_se"] = round(float(table[(alg, False)]["se"][a - 1]), 4)
        res[f"{alg}_path_per_meas_mm"] = round(table[(alg, False)]["per_meas"] * 1e3, 3)
    for a in at:
        res[f"aas_obst@{a}"] = round(float(aob["mean"][a - 1]), 4)
        res[f"aas_obst@{a}_se"] = round(float(aob["se"][a - 1]), 4)
    verdicts = []
    for a in (30, 60):
        if a not in at:
            continue
        for other in ALGS[1:]:
            d = aas["R"][:, a - 1] - table[(other, False)]["R"][:, a - 1]
            res[f"aas_minus_{other}@{a}"] = paired(aas["R"][:, a - 1], table[(other, False)]["R"][:, a - 1])
            verdicts.append(claim(f"AAS > {other} @{a} (paired, same ground truths)", d, ">", 0.0))
    for a, d in drop.items():
        res[f"aas_drop@{a}"] = d
    a_max = max(at)
    verdicts.append(claim(f"AAS recall drop with ~15 % restricted @{a_max} (paired, mean + 1 se)",
                          aas["R"][:, a_max - 1] - aob["R"][:, a_max - 1], "<=", 0.05))
    verdicts.append(check("path samples violating a region or the domain", aob["viol"], "<=", 0))
    res["restricted_fraction"] = round(aob["frac"], 4)
    res["violations"] = aob["viol"]
    res["aas_best_at_30_60"] = all(best.get(a) == "aas" for a in (30, 60) if a in best)
    res["aas_drop_max"] = round(max(d["diff"] for d in drop.values()), 4)
    res["target"] = "AAS highest at 30 and 60; drop <= 0.05 with ~15 % regions; 0 violations"
    finish(res, verdicts)


if __name__ == "__main__":
    main()

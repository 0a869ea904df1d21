"""Benchmark: the paper's randomized discrete protocol (Salman et al. 2018, Fig. 4 top).

100 ground truths (Phantom.random(seed): SE GP draw, length-scale 30 mm, 50 x 50 over
150 mm, clipped at 0, max 5) x 60 probes, random start; inference GP length-scale 15 mm,
sf 1, sn 0.01; tau 1, theta 0.8; the clean 10 x 10 tiling of regions. Mean recall and
standard error at 10/20/30/60 probes for all five algorithms, beside the published table.

    python benchmarks/recall_discrete.py [--runs 100] [--quick] [--noise 0.03]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import palpation as pp

PUBLISHED = {"aas": (0.423, 0.782, 0.933, 0.993), "lse": (0.312, 0.585, 0.789, 0.959),
             "unc": (0.188, 0.497, 0.709, 0.918), "ei": (0.213, 0.335, 0.465, 0.774),
             "random": (0.210, 0.395, 0.533, 0.805)}
AT = (10, 20, 30, 60)


def one(job):
    alg, seed, noise, budget = job
    res = pp.run_search(pp.Phantom.random(seed), alg, budget=budget, seed=seed,
                        lengthscale=0.015, force_noise_sd=noise)
    return res.recall, res.precision[-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="5 runs, for a smoke test")
    ap.add_argument("--noise", type=float, default=0.03, help="force noise sd (N); 0 = the paper's noise-free probes")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    args = ap.parse_args()
    runs = 5 if args.quick else args.runs
    t0 = time.perf_counter()
    out = {"benchmark": "recall_discrete", "runs": runs, "force_noise_sd": args.noise}
    print(f"{'':8s}" + "".join(f"{'@' + str(a):>22s}" for a in AT) + "   precision@60")
    with Pool(args.workers) as pool:
        for alg in PUBLISHED:
            rows = pool.map(one, [(alg, s, args.noise, max(AT)) for s in range(runs)])
            R = np.array([r[0] for r in rows])
            m, se = R.mean(0), R.std(0, ddof=1) / np.sqrt(runs)
            cells = "".join(f"  {m[a - 1]:.3f}±{se[a - 1]:.3f} ({p:.3f})" for a, p in zip(AT, PUBLISHED[alg]))
            print(f"{alg:8s}{cells}   {np.mean([r[1] for r in rows]):.3f}")
            for a in AT:
                out[f"{alg}@{a}"] = round(float(m[a - 1]), 3)
                out[f"{alg}@{a}_se"] = round(float(se[a - 1]), 3)
    print("(ours mean ± standard error, published in brackets)")
    aas = [out[f"aas@{a}"] for a in AT]
    out["aas_at_or_above_published"] = all(o >= p for o, p in zip(aas, PUBLISHED["aas"]))
    out["order_at_30"] = " > ".join(sorted(("aas", "lse", "unc", "ei"), key=lambda k: -out[f"{k}@30"]))
    out["target"] = "aas >= published in every column; aas > lse > unc > ei @30; aas@20 >= 0.80, aas@30 >= 0.95"
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

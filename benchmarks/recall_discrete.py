"""Benchmark: the paper's randomized discrete protocol (Salman et al. 2018, Fig. 4 top).

100 ground truths (Phantom.random(seed): SE GP draw, length-scale 30 mm, 50 x 50 over
150 mm, clipped at 0, max 5) x 60 probes, random start; inference GP length-scale 15 mm,
sf 1, sn 0.01; tau 1, theta 0.8; the clean 10 x 10 tiling of regions. Mean recall and
standard error at 10/20/30/60 probes for all five algorithms, beside the published table.
Probes carry force noise (default sd 0.03 N). Same-run anchor: the original code's
AAS look-ahead (`ORIGINAL`: prior predictive variance cached forever) on the same
ground truths, with the paired difference; AAS is also run with the paper's
noise-free probes.

    python benchmarks/recall_discrete.py [--runs 100] [--quick] [--noise 0.03]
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

import palpation as pp
from _verdict import check, claim, finish, paired

PUBLISHED = {"aas": (0.423, 0.782, 0.933, 0.993), "lse": (0.312, 0.585, 0.789, 0.959),
             "unc": (0.188, 0.497, 0.709, 0.918), "ei": (0.213, 0.335, 0.465, 0.774),
             "random": (0.210, 0.395, 0.533, 0.805)}
AT = (10, 20, 30, 60)


#: The original MATLAB AAS look-ahead: the prior predictive variance cached forever
#: (exploration 1) and the reporting GP's own predictive. The same-run anchor.
ORIGINAL = {"exploration": 1.0, "predictive": "fixed"}


def one(job):
    alg, seed, noise, budget, acq = job
    res = pp.run_search(pp.Phantom.random(seed), alg, budget=budget, seed=seed,
                        lengthscale=0.015, force_noise_sd=noise, acquisition=acq)
    return res.recall, res.precision[-1]


def run(pool, label: str, alg: str, noise: float, runs: int, acq: dict | None, out: dict) -> np.ndarray:
    """Recall curves (runs, 60) of one algorithm; prints a row and fills `out`."""
    rows = pool.map(one, [(alg, s, noise, max(AT), acq) for s in range(runs)])
    R = np.array([r[0] for r in rows])
    m, se = R.mean(0), R.std(0, ddof=1) / np.sqrt(runs)
    cells = "".join(f"  {m[a - 1]:.3f}±{se[a - 1]:.3f} ({p:.3f})" for a, p in zip(AT, PUBLISHED[alg]))
    print(f"{label:22s}{cells}   {np.mean([r[1] for r in rows]):.3f}")
    for a in AT:
        out[f"{label}@{a}"] = round(float(m[a - 1]), 3)
        out[f"{label}@{a}_se"] = round(float(se[a - 1]), 3)
    return R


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
    print(f"{'':22s}" + "".join(f"{'@' + str(a):>22s}" for a in AT) + "   precision@60")
    with Pool(args.workers) as pool:
        ours = {alg: run(pool, alg, alg, args.noise, runs, None, out) for alg in PUBLISHED}
        orig = run(pool, "aas_original", "aas", args.noise, runs, ORIGINAL, out)
        if args.noise > 0:
            run(pool, "aas_noise_free", "aas", 0.0, runs, None, out)
    print("(mean ± standard error over the same ground truths, published in brackets; aas_original:\n"
          " the original code's look-ahead, the same-run anchor; aas_noise_free: the paper's exact probes)")
    d = ours["aas"] - orig
    dm, dse = d.mean(0), d.std(0, ddof=1) / np.sqrt(runs)
    print("aas - aas_original (paired):" + "".join(f"  @{a}: {dm[a - 1]:+.3f}±{dse[a - 1]:.3f}" for a in AT))
    for a in AT:
        out[f"aas_minus_original@{a}"] = round(float(dm[a - 1]), 3)
        out[f"aas_minus_original@{a}_se"] = round(float(dse[a - 1]), 3)
    aas = [out[f"aas@{a}"] for a in AT]
    out["aas_at_or_above_published"] = all(o >= p for o, p in zip(aas, PUBLISHED["aas"]))
    out["order_at_30"] = " > ".join(sorted(("aas", "lse", "unc", "ei"), key=lambda k: -out[f"{k}@30"]))
    verdicts = [check(f"AAS recall @{a} >= published {p}", out[f"aas@{a}"], ">=", p,
                      note=f"se {out[f'aas@{a}_se']}; published: paper Fig. 4, 100 runs, noise-free probes")
                for a, p in zip(AT, PUBLISHED["aas"])]
    for better, worse in (("aas", "lse"), ("lse", "unc"), ("unc", "ei")):
        d = ours[better][:, 29] - ours[worse][:, 29]
        out[f"{better}_minus_{worse}@30"] = paired(ours[better][:, 29], ours[worse][:, 29])
        verdicts.append(claim(f"{better} > {worse} @30 (paired, same ground truths)", d, ">", 0.0))
    verdicts.append(claim("AAS > the original code's look-ahead @30 (paired)", ours["aas"][:, 29] - orig[:, 29], ">", 0.0))
    verdicts += [check("AAS recall @20 (stretch)", out["aas@20"], ">=", 0.80, note=f"se {out['aas@20_se']}"),
                 check("AAS recall @30 (stretch)", out["aas@30"], ">=", 0.95, note=f"se {out['aas@30_se']}")]
    out["target"] = "aas >= published in every column; aas > lse > unc > ei @30; aas@20 >= 0.80, aas@30 >= 0.95"
    out["seconds"] = round(time.perf_counter() - t0, 1)
    finish(out, verdicts)


if __name__ == "__main__":
    main()

"""Benchmark: one discrete AAS step (n = 200 observations, 100 x 100 candidates, 100 regions).

Ours: the incremental belief (rank-1 GP, grid and region posteriors) and the AAS
look-ahead updated in place, then scored, with the default acquisition (tempered
variance, averaged predictive). Anchor: a straightforward implementation on
scikit-learn's GaussianProcessRegressor: refit on all data, predict on the candidates,
recompute the region covariances and the look-ahead from scratch, score.

    python benchmarks/step_time.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import ndtr, ndtri
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

from palpation.aas import ActiveAreaSearch
from palpation.belief import Belief
from palpation.grid import Grid
from palpation.kernel import SEKernel
from palpation.phantom import Phantom
from palpation.regions import Regions

EXTENT, LS, SF, SN, TAU, THETA = (0.15, 0.15), 0.015, 1.0, 0.01, 1.0, 0.8


def anchor_step(X, y, grid_pts, regions):
    """Refit + predict + full look-ahead, the way a first implementation would."""
    gpr = GaussianProcessRegressor(ConstantKernel(SF ** 2, "fixed") * RBF(LS, "fixed"),
                                   alpha=SN ** 2, optimizer=None).fit(X, y)
    _, sd = gpr.predict(grid_pts, return_std=True)
    k = SEKernel(LS, SF)
    L = np.linalg.cholesky(k(X, X) + SN ** 2 * np.eye(len(X)))
    z = solve_triangular(L, y, lower=True)
    W = solve_triangular(L, k.region_cov(regions.lo, regions.hi, X).T, lower=True)
    mu, beta2 = W.T @ z, k.region_var(regions.lo, regions.hi) - (W * W).sum(0)
    Q = solve_triangular(L, k(X, grid_pts), lower=True)
    C = k.region_cov(regions.lo, regions.hi, grid_pts) - W.T @ Q
    V = sd ** 2 + SN ** 2
    open_ = ndtr((mu - TAU) / np.sqrt(beta2)) <= THETA
    nu = np.abs(C[open_]) / np.sqrt(V)
    bp = np.sqrt(np.maximum(beta2[open_, None] - nu ** 2, 0))
    P = ndtr(((mu[open_, None] - TAU) - bp * ndtri(THETA)) / np.maximum(nu, 1e-30))
    return int(np.argmax(P.sum(0)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    reps = 3 if args.quick else args.repeats
    rng = np.random.default_rng(0)
    ph = Phantom.random(0)
    grid, regions = Grid.over(EXTENT, (100, 100)), Regions.tile(EXTENT, (10, 10))
    belief = Belief(grid, regions, LS, SF, SN)
    acq = ActiveAreaSearch(belief, TAU, THETA)          # defaults: tempered, averaged predictive
    X = rng.uniform(0, 0.15, (200 + reps, 2))
    y = ph.value_at(X)
    for i in range(200):
        acq.observe(belief.observe(X[i], y[i]))
    ours, anchor = [], []
    for r in range(reps):
        i = 200 + r
        t0 = time.perf_counter()
        acq.observe(belief.observe(X[i], y[i]))
        acq.select()
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        anchor_step(X[: i + 1], y[: i + 1], grid.points, regions)
        anchor.append(time.perf_counter() - t0)
    o, a = float(np.median(ours)), float(np.median(anchor))
    print(f"one AAS step, n=200, N=10^4, G=100: ours {o * 1e3:.2f} ms, anchor (sklearn refit) "
          f"{a * 1e3:.2f} ms, ratio {a / o:.1f}x (medians of {reps})")
    print(json.dumps({"benchmark": "aas_step", "ours": round(o, 5), "anchor": round(a, 5), "unit": "s",
                      "ratio": round(a / o, 1), "target": "ours <= 0.015 s and ratio >= 10"}))


if __name__ == "__main__":
    main()

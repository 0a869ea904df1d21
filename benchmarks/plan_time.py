"""Benchmark: one continuous AAS planning step on a 100 x 100 acquisition map.

Setting (issue 3): n = 200 observations, CE 1000 samples x 10 iterations, K = 3
mixture components, m = 5 primitives, 50 samples per plan. Timed: the planning step
given the normalised map (TrajectoryPlanner.plan). Second figure: the AAS map itself
for n = 200 (the core's palpation/aas.py), then map + plan.

Anchor, in the same run: a straightforward version of the same planner: scikit-learn
GaussianMixture refit on the elite set per iteration, scipy RegularGridInterpolator
for the map look-up, a Python loop over primitives and samples for the roll-out,
samples clipped to the bounds.

    python benchmarks/plan_time.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from sklearn.mixture import GaussianMixture

from palpation.cem import CEMOptions
from palpation.trajectory import TrajectoryPlanner

EXTENT = (0.15, 0.15)
N_OBS, MAP, SAMPLES, ITERS, K, M, PER_PLAN = 200, 100, 1000, 10, 3, 5, 50


def aas_map(n_obs: int, rng: np.random.Generator):
    """An AAS belief after n_obs random observations on a random phantom; returns (acq, map fn)."""
    from palpation.aas import ActiveAreaSearch
    from palpation.belief import Belief
    from palpation.grid import Grid
    from palpation.phantom import Phantom
    from palpation.regions import Regions

    ph = Phantom.random(seed=0)
    grid = Grid.over(EXTENT, (MAP, MAP))
    belief = Belief(grid, Regions.tile(EXTENT, (10, 10)), 0.015, 1.0, 0.01)
    acq = ActiveAreaSearch(belief, tau=1.0, theta=0.8)
    X = rng.uniform(0, 1, (n_obs, 2)) * EXTENT
    for x, y in zip(X, ph.value_at(X)):
        acq.observe(belief.observe(x, float(y), 0.0005))
    return acq


def anchor_plan(acq_map, start, rng, lo, hi, dt_per_primitive=1.0):
    """Straightforward CE: sklearn GMM refit, RegularGridInterpolator, Python loop roll-out, clipping."""
    x = np.linspace(0, EXTENT[0], acq_map.shape[1])
    y = np.linspace(0, EXTENT[1], acq_map.shape[0])
    interp = RegularGridInterpolator((y, x), acq_map, bounds_error=False, fill_value=None)
    per = PER_PLAN // M
    dt = dt_per_primitive / per
    mean, cov = (lo + hi) / 2, np.diag(((hi - lo) / 2) ** 2)
    gm = None
    best, best_c = None, np.inf
    for it in range(ITERS):
        z = rng.multivariate_normal(mean, cov, SAMPLES) if gm is None else gm.sample(SAMPLES)[0]
        z = np.clip(z, lo, hi)
        px = np.full(SAMPLES, start[0]); py = np.full(SAMPLES, start[1]); th = np.full(SAMPLES, start[2])
        pts = []
        for i in range(M):                                    # loop over primitives and samples
            v, w = z[:, 2 * i], z[:, 2 * i + 1]
            for _ in range(per):
                with np.errstate(divide="ignore", invalid="ignore"):
                    small = np.abs(w) < 1e-9
                    nth = th + w * dt
                    px = np.where(small, px + v * dt * np.cos(th), px + v / w * (np.sin(nth) - np.sin(th)))
                    py = np.where(small, py + v * dt * np.sin(th), py - v / w * (np.cos(nth) - np.cos(th)))
                th = nth
                pts.append(np.column_stack([py, px]))
        pts = np.stack(pts, axis=1)                           # (B, M, 2) as (y, x)
        vals = interp(pts.reshape(-1, 2)).reshape(SAMPLES, -1)
        out = (pts[..., 1] < 0) | (pts[..., 1] > EXTENT[0]) | (pts[..., 0] < 0) | (pts[..., 0] > EXTENT[1])
        c = -vals.sum(axis=1) * dt + 1e5 * out.any(axis=1)
        el = np.argsort(c)[: SAMPLES // 10]
        if c[el[0]] < best_c:
            best_c, best = c[el[0]], z[el[0]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm = GaussianMixture(K, covariance_type="full", random_state=int(rng.integers(1 << 31)),
                                 reg_covar=1e-9).fit(z[el])
    return best, best_c


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few repeats (smoke run)")
    args = ap.parse_args()
    reps, reps_anchor = (3, 1) if args.quick else (21, 5)
    rng = np.random.default_rng(0)
    acq = aas_map(N_OBS, rng)
    acq_map = acq.normalised()
    iy, ix = np.unravel_index(np.argmax(acq_map), acq_map.shape)   # start 10 mm from the best spot
    g = np.array([ix, iy]) / (MAP - 1) * EXTENT
    start = np.array([*np.clip(g + [0.01, 0.0], 0.005, EXTENT[0] - 0.005), np.pi / 2])
    pl = TrajectoryPlanner(EXTENT, cem=CEMOptions(n_samples=SAMPLES, n_iterations=ITERS, n_components=K),
                           score_rate=PER_PLAN / 5.0, seed=0)
    assert pl.score_times.size == PER_PLAN and pl.model.n_primitives == M
    pl.plan(acq_map, start, rng=0)                            # warm-up
    ours = median_time(lambda: (pl.reset(), pl.plan(acq_map, start, rng=rng)), reps)
    ours_warm = median_time(lambda: pl.plan(acq_map, start, rng=rng), reps)
    t_map = median_time(lambda: acq.normalised(), max(3, reps // 3))
    lo, hi = pl.model.lower, pl.model.upper
    anchor = median_time(lambda: anchor_plan(acq_map, start, rng, lo, hi), reps_anchor)
    # same map, same budget: compare the plans' costs under our exact cost
    zo = pl.plan(acq_map, start, rng=1)
    za, _ = anchor_plan(acq_map, start, np.random.default_rng(1), lo, hi)
    c_ours, c_anchor = zo.cost, float(pl.cost(za, acq_map, start)[0])
    ratio = anchor / ours
    print(f"planning step (map given), {SAMPLES} x {ITERS} CE, K={K}, m={M}, {PER_PLAN} samples/plan")
    print(f"  ours (cold start)      {ours * 1e3:8.1f} ms   median of {reps}")
    print(f"  ours (warm start)      {ours_warm * 1e3:8.1f} ms")
    print(f"  anchor (sklearn GMM, RegularGridInterpolator, loop roll-out) {anchor * 1e3:8.1f} ms")
    print(f"  ratio anchor / ours    {ratio:8.1f} x")
    print(f"  plan cost: ours {c_ours:.5g}, anchor {c_anchor:.5g} (lower is better)")
    print(f"AAS map for n = {N_OBS} on {MAP} x {MAP}: {t_map * 1e3:.1f} ms; map + plan {(t_map + ours) * 1e3:.1f} ms")
    print(json.dumps({"benchmark": "plan_time", "ours": round(ours, 5), "anchor": round(anchor, 5), "unit": "s",
                      "ratio": round(ratio, 2), "ours_warm": round(ours_warm, 5), "aas_map": round(t_map, 5),
                      "map_plus_plan": round(t_map + ours, 5), "cost_ours": float(f"{c_ours:.5g}"),
                      "cost_anchor": float(f"{c_anchor:.5g}"), "target": "<= 60 ms median"}))


if __name__ == "__main__":
    main()

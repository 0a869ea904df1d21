"""Benchmark: one continuous AAS planning step (CE over Dubins primitives) on a 100 x 100 map.

Setting (issue 3): an AAS map after n = 200 observations, CE with 1000 samples x 10
iterations, elite fraction 0.1, m = 5 primitives of 1 s, the plan scored at 50 samples
(10 a second), the planner's default bounds, domain and terminal margin; ours with the
"paper" planner preset's CE settings (PlannerOptions.preset("paper").cem_options():
K = 3, initial spread init_sd 5, chosen on the development maps below: mean plan cost
-0.716 / -0.770 / -0.777 / -0.779 / -0.779 at init_sd 1.5 / 3 / 4 / 5 / 6, the paper's
CE -0.770; the validation cases of this script are the other maps); ours scores plans
with the compiled time score (palpation.plan_kernel, numba; equal to the numpy cost to
1e-12, tests/palpation/test_plan_kernel.py). The anchor at its best is the paper's CE on
that same compiled cost (the target's ratio); the paper's CE with numpy, as its code
runs, is printed beside it for information only (a ratio against it would be won by
the compiled cost, not by the CE). Timed: the
planning step given the normalised map (TrajectoryPlanner.plan from a cold start, no
warm start from an earlier plan); the AAS map itself is timed beside it.

Anchors, same run, same samples, iterations, elite fraction and cost:
- "paper": the paper's own CE, a single Gaussian (Kobilarov's CE with K = 1, as the
  original code runs it): samples clipped to the box, the elite's mean and covariance
  smoothed by 0.8, in plain vectorised numpy with its own closed-form roll-out, bilinear
  map look-up and the same feasibility (tip inside the chart between samples, terminal
  margin); CE in box coordinates scaled to [0, 1] (affine: the same search), initial
  mean the box centre and sd 2 x the range, so that most first samples are clipped to
  the bounds (chosen on development maps, phantom seeds 100-103, 16 cases: mean plan
  cost -0.484 / -0.522 / -0.561 / -0.568 / -0.569 / -0.571 / -0.572 at sd 1/6, 1/4,
  1/2, 3/4, 1, 3/2, 2 of the range; fast plans along the bounds score best).
- "mixture": a warm-started Gaussian mixture, scikit-learn's GaussianMixture (K = 3,
  full covariances, warm_start=True, one EM iteration per CE iteration: the k-means
  initialisation only on the first), on the same numpy cost, first samples as the
  paper's with sd 1.5 x the range (its best on the same development maps: -0.570).
The anchors' cost is checked equal to ours (TrajectoryPlanner.cost, relative 1e-9) on
random plans before timing; every anchor is warmed up; rounds interleave ours and the
anchors (order rotated), medians.

Plan quality: over the same cases (maps of several random phantoms x random starts,
one seed per case, every planner cold), the cost of each returned plan under our exact
cost, as a distribution (median, quartiles) and as the paired difference ours - anchor
(lower is better).

Ours at a smaller CE budget (the target's "at an equal or better plan cost"): the mixture
needs fewer samples than the single Gaussian for the same plan. The timed "ours" is the
paper preset with OURS_SAMPLES x OURS_ITERS = 400 x 6 (2,400 cost evaluations against the
anchor's 10,000), chosen on the development maps (phantom seeds 100-103, 4 starts each,
16 cases) as the cheapest budget tried whose mean plan cost stays below the paper's CE at
1000 x 10 by more than 1.5 standard errors; mean paired ours - paper there: 1000 x 10
-0.0092 +- 0.0039, 500 x 10 -0.0082, 300 x 10 -0.0070, 300 x 8 -0.0060, 400 x 6 -0.0057 +-
0.0028, 500 x 6 -0.0055, 500 x 5 -0.0039 +- 0.0024, 250 x 8 -0.0019, 400 x 5 -0.0007, 300 x 5
+0.0011, 600 x 4 +0.0021 (the paper's CE itself at 400 x 6: -0.757 against -0.770 at 1000 x
10). Ours at the paper's full budget is timed beside it (information). The validation
cases below are other maps.

Targets: ours <= 40 ms; paper / ours >= 2 at an equal or better plan cost (mean paired
difference ours - paper <= 0 on the validation cases).

    python benchmarks/plan_time.py [--quick] [--rounds 21] [--maps 8] [--starts 4]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from _timing import interleaved, load_average, median_ratio
from _verdict import check, finish, paired
from palpation.aas import ActiveAreaSearch
from palpation.belief import Belief
from palpation.options import PlannerOptions
from palpation.dubins import UnicycleModel, sinc_terms
from palpation.grid import Grid
from palpation.phantom import Phantom
from palpation.regions import Regions
from palpation.trajectory import TrajectoryPlanner

EXTENT = (0.15, 0.15)
N_OBS, MAP, SAMPLES, ITERS, K, PER_PLAN = 200, 100, 1000, 10, 3, 50
ELITE, SMOOTHING = 0.1, 0.8
PAPER_INIT_SD, MIXTURE_INIT_SD = 2.0, 1.5     # x the range, chosen on development maps (docstring)
OURS_SAMPLES, OURS_ITERS = 400, 6             # ours' CE budget, chosen on development maps (docstring)
TARGET_S, TARGET_RATIO = 0.040, 2.0
COST_RTOL = 1e-9


def aas_map(seed: int) -> tuple[ActiveAreaSearch, np.ndarray]:
    """An AAS acquisition after N_OBS random observations on Phantom.random(seed), and its
    normalised map (MAP x MAP)."""
    rng = np.random.default_rng(seed)
    ph = Phantom.random(seed=seed)
    grid = Grid.over(EXTENT, (MAP, MAP))
    belief = Belief(grid, Regions.tile(EXTENT, (10, 10)), 0.015, 1.0, 0.01)
    acq = ActiveAreaSearch(belief, tau=1.0, theta=0.8)
    X = rng.uniform(0, 1, (N_OBS, 2)) * EXTENT
    for x, y in zip(X, ph.value_at(X)):
        acq.observe(belief.observe(x, float(y), 0.0005))
    return acq, acq.normalised()


class PaperCost:
    """The planner's cost J(z) in plain vectorised numpy: -dt * sum of the bilinearly
    interpolated map at the score samples; +inf when the tip leaves the chart between
    samples (clearance to the edge, 1-Lipschitz, against the arc length travelled) or
    ends closer to the edge than the terminal margin."""

    def __init__(self, acq_map: np.ndarray, start: np.ndarray, model: UnicycleModel, times: np.ndarray,
                 dt: float, terminal_margin: float) -> None:
        self.map = np.ascontiguousarray(acq_map, dtype=float)
        ny, nx = self.map.shape
        self.nx, self.ny = nx, ny
        self.sx, self.sy = (nx - 1) / EXTENT[0], (ny - 1) / EXTENT[1]
        self.start, self.dt, self.margin = np.asarray(start, float), float(dt), float(terminal_margin)
        m, tau = model.n_primitives, model.duration
        self.m, self.tau = m, tau
        self.idx = np.clip(np.ceil(times / tau - 1e-12).astype(int) - 1, 0, m - 1)     # primitive of each sample
        self.s = times - self.idx * tau                                                 # time into it
        t0 = np.r_[0.0, times[:-1]]
        lo = np.arange(m) * tau
        self.overlap = np.clip(np.minimum(times[:, None], lo + tau) - np.maximum(t0[:, None], lo), 0.0, None)
        x0, y0 = self.start[:2]
        self.c0 = min(x0, EXTENT[0] - x0, y0, EXTENT[1] - y0)

    def rollout(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, arc length per segment), each (B, M), of plans Z (B, 2m)."""
        v, w = Z[:, 0::2], Z[:, 1::2]
        B, tau = len(Z), self.tau
        x0, y0, th0 = self.start
        th = th0 + np.concatenate([np.zeros((B, 1)), np.cumsum(w[:, :-1] * tau, axis=1)], axis=1)
        S, C = sinc_terms(w * tau)
        ct, st = np.cos(th), np.sin(th)
        px = x0 + np.concatenate([np.zeros((B, 1)), np.cumsum((v * tau * (ct * S - st * C))[:, :-1], axis=1)], axis=1)
        py = y0 + np.concatenate([np.zeros((B, 1)), np.cumsum((v * tau * (st * S + ct * C))[:, :-1], axis=1)], axis=1)
        i, s = self.idx, self.s
        vs = v[:, i] * s
        Sk, Ck = sinc_terms(w[:, i] * s)
        cti, sti = ct[:, i], st[:, i]
        return px[:, i] + vs * (cti * Sk - sti * Ck), py[:, i] + vs * (sti * Sk + cti * Ck), v @ self.overlap.T

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        x, y, seg = self.rollout(Z)
        fx = np.clip(x * self.sx, 0.0, self.nx - 1)
        fy = np.clip(y * self.sy, 0.0, self.ny - 1)
        ix = np.minimum(fx.astype(np.intp), self.nx - 2)
        iy = np.minimum(fy.astype(np.intp), self.ny - 2)
        tx, ty = fx - ix, fy - iy
        flat = self.map.ravel()
        k = iy * self.nx + ix
        f00, f10, f01, f11 = flat[k], flat[k + 1], flat[k + self.nx], flat[k + self.nx + 1]
        vals = (f00 * (1 - tx) + f10 * tx) * (1 - ty) + (f01 * (1 - tx) + f11 * tx) * ty
        J = -self.dt * vals.sum(axis=1)
        c = np.minimum(np.minimum(x, EXTENT[0] - x), np.minimum(y, EXTENT[1] - y))
        prev = np.concatenate([np.full((len(Z), 1), self.c0), c[:, :-1]], axis=1)
        ok = np.all(prev + c - seg >= 0.0, axis=1) & (c[:, -1] >= self.margin) & (self.c0 >= 0)
        return np.where(ok, J, np.inf)


def paper_ce(cost: PaperCost, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator,
             samples: int = SAMPLES, iters: int = ITERS) -> np.ndarray:
    """The paper's CE: one Gaussian over the box (scaled to [0, 1]), samples clipped,
    the elite's mean and covariance smoothed; returns the best plan found (2m,)."""
    d, n_el = lo.size, int(np.ceil(ELITE * samples))
    mean, cov = np.full(d, 0.5), np.eye(d) * PAPER_INIT_SD ** 2
    best, best_c = None, np.inf
    for _ in range(iters):
        U = np.clip(mean + rng.standard_normal((samples, d)) @ np.linalg.cholesky(cov).T, 0.0, 1.0)
        Z = lo + (hi - lo) * U
        c = cost(Z)
        el = np.argpartition(c, n_el - 1)[:n_el]
        el = el[np.isfinite(c[el])]
        if not len(el):
            cov *= 2.0
            continue
        i = el[np.argmin(c[el])]
        if c[i] < best_c:
            best_c, best = c[i], Z[i].copy()
        E = U[el]
        mean = SMOOTHING * E.mean(axis=0) + (1 - SMOOTHING) * mean
        cov = SMOOTHING * (np.cov(E.T, bias=True) + 1e-9 * np.eye(d)) + (1 - SMOOTHING) * cov
    return best


def mixture_ce(cost: PaperCost, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """CE with a warm-started scikit-learn GaussianMixture (K components, one EM iteration
    per CE iteration continuing from the last), samples clipped to the box ([0, 1])."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture
    d, n_el = lo.size, int(np.ceil(ELITE * SAMPLES))
    gm = GaussianMixture(K, covariance_type="full", warm_start=True, max_iter=1,
                         random_state=int(rng.integers(1 << 31)))
    best, best_c = None, np.inf
    fitted = False
    for _ in range(ITERS):
        if fitted:
            U = gm.sample(SAMPLES)[0]
        else:
            U = 0.5 + MIXTURE_INIT_SD * rng.standard_normal((SAMPLES, d))
        U = np.clip(U, 0.0, 1.0)
        Z = lo + (hi - lo) * U
        c = cost(Z)
        el = np.argpartition(c, n_el - 1)[:n_el]
        el = el[np.isfinite(c[el])]
        if len(el) < K:
            continue
        i = el[np.argmin(c[el])]
        if c[i] < best_c:
            best_c, best = c[i], Z[i].copy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(U[el])
        fitted = True
    return best


def random_start(amap: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A start 10 mm from one of the map's best 1 % of nodes (at random), random heading, at
    least 5 mm inside the chart: where a search plans from."""
    ny, nx = amap.shape
    top = np.flatnonzero(amap.ravel() >= np.quantile(amap, 0.99))
    iy, ix = np.unravel_index(rng.choice(top), amap.shape)
    a = rng.uniform(-np.pi, np.pi)
    p = np.array([ix / (nx - 1) * EXTENT[0], iy / (ny - 1) * EXTENT[1]]) + 0.01 * np.array([np.cos(a), np.sin(a)])
    return np.array([*np.clip(p, 0.005, np.array(EXTENT) - 0.005), rng.uniform(-np.pi, np.pi)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 rounds, 2 maps x 2 starts (smoke run)")
    ap.add_argument("--rounds", type=int, default=21)
    ap.add_argument("--maps", type=int, default=8)
    ap.add_argument("--starts", type=int, default=4)
    args = ap.parse_args()
    rounds, n_maps, n_starts = (3, 2, 2) if args.quick else (args.rounds, args.maps, args.starts)
    full = PlannerOptions.preset("paper").cem_options()
    assert (full.n_samples, full.n_iterations, full.n_components, full.elite_fraction) == (SAMPLES, ITERS, K, ELITE)
    cem = PlannerOptions.preset("paper", n_samples=OURS_SAMPLES, n_iterations=OURS_ITERS).cem_options()
    pl = TrajectoryPlanner(EXTENT, cem=cem, score_rate=PER_PLAN / 5.0, seed=0)
    pl_full = TrajectoryPlanner(EXTENT, cem=full, score_rate=PER_PLAN / 5.0, seed=0)
    assert pl.score_times.size == PER_PLAN and pl.model.n_primitives == 5
    lo, hi = pl.model.lower, pl.model.upper
    cases = []
    for s in range(n_maps):
        acq, amap = aas_map(s)
        rng = np.random.default_rng(1000 + s)
        for j in range(n_starts):
            start = random_start(amap, rng)
            cases.append((amap, start, PaperCost(amap, start, pl.model, pl.score_times, pl.score_dt,
                                                 pl.terminal_margin), 100 * s + j))
        if s == 0:
            acq0, map0 = acq, amap
    # the anchors' cost is ours
    zr = lo + (hi - lo) * np.random.default_rng(5).random((2000, lo.size))
    for amap, start, cost, _ in cases:
        ours_c, anchor_c = pl.cost(zr, amap, start), cost(zr)
        fin = np.isfinite(ours_c)
        if not (np.array_equal(fin, np.isfinite(anchor_c)) and fin.any()
                and np.allclose(anchor_c[fin], ours_c[fin], rtol=COST_RTOL, atol=0.0)):
            raise SystemExit("the anchors' cost differs from ours (feasibility or value): they would optimise "
                             "a different problem")
    amap, start, cost, _ = cases[0]

    def seed(r):                                          # round r's seed (warm-up rounds are r < 0)
        return r if r >= 0 else 10_000 - r

    def ours(r, planner=pl):
        planner.reset()                                   # cold: no warm start from an earlier plan
        return planner.plan(amap, start, rng=seed(r)).z

    # the anchor at its best: the paper's CE on our compiled cost (the planner's own closure, the same values)
    compiled = pl._cost_fn(pl._sampler(amap), start, 0.0, acq=amap)
    sides = {"ours": ours, "ours_full": lambda r: ours(r, pl_full),
             "paper_compiled": lambda r: paper_ce(compiled, lo, hi, np.random.default_rng(seed(r))),
             "paper": lambda r: paper_ce(cost, lo, hi, np.random.default_rng(seed(r))),
             "mixture": lambda r: mixture_ce(cost, lo, hi, np.random.default_rng(seed(r)))}
    times, _ = interleaved(sides, rounds, warmup=1)
    t_map = float(np.median(interleaved({"map": lambda r: acq0.normalised()}, max(3, rounds // 3))[0]["map"]))
    # plan quality over the cases, every planner cold, one seed per case
    costs = {k: [] for k in ("ours", "ours_full", "paper", "paper_small", "mixture")}
    for amap, start, cost, case_seed in cases:
        pl.reset()
        pl_full.reset()
        zs = {"ours": pl.plan(amap, start, rng=case_seed).z,
              "ours_full": pl_full.plan(amap, start, rng=case_seed).z,
              "paper": paper_ce(cost, lo, hi, np.random.default_rng(case_seed)),
              "paper_small": paper_ce(cost, lo, hi, np.random.default_rng(case_seed), OURS_SAMPLES, OURS_ITERS),
              "mixture": mixture_ce(cost, lo, hi, np.random.default_rng(case_seed))}
        for k, z in zs.items():
            costs[k].append(float(pl.cost(z, amap, start)[0]))
    med = {k: float(np.median(v)) for k, v in times.items()}
    cpu = {k: float(np.median(v)) for k, v in times.cpu.items()}
    r_paper, r_mix = median_ratio(times["paper"], times["ours"]), median_ratio(times["mixture"], times["ours"])
    d_paper, d_mix = paired(costs["ours"], costs["paper"]), paired(costs["ours"], costs["mixture"])
    q = {k: np.percentile(v, [25, 50, 75]) for k, v in costs.items()}
    r_full = median_ratio(times["ours_full"], times["ours"])
    print(f"planning step (map given), elite {ELITE:g}, m = 5, {PER_PLAN} score samples; anchors {SAMPLES} x {ITERS} "
          f"CE; medians of {rounds} interleaved rounds, load average {load_average()}")
    ours_label = f"ours ({OURS_SAMPLES} x {OURS_ITERS}, mixture K={K}, init_sd {cem.init_sd:g})"
    print(f"  {ours_label:46s}{med['ours'] * 1e3:8.1f} ms  (CPU {cpu['ours'] * 1e3:.1f})")
    print(f"  {f'ours at {SAMPLES} x {ITERS} (info)':46s}{med['ours_full'] * 1e3:8.1f} ms   ratio {r_full:5.2f}x  "
          f"(CPU {cpu['ours_full'] * 1e3:.1f})")
    r_pc = median_ratio(times["paper_compiled"], times["ours"])
    pc_label = "paper's CE on our compiled cost (anchor)"
    print(f"  {pc_label:46s}{med['paper_compiled'] * 1e3:8.1f} ms   ratio {r_pc:5.2f}x  "
          f"(CPU {cpu['paper_compiled'] * 1e3:.1f}, ratio {cpu['paper_compiled'] / cpu['ours']:.2f}x)")
    paper_label = "paper's CE, numpy cost (info)"
    print(f"  {paper_label:46s}{med['paper'] * 1e3:8.1f} ms   ratio {r_paper:5.2f}x  "
          f"(CPU {cpu['paper'] * 1e3:.1f})")
    print(f"  {f'warm-started sklearn mixture (K={K}, info)':46s}{med['mixture'] * 1e3:8.1f} ms   ratio {r_mix:5.2f}x  "
          f"(CPU {cpu['mixture'] * 1e3:.1f})")
    print(f"  plan cost under our J over {len(cases)} cases (lower is better), median [quartiles]:")
    for k in costs:
        print(f"    {k:8s} {q[k][1]:+.4g} [{q[k][0]:+.4g}, {q[k][2]:+.4g}]")
    print(f"    (paper_small: the paper's CE at ours' {OURS_SAMPLES} x {OURS_ITERS}; ours_full: ours at {SAMPLES} x "
          f"{ITERS})")
    d_small = paired(costs["paper_small"], costs["paper"])
    print(f"  paired ours - paper {d_paper['diff']:+.4g} ± {d_paper['se']:.2g}, "
          f"ours - mixture {d_mix['diff']:+.4g} ± {d_mix['se']:.2g}, "
          f"paper_small - paper {d_small['diff']:+.4g} ± {d_small['se']:.2g} (se)")
    print(f"AAS map for n = {N_OBS} on {MAP} x {MAP}: {t_map * 1e3:.1f} ms; map + plan "
          f"{(t_map + med['ours']) * 1e3:.1f} ms")
    verdicts = [check("CE plan step (ours)", med["ours"], "<=", TARGET_S, "s"),
                check("paper's CE (compiled cost) / ours", r_pc, ">=", TARGET_RATIO, "x"),
                check("plan cost ours - paper's CE (mean paired, lower is better)", d_paper["diff"], "<=", 0.0,
                      note=f"se {d_paper['se']:.2g}, n = {d_paper['n']}")]
    finish({"benchmark": "plan_time", "ours": med["ours"], "anchor": med["paper_compiled"], "unit": "s",
            "ratio": r_pc, "anchor_name": "paper's CE (single Gaussian) on our compiled cost",
            "ours_budget": [OURS_SAMPLES, OURS_ITERS], "anchor_budget": [SAMPLES, ITERS],
            "ours_full": med["ours_full"], "ratio_ours_full": r_full,
            "cost_paper_small_minus_paper": d_small,
            "paper_numpy": med["paper"], "ratio_paper_numpy": r_paper, "mixture": med["mixture"],
            "ratio_mixture": r_mix, "cpu_s": cpu, "aas_map": t_map, "map_plus_plan": t_map + med["ours"], "rounds": rounds,
            "cases": len(cases), "cost_median": {k: q[k][1] for k in costs},
            "cost_ours_minus_paper": d_paper, "cost_ours_minus_mixture": d_mix, "load_average": load_average(),
            "target": f"ours <= {TARGET_S * 1e3:g} ms and paper / ours >= {TARGET_RATIO:g} at an equal or better "
                      "plan cost"}, verdicts)


if __name__ == "__main__":
    main()

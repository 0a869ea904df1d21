"""Benchmark: one discrete AAS step (n = 200 observations, 100 x 100 candidates, 100 regions).

One step = fold in one more observation and score every candidate, with the default
acquisition (exploration gamma = 0.5, the averaged predictive).

Ours: the incremental belief (rank-1 GP, grid and region posteriors), the AAS
look-ahead C and the averaged predictive's models updated in place, then scored.

Anchors, doing the same work from the same n observations, every step:
- "numpy": the vectorised full recompute (what the original code does each step):
  Cholesky of the n x n kernel matrix, z = L^-1 y, Q = L^-1 k(X, grid) (the kernel on
  the grid by per-axis exponentials and an outer product), W = L^-1 Omega^T, the region
  posteriors, C = Omega* - W^T Q; the data-independent prior region covariance Omega*
  (G x N) and region variances are computed once, before timing. The averaged
  predictive is recomputed the same way for every model ours still holds (the cheapest
  exact schedule: pruned models stay pruned), with its marginal-likelihood weights.
- "sklearn": scikit-learn's GaussianProcessRegressor fitted on the data (its Cholesky),
  Q from one triangular solve on its factor (predictive variance from Q: no second
  solve), and one fitted regressor per predictive model (predict with return_std,
  log_marginal_likelihood_value_ for the weights).
Both score exactly our acquisition with our scoring code (palpation.aas.live_rows and
look_ahead_gain: same gamma, same averaged predictive, the regions no candidate can find
skipped, C computed only for the regions scored, regions once found staying found);
after every timed round the chosen candidate is checked equal to ours
and the scores close (relative 1e-4 of the largest).

Rounds interleave ours and the anchors (order rotated), medians; one BLAS thread.
Targets: ours <= 12 ms, numpy / ours >= 5.

    python benchmarks/step_time.py [--quick] [--rounds 15]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.special import ndtr

from _timing import interleaved, load_average, median_ratio
from _verdict import check, finish
from palpation.aas import ActiveAreaSearch, live_rows, look_ahead_gain
from palpation.belief import Belief
from palpation.grid import Grid
from palpation.kernel import SEKernel
from palpation.phantom import Phantom
from palpation.regions import Regions

EXTENT, LS, SF, SN, TAU, THETA = (0.15, 0.15), 0.015, 1.0, 0.01, 1.0, 0.8
N_OBS = 200
TARGET_S, TARGET_RATIO = 0.012, 5.0
SCORE_RTOL = 1e-4


class FullRecompute:
    """The AAS scores of `acq`'s acquisition recomputed from the observations alone.

    `gp_backend` computes (mean, var, Q, L, z) of a GP with given hyper-parameters on the
    grid, and (mean, var, log marginal likelihood) of a predictive model: numpy or sklearn.
    """

    def __init__(self, acq: ActiveAreaSearch, backend: str) -> None:
        b = acq.belief
        self.acq, self.backend = acq, backend
        self.grid, self.regions = b.grid, b.regions
        self.points = b.grid.points
        k = b.kernel
        r = b.regions
        self.omega_star = k.region_cov(r.lo, r.hi, self.points)        # data-independent, once
        self.region_var = k.region_var(r.lo, r.hi)
        self.reported = acq.reported.copy()                            # regions found before step 1

    # -- one GP on the grid ----------------------------------------------------------------
    def _numpy_gp(self, ls, sf, X, y):
        n = len(X)
        ker = SEKernel(ls, sf)
        K = ker(X, X)
        K[np.diag_indices(n)] += SN ** 2
        L = cholesky(K, lower=True, overwrite_a=True, check_finite=False)
        z = solve_triangular(L, y, lower=True, check_finite=False)
        l0, l1 = ker.lengthscale
        kx = np.exp(-0.5 * np.square(X[:, 0, None] - self.grid.x[None]) / l0 ** 2)     # (n, nx)
        ky = np.exp(-0.5 * np.square(X[:, 1, None] - self.grid.y[None]) / l1 ** 2)     # (n, ny)
        Ks = (ky[:, :, None] * (sf * sf * kx)[:, None, :]).reshape(n, -1)               # k(X, grid)
        Q = solve_triangular(L, Ks, lower=True, overwrite_b=True, check_finite=False)
        mean = Q.T @ z
        var = np.maximum(sf * sf - np.einsum("ij,ij->j", Q, Q), 0.0)
        lml = -0.5 * z @ z - np.log(np.diag(L)).sum() - 0.5 * n * np.log(2 * np.pi)
        return mean, var, Q, L, z, lml

    def _sklearn_gpr(self, ls, sf, X, y):
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel
        return GaussianProcessRegressor(ConstantKernel(sf ** 2, "fixed") * RBF(float(np.ravel(ls)[0]), "fixed"),
                                        alpha=SN ** 2, optimizer=None).fit(X, y)

    def _sklearn_gp(self, ls, sf, X, y):
        gpr = self._sklearn_gpr(ls, sf, X, y)
        L = gpr.L_
        z = solve_triangular(L, y, lower=True, check_finite=False)
        Q = solve_triangular(L, gpr.kernel_(X, self.points), lower=True, overwrite_b=True, check_finite=False)
        mean = Q.T @ z
        var = np.maximum(sf * sf - np.einsum("ij,ij->j", Q, Q), 0.0)
        return mean, var, Q, L, z, gpr.log_marginal_likelihood_value_

    def _sklearn_model(self, ls, sf, X, y):
        gpr = self._sklearn_gpr(ls, sf, X, y)
        mean, sd = gpr.predict(self.points, return_std=True)
        return mean, sd ** 2, gpr.log_marginal_likelihood_value_

    # -- the step ----------------------------------------------------------------------------
    def scores(self, X: np.ndarray, y: np.ndarray) -> np.ndarray:
        acq, b = self.acq, self.acq.belief
        k, r = b.kernel, self.regions
        gp = self._numpy_gp if self.backend == "numpy" else self._sklearn_gp
        mean, var, Q, L, z, _ = gp(k.lengthscale, k.signal_sd, X, y)
        W = solve_triangular(L, k.region_cov(r.lo, r.hi, X).T, lower=True, check_finite=False)   # (n, G)
        mu = W.T @ z
        beta2 = np.maximum(self.region_var - np.einsum("ij,ij->j", W, W), 1e-300)
        self.reported |= ndtr(acq.sign * (mu - acq.tau) / np.sqrt(beta2)) > acq.theta
        open_ = np.flatnonzero(~self.reported)
        sn2 = SN ** 2
        y_var = var + sn2
        V = y_var ** (1 - acq.exploration) * (k.variance + sn2) ** acq.exploration
        a = acq.sign * (mu[open_] - acq.tau)
        drift = scale = None
        if acq.predictive is not None:
            means, vars_, lml = [], [], []
            for ls, sf in acq.predictive.hyper:              # the models ours still holds
                if self.backend == "numpy":
                    m, v, _, _, _, ll = self._numpy_gp(ls, sf, X, y)
                else:
                    m, v, ll = self._sklearn_model(ls, sf, X, y)
                means.append(m)
                vars_.append(v)
                lml.append(ll)
            w = np.exp(np.array(lml) - max(lml))
            w /= w.sum()
            p_mean = sum(wi * m for wi, m in zip(w, means))
            p_var = np.maximum(sum(wi * (v + m * m) for wi, v, m in zip(w, vars_, means)) - p_mean ** 2, 0.0) + sn2
            drift, scale = acq.sign * (p_mean - mean) / V, np.sqrt(np.maximum(p_var / V, 1.0))
        rows = live_rows(a, beta2[open_], y_var, V, drift, scale)   # the same skipping as ours
        g = open_[rows]
        C = self.omega_star[g] - W[:, g].T @ Q                        # C only where it is scored
        P = look_ahead_gain(a[rows], beta2[g], C.astype(np.float32), V, acq._c, drift, scale)
        return P.sum(axis=0) if len(rows) else np.zeros(len(self.points))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 rounds (smoke run)")
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    rounds = 3 if args.quick else args.rounds
    rng = np.random.default_rng(0)
    ph = Phantom.random(0)
    grid, regions = Grid.over(EXTENT, (100, 100)), Regions.tile(EXTENT, (10, 10))
    belief = Belief(grid, regions, LS, SF, SN)
    acq = ActiveAreaSearch(belief, TAU, THETA)          # defaults: gamma 0.5, averaged predictive
    X = rng.uniform(0, EXTENT[0], (N_OBS + rounds + 1, 2))
    y = ph.value_at(X)
    for i in range(N_OBS - 1):
        acq.observe(belief.observe(X[i], y[i]))
    anchors = {"numpy": FullRecompute(acq, "numpy"), "sklearn": FullRecompute(acq, "sklearn")}

    def ours(r):                                        # round r folds in observation N_OBS + r
        i = N_OBS + r
        acq.observe(belief.observe(X[i], y[i]))
        return acq.scores()

    def anchor(name):
        return lambda r: anchors[name].scores(X[: N_OBS + r + 1], y[: N_OBS + r + 1])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                 # sklearn's fixed-kernel notices
        times, outs = interleaved({"ours": ours, "numpy": anchor("numpy"), "sklearn": anchor("sklearn")},
                                  rounds, warmup=1)
    same, worst = True, 0.0
    for r in range(rounds):
        o = outs["ours"][r]
        for name in anchors:
            a = outs[name][r]
            same &= int(np.argmax(a)) == int(np.argmax(o))
            worst = max(worst, float(np.max(np.abs(a - o)) / max(np.max(np.abs(o)), 1e-300)))
    if not (same and worst <= SCORE_RTOL):
        raise SystemExit(f"anchor disagrees with ours: same candidate {same}, max relative score difference "
                         f"{worst:.2e} (> {SCORE_RTOL:g}): the benchmark would compare different work")
    o, a_np, a_sk = (float(np.median(times[k])) for k in ("ours", "numpy", "sklearn"))
    r_np, r_sk = median_ratio(times["numpy"], times["ours"]), median_ratio(times["sklearn"], times["ours"])
    models = len(acq.predictive.hyper) if acq.predictive is not None else 0
    print(f"one AAS step, n = {N_OBS}, N = 10^4 candidates, G = 100 regions, gamma {acq.exploration:g}, "
          f"averaged predictive ({models} model(s) left), {int((~acq.found()).sum())} open regions; "
          f"medians of {rounds} interleaved rounds, load average {load_average()}")
    cpu = {k: float(np.median(v)) for k, v in times.cpu.items()}
    print(f"  ours (incremental)          {o * 1e3:8.2f} ms  (CPU {cpu['ours'] * 1e3:.2f} ms)")
    print(f"  numpy full recompute        {a_np * 1e3:8.2f} ms   ratio {r_np:5.1f}x  (CPU {cpu['numpy'] * 1e3:.2f} ms, "
          f"ratio {cpu['numpy'] / cpu['ours']:.1f}x)")
    print(f"  scikit-learn full recompute {a_sk * 1e3:8.2f} ms   ratio {r_sk:5.1f}x  (CPU {cpu['sklearn'] * 1e3:.2f} ms)")
    print(f"  equality: same chosen candidate in every round, max relative score difference {worst:.1e}")
    verdicts = [check("AAS step (ours)", o, "<=", TARGET_S, "s"),
                check("numpy full recompute / ours", r_np, ">=", TARGET_RATIO, "x")]
    finish({"benchmark": "aas_step", "ours": o, "anchor": a_np, "unit": "s", "ratio": r_np,
            "anchor_name": "numpy full recompute (same acquisition)", "sklearn": a_sk, "ratio_sklearn": r_sk,
            "cpu_s": cpu, "rounds": rounds, "predictive_models": models, "max_rel_score_diff": worst,
            "load_average": load_average(),
            "target": f"ours <= {TARGET_S * 1e3:g} ms and numpy full recompute / ours >= {TARGET_RATIO:g}"},
           verdicts)


if __name__ == "__main__":
    main()

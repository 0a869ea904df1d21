"""Compiled time-score cost of a batch of plans: roll-out, bilinear look-up and feasibility in one pass.

The planner's cost (:meth:`palpation.trajectory.TrajectoryPlanner.cost`, score "time")
evaluated plan by plan and sample by sample in one loop compiled by numba, instead of
numpy passes over (B, M) temporaries: the same arithmetic, so the same values (relative
1e-12, tests/palpation/test_plan_kernel.py). For B = 1000 plans x 50 samples it takes
0.6 ms against 2.8 ms for the numpy passes (benchmarks/plan_time.py's map).

Covered: S evenly spaced score samples per primitive (``UnicycleModel``'s regular
grid), an acquisition map and an optional prior map with per-sample weights, the
domain's inner distance minus the domain margin, and optionally the obstacle
clearance field of :class:`~palpation.obstacles.FreeSpace` (nearest node, minus the
tip radius). The roll-out is ``dubins._rollout_regular``'s: per step the heading unit
vector is rotated by e^{i w dt} and the step v dt (S(w dt) + i C(w dt)) added.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["time_score_cost"]


@njit(cache=True)
def _sinc_terms(b: float) -> tuple[float, float]:
    """S(b) = sin(b)/b and C(b) = (1 - cos b)/b = sin(b/2) S(b/2), smooth at b = 0."""
    if b == 0.0:
        return 1.0, 0.0
    h = 0.5 * b
    return np.sin(b) / b, np.sin(h) * (np.sin(h) / h)


@njit(cache=True)
def _clearance(x: float, y: float, ux: float, vy: float, margin: float, field: np.ndarray, res: float,
               fnx: int, fny: int, tip: float) -> float:
    """FreeSpace.clearance of one point: domain inner distance - margin, and the field's obstacle term."""
    c = min(min(x, ux - x), min(y, vy - y)) - margin
    if field.size:
        ix = int(min(max(np.rint(x / res), 0.0), fnx - 1.0))
        iy = int(min(max(np.rint(y / res), 0.0), fny - 1.0))
        c = min(c, field[iy * fnx + ix] - tip)
    return c


@njit(cache=True)
def time_score_cost(z: np.ndarray, start: np.ndarray, per: int, dt: float, coef: np.ndarray, prior: np.ndarray,
                    alpha: np.ndarray, nx: int, ny: int, sx: float, sy: float, scale: float, ux: float, vy: float,
                    margin: float, field: np.ndarray, res: float, fnx: int, fny: int, tip: float,
                    terminal: float) -> np.ndarray:
    """(B,) cost of plans z (B, 2m): -scale x (sum of the acquisition map + sum of alpha x the prior)
    at the per x m samples, +inf where the tip leaves free space between samples or the last
    sample's clearance is below ``terminal`` (m; -inf: no terminal check).

    coef / prior: (cells, 4) bilinear coefficients of MapSampler (prior empty without one);
    sx, sy: grid nodes per metre; field: flattened clearance field (empty without obstacles)."""
    B, m = z.shape[0], z.shape[1] // 2
    out = np.empty(B)
    x0, y0, th0 = start[0], start[1], start[2]
    c0 = _clearance(x0, y0, ux, vy, margin, field, res, fnx, fny, tip)
    has_prior = prior.shape[0] > 0
    for i in range(B):
        px, py, th, prev = x0, y0, th0, c0
        ok = c0 >= 0.0
        acc, acc_p = 0.0, 0.0
        n = 0
        for k in range(m):
            v, w = z[i, 2 * k], z[i, 2 * k + 1]
            b = w * dt
            s_b, c_b = _sinc_terms(b)
            vdt = v * dt
            sr, si = vdt * s_b, vdt * c_b
            er, ei = np.cos(th), np.sin(th)
            rr, ri = np.cos(b), np.sin(b)
            for j in range(per):
                if j > 0:
                    er, ei = er * rr - ei * ri, er * ri + ei * rr
                px += er * sr - ei * si
                py += er * si + ei * sr
                fx = min(max(px * sx, 0.0), nx - 1.0)
                fy = min(max(py * sy, 0.0), ny - 1.0)
                ix, iy = min(int(fx), nx - 2), min(int(fy), ny - 2)
                tx, ty = fx - ix, fy - iy
                cell = iy * (nx - 1) + ix
                acc += coef[cell, 0] + coef[cell, 1] * tx + (coef[cell, 2] + coef[cell, 3] * tx) * ty
                if has_prior:
                    acc_p += alpha[n] * (prior[cell, 0] + prior[cell, 1] * tx
                                         + (prior[cell, 2] + prior[cell, 3] * tx) * ty)
                c = _clearance(px, py, ux, vy, margin, field, res, fnx, fny, tip)
                if prev + c - vdt < 0.0:
                    ok = False
                prev = c
                n += 1
            th += b * per
        if prev < terminal:
            ok = False
        out[i] = -scale * (acc + acc_p) if ok else np.inf
    return out

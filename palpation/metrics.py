"""Search quality: region recall and precision, pixel-level F1.

Ground-truth regions (rule):
- "gp" (default, as the paper): a region is a true tumour region when the GP with the
  phantom's own length-scale (`run_search` uses its lengthscale_hint, whatever the
  belief's), signal sd TRUTH_SIGNAL_SD and noise sd TRUTH_NOISE_SD (the paper's inference
  GP; `run_search` keeps them whatever signal and noise sd the belief is given)
  conditioned on every grid cell of the phantom gives P(f_g > tau) > theta.
- "mean": the phantom's own average over the region exceeds tau.

Recall = found true regions / true regions (1 when there is none to find);
precision = found true regions / found regions (1 when nothing is claimed). Against the
robot's clock: `recall_at_time` (the recall a search had collected by a time) and
`time_to_recall` (when it first reached a level).
"""
from __future__ import annotations

import numpy as np
from scipy.special import erf, ndtr

from .errors import ConfigError
from .grid import Grid
from .kernel import SEKernel
from .regions import Regions

RULES = ("gp", "mean")
#: signal sd and noise sd of the "gp" rule's GP (the paper's inference GP)
TRUTH_SIGNAL_SD, TRUTH_NOISE_SD = 1.0, 0.01


def _axis_region_factor(nodes: np.ndarray, lo: np.ndarray, hi: np.ndarray, l: float) -> np.ndarray:
    """(G, n): (1/L_g) integral over [lo_g, hi_g] of exp(-(t - x)^2 / 2 l^2) dt."""
    s = np.sqrt(2.0) * l
    return l * np.sqrt(np.pi / 2) * (erf((hi[:, None] - nodes) / s) - erf((lo[:, None] - nodes) / s)) \
        / (hi - lo)[:, None]


def gp_region_posterior(values: np.ndarray, grid: Grid, regions: Regions, kernel: SEKernel,
                        noise_sd: float) -> tuple[np.ndarray, np.ndarray]:
    """(mu_g, beta_g^2) of every region for the GP conditioned on all grid cells.

    Exact and O(n^1.5): on a grid the SE kernel is K_y (x) K_x, so both axes are
    diagonalised separately.
    """
    lx, ly = kernel.lengthscale
    sf2 = kernel.variance
    dx, Ux = np.linalg.eigh(np.exp(-0.5 * np.subtract.outer(grid.x, grid.x) ** 2 / lx ** 2))
    dy, Uy = np.linalg.eigh(np.exp(-0.5 * np.subtract.outer(grid.y, grid.y) ** 2 / ly ** 2))
    # (ny, nx) eigenvalues of K + sn^2 I; a tiny jitter keeps sn = 0 well posed.
    D = sf2 * np.outer(np.clip(dy, 0, None), np.clip(dx, 0, None)) + max(noise_sd ** 2, 1e-10 * sf2)
    alpha = Uy @ ((Uy.T @ values @ Ux) / D) @ Ux.T                               # K^-1 y on the grid
    ax = _axis_region_factor(grid.x, regions.lo[:, 0], regions.hi[:, 0], lx)     # (G, nx)
    ay = _axis_region_factor(grid.y, regions.lo[:, 1], regions.hi[:, 1], ly)     # (G, ny)
    mu = sf2 * np.einsum("gy,yx,gx->g", ay, alpha, ax)
    px, py = ax @ Ux, ay @ Uy                                                    # projections
    quad = sf2 ** 2 * np.einsum("gy,yx,gx->g", py ** 2, 1.0 / D, px ** 2)
    beta2 = np.maximum(kernel.region_var(regions.lo, regions.hi) - quad, 1e-300)
    return mu, beta2


def truth_kernel(lengthscale: float) -> SEKernel:
    """The ground truth's SE kernel: length-scale `lengthscale` (m), signal sd TRUTH_SIGNAL_SD."""
    return SEKernel(lengthscale, TRUTH_SIGNAL_SD)


def true_regions(values: np.ndarray, grid: Grid, regions: Regions, tau: float = 1.0,
                 theta: float = 0.8, rule: str = "gp", kernel: SEKernel | None = None,
                 noise_sd: float = TRUTH_NOISE_SD, lengthscale: float | None = None) -> np.ndarray:
    """Boolean (G,): the ground-truth tumour regions under `rule` ("gp" or "mean"). The
    "gp" rule's GP: `kernel`, or `truth_kernel(lengthscale)` (m); noise sd `noise_sd`."""
    if rule == "mean":
        return regions.mean_of(values, grid.x, grid.y) > tau
    if rule != "gp":
        raise ConfigError(f"unknown ground-truth rule {rule!r}; choose one of {RULES}")
    if kernel is None and lengthscale is None:
        raise ConfigError("the 'gp' ground-truth rule needs a kernel or a length-scale")
    kernel = truth_kernel(lengthscale) if kernel is None else kernel
    mu, beta2 = gp_region_posterior(values, grid, regions, kernel, noise_sd)
    return ndtr((mu - tau) / np.sqrt(beta2)) > theta


def recall(found: np.ndarray, truth: np.ndarray) -> float:
    """Found true regions over true regions (1.0 when there are none)."""
    n = int(truth.sum())
    return float((found & truth).sum() / n) if n else 1.0


def precision(found: np.ndarray, truth: np.ndarray) -> float:
    """Found true regions over found regions (1.0 when nothing is claimed)."""
    n = int(found.sum())
    return float((found & truth).sum() / n) if n else 1.0


def recall_at_time(t: np.ndarray, recall: np.ndarray, at) -> np.ndarray:
    """Recall collected by robot times `at` (s, any shape): that after the last measurement
    at or before each time, 0 before the first; `t` (n,) s nondecreasing, the robot time of
    each measurement, `recall` (n,) the recall after it."""
    t, r = np.asarray(t, dtype=float), np.asarray(recall, dtype=float)
    k = np.searchsorted(t, np.asarray(at, dtype=float), side="right")
    return np.where(k > 0, r[np.maximum(k - 1, 0)] if r.size else 0.0, 0.0)


def time_to_recall(t: np.ndarray, recall: np.ndarray, level: float = 0.9) -> float | None:
    """Robot time (s) of the first measurement after which recall reached `level`, or
    None when it never did; `t`, `recall` (n,) as in `recall_at_time`."""
    hit = np.flatnonzero(np.asarray(recall) >= level)
    return float(np.asarray(t)[hit[0]]) if hit.size else None


def f1_score(estimate: np.ndarray, truth: np.ndarray, tau: float = 1.0) -> float:
    """Pixel-level F1 of the inclusion masks estimate > tau against truth > tau."""
    e, t = np.asarray(estimate) > tau, np.asarray(truth) > tau
    tp = (e & t).sum()
    denom = e.sum() + t.sum()
    return float(2 * tp / denom) if denom else 1.0

"""Run directories: settings, recall CSV, summary and figures of a finished search."""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np

from .phantom import Phantom
from .search import SearchResult


def new_run_dir(root: str | Path = "runs", tag: str = "run") -> Path:
    """A fresh directory root/<UTC time>-<tag>[-k]."""
    root = Path(root)
    stem = time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + f"-{tag}"
    for k in range(1000):
        d = root / (stem if k == 0 else f"{stem}-{k}")
        try:
            d.mkdir(parents=True)
            return d
        except FileExistsError:
            continue
    raise FileExistsError(f"cannot create a fresh run directory under {root}")


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return repr(v)


def write_recall_csv(res: SearchResult, path: Path) -> None:
    """One row per measurement: index, u_m, v_m, stiffness, recall, precision."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["measurement", "u_m", "v_m", "stiffness", "recall", "precision"])
        for i, (p, y, r, q) in enumerate(zip(res.points, res.values, res.recall, res.precision), 1):
            w.writerow([i, f"{p[0]:.6f}", f"{p[1]:.6f}", f"{y:.6f}", f"{r:.4f}", f"{q:.4f}"])


def plot_search(res: SearchResult, phantom: Phantom, path: Path) -> None:
    """Estimate with probes / path beside the ground truth, and the recall curve."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mm = 1000.0
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.3), gridspec_kw={"width_ratios": [1, 1, 0.9]})
    ext = (0, phantom.extent[0] * mm, 0, phantom.extent[1] * mm)
    vmax = max(float(phantom.values.max()), float(res.estimate.max()))
    im = ax[0].imshow(res.estimate, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis")
    if res.path is not None and len(res.path):
        ax[0].plot(res.path[:, 0] * mm, res.path[:, 1] * mm, "-", color="w", lw=1.2, label="path")
    ax[0].plot(res.points[:, 0] * mm, res.points[:, 1] * mm, "o", ms=3.5, mfc="r", mec="k", label="measurements")
    ax[0].set_title(f"estimate ({res.algorithm}, {res.mode}, {len(res.values)} measurements)")
    ax[1].imshow(phantom.values, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis")
    ax[1].set_title(f"ground truth ({phantom.name})")
    for g in np.flatnonzero(res.truth | res.found):
        lo, hi = res.regions.lo[g] * mm, res.regions.hi[g] * mm
        style = {"ec": "w" if res.found[g] and res.truth[g] else ("r" if res.found[g] else "orange"),
                 "ls": "-" if res.found[g] else "--"}
        for a in ax[:2]:
            a.add_patch(plt.Rectangle(lo, *(hi - lo), fill=False, lw=0.8, **style))
    for a in ax[:2]:
        a.set_xlabel("u (mm)")
        a.set_ylabel("v (mm)")
    fig.colorbar(im, ax=ax[:2], shrink=0.85, label="stiffness (relative)")
    n = np.arange(1, len(res.recall) + 1)
    ax[2].plot(n, res.recall, "-", lw=2, label="recall")
    ax[2].plot(n, res.precision, "--", lw=1.5, label="precision")
    ax[2].set_ylim(0, 1.05)
    ax[2].set_xlabel("measurements")
    ax[2].set_title("recall per measurement")
    fig.text(0.01, -0.02, "regions: solid white = found (true), solid red = false alarm, dashed orange = true but missed", fontsize=9)
    ax[2].legend(loc="lower right")
    ax[2].grid(alpha=0.3)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_run(res: SearchResult, phantom: Phantom, out: Path, extra: dict | None = None) -> dict:
    """settings.json, recall.csv, stiffness_map.png, summary.json in `out`; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "settings.json").write_text(json.dumps(_jsonable(res.settings | {
        "algorithm": res.algorithm, "mode": res.mode, "phantom": phantom.name}), indent=2))
    write_recall_csv(res, out / "recall.csv")
    plot_search(res, phantom, out / "stiffness_map.png")
    path_len = float(np.linalg.norm(np.diff(res.path, axis=0), axis=1).sum()) if res.path is not None else 0.0
    summary = {"algorithm": res.algorithm, "mode": res.mode, "phantom": phantom.name,
               "measurements": int(len(res.values)), "recall": float(res.recall[-1]),
               "precision": float(res.precision[-1]), "f1": res.f1,
               "true_regions": int(res.truth.sum()), "found_regions": int(res.found.sum()),
               "path_length_m": path_len} | (extra or {})
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
    return summary

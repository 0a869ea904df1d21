"""Run directories: settings, recall CSV, summary and figures of a finished search."""
from __future__ import annotations

import base64
import csv
import html
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..phantom import Phantom
from ..search import SearchResult
from .viewer import save_run_data, write_scene_html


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


def plot_search(res: SearchResult, phantom: Phantom, path: Path, restricted: np.ndarray | None = None,
                title: str | None = None) -> None:
    """Estimate with probes / path beside the ground truth, with the regions the final
    map holds and those claimed on the way, and the recall curve (collected set) with
    the final map's recall and precision at its end.

    restricted: optional (ny, nx) bool cells over the chart (e.g. what the robot cannot
    reach), shaded grey on both maps. title: optional figure title."""
    mm = 1000.0
    fig = Figure(figsize=(14, 4.3))                  # no pyplot: no global backend state
    ax = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 0.9]})
    ext = (0, phantom.extent[0] * mm, 0, phantom.extent[1] * mm)
    vmax = max(float(phantom.values.max()), float(res.estimate.max()))
    im = ax[0].imshow(res.estimate, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis")
    if res.path is not None and len(res.path):
        ax[0].plot(res.path[:, 0] * mm, res.path[:, 1] * mm, "-", color="w", lw=1.2, label="path")
    ax[0].plot(res.points[:, 0] * mm, res.points[:, 1] * mm, "o", ms=3.5, mfc="r", mec="k", label="measurements")
    ax[0].set_title(f"estimate ({res.algorithm}, {res.mode},\n{len(res.values)} measurements)")
    if restricted is not None and np.any(restricted):
        shade = np.where(np.asarray(restricted, bool), 1.0, np.nan)
        for a in ax[:2]:
            a.imshow(shade, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=2, alpha=0.6,
                     interpolation="nearest")
    if title:
        fig.suptitle(title)
    ax[1].imshow(phantom.values, origin="lower", extent=ext, vmin=0, vmax=vmax, cmap="viridis")
    ax[1].set_title(f"ground truth ({phantom.name})")
    for g in np.flatnonzero(res.truth | res.found | res.final_found):
        lo, hi = res.regions.lo[g] * mm, res.regions.hi[g] * mm
        claimed = res.found[g] or res.final_found[g]
        style = {"ec": ("w" if res.truth[g] else "r") if claimed else "orange",
                 "ls": "-" if res.final_found[g] else (":" if claimed else "--")}
        for a in ax[:2]:
            a.add_patch(Rectangle(lo, *(hi - lo), fill=False, lw=0.8, **style))
    for a in ax[:2]:
        a.set_xlabel("u (mm)")
        a.set_ylabel("v (mm)")
    fig.colorbar(im, ax=ax[:2], shrink=0.85, label="stiffness (relative)")
    timed = len(res.t) > 0 and res.t[-1] > 0
    n = res.t if timed else np.arange(1, len(res.recall) + 1)
    ax[2].plot(n, res.recall, "-", lw=2, label="recall")
    ax[2].plot(n, res.precision, "--", lw=1.5, label="precision")
    if len(n):
        ax[2].plot([n[-1]], [res.final_recall], "s", color="C0", label="final map recall")
        ax[2].plot([n[-1]], [res.final_precision], "D", color="C1", label="final map precision")
    ax[2].set_ylim(0, 1.05)
    ax[2].set_xlabel("robot time (s)" if timed else "measurements")
    ax[2].set_title("recall over robot time" if timed else "recall per measurement")
    fig.text(0.01, -0.02, "regions: white = true, red = false alarm; solid = the final map holds it, dotted = "
             "claimed during the search and let go; dashed orange = true, never claimed", fontsize=9)
    ax[2].legend(loc="lower right")
    ax[2].grid(alpha=0.3)
    fig.savefig(path, dpi=110, bbox_inches="tight")


def final_figures(res: SearchResult) -> dict:
    """The summary's figures of the final map: the regions the belief holds found at the
    end (`SearchResult.final_found`), their recall and precision."""
    return {"final_flagged_regions": int(res.final_found.sum()), "final_recall": res.final_recall,
            "final_precision": res.final_precision}


def write_run(res: SearchResult, phantom: Phantom, out: Path, extra: dict | None = None,
              restricted: np.ndarray | None = None, title: str | None = None) -> dict:
    """settings.json, recall.csv, stiffness_map.png, summary.json in `out`; returns the summary.
    `extra` entries are added to (and override) the summary; `restricted`, `title`: see plot_search."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "settings.json").write_text(json.dumps(_jsonable(res.settings | {
        "algorithm": res.algorithm, "mode": res.mode, "phantom": phantom.name}), indent=2))
    write_recall_csv(res, out / "recall.csv")
    plot_search(res, phantom, out / "stiffness_map.png", restricted=restricted, title=title)
    path_len = float(np.linalg.norm(np.diff(res.path, axis=0), axis=1).sum()) if res.path is not None else 0.0
    summary = {"algorithm": res.algorithm, "mode": res.mode, "phantom": phantom.name,
               "measurements": int(len(res.values)),
               "recall": float(res.recall[-1]) if len(res.recall) else 0.0,
               "precision": float(res.precision[-1]) if len(res.precision) else 0.0, "f1": res.f1,
               "true_regions": int(res.truth.sum()), "flagged_regions": int(res.found.sum()),
               **final_figures(res), "path_length_m": path_len} | (extra or {})
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
    return summary


def write_session(result, phantom: Phantom, robot, scene, out: Path) -> dict:
    """A robot session's run directory (palpation.app.session): settings.json (session and
    search settings), recall.csv, stiffness_map.png, summary.json, executed.npz,
    scene.html (meshcat) and report.html; log.mcap is written by the adapter during the
    run. Returns {name: path}."""
    out = Path(out)
    s = result.summary
    title = (f"{s['robot']} ({s['backend']}), {s['algorithm']} {s['mode']}: recall {s['recall']:.2f}, "
             f"max force {s['max_force_N']:.2f} N (cap {s['force_cap_N']:.0f} N)")
    write_run(result.search, phantom, out, extra=s, restricted=~result.reach_ok, title=title)
    (out / "settings.json").write_text(json.dumps(_jsonable({
        "session": result.settings.as_dict(), "search": result.search.settings | {
            "algorithm": result.search.algorithm, "mode": result.search.mode, "phantom": phantom.name}}), indent=2))
    save_run_data(result, phantom, out / "executed.npz")
    write_scene_html(out)
    write_report_page(out)
    names = ("settings.json", "log.mcap", "recall.csv", "stiffness_map.png", "summary.json", "executed.npz",
             "scene.html", "report.html")
    return {n: out / n for n in names if (out / n).exists()}


def write_report_page(out: Path) -> Path:
    """report.html: the figure (inline PNG), the summary table and a link to scene.html."""
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    png = base64.b64encode((out / "stiffness_map.png").read_bytes()).decode()
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>"
                   for k, v in summary.items())
    page = ("<!DOCTYPE html><html><head><meta charset=utf-8><title>palpation run</title><style>"
            "body{font-family:sans-serif;margin:16px;background:#fff}table{border-collapse:collapse}"
            "th,td{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:13px}</style></head><body>"
            f"<h2>Palpation run {html.escape(out.name)}</h2>"
            f"<img alt='stiffness map' style='max-width:100%' src='data:image/png;base64,{png}'>"
            "<p><a href='scene.html'>3-D scene (meshcat)</a> &middot; <a href='log.mcap'>log.mcap</a></p>"
            f"<table>{rows}</table></body></html>\n")
    path = out / "report.html"
    path.write_text(page)
    return path


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)

"""A finished run as a meshcat scene: the robot at its last measured configuration, the
organ coloured by the estimated stiffness (viridis, the figure's colormap), the
executed palpation path (measured tip centres, blue) and the measurement points (red),
saved as a self-contained HTML page (`robots.viz`: no server, no network).

`save_run_data` stores what the page needs in executed.npz; `write_scene_html(run_dir)`
rebuilds robot and scene from it (the `palpate view` command), so a run directory can
be re-rendered later.
"""
from __future__ import annotations

import json
import zipfile
import zlib
from pathlib import Path

import meshcat.transformations as tf
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from robots import load_robot, viz

from ..errors import ConfigError
from .placement import build_scene


def save_run_data(result, phantom, path: Path) -> Path:
    """executed.npz: robot name, chart scale, organ placement settings, the estimate on
    its grid, the executed tip path (base frame, m), the measurement points (phantom
    chart, m), the last measured joints and the reachability cells."""
    res, st, ex = result.search, result.settings, result.executed
    np.savez_compressed(
        path, robot=np.array(st.robot), scale=np.array(result.scale),
        organ_offset=np.asarray(st.organ_offset, float),
        margin=np.array(np.nan if st.margin is None else st.margin),
        phantom_extent=np.asarray(phantom.extent, float),
        estimate=res.estimate, grid_x=res.grid.x, grid_y=res.grid.y,
        tip=ex["tip"], points_uv=np.asarray(ex["points_uv"]).reshape(-1, 2), q_final=ex["q_final"],
        reach_ok=ex["reach_ok"])
    return path


def _estimate_field(est: np.ndarray, gx: np.ndarray, gy: np.ndarray, scale: float):
    f = RegularGridInterpolator((gy, gx), est, bounds_error=False, fill_value=None)

    def field(uv: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(uv) * scale
        return f(np.column_stack([np.clip(p[:, 1], gy[0], gy[-1]), np.clip(p[:, 0], gx[0], gx[-1])]))
    return field


#: the arrays executed.npz holds (save_run_data)
RUN_DATA = ("robot", "scale", "organ_offset", "margin", "phantom_extent", "estimate", "grid_x", "grid_y",
            "tip", "points_uv", "q_final", "reach_ok")


def load_run_data(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The arrays of run_dir/executed.npz, read in full. ConfigError (one line: the file,
    that it is damaged, how to get it back) when it is missing, cut short, corrupt or
    lacks an array."""
    run_dir = Path(run_dir)
    path = run_dir / "executed.npz"
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a finished run directory (no executed.npz); "
                          "pass a directory written by `palpate run` or `palpate demo`")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in RUN_DATA if k not in z.files]
            if missing:
                raise KeyError(f"no {', '.join(missing)}")
            return {k: z[k] for k in RUN_DATA}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        why = str(e).strip("'\"") or type(e).__name__
        raise ConfigError(f"{path} is damaged ({why}); {_recovery(run_dir)}") from None


def _recovery(run_dir: Path) -> str:
    """How to get a run's scene back: re-run its settings, or render its log."""
    ways = []
    if (run_dir / "settings.toml").is_file():
        ways.append(f"re-run it with `palpate run --config {run_dir / 'settings.toml'}`")
    if (run_dir / "log.mcap").is_file():
        ways.append(f"see its measured path with `palpate replay {run_dir / 'log.mcap'} --render`")
    return "; or ".join(ways) if ways else "re-run the session"


def write_scene_html(run_dir: str | Path, out: str | Path | None = None, show_robot: bool = True) -> Path:
    """Write run_dir/scene.html (or `out`) from run_dir/executed.npz; returns the path.
    `show_robot=False` leaves the robot out (tests compare both renderings)."""
    run_dir = Path(run_dir)
    d = load_run_data(run_dir)
    robot = load_robot(str(d["robot"]))
    try:
        margin = float(d["margin"])
        scene, scale = build_scene(robot, tuple(d["phantom_extent"]), tuple(d["organ_offset"]),
                                   None if np.isnan(margin) else margin)
    except (TypeError, ValueError, IndexError) as e:
        raise ConfigError(f"{run_dir / 'executed.npz'} is from another version or damaged ({e}); "
                          f"{_recovery(run_dir)}") from None
    est, gx, gy = d["estimate"], d["grid_x"], d["grid_y"]
    tip, pts_uv, q = d["tip"], d["points_uv"], d["q_final"]
    vis = viz.recorder()
    viz.show_scene(vis, scene, _estimate_field(est, gx, gy, scale))
    if show_robot:
        viz.show_robot(vis, robot, q)
    if len(tip) >= 2:
        n = scene.surface.normal(scene.surface.project(tip)[0])
        viz.show_path(vis, tip + 0.0005 * n, name="executed")
    if len(pts_uv):
        uv = np.clip(pts_uv / scale, 0.0, scene.surface.extent)
        p = scene.surface.point(uv) + 0.001 * scene.surface.normal(uv)
        viz.show_points(vis, p, name="measurements", size=0.004 / max(1.0, scale))
    _set_camera(vis, robot, scene, q)
    path = Path(out) if out is not None else run_dir / "scene.html"
    viz.save_html(vis, path)
    return path


def _set_camera(vis, robot, scene, q: np.ndarray) -> None:
    """Centre the view on the organ (meshcat's orbit target is the world origin, so the
    drawn groups are shifted by -organ centre) and look at it from above, beyond it as
    seen from the robot base (the arm behind it, not in front), far enough to see the tool and the arm: distance 1.6 x max(organ diagonal, organ centre
    to the tip at home, 3 cm)."""

    surf = scene.surface
    c = surf.point(surf.centre_uv[None])[0]
    tip = robot.fk(robot.q_home)[:3, 3]
    size = float(np.hypot(*surf.extent))
    d = 1.6 * max(size, float(np.linalg.norm(tip - c)), 0.03)
    n = surf.normal(surf.centre_uv[None])[0]
    away = c - np.dot(c, n) * n                     # from the robot base, along the organ plane
    if np.linalg.norm(away) < 0.2 * size:
        away = np.cross(n, [1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.cross(n, [0.0, 1.0, 0.0])
    if abs(np.dot(c, n)) > 0.7 * np.linalg.norm(c):  # the arm comes in along the normal (PSM, IREP):
        w = (0.35, 0.9, 0.25)                         # a low view from aside keeps it off the organ
    else:                                             # beyond the organ, looking back at the robot
        w = (0.7, 0.65, 0.3)
    away /= np.linalg.norm(away)
    side = np.cross(n, away)
    off = d * (w[0] * n + w[1] * away + w[2] * side)
    vis["/Axes"].set_property("visible", False)
    for group in ("robot", "scene", "paths", "points"):
        vis[group].set_transform(tf.translation_matrix(-c))
    # the camera node is in meshcat's y-up frame: world (x, y, z) -> (x, z, -y)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [off[0], off[2], -off[1]])


def run_summary(run_dir: str | Path) -> dict:
    """summary.json of a run directory."""
    p = Path(run_dir) / "summary.json"
    if not p.is_file():
        raise ConfigError(f"{run_dir} has no summary.json: not a finished run directory")
    return json.loads(p.read_text())

"""lift_path for a 30 s palpation path (a lawnmower at 10 mm/s over the scene chart) on
each robot: wall time per robot (target <= 3 s each, i.e. >= 10x faster than real time),
with the trajectory's duration, sample count and tip deviation during palpation.

The IREP runs with a 2 mm margin and 1 mm depth (its last continuum link ends 6 mm
behind the tip: at the default 5 mm margin it cannot press 3 mm deep).

    .venv/bin/python benchmarks/lift_path.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from robots.lift import lift_path  # noqa: E402
from robots.load import load_robot  # noqa: E402
from robots.scene import Scene  # noqa: E402

CASES = {"ur5": (0.005, 0.003), "dvrk_psm": (0.005, 0.003), "irep": (0.002, 0.001)}


def lawnmower(ext: np.ndarray, length: float, inset: float = 0.2) -> np.ndarray:
    """Boustrophedon rows across the chart whose total length is about `length` (m)."""
    u0, u1 = inset * ext[0], (1 - inset) * ext[0]
    width = u1 - u0
    n_rows = max(2, int(np.ceil(length / width)))
    vs = np.linspace(inset * ext[1], (1 - inset) * ext[1], n_rows)
    pts = []
    for i, v in enumerate(vs):
        pts += [[u0, v], [u1, v]] if i % 2 == 0 else [[u1, v], [u0, v]]
    pts = np.array(pts)
    # truncate to `length` along the chart polyline
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(cum, length))
    if k >= len(pts):
        return pts
    f = (length - cum[k - 1]) / seg[k - 1]
    return np.vstack([pts[:k], pts[k - 1] + f * (pts[k] - pts[k - 1])])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a 3 s path, one run (smoke)")
    args = ap.parse_args()
    speed = 0.01
    duration = 3.0 if args.quick else 30.0
    reps = 1 if args.quick else 3
    out = {"benchmark": "lift_path", "path_s": duration, "unit": "s", "target": "<= 3 s per robot"}
    for name, (margin, depth) in CASES.items():
        robot = load_robot(name)
        scene = Scene.default(robot, margin=margin)
        ext = np.array(scene.surface.extent)
        # the chart is smaller for the IREP: shrink the rows to fit, keep the 30 s at 10 mm/s
        uv = lawnmower(ext, speed * duration)
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            tr = lift_path(robot, scene, uv, depth=depth, speed=speed)
            times.append(time.perf_counter() - t0)
        m = tr.mask("palpate")
        tips = np.array([robot.fk(q)[:3, 3] for q in tr.q[m][::10]])
        dev = float(np.max(np.linalg.norm(tips - tr.tip[m][::10], axis=1)))
        path_len = float(np.sum(np.linalg.norm(np.diff(scene.surface.point(uv), axis=0), axis=1)))
        wall = float(np.median(times))
        print(f"{name:9s} path {path_len * 1e3:6.1f} mm, trajectory {tr.duration:6.2f} s "
              f"({len(tr)} samples at {robot.servo_rate:.0f} Hz), lift_path {wall:.3f} s "
              f"({tr.duration / wall:.1f}x real time), tip deviation {dev * 1e3:.3f} mm")
        out[name] = wall
        out[f"{name}_trajectory_s"] = tr.duration
        out[f"{name}_tip_dev_m"] = dev
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""lift_path for a 30 s palpation path (a lawnmower at 10 mm/s over the scene chart) on
each robot: wall time per robot (target <= 3 s each, i.e. >= 10x faster than real time),
with the trajectory's duration, sample count and tip deviation during palpation.

Curvy plans (#14): CE-optimised Dubins plans of the 'dense' preset (5 x 2 s primitives,
v in [1, 12] mm/s, turns up to 1.5 rad/s: radius down to ~1 mm) on random
acquisition maps over the robot's default chart (the IREP's 20 mm patch gets the plans
made over the UR5's chart, scaled down as palpation.app.placement maps a phantom onto
it), each lifted as the continuous executor does (approach_height 0, depth 1.4 mm,
IREP 0.9 mm) at the robot's palpation_speed. Reported per robot: the ratio trajectory
duration / (arc length / palpation_speed), median and max over the plans (1 would be
the whole plan at the requested speed with no speed-up or slow-down), and the lift
wall time.

The IREP runs with a 2 mm margin and 1 mm depth (its last continuum link ends 6 mm
behind the tip: at the default 5 mm margin it cannot press 3 mm deep).

    .venv/bin/python benchmarks/lift_path.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from _verdict import check, finish  # noqa: E402

from palpation.dubins import UnicycleModel  # noqa: E402
from palpation.trajectory import TrajectoryPlanner  # noqa: E402
from robots.lift import lift_path  # noqa: E402
from robots.load import load_robot  # noqa: E402
from robots.scene import Scene  # noqa: E402

CASES = {"ur5": (0.005, 0.003), "dvrk_psm": (0.005, 0.003), "irep": (0.002, 0.001)}
CURVY_DEPTH = {"ur5": 0.0014, "dvrk_psm": 0.0014, "irep": 0.0009}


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


def curvy_plans(ext: tuple[float, float], n: int, seed: int = 0) -> list[np.ndarray]:
    """Dense chart paths (m) of `n` CE plans of the 'dense' preset's model over `ext`, each
    on its own random acquisition map (uniform noise on a 40 x 40 grid) from a random start."""
    rng = np.random.default_rng(seed)
    model = UnicycleModel(n_primitives=5, duration=2.0, v_bounds=(1e-3, 0.012), w_bounds=(-1.5, 1.5))
    planner = TrajectoryPlanner(ext, model=model, seed=seed)
    ny, nx = 40, 40
    paths = []
    for _ in range(n):
        acq = rng.random((ny, nx))             # a random acquisition map in [0, 1]
        start = [*(rng.uniform(0.2, 0.8, 2) * ext), rng.uniform(-np.pi, np.pi)]
        planner.reset()
        paths.append(planner.plan(acq, start, rng=rng).dense)
    return paths


def lawnmower_case(name: str, duration: float, reps: int, out: dict) -> None:
    speed = 0.01
    margin, depth = CASES[name]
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
          f"({tr.duration / wall:.1f}x real time), tip deviation {dev * 1e3:.3f} mm, "
          f"duration / (length / speed) {tr.duration / (path_len / speed):.2f}")
    out[name] = wall
    out[f"{name}_trajectory_s"] = tr.duration
    out[f"{name}_tip_dev_m"] = dev
    out[f"{name}_lawnmower_ratio"] = tr.duration / (path_len / speed)


def curvy_case(name: str, plans: list[np.ndarray], plan_ext: np.ndarray, out: dict) -> None:
    robot = load_robot(name)
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    scale = float(max(1.0, *(plan_ext / ext)))
    speed, depth = robot.palpation_speed, CURVY_DEPTH[name]
    ratios, palp_ratios, walls, slow, arcs = [], [], [], [], []
    for dense in plans:
        uv = np.clip(dense / scale, 0.0, ext)
        t0 = time.perf_counter()
        tr = lift_path(robot, scene, uv, depth=depth, approach_height=0.0, speed=speed)
        walls.append(time.perf_counter() - t0)
        arc = float(np.sum(np.linalg.norm(np.diff(scene.surface.point(uv), axis=0), axis=1)))
        arcs.append(arc)
        ratios.append(tr.duration / (arc / speed))
        m = tr.mask("palpate")
        palp_ratios.append(float(np.sum(m)) * tr.dt / (arc / speed))
        v = np.linalg.norm(np.gradient(tr.tip[m], tr.dt, axis=0), axis=1)
        slow.append(float(np.mean(v < 0.5 * speed)))
    r, w = np.array(ratios), np.array(walls)
    print(f"{name:9s} {len(plans)} curvy plans (arc median {np.median(arcs) * 1e3:.1f} mm) at "
          f"{speed * 1e3:.0f} mm/s: duration / (arc / speed) "
          f"median {np.median(r):.2f}, max {r.max():.2f} (palpation phase alone median "
          f"{np.median(palp_ratios):.2f}); tip below half speed on {np.median(slow) * 100:.0f} % of the "
          f"palpation samples (median); lift_path median {np.median(w):.3f} s, max {w.max():.3f} s")
    out[f"{name}_curvy_ratio_median"] = float(np.median(r))
    out[f"{name}_curvy_ratio_max"] = float(r.max())
    out[f"{name}_curvy_palpate_ratio_median"] = float(np.median(palp_ratios))
    out[f"{name}_curvy_lift_s_median"] = float(np.median(w))
    out[f"{name}_curvy_lift_s_max"] = float(w.max())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a 3 s path and 2 curvy plans, one run (smoke)")
    args = ap.parse_args()
    duration = 3.0 if args.quick else 30.0
    reps = 1 if args.quick else 3
    n_plans = 2 if args.quick else 20
    out = {"benchmark": "lift_path", "path_s": duration, "unit": "s", "target": "<= 3 s per robot",
           "curvy_plans": n_plans}
    for name in CASES:
        lawnmower_case(name, duration, reps, out)
    plan_ext = np.array(Scene.default(load_robot("ur5")).surface.extent)
    plans = curvy_plans(tuple(plan_ext), n_plans)
    for name in CASES:
        curvy_case(name, plans, plan_ext, out)
    finish(out, [check(f"{name}: lift_path of the {duration:.0f} s lawnmower (s)", out[name], "<=", 3.0, "s")
                 for name in CASES])


if __name__ == "__main__":
    main()

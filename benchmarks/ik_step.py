"""One differential-IK step on the UR5 (6 joints, joint position/velocity limits, 18
robot-scene collision pairs as distance dampers), ours vs pink (pin-pink) set up with
the same tasks (tip position, tool axis with roll free, posture), the same limits and
a collision barrier on the same pairs, with pink's best installed QP backend (daqp via
qpsolvers). Both include the kinematics/distances update. Medians of several runs.

Also compares our two kept-alive solvers (DAQP default vs OSQP option), and reports how
many pairs coal evaluates per step (broad phase) and how many damper rows reach the QP.

    .venv/bin/python benchmarks/ik_step.py [--quick]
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
import pinocchio as pin  # noqa: E402

from robots.ik import DiffIK  # noqa: E402
from robots.load import load_robot  # noqa: E402
from robots.scene import Scene  # noqa: E402


def _median_time(fn, n: int, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t0) / n)
    return float(np.median(ts))


def _collision_work(ik: DiffIK, step, n: int) -> tuple[float, float]:
    """Mean coal pair evaluations and damper rows per step over n more steps (untimed)."""
    barrier, dm = ik.barrier, ik.barrier.distance_model
    raw, fill = dm.raw_distances, barrier.fill
    counts = {"pairs": 0, "rows": 0}

    def counted_raw(pairs=None):
        counts["pairs"] += dm.n_pairs if pairs is None else len(pairs)
        return raw(pairs)

    def counted_fill(*a, **kw):
        rows = fill(*a, **kw)
        counts["rows"] += rows
        return rows
    dm.raw_distances, barrier.fill = counted_raw, counted_fill
    try:
        for _ in range(n):
            step()
    finally:
        del dm.raw_distances, barrier.fill
    return counts["pairs"] / n, counts["rows"] / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="few repetitions (smoke run)")
    args = ap.parse_args()
    n, reps = (20, 3) if args.quick else (300, 15)

    robot = load_robot("ur5")
    scene = Scene.default(robot)
    dt = 1.0 / robot.servo_rate
    # A circle on the surface at the palpation depth: the streaming use case.
    surf = scene.surface
    c = surf.centre_uv
    ang = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    uv = c + 0.02 * np.column_stack([np.cos(ang), np.sin(ang)])
    P = surf.point(uv) + surf.normal(uv) * (robot.tip_radius - 0.003)
    Z = -surf.normal(uv)

    results = {}
    qs = {}
    for solver in ("daqp", "osqp"):
        ik = DiffIK(robot, scene, dt=dt, solver=solver)
        q = robot.q_home.copy()
        k = [0]

        def ours_step():
            i = k[0] % len(P)
            ik.set_target((P[i], Z[i]))
            q[:] = q + ik.step(q)
            k[0] += 1
        for _ in range(300):        # converge onto the circle first
            ours_step()
        results[solver] = _median_time(ours_step, n, reps)
        qs[solver] = q.copy()
        if solver == "daqp":
            pairs_evaluated, damper_rows = _collision_work(ik, ours_step, 400)
    n_pairs = DiffIK(robot, scene).barrier.n_rows

    # ---- pink, same tasks / limits / pairs
    anchor = None
    pink_solver = None
    try:
        import pink
        import qpsolvers
        from pink.barriers import SelfCollisionBarrier
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask
        avail = qpsolvers.available_solvers
        pink_solver = next(s for s in ("daqp", "proxqp", "quadprog", "osqp", "clarabel") if s in avail)
        from robots.collision import DistanceModel
        dm = DistanceModel.from_scene(robot, scene)          # same 18 robot-scene pairs
        model = pin.Model(robot.model)
        model.velocityLimit = robot.v_max.copy()
        model.lowerPositionLimit = robot.q_min.copy()
        model.upperPositionLimit = robot.q_max.copy()
        data = model.createData()
        gdata = pin.GeometryData(dm.geom_model)
        conf = pink.Configuration(model, data, qs["daqp"].copy(), collision_model=dm.geom_model,
                                  collision_data=gdata)
        frame = FrameTask(robot.tip_frame, position_cost=1.0, orientation_cost=[0.1, 0.1, 0.0])
        posture = PostureTask(cost=1e-3)
        posture.set_target(robot.q_home)
        limits = [ConfigurationLimit(model), VelocityLimit(model)]
        barrier = SelfCollisionBarrier(n_collision_pairs=len(dm.geom_model.collisionPairs), gain=0.5,
                                       d_min=scene.margin)
        T_tip = robot.fk(qs["daqp"]).copy()
        kk = [0]

        def pink_step():
            i = kk[0] % len(P)
            T = np.eye(4)
            z = Z[i]
            x = T_tip[:3, 0] - (T_tip[:3, 0] @ z) * z
            x /= np.linalg.norm(x)
            T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            T[:3, 3] = P[i]
            frame.set_target(pin.SE3(T))
            v = pink.solve_ik(conf, [frame, posture], dt, solver=pink_solver, limits=limits,
                              barriers=[barrier], safety_break=False)
            conf.integrate_inplace(v, dt)
            kk[0] += 1
        for _ in range(50):
            pink_step()
        anchor = _median_time(pink_step, max(5, n // 3), reps)
    except ImportError as exc:  # pragma: no cover
        print(f"pink / qpsolvers not installed ({exc}): no anchor")

    ours = results["daqp"]
    print(f"UR5 IK step, {robot.nq} joints, {n_pairs} collision pairs (dampers), dt = {dt * 1e3:.1f} ms")
    print(f"  ours (DAQP kept alive): {ours * 1e6:8.1f} us  (per step coal evaluates {pairs_evaluated:.1f} of "
          f"{n_pairs} pairs and {damper_rows:.1f} damper rows reach the QP: no other row can bind within v_max dt)")
    print(f"  ours (OSQP kept alive): {results['osqp'] * 1e6:8.1f} us  (the design card's solver; "
          f"DAQP is {results['osqp'] / ours:.1f}x faster)")
    if anchor is not None:
        print(f"  pink ({pink_solver}):           {anchor * 1e6:8.1f} us   ratio pink/ours = {anchor / ours:.2f}")
    print(json.dumps({"benchmark": "ik_step", "ours": ours, "anchor": anchor, "unit": "s",
                      "ratio": (anchor / ours) if anchor else None, "ours_osqp": results["osqp"],
                      "anchor_solver": pink_solver, "n_pairs": n_pairs, "pairs_evaluated": pairs_evaluated,
                      "damper_rows": damper_rows,
                      "target": "<= 100 us and >= 2x"}))


if __name__ == "__main__":
    main()

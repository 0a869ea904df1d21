"""IK success in the TRAC-IK protocol: random reachable poses, solved from one nominal seed.

Beeson & Ames (TRAC-IK, 2015) draw random joint vectors uniformly within the limits, take
their forward kinematics as targets and solve each from the nominal seed (every joint at
the middle of its range), 5 ms timeout, tolerance 1e-5. Here the same, on the UR5 and
the dVRK PSM, 10,000 poses each (--quick: 500), for the palpation task our IK solves:
tip position and tool axis (roll about the tool axis free, 5 DoF; TRAC-IK solves the
full 6-DoF pose), tolerance 1e-5 m and 1e-5 rad, no scene (TRAC-IK has no collision
model).

Columns, all from the same run on the same poses:
- ours: robots.ik.solve_ik as callers use it (``seeds=True``, the default): on the UR5 it
  first tries Hawkins' closed-form solutions (robots/ur_ik.py) nearest the seed, each
  polished by the DiffIK iterations, which is what IKFast / ur_kinematics users do on a
  UR; the dVRK PSM has no closed form here, so its row is the numeric solver alone.
- ours numeric: solve_ik(seeds=False), the numeric solver only: a kept-alive DiffIK
  (the default weights, trust region v_max x 0.2 s, the posture term dropped once
  progress stalls) and up to 50 random restarts within the limits (seeded per pose),
  TRAC-IK's remedy for local minima (the figure before the closed form).
- pink: numeric, the anchor below.
Anchor: pink (DAQP through qpsolvers) iterated the same way to the same tolerance: the
same tasks and weights as benchmarks/ik_step.py's same-QP pink, its ConfigurationLimit
(gain 1) and VelocityLimit with the same trust region, the same stopping, polishing and
restart rule from the same seeds. Success = within
tolerance inside TRAC-IK's 5 ms; the time is per pose (failures included), mean and
p99, in CPU time of the solving thread (on a loaded machine wall time adds whatever the
scheduler gives to others; both are printed, wall time in the JSON too). TRAC-IK's published UR5 figure (99.8 % in 0.37 ms mean, C++, 6-DoF, REFERENCE
section 10) is printed beside; the paired difference in success between ours and pink
on the same poses is reported with its standard error, and so is ours - ours numeric.
pink and TRAC-IK are numeric solvers: the like-for-like comparison with them is the
"ours numeric" column; "ours" shows what the closed form adds on a UR.

Target: UR5 success >= 99.8 % at a mean <= 1 ms.

    python benchmarks/ik_success.py [--quick] [--poses 10000] [--robots ur5,dvrk_psm]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from _timing import load_average  # noqa: E402
from _verdict import check, finish, mean_se, paired  # noqa: E402
from ik_step import pink_tasks  # noqa: E402
from robots.errors import UnreachableError  # noqa: E402
from robots.ik import DiffIK, solve_ik  # noqa: E402
from robots.load import load_robot  # noqa: E402

TOL_POS, TOL_ANG, TIMEOUT, STEP_DT, MAX_ITERS, RESTARTS = 1e-5, 1e-5, 5e-3, 0.2, 200, 50
TRAC_IK_UR5 = {"success": 0.998, "mean_s": 0.37e-3}
TARGET_SUCCESS, TARGET_MEAN = 0.998, 1e-3


def poses(robot, n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """(tip position, tool axis) of n joint vectors drawn uniformly within the limits."""
    q = robot.q_min + (robot.q_max - robot.q_min) * rng.random((n, robot.nq))
    out = []
    for x in q:
        T = robot.fk(x)
        out.append((T[:3, 3].copy(), T[:3, 2].copy()))
    return out


def ours_solver(robot, seeds: bool = True):
    """solve_ik from the nominal seed with restarts; `seeds` False: the numeric solver only."""
    ik = DiffIK(robot, None, dt=STEP_DT)
    nominal = 0.5 * (robot.q_min + robot.q_max)

    def solve(target, seed: int) -> bool:
        try:
            q = solve_ik(robot, None, target, q0=nominal, tol_pos=TOL_POS, tol_ang=TOL_ANG, max_iters=MAX_ITERS,
                         ik=ik, restarts=RESTARTS, rng=seed, seeds=seeds)
        except UnreachableError:
            return False
        T = robot.fk(q)                     # the solution checked against the target, not trusted
        return bool(np.linalg.norm(T[:3, 3] - target[0]) <= TOL_POS
                    and np.arccos(min(1.0, float(T[:3, 2] @ target[1]))) <= TOL_ANG)
    return solve


def ours_numeric_solver(robot):
    return ours_solver(robot, seeds=False)


def pink_solver(robot):
    """pink's step iterated as solve_ik iterates ours (same tasks, weights, trust region,
    stopping and posture-polishing rule)."""
    ref = DiffIK(robot, None, dt=STEP_DT)
    weights = {"position": ref.position.weight, "axis": ref.axis.weight, "posture": ref.posture.weight,
               "damping": ref.damping.weight}
    pink, position, axis, posture = pink_tasks(robot, weights)
    from pink.limits import ConfigurationLimit, VelocityLimit
    model = pin.Model(robot.model)
    model.velocityLimit = robot.v_max.copy()
    model.lowerPositionLimit = robot.q_min.copy()
    model.upperPositionLimit = robot.q_max.copy()
    data = model.createData()
    limits = [ConfigurationLimit(model, config_limit_gain=1.0), VelocityLimit(model)]
    nominal = 0.5 * (robot.q_min + robot.q_max)
    w_post = posture.cost

    def errors(conf):
        T = conf.data.oMf[robot.tip_id]
        c = np.cross(T.rotation[:, 2], axis.target)
        return (float(np.linalg.norm(T.translation - position.target)),
                float(np.arctan2(np.linalg.norm(c), T.rotation[:, 2] @ axis.target)))

    def attempt(q0, polish_after: int, give_up_after: int) -> bool:
        conf = pink.Configuration(model, data, q0)
        best, stall, polishing = np.inf, 0, False
        posture.cost = w_post
        for _ in range(MAX_ITERS):
            e_p, e_a = errors(conf)
            if e_p <= TOL_POS and e_a <= TOL_ANG:
                return True
            score = e_p + 0.1 * e_a
            if score < best * 0.999:
                best, stall = score, 0
            else:
                stall += 1
                if stall >= polish_after and not polishing:
                    posture.cost, polishing, stall = 0.0, True, 0
                elif stall >= give_up_after:
                    return False
            v = pink.solve_ik(conf, [position, axis, posture], STEP_DT, solver="daqp",
                              damping=weights["damping"], limits=limits, safety_break=False)
            conf.integrate_inplace(v, STEP_DT)
        return False

    def solve(target, seed: int) -> bool:
        position.target, axis.target = target
        gen = np.random.default_rng(seed)
        q0 = nominal.copy()
        for k in range(RESTARTS + 1):
            if k:
                q0 = robot.q_min + (robot.q_max - robot.q_min) * gen.random(robot.nq)
            if attempt(q0, *((3, 6) if k < RESTARTS else (10, 20))):
                return True
        return False
    return solve


def run(solve, targets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(solved within tolerance (bool), CPU seconds, wall seconds) per target."""
    solved, cpu, wall = np.zeros(len(targets), bool), np.zeros(len(targets)), np.zeros(len(targets))
    for i, target in enumerate(targets):
        c0, t0 = time.thread_time(), time.perf_counter()
        solved[i] = solve(target, i)
        cpu[i], wall[i] = time.thread_time() - c0, time.perf_counter() - t0
    return solved, cpu, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="500 poses per robot (smoke run)")
    ap.add_argument("--poses", type=int, default=None, help="poses per robot (default 10,000; 500 with --quick)")
    ap.add_argument("--robots", default="ur5,dvrk_psm")
    args = ap.parse_args()
    n = args.poses or (500 if args.quick else 10_000)
    out = {"benchmark": "ik_success", "poses": n, "tolerance_m": TOL_POS, "tolerance_rad": TOL_ANG,
           "timeout_s": TIMEOUT, "trac_ik_ur5": TRAC_IK_UR5, "load_average": load_average()}
    verdicts = []
    print(f"TRAC-IK protocol, {n} random reachable poses per robot from the nominal seed, tolerance "
          f"{TOL_POS:g} m / {TOL_ANG:g} rad (position + tool axis), {TIMEOUT * 1e3:g} ms timeout; "
          f"load average {load_average()}")
    for name in args.robots.split(","):
        robot = load_robot(name)
        targets = poses(robot, n, np.random.default_rng(0))
        res = {}
        for side, make in (("ours", ours_solver), ("ours_numeric", ours_numeric_solver), ("pink", pink_solver)):
            solve = make(robot)
            solve(targets[0], 0)                               # warm-up
            solved, t, wall = run(solve, targets)
            ok = solved & (t <= TIMEOUT)
            s, s_se = mean_se(ok)
            res[side] = {"success": s, "success_se": s_se, "mean_s": float(t.mean()),
                         "p99_s": float(np.percentile(t, 99)), "solved_without_timeout": float(solved.mean()),
                         "wall_mean_s": float(wall.mean()), "wall_p99_s": float(np.percentile(wall, 99)), "ok": ok}
            print(f"  {name:9s} {side:12s} success {s * 100:6.2f} % (se {s_se * 100:.2f}; without the timeout "
                  f"{solved.mean() * 100:.2f} %), CPU time mean {t.mean() * 1e3:6.3f} ms, p99 "
                  f"{np.percentile(t, 99) * 1e3:6.3f} ms (wall mean {wall.mean() * 1e3:.3f} ms)")
        d = paired(res["ours"]["ok"], res["pink"]["ok"])
        dn = paired(res["ours"]["ok"], res["ours_numeric"]["ok"])
        dnp = paired(res["ours_numeric"]["ok"], res["pink"]["ok"])
        print(f"  {name:9s} success ours - pink (paired, same poses) {d['diff'] * 100:+.2f} % (se {d['se'] * 100:.2f}); "
              f"ours - ours numeric {dn['diff'] * 100:+.2f} % (se {dn['se'] * 100:.2f}); ours numeric - pink "
              f"{dnp['diff'] * 100:+.2f} % (se {dnp['se'] * 100:.2f})")
        if robot.ik_seeder is not None:
            print(f"  {name:9s} note: ours starts from the closed form (what IKFast / ur_kinematics users do on a "
                  f"UR); pink and TRAC-IK are numeric, compare them with 'ours numeric'")
        if name == "ur5":
            print(f"  {name:9s} TRAC-IK published: {TRAC_IK_UR5['success'] * 100:.1f} % in "
                  f"{TRAC_IK_UR5['mean_s'] * 1e3:.2f} ms mean (C++, 6-DoF pose, 5 ms timeout)")
            verdicts += [check("UR5 IK success (ours)", res["ours"]["success"], ">=", TARGET_SUCCESS),
                         check("UR5 IK mean solve time (ours)", res["ours"]["mean_s"], "<=", TARGET_MEAN, "s")]
        for side in res:
            res[side].pop("ok")
        out[name] = dict(res, ours_minus_pink_success=d, ours_minus_ours_numeric_success=dn,
                         ours_numeric_minus_pink_success=dnp, closed_form=robot.ik_seeder is not None)
    if "ur5" in out:
        out.update(ours=out["ur5"]["ours"]["mean_s"], anchor=out["ur5"]["pink"]["mean_s"], unit="s (UR5 mean)",
                   ratio=out["ur5"]["pink"]["mean_s"] / out["ur5"]["ours"]["mean_s"],
                   ratio_numeric=out["ur5"]["pink"]["mean_s"] / out["ur5"]["ours_numeric"]["mean_s"])
    out["target"] = f"UR5 success >= {TARGET_SUCCESS * 100:g} % at a mean <= {TARGET_MEAN * 1e3:g} ms"
    finish(out, verdicts)


if __name__ == "__main__":
    main()

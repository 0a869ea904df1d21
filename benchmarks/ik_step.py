"""One differential-IK step on the UR5 tracking a palpation circle at the servo rate,
ours against pink solving the same QP.

The QP (robots.ik.DiffIK defaults): tip position (weight 1), tool axis with roll free
(weight 0.01), posture towards q_home (1e-6), damping 1e-9, joint position limits
(gain 1) and velocity limits |dq| <= v_max dt, and collision dampers
-J_d dq <= 0.5 (d - d_s) on the 18 robot-scene pairs.

Anchor: pink (pin-pink) with the same QP: our tip tasks as pink Tasks (pink's cost is
sqrt(weight), pink's task gain 1), pink's PostureTask, its damping, ConfigurationLimit
(config_limit_gain 1) and VelocityLimit, and its SelfCollisionBarrier on the same pairs
evaluating only the closest pair (n_collision_pairs=1; barrier gain 0.5 / dt, which is
our damper gain per step; safe_displacement_gain 0: no extra cost), on DAQP through
qpsolvers. Both steps include the kinematics update (pink: its Configuration update,
distances of every pair). Before timing, at 50 configurations along the circle, pink's
step is checked equal to ours (max |dq difference| <= 1e-7 rad); the tip tracking error
of both loops is reported. mink is not timed: there is no MuJoCo model of this UR5 and
scene at hand.

Also: pink with no collision model or barrier (its QP machinery alone; the barrier is
inactive on this circle, so the step is the same), our OSQP option against DAQP, and how many pairs coal evaluates per step (broad
phase) and how many damper rows reach the QP.

Rounds of steps interleave ours and pink (order rotated); medians. Targets: ours <= 80
us and pink / ours >= 3 with the same tracking error (ours' median within 1.5 x pink's
or 0.01 mm).

    .venv/bin/python benchmarks/ik_step.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from _timing import interleaved, load_average, median_ratio  # noqa: E402
from _verdict import check, finish  # noqa: E402
from robots.collision import DistanceModel  # noqa: E402
from robots.ik import DiffIK  # noqa: E402
from robots.load import load_robot  # noqa: E402
from robots.scene import Scene  # noqa: E402

TARGET_S, TARGET_RATIO = 80e-6, 3.0
STEP_TOL = 1e-7          # rad, max |dq ours - dq pink| at the checked configurations
TRACK_FACTOR, TRACK_ABS = 1.5, 1e-5


def pink_tasks(robot, weights: dict):
    """Our tip-position and tool-axis tasks as pink Tasks (base frame, gain 1), and pink's posture."""
    import pink
    from pink.tasks import PostureTask, Task

    fid = robot.tip_id

    def world_jacobian(conf):
        return pin.getFrameJacobian(conf.model, conf.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    class Position(Task):
        """p - target (m); rows J_lin."""

        def __init__(self, cost):
            super().__init__(cost=cost, gain=1.0)
            self.target = np.zeros(3)

        def compute_error(self, conf):
            return conf.data.oMf[fid].translation - self.target

        def compute_jacobian(self, conf):
            return world_jacobian(conf)[:3]

        def __repr__(self):
            return f"Position(target={self.target})"

    class Axis(Task):
        """-angle * unit(z x target) (rad); rows (I - z z^T) J_ang: the tool axis, roll free."""

        def __init__(self, cost):
            super().__init__(cost=cost, gain=1.0)
            self.target = np.array([0.0, 0.0, -1.0])

        def compute_error(self, conf):
            z = conf.data.oMf[fid].rotation[:, 2]
            c = np.cross(z, self.target)
            s = np.linalg.norm(c)
            return -np.arctan2(s, z @ self.target) / s * c if s > 1e-12 else np.zeros(3)

        def compute_jacobian(self, conf):
            z = conf.data.oMf[fid].rotation[:, 2]
            return (np.eye(3) - np.outer(z, z)) @ world_jacobian(conf)[3:]

        def __repr__(self):
            return f"Axis(target={self.target})"

    posture = PostureTask(cost=np.sqrt(weights["posture"]))
    posture.set_target(robot.q_home)
    return pink, Position(np.sqrt(weights["position"])), Axis(np.sqrt(weights["axis"])), posture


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
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few repetitions (smoke run)")
    args = ap.parse_args()
    n, rounds = (100, 3) if args.quick else (300, 15)

    robot = load_robot("ur5")
    scene = Scene.default(robot)
    dt = 1.0 / robot.servo_rate
    surf = scene.surface                                 # a circle on the surface at the palpation depth
    ang = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    uv = surf.centre_uv + 0.02 * np.column_stack([np.cos(ang), np.sin(ang)])
    P = surf.point(uv) + surf.normal(uv) * (robot.tip_radius - 0.003)
    Z = -surf.normal(uv)

    iks = {s: DiffIK(robot, scene, dt=dt, solver=s) for s in ("daqp", "osqp")}
    ik = iks["daqp"]
    weights = {"position": ik.position.weight, "axis": ik.axis.weight, "posture": ik.posture.weight,
               "damping": ik.damping.weight}
    gain, margin = ik.barrier.gain, ik.barrier.margin

    class Tracker:
        """A loop stepping along the circle with its own state; err collects tip errors (m)."""

        def __init__(self, step_fn, q0):
            self.q, self.k, self.step_fn, self.err = q0.copy(), 0, step_fn, []

        def run(self, steps: int, record: bool = False) -> None:
            for _ in range(steps):
                i = self.k % len(P)
                self.q = self.q + self.step_fn(self.q, P[i], Z[i])
                self.k += 1
                if record:
                    self.err.append(float(np.linalg.norm(robot.fk(self.q)[:3, 3] - P[i])))

    def ours_dq(solver):
        def f(q, p, z):
            iks[solver].set_target((p, z))
            return iks[solver].step(q)
        return f

    trackers = {s: Tracker(ours_dq(s), robot.q_home) for s in iks}
    for t in trackers.values():
        t.run(300)                                       # converge onto the circle first
    q_on = trackers["daqp"].q.copy()
    k_on = trackers["daqp"].k

    # ---- pink, the same QP
    pink, position, axis, posture = pink_tasks(robot, weights)
    import qpsolvers
    from pink.barriers import SelfCollisionBarrier
    from pink.limits import ConfigurationLimit, VelocityLimit
    if "daqp" not in qpsolvers.available_solvers:
        raise SystemExit("qpsolvers has no DAQP backend: install daqp (a dependency of this project)")
    dm = DistanceModel.from_scene(robot, scene)          # the same 18 robot-scene pairs
    model = pin.Model(robot.model)
    model.velocityLimit = robot.v_max.copy()
    model.lowerPositionLimit = robot.q_min.copy()
    model.upperPositionLimit = robot.q_max.copy()
    gdata = pin.GeometryData(dm.geom_model)
    for req, ours_req in zip(gdata.distanceRequests, dm.geom_data.distanceRequests):
        req.enable_signed_distance = ours_req.enable_signed_distance
        req.gjk_tolerance = ours_req.gjk_tolerance
    conf = pink.Configuration(model, model.createData(), q_on.copy(), collision_model=dm.geom_model,
                              collision_data=gdata)
    limits = [ConfigurationLimit(model, config_limit_gain=1.0), VelocityLimit(model)]
    barrier = SelfCollisionBarrier(n_collision_pairs=1, gain=gain / dt, safe_displacement_gain=0.0, d_min=margin)

    def pink_dq(q, p, z):
        if not np.array_equal(conf.q, q):
            conf.update(q)
        position.target, axis.target = p, z
        v = pink.solve_ik(conf, [position, axis, posture], dt, solver="daqp", damping=weights["damping"],
                          limits=limits, barriers=[barrier], safety_break=False)
        return v * dt

    def pink_step(q, p, z):                              # one step as a pink loop runs it
        dq = pink_dq(q, p, z)
        conf.integrate_inplace(dq / dt, dt)
        return conf.q - q

    # pink without any collision model or barrier: its QP machinery alone (the barrier is inactive
    # on this circle, so the step is the same)
    conf_free = pink.Configuration(model, model.createData(), q_on.copy())

    def pink_free_step(q, p, z):
        if not np.array_equal(conf_free.q, q):
            conf_free.update(q)
        position.target, axis.target = p, z
        v = pink.solve_ik(conf_free, [position, axis, posture], dt, solver="daqp", damping=weights["damping"],
                          limits=limits, safety_break=False)
        conf_free.integrate_inplace(v, dt)
        return conf_free.q - q

    # ---- the same step, to a tolerance, at configurations along the circle
    probe = Tracker(ours_dq("daqp"), q_on)
    probe.k = k_on
    worst = 0.0
    for _ in range(50):
        i = probe.k % len(P)
        d_ours = ours_dq("daqp")(probe.q, P[i], Z[i])
        d_pink = pink_dq(probe.q, P[i], Z[i])
        worst = max(worst, float(np.max(np.abs(d_ours - d_pink))))
        probe.q, probe.k = probe.q + d_ours, probe.k + 1
    if worst > STEP_TOL:
        raise SystemExit(f"pink's step differs from ours by {worst:.2e} rad (> {STEP_TOL:g}): not the same QP")
    conf.update(q_on)

    pink_tr, free_tr = Tracker(pink_step, q_on), Tracker(pink_free_step, q_on)
    pink_tr.k = free_tr.k = k_on
    trackers["daqp"].err, pink_tr.err = [], []

    def timed(tr):
        return lambda r: tr.run(n)

    times, _ = interleaved({"ours": timed(trackers["daqp"]), "pink": timed(pink_tr),
                            "osqp": timed(trackers["osqp"]), "pink_free": timed(free_tr)}, rounds, warmup=1)
    per = {k: v / n for k, v in times.items()}
    cpu = {k: float(np.median(v / n)) for k, v in times.cpu.items()}
    for tr in (trackers["daqp"], pink_tr):               # tracking error, untimed
        tr.run(len(P), record=True)
    pairs_evaluated, damper_rows = _collision_work(ik, lambda: trackers["daqp"].run(1), 400)
    ours, anchor, osqp, free = (float(np.median(per[k])) for k in ("ours", "pink", "osqp", "pink_free"))
    ratio = median_ratio(per["pink"], per["ours"])
    e_ours, e_pink = float(np.median(trackers["daqp"].err)), float(np.median(pink_tr.err))
    print(f"UR5 IK step, {robot.nq} joints, {dm.n_pairs} collision pairs, dt = {dt * 1e3:.1f} ms; medians of "
          f"{rounds} interleaved rounds of {n} steps, load average {load_average()}")
    print(f"  equality: max |dq ours - dq pink| over 50 configurations {worst:.1e} rad")
    print(f"  ours (DAQP kept alive): {ours * 1e6:8.1f} us  (coal evaluates {pairs_evaluated:.1f} of {dm.n_pairs} "
          f"pairs a step, {damper_rows:.1f} damper rows reach the QP)")
    print(f"  ours (OSQP kept alive): {osqp * 1e6:8.1f} us")
    print(f"  pink (daqp, same QP):   {anchor * 1e6:8.1f} us   ratio pink / ours {ratio:.2f}  (CPU: ours "
          f"{cpu['ours'] * 1e6:.1f} us, pink {cpu['pink'] * 1e6:.1f} us, ratio {cpu['pink'] / cpu['ours']:.2f})")
    print(f"  pink without collision model or barrier (its QP machinery alone): {free * 1e6:8.1f} us   ratio "
          f"{median_ratio(per['pink_free'], per['ours']):.2f}")
    print(f"  tip tracking error, median over one lap: ours {e_ours * 1e3:.4f} mm, pink {e_pink * 1e3:.4f} mm")
    verdicts = [check("IK step (ours)", ours, "<=", TARGET_S, "s"),
                check("pink / ours, same QP", ratio, ">=", TARGET_RATIO, "x"),
                check("tracking error ours (median)", e_ours, "<=", max(TRACK_FACTOR * e_pink, TRACK_ABS), "m",
                      note=f"pink {e_pink:.3g} m")]
    finish({"benchmark": "ik_step", "ours": ours, "anchor": anchor, "unit": "s", "ratio": ratio,
            "anchor_name": "pink 4 (same tasks, weights, closest-pair barrier, daqp)",
            "pink_version": getattr(pink, "__version__", "?"), "ours_osqp": osqp, "cpu_s": cpu,
            "pink_no_collision": free, "ratio_pink_no_collision": median_ratio(per["pink_free"], per["ours"]),
            "step_max_diff_rad": worst,
            "tracking_error_ours_m": e_ours, "tracking_error_pink_m": e_pink, "n_pairs": dm.n_pairs,
            "pairs_evaluated": pairs_evaluated, "damper_rows": damper_rows, "rounds": rounds,
            "load_average": load_average(),
            "target": f"<= {TARGET_S * 1e6:g} us and pink / ours >= {TARGET_RATIO:g} at the same tracking error"},
           verdicts)


if __name__ == "__main__":
    main()

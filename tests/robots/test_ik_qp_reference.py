"""DiffIK's step against its QP posed independently in cvxpy (Clarabel, an interior-point
solver, where DiffIK uses DAQP's active set).

The reference QP is built from the math with public interfaces only:

    min  sum_k w_k |A_k dq - b_k|^2            the tasks' own rows (robots.tasks ``rows``) at the
                                               robot's fk / jacobian, damping task included
    s.t. clip(q_min - q, -v dt, v dt) <= dq <= clip(q_max - q, -v dt, v dt)
         G dq <= h                             robot.config_constraints(q) (IREP bending discs)
         -J_d dq <= gain (d - d_s)             every pair closer than the influence distance,
                                               d and J_d from the brute-force scene reference

DiffIK keeps only damper rows that can bind within v_max dt (broad phase, activation
distances) and gets its distances from DistanceModel (GJK to 1e-6 m); the steps must
agree to 1e-6 rad (they agree to 2e-10 here), with a joint limit, a bending disc and a
damper row active in the cases that say so, and nothing active in the free cases.
"""
import cvxpy as cp
import numpy as np
import pytest

from robots.ik import DiffIK
from robots.load import load_robot
from robots.scene import Scene
from scene_reference import SceneCollision

INFLUENCE, GAIN = 0.05, 0.5        # m, damper influence distance; damper gain
TOL = 1e-6                         # rad (m for prismatic joints)
ACTIVE = 1e-6                      # a constraint's multiplier above this: active
#: The joint held next to a limit in the "limit" case, and which limit.
LIMIT = {"ur5": (0, "upper"), "dvrk_psm": (2, "lower"), "irep": (0, "lower")}


def reference_step(ik: DiffIK, scene: Scene, q: np.ndarray, dt: float) -> tuple[np.ndarray, dict]:
    """The optimal step of the QP above (targets as (p, z): no roll task), and its constraints
    by name (cvxpy objects)."""
    robot = ik.robot
    T, J = robot.fk(q).copy(), robot.jacobian(q)
    dq = cp.Variable(robot.nq)
    cost = 0
    for task in (ik.position, ik.axis, ik.posture, ik.damping):
        A, b = task.rows(q, T, J)
        cost = cost + task.weight * cp.sum_squares(A @ dq - b)
    v = robot.v_max * dt
    cons = {"lower": dq >= np.clip(robot.q_min - q, -v, v), "upper": dq <= np.clip(robot.q_max - q, -v, v)}
    G, h = robot.config_constraints(q)
    if len(h):
        cons["config"] = G @ dq <= h
    dist, Jd = SceneCollision(scene, robot).distance_jacobian(q, INFLUENCE)
    if len(dist.d):
        cons["damper"] = -Jd @ dq <= GAIN * (dist.d - scene.margin)
    # The cost is ~1e-4 here and flat along the redundancy (posture weight 1e-6): scaled by 1e4
    # (same minimiser) so that Clarabel's gap tolerance resolves those directions too.
    cp.Problem(cp.Minimize(1e4 * cost), list(cons.values())).solve(
        solver="CLARABEL", tol_gap_abs=1e-13, tol_gap_rel=1e-13, tol_feas=1e-12)
    return dq.value, cons


def _setup(name: str, case: str) -> tuple[DiffIK, Scene, np.ndarray, float]:
    """(ik with its target set, scene, q, dt) of one case.

    free: the tip pose 0.3 v_max dt per joint away from q_home (no constraint binds).
    limit: one joint 0.3 v_max dt inside a position limit, the target where that joint
    would be 2 v_max dt further on (ur5 shoulder pan at its upper limit; dVRK insertion and
    IREP insertion at their lower limit, the tip pulled back towards the port).
    disc: IREP segment 1 bent to 0.995 phi_max, the target that of a 3 % larger bend.
    collision: the tool pushed towards a point 5 cm inside the tissue until a pair is within
    0.2 mm of the margin, then 5 steps more (the damper holds it there).
    """
    robot = load_robot(name)
    scene = Scene.default(robot)
    dt = 10.0 / robot.servo_rate
    ik = DiffIK(robot, scene, dt=dt, influence=INFLUENCE, collision_gain=GAIN)
    v = robot.v_max * dt
    q = robot.q_home.copy()
    if case == "free":
        T = robot.fk(q + 0.3 * v * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])).copy()
        ik.set_target((T[:3, 3], T[:3, 2]))
    elif case == "limit":
        j, side = LIMIT[name]
        up = side == "upper"
        q[j] = robot.q_max[j] - 0.3 * v[j] if up else robot.q_min[j] + 0.3 * v[j]
        qt = q.copy()
        qt[j] += 2 * v[j] if up else -2 * v[j]
        T = robot.fk(qt).copy()
        ik.set_target((T[:3, 3], T[:3, 2]))
    elif case == "disc":
        phi = robot.params.phi_max
        q[2:4] = 0.995 * phi * np.array([np.cos(0.3), np.sin(0.3)])
        qt = q.copy()
        qt[2:4] *= 1.03
        T = robot.fk(qt).copy()
        ik.set_target((T[:3, 3], T[:3, 2]))
    else:
        s, uv = scene.surface, scene.surface.centre_uv
        ik.set_target((s.point(uv) - 0.05 * s.normal(uv), -s.normal(uv)))
        extra = None
        for _ in range(300):
            q = q + ik.step(q)
            if extra is None and ik.last_distances.min() < scene.margin + 2e-4:
                extra = 5
            if extra is not None:
                extra -= 1
                if extra == 0:
                    break
        assert extra == 0, "the push never reached the margin"
    return ik, scene, q, dt


CASES = [("ur5", "free"), ("ur5", "limit"), ("ur5", "collision"),
         ("dvrk_psm", "free"), ("dvrk_psm", "limit"), ("dvrk_psm", "collision"),
         ("irep", "free"), ("irep", "limit"), ("irep", "disc"), ("irep", "collision")]


@pytest.mark.parametrize("name, case", CASES)
def test_step_is_the_qp_solution(name, case):
    ik, scene, q, dt = _setup(name, case)
    dq = ik.step(q)
    dq_ref, cons = reference_step(ik, scene, q, dt)
    np.testing.assert_allclose(dq, dq_ref, atol=TOL, rtol=0)
    active = {k: np.atleast_1d(c.dual_value).max() > ACTIVE for k, c in cons.items()}
    robot = ik.robot
    if case == "free":
        assert not any(active.values()), active
    elif case == "limit":
        j, side = LIMIT[name]
        bound = robot.q_max[j] if side == "upper" else robot.q_min[j]
        assert active[side] and cons[side].dual_value[j] > ACTIVE
        assert (q + dq)[j] == pytest.approx(bound, abs=1e-12)
    elif case == "disc":
        assert active["config"] and cons["config"].dual_value[0] > ACTIVE
        G, h = robot.config_constraints(q)          # segment 1's linearised disc row binds
        assert G[0] @ dq == pytest.approx(h[0], abs=1e-12)
    else:
        assert active["damper"]

"""UR closed-form IK (robots/ur_ik.py): every solution reproduces the pose (checked with
Pinocchio's fk, not the closed form's own DH chain), the original joint vector is among
them, unreachable poses give none, the constants are the published UR5 DH numbers, a
model that is no UR chain is refused, and solve_ik's seeds solve what the numeric IK
from the nominal seed cannot."""
import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from robots.errors import ModelError, UnreachableError
from robots.ik import DiffIK, solve_ik
from robots.load import load_robot
from robots.ur5 import DH_A, DH_D, PalpationTool
from robots.ur_ik import URClosedFormIK


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _random_q(robot, rng, n):
    """Random joint vectors within the limits; a quarter with a singular wrist (q5 at 0 or +-pi),
    a quarter with a joint at a limit."""
    Q = robot.q_min + (robot.q_max - robot.q_min) * rng.random((n, 6))
    for i in range(0, n, 4):
        Q[i, 4] = rng.choice([0.0, np.pi, -np.pi, 1e-12, np.pi - 1e-9])
    for i in range(1, n, 4):
        j = rng.integers(6)
        Q[i, j] = robot.q_min[j] if rng.random() < 0.5 else robot.q_max[j]
    return Q


def test_constants_are_the_ur5_dh_numbers(ur5):
    ik = ur5.ik_seeder
    assert [ik.d1, ik.d4, ik.d5] == pytest.approx([DH_D[0], DH_D[3], DH_D[4]], abs=1e-9)
    assert [ik.a2, ik.a3] == pytest.approx([DH_A[1], DH_A[2]], abs=1e-9)
    assert ik.d6 == pytest.approx(DH_D[5] + PalpationTool().tip_offset, abs=1e-9)
    assert ik.roll_offset == pytest.approx(0.0, abs=1e-9)


def test_every_solution_reproduces_the_pose_and_the_original_is_among_them(ur5):
    rng = np.random.default_rng(3)
    nominal = 0.5 * (ur5.q_min + ur5.q_max)
    for q in _random_q(ur5, rng, 200):
        T = ur5.fk(q).copy()
        free = ur5.ik_seeds(T[:3, 3], T[:3, 2], nominal)           # roll free
        full = ur5.ik_seeds(T[:3, 3], T[:3, 2], q, x=T[:3, 0])     # full pose, nearest the original first
        assert free and full
        for s in free:
            assert ur5.within_limits(s)
            Ts = ur5.fk(s)
            assert np.abs(Ts[:3, 3] - T[:3, 3]).max() < 1e-9 and np.abs(Ts[:3, 2] - T[:3, 2]).max() < 1e-9
            assert s[5] == pytest.approx(nominal[5])               # roll free: joint 6 stays the seed's
        for s in full:
            assert np.abs(ur5.fk(s)[:3] - T[:3]).max() < 1e-9
        if abs(np.sin(q[4])) > 1e-6 and abs(np.sin(q[2])) > 1e-6:  # regular wrist and elbow: isolated solutions
            assert np.abs(full[0] - q).max() < 1e-7
            assert len(full) <= 8 * 3 ** 6


def test_unreachable_poses_give_no_solution(ur5):
    z = np.array([0.0, 0.0, -1.0])
    assert ur5.ik_seeds(np.array([2.0, 0.0, 0.3]), z, ur5.q_home) == []          # beyond the arm's reach
    d6 = ur5.ik_seeder.d6
    # wrist centre on the shoulder-pan axis: closer to it than d4, no shoulder angle works
    assert ur5.ik_seeds(np.array([0.0, 0.02, 0.3]) + d6 * z, z, ur5.q_home) == []


def test_limits_filter_the_solutions(ur5):
    q = np.array([0.3, -1.0, 1.2, -0.8, 1.1, 0.4])
    T = ur5.fk(q)
    every = ur5.ik_seeder.branches(T[:3, 3], T[:3, 2], T[:3, 0])
    kept = ur5.ik_seeds(T[:3, 3], T[:3, 2], q, x=T[:3, 0])
    # q2 in [-pi, 0]: the branches with the upper arm below the shoulder are dropped
    assert len(kept) < len(every) and all(-np.pi <= s[1] <= 0.0 for s in kept)
    assert ur5.ik_seeds(T[:3, 3], T[:3, 2], q, x=T[:3, 0], margin=np.pi) == []


def test_a_model_that_is_no_ur_chain_is_refused(ur5):
    model = pin.Model(ur5.model)
    # the elbow axis tilted by 10 mrad: no longer parallel to the shoulder-lift axis
    model.jointPlacements[3] = model.jointPlacements[3] * pin.SE3(pin.exp3(np.array([0.01, 0.0, 0.0])), np.zeros(3))
    bent = dataclasses.replace(ur5, model=model)
    with pytest.raises(ModelError, match="not a UR-class"):
        URClosedFormIK.from_robot(bent)
    with pytest.raises(ModelError, match="not a UR-class"):
        URClosedFormIK.from_robot(load_robot("dvrk_psm"))


def test_robots_without_a_closed_form_give_no_seeds():
    irep = load_robot("irep")
    T = irep.fk(irep.q_home)
    assert irep.ik_seeder is None and irep.ik_seeds(T[:3, 3], T[:3, 2], irep.q_home) == []


def test_seeds_solve_a_pose_the_numeric_ik_misses_from_the_nominal_seed(ur5):
    q = np.array([0.861, -2.294, -2.884, -6.075, 3.937, 5.187])    # a failure of the TRAC-IK benchmark
    T = ur5.fk(q).copy()
    target, nominal = (T[:3, 3], T[:3, 2]), 0.5 * (ur5.q_min + ur5.q_max)
    with pytest.raises(UnreachableError):
        solve_ik(ur5, None, target, q0=nominal, tol_pos=1e-5, tol_ang=1e-5, seeds=False)
    sol = solve_ik(ur5, None, target, q0=nominal, tol_pos=1e-5, tol_ang=1e-5)
    Ts = ur5.fk(sol)
    assert np.linalg.norm(Ts[:3, 3] - T[:3, 3]) < 1e-5 and np.arccos(min(1.0, Ts[:3, 2] @ T[:3, 2])) < 1e-5


def test_seeded_solve_ik_stays_on_the_branch_of_q0(ur5):
    rng = np.random.default_rng(5)
    for q in _random_q(ur5, rng, 20)[2::4]:
        T = ur5.fk(q).copy()
        q0 = np.clip(q + rng.normal(0.0, 0.05, 6), ur5.q_min, ur5.q_max)
        sol = solve_ik(ur5, None, (T[:3, 3], T[:3, 2]), q0=q0, tol_pos=1e-6, tol_ang=1e-6)
        assert np.abs(sol[:5] - q[:5]).max() < 1e-4 and sol[5] == pytest.approx(q0[5])


def test_seeds_follow_the_roll_when_the_ik_tracks_it(ur5):
    q = np.array([-0.5, -1.4, 1.6, -1.7, -1.5, 2.0])
    T = ur5.fk(q).copy()
    ik = DiffIK(ur5, None, roll_weight=0.01)
    sol = solve_ik(ur5, None, T, q0=ur5.q_home, ik=ik, tol_pos=1e-6, tol_ang=1e-6)
    assert np.abs(ur5.fk(sol)[:3, 0] - T[:3, 0]).max() < 1e-6


def test_seeds_closer_than_the_margin_are_skipped(ur5):
    import coal
    from robots.collision import DistanceModel
    from robots.scene import Obstacle
    q = np.array([0.3, -1.0, 1.2, -0.8, 1.1, 0.4])
    T = ur5.fk(q).copy()
    target = (T[:3, 3], T[:3, 2])
    nearest = ur5.ik_seeds(target[0], target[1], q)[0]
    ur5.fk(nearest)
    elbow = ur5.data.oMi[3].translation.copy()          # a ball on the nearest solution's elbow
    ball = Obstacle("ball", coal.Sphere(0.02), np.block([[np.eye(3), elbow[:, None]], [np.zeros((1, 3)), 1.0]]))
    dm = DistanceModel(ur5, [ball])
    ik = DiffIK(ur5, None, distance_model=dm, margin=0.005)
    assert dm.distances(nearest).min() < 0
    sol = solve_ik(ur5, None, target, q, ik=ik, tol_pos=1e-6, tol_ang=1e-6)
    assert dm.distances(sol).min() >= 0.005 - 1e-9
    assert np.abs(sol - nearest).max() > 0.1            # another branch (elbow down)
    assert np.linalg.norm(ur5.fk(sol)[:3, 3] - target[0]) < 1e-6


def test_a_q0_already_on_target_is_returned_unchanged(ur5):
    """A move from where the arm is must start there: with the closed-form seeds tried first, a
    solution on the target at q0 was replaced by the nearest closed-form one (another roll), and
    a homing trajectory built on it began with a 2000 rad/s^2 joint jump the safety layer refused."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = ur5.q_min + (ur5.q_max - ur5.q_min) * (0.2 + 0.6 * rng.random(ur5.nq))
        T = ur5.fk(q).copy()
        sol = solve_ik(ur5, None, (T[:3, 3], T[:3, 2]), q, tol_pos=1e-4, tol_ang=np.deg2rad(1.0))
        np.testing.assert_array_equal(sol, q)

"""IREP arm: exact model, rigid surrogate, limits, actuation, parameters."""
import numpy as np
import pinocchio as pin
import pytest

from robots import continuum as cc
from robots.errors import JointLimitError, ModelError
from robots.irep import JOINT_NAMES, IrepParams, IrepRobot, load_irep
from robots.robot import Robot


@pytest.fixture(scope="module")
def robot():
    return load_irep()


def random_qs(robot, n, seed=0):
    """Random joint vectors inside the limits (bending uniform on the discs) + special poses."""
    rng = np.random.default_rng(seed)
    pm = robot.params.phi_max
    qs = []
    for _ in range(n):
        q = rng.uniform(robot.q_min, robot.q_max)
        for j in (2, 4):
            rad, ang = pm * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
            q[j:j + 2] = rad * np.cos(ang), rad * np.sin(ang)
        qs.append(q)
    straight = np.array([0.02, 0.4, 0, 0, 0, 0])
    qs += [straight, straight + [0, 0, 1e-9, 0, 0, -1e-9], straight + [0, 0, 0, 0, 0.9, 0],
           straight + [0, 0, 1e-5, 2e-5, 0, 0], np.array([0.06, -3.0, pm, 0, 0, -pm]), robot.q_home]
    return qs


def fd_pose_jacobian(fk, q, h=1e-6):
    J = np.zeros((6, q.size))
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = h
        Tp, Tm = fk(q + e), fk(q - e)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, i] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return J


def surrogate_tip(robot, q):
    pin.framesForwardKinematics(robot.model, robot.data, robot.pin_q(q))
    return robot.data.oMf[robot.tip_id].homogeneous.copy()


# ------------------------------------------------------------------ interface
def test_loads_as_a_robot(robot):
    assert isinstance(robot, Robot) and isinstance(robot, IrepRobot)
    assert robot.name == "irep" and robot.nq == 6 and robot.joint_names == JOINT_NAMES
    assert robot.servo_rate == 1000.0 and robot.force_cap == 2.0 and robot.tip_radius == 0.002
    np.testing.assert_allclose(robot.q_min, [0.0, -np.pi, -1.4, -1.4, -1.4, -1.4])
    np.testing.assert_allclose(robot.q_max, [0.06, np.pi, 1.4, 1.4, 1.4, 1.4])
    for arr in (robot.v_max, robot.a_max, robot.j_max):
        assert arr.shape == (6,) and np.all(arr > 0)
    assert robot.model.existFrame("tip")
    names = [g.name for g in robot.collision_model.geometryObjects]
    assert "tip_sphere" in names and "shaft" in names
    assert sum(n.startswith("seg") for n in names) == 2 * robot.params.units_per_segment
    caps = [g.geometry for g in robot.collision_model.geometryObjects if g.name.startswith("seg")]
    assert all(c.radius == pytest.approx(0.003) for c in caps)


def test_load_robot_delegates_to_irep():
    from robots.load import load_robot
    r = load_robot("irep")
    assert isinstance(r, IrepRobot)
    np.testing.assert_allclose(r.fk(r.q_home), load_irep().fk(r.q_home))


# ------------------------------------------------------------------ exact model
def test_straight_pose(robot):
    p = robot.params
    for ins, roll in [(0.0, 0.0), (0.037, 1.2)]:
        T = robot.fk(np.array([ins, roll, 0, 0, 0, 0]))
        reach = ins + sum(p.segment_lengths) + p.stub_length
        np.testing.assert_allclose(T[:3, 3], [0, 0, reach], atol=1e-15)
        np.testing.assert_allclose(T[:3, :3], [[np.cos(roll), -np.sin(roll), 0],
                                               [np.sin(roll), np.cos(roll), 0], [0, 0, 1]], atol=1e-15)


def test_exact_fk_is_base_roll_then_the_two_arcs(robot):
    """Independent composition from Simaan's (theta_L, delta) closed form (REFERENCE section 7)."""
    p = robot.params

    def simaan(phi, delta, L):
        tl = np.pi / 2 - phi
        T = np.eye(4)
        T[:3, 3] = L / (tl - np.pi / 2) * np.array([np.cos(delta) * (np.sin(tl) - 1),
                                                    -np.sin(delta) * (np.sin(tl) - 1), -np.cos(tl)])
        T[:3, :3] = pin.rpy.rpyToMatrix(0, 0, -delta) @ pin.rpy.rpyToMatrix(0, phi, 0) @ pin.rpy.rpyToMatrix(0, 0, delta)
        return T

    rng = np.random.default_rng(3)
    for _ in range(50):
        ins, roll = rng.uniform(0, 0.06), rng.uniform(-3, 3)
        (f1, d1), (f2, d2) = rng.uniform([0.01, -3], [1.4, 3], size=(2, 2))
        q = np.array([ins, roll, *cc.psi_to_ab(np.pi / 2 - f1, d1), *cc.psi_to_ab(np.pi / 2 - f2, d2)])
        B = np.eye(4)
        B[:3, :3] = pin.rpy.rpyToMatrix(0, 0, roll)
        B[2, 3] = ins
        S = np.eye(4)
        S[2, 3] = p.stub_length
        T = B @ simaan(f1, d1, p.segment_lengths[0]) @ simaan(f2, d2, p.segment_lengths[1]) @ S
        np.testing.assert_allclose(robot.fk(q), T, atol=1e-14)


@pytest.mark.parametrize("phi", [0.0, 1e-12, 1e-8, 1e-4, 0.0316, 0.0317, 0.8, np.pi - 1e-6, np.pi])
def test_fk_closed_form_matches_pinocchio_at_zero_small_angles_and_pi(robot, phi):
    """fk's inline closed form (kept for the servo tick) against a Pinocchio composition:
    SE3(Rz(roll), insertion) exp6(segment 1 twist) exp6(segment 2 twist) SE3(I, stub), the
    segment twists (v = L e_z, w = (b, a, 0)); bends of phi (0 to pi) in two planes."""
    p = robot.params
    for d1, d2 in [(0.3, -1.2), (2.0, 0.0)]:
        a1, b1, a2, b2 = phi * np.cos(d1), phi * np.sin(d1), 0.7 * phi * np.cos(d2), 0.7 * phi * np.sin(d2)
        q = np.array([0.02, 0.6, a1, b1, a2, b2])
        M = (pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.6])), np.array([0.0, 0.0, 0.02]))
             * pin.exp6(pin.Motion(np.array([0.0, 0.0, p.segment_lengths[0]]), np.array([b1, a1, 0.0])))
             * pin.exp6(pin.Motion(np.array([0.0, 0.0, p.segment_lengths[1]]), np.array([b2, a2, 0.0])))
             * pin.SE3(np.eye(3), np.array([0.0, 0.0, p.stub_length])))
        np.testing.assert_allclose(robot.fk(q), M.homogeneous, atol=1e-15)


def test_surrogate_spherical_joints_are_pin_quaternions(robot):
    """pin_q writes each spherical joint as pin.exp3_quat of its rotation vector: unit, and the
    rotation of (b, a, 0) / 2N at the end joints, / N in between."""
    q = np.array([0.03, 0.2, 0.9, -0.4, -0.3, 1.1])
    x = robot.pin_q(q)
    N = robot.params.units_per_segment
    for j, (a, b) in enumerate([(0.9, -0.4), (-0.3, 1.1)], start=1):
        for k in range(N + 1):
            jm = robot.model.joints[robot.model.getJointId(f"seg{j}_bend{k}")]
            quat = pin.Quaternion(x[jm.idx_q + 3], *x[jm.idx_q:jm.idx_q + 3])   # (w, x, y, z)
            scale = 1.0 / (2 * N) if k in (0, N) else 1.0 / N
            assert quat.norm() == pytest.approx(1.0, abs=1e-15)
            np.testing.assert_allclose(quat.toRotationMatrix(), pin.exp3(scale * np.array([b, a, 0.0])), atol=1e-15)


def test_exact_jacobian_vs_finite_differences(robot):
    for q in random_qs(robot, 40, seed=1):
        np.testing.assert_allclose(robot.jacobian(q), fd_pose_jacobian(robot.fk, q), atol=1e-8)


def test_home_is_slightly_bent_and_points_along_the_port(robot):
    q = robot.q_home
    assert robot.within_limits(q)
    assert np.hypot(q[2], q[3]) > 0.05 and np.hypot(q[4], q[5]) > 0.05
    z = robot.fk(q)[:3, 2]
    assert np.degrees(np.arccos(np.clip(z[2], -1, 1))) < 10.0
    assert np.linalg.matrix_rank(robot.jacobian(q), tol=1e-6) == 6


# ------------------------------------------------------------------ surrogate
def test_surrogate_tip_matches_exact_model(robot):
    worst_p = worst_r = 0.0
    for q in random_qs(robot, 500, seed=2):
        T, Ts = robot.fk(q), surrogate_tip(robot, q)
        worst_p = max(worst_p, np.linalg.norm(T[:3, 3] - Ts[:3, 3]))
        worst_r = max(worst_r, np.linalg.norm(pin.log3(T[:3, :3].T @ Ts[:3, :3])))
    assert worst_p < 1e-4                   # requirement: 0.1 mm
    assert worst_p < 1e-12 and worst_r < 1e-12  # the surrogate is exact on the arc


@pytest.mark.parametrize("units", [1, 2, 7])
def test_surrogate_exact_for_any_unit_count(units):
    r = load_irep(IrepParams(units_per_segment=units, segment_lengths=(0.03, 0.015)))
    for q in random_qs(r, 30, seed=units):
        np.testing.assert_allclose(surrogate_tip(r, q), r.fk(q), atol=1e-12)


def test_pin_q_is_a_valid_configuration(robot):
    for q in random_qs(robot, 20, seed=4):
        qp = robot.pin_q(q)
        assert qp.shape == (robot.model.nq,)
        assert pin.isNormalized(robot.model, qp, 1e-12)


def test_pin_q_jacobian_vs_finite_differences(robot):
    h = 1e-6
    for q in random_qs(robot, 40, seed=5):
        Jfd = np.column_stack([pin.difference(robot.model, robot.pin_q(q - e), robot.pin_q(q + e)) / (2 * h)
                               for e in np.eye(6) * h])
        np.testing.assert_allclose(robot.pin_q_jacobian(q), Jfd, atol=1e-8)


def test_surrogate_chain_rule_jacobian_equals_exact(robot):
    """Pinocchio's surrogate frame Jacobian times d pin_q / d q (the base-class path)."""
    for q in random_qs(robot, 40, seed=6):
        np.testing.assert_allclose(Robot.jacobian(robot, q), robot.jacobian(q), atol=1e-12)


def test_capsules_follow_the_arc(robot):
    """Each link capsule starts on the arc and ends within 0.1 mm of the next arc point."""
    p = robot.params
    N = p.units_per_segment
    rng = np.random.default_rng(8)
    geoms = {g.name: (i, g) for i, g in enumerate(robot.collision_model.geometryObjects)}
    for _ in range(20):
        q = random_qs(robot, 1, seed=int(rng.integers(1 << 30)))[0]
        pin.updateGeometryPlacements(robot.model, robot.data, robot.collision_model,
                                     robot.collision_data, robot.pin_q(q))
        B = robot.fk(np.array([q[0], q[1], 0, 0, 0, 0]))
        B[2, 3] -= sum(p.segment_lengths) + p.stub_length   # segment 1's base disk
        for j, L in ((0, p.segment_lengths[0]), (1, p.segment_lengths[1])):
            ab = q[2 + 2 * j:4 + 2 * j]
            for k in range(N):
                i, g = geoms[f"seg{j + 1}_link{k}"]
                M = robot.collision_data.oMg[i]
                half = g.geometry.halfLength
                start = M.translation - half * M.rotation[:, 2]
                end = M.translation + half * M.rotation[:, 2]
                arc = [(B @ cc.segment_pose(ab * s / L, s))[:3, 3] for s in (k * L / N, (k + 1) * L / N)]
                np.testing.assert_allclose(start, arc[0], atol=1e-12)
                assert np.linalg.norm(end - arc[1]) < 1e-4
            B = B @ cc.segment_pose(ab, L)
        i, g = geoms["tip_sphere"]
        np.testing.assert_allclose(robot.collision_data.oMg[i].translation, robot.fk(q)[:3, 3], atol=1e-12)


# ------------------------------------------------------------------ limits
def test_config_constraints_linearise_the_bending_discs(robot):
    pm = robot.params.phi_max
    G, h = robot.config_constraints(np.array([0.02, 0, 0, 0, 0, 0]))
    assert G.shape == (2, 6) and h.shape == (2,)
    np.testing.assert_allclose(G, 0.0)
    np.testing.assert_allclose(h, pm / 2)
    q = np.array([0.02, 0.1, pm * np.cos(0.3), pm * np.sin(0.3), 0.2, -0.1])
    G, h = robot.config_constraints(q)
    assert np.linalg.norm(G[0]) == pytest.approx(1.0) and h[0] == pytest.approx(0.0, abs=1e-15)
    # first-order agreement with g(q) = (pm^2 - a^2 - b^2) / (2 pm) >= 0
    rng = np.random.default_rng(9)
    for _ in range(20):
        q = random_qs(robot, 1, seed=int(rng.integers(1 << 30)))[0]
        dq = rng.normal(size=6) * 1e-4
        G, h = robot.config_constraints(q)
        g_new = np.array([(pm ** 2 - q[2:4] @ q[2:4] - 2 * q[2:4] @ dq[2:4] - dq[2:4] @ dq[2:4]) / (2 * pm),
                          (pm ** 2 - q[4:6] @ q[4:6] - 2 * q[4:6] @ dq[4:6] - dq[4:6] @ dq[4:6]) / (2 * pm)])
        quad_term = np.array([dq[2:4] @ dq[2:4], dq[4:6] @ dq[4:6]]) / (2 * pm)
        np.testing.assert_allclose(h - G @ dq - quad_term, g_new, atol=1e-15)


def test_within_limits_uses_the_disc(robot):
    pm = robot.params.phi_max
    corner = np.array([0.02, 0.0, pm, pm, 0.0, 0.0])       # inside the box, outside the disc
    assert np.all(corner <= robot.q_max) and not robot.within_limits(corner)
    assert robot.within_limits(np.array([0.02, 0.0, pm / np.sqrt(2), pm / np.sqrt(2), 0, 0]))
    assert not robot.within_limits(np.array([0.07, 0, 0, 0, 0, 0]))


# ------------------------------------------------------------------ actuation
def test_backbone_mapping(robot):
    A = robot.backbone_jacobian()
    assert A.shape == (8, 6)
    np.testing.assert_allclose(A[:, :2], 0.0)             # insertion / roll move no backbone
    np.testing.assert_allclose(A[:4, 4:], 0.0)            # block lower-triangular
    np.testing.assert_allclose(A[4:, 2:4], A[4:, 4:])     # segment 2 backbones route through segment 1
    q = np.array([0.03, 0.5, 0.4, -0.7, 0.9, 0.3])
    d = robot.backbone_displacements(q)
    np.testing.assert_allclose(d, A @ q, atol=1e-18)
    assert abs(d[:4].sum()) < 1e-17 and abs(d[4:].sum()) < 1e-17
    r, sig2 = robot.params.pitch_radius, cc.backbone_angles(4, np.pi / 4)
    np.testing.assert_allclose(d[4:], -r * ((q[2] + q[4]) * np.cos(sig2) - (q[3] + q[5]) * np.sin(sig2)))


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kwargs, match", [
    ({"segment_lengths": (0.025, -0.02)}, "segment_lengths"),
    ({"segment_lengths": (0.025,)}, "segment_lengths"),
    ({"pitch_radius": 0.004}, "pitch_radius"),
    ({"pitch_radius": 0.0}, "pitch_radius"),
    ({"phi_max": 4.0}, "phi_max"),
    ({"phi_max": -1.0}, "phi_max"),
    ({"n_backbones": 2}, "n_backbones"),
    ({"units_per_segment": 0}, "units_per_segment"),
    ({"insertion_range": (0.06, 0.0)}, "insertion_range"),
    ({"v_max": (1, 1, 1, 1, 0, 1)}, "v_max"),
    ({"a_max": (1, 1, 1)}, "a_max"),
    ({"q_home": (0.1, 0, 0, 0, 0, 0)}, "q_home"),
    ({"q_home": (0.03, 0, 1.2, 1.2, 0, 0)}, "q_home"),
    ({"tip_radius": float("nan")}, "tip_radius"),
    ({"stub_length": -0.001}, "stub_length"),
])
def test_bad_params_raise_model_error(kwargs, match):
    with pytest.raises(ModelError, match=match):
        IrepParams(**kwargs)


def test_bad_inputs(robot):
    with pytest.raises(ModelError, match="IrepParams"):
        load_irep({"phi_max": 1.0})
    for bad in (np.zeros(5), np.array([0, 0, np.nan, 0, 0, 0])):
        for fn in (robot.fk, robot.jacobian, robot.pin_q, robot.pin_q_jacobian, robot.config_constraints):
            with pytest.raises(JointLimitError, match="6 finite numbers"):
                fn(bad)

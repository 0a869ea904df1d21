"""dVRK PSM model: FK vs an independent modified-DH computation, RCM invariant, Jacobian, bad URDFs."""
import numpy as np
import pinocchio as pin
import pytest

from robots.dvrk_psm import JOINT_NAMES, URDF_PATH, load_dvrk_psm, urdf_from_modified_dh
from robots.errors import ModelError
from robots.load import load_robot

# REFERENCE section 5, typed in again here (independent of robots/dvrk_psm.py):
# (alpha, a, theta, d, type, offset)
TABLE = [
    (np.pi / 2, 0.0, 0.0, 0.0, "R", np.pi / 2),
    (-np.pi / 2, 0.0, 0.0, 0.0, "R", -np.pi / 2),
    (np.pi / 2, 0.0, 0.0, 0.0, "P", -0.4318),
    (0.0, 0.0, 0.0, 0.4162, "R", 0.0),
    (-np.pi / 2, 0.0, 0.0, 0.0, "R", -np.pi / 2),
    (-np.pi / 2, 0.0091, 0.0, 0.0, "R", -np.pi / 2),
]
LIMITS = np.array([[-1.588, 1.588], [-0.925, 0.925], [0.0, 0.240],
                   [-4.538, 4.538], [-1.396, 1.396], [-1.396, 1.396]])
T_TOOLTIP = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0102], [-1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0]])


def mdh(alpha, a, theta, d):
    """Craig: RotX(alpha) TransX(a) RotZ(theta) TransZ(d), written out element by element."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


def dh_frames(q):
    Ts, T = [], np.eye(4)
    for qi, (alpha, a, theta, d, kind, off) in zip(q, TABLE):
        T = T @ (mdh(alpha, a, qi + off, d) if kind == "R" else mdh(alpha, a, theta, qi + off))
        Ts.append(T)
    return Ts


def dh_tip(q, r):
    Tz = np.eye(4)
    Tz[2, 3] = r
    return dh_frames(q)[-1] @ T_TOOLTIP @ Tz


@pytest.fixture(scope="module")
def psm():
    return load_robot("dvrk_psm")


def random_q(rng, n):
    return rng.uniform(LIMITS[:, 0], LIMITS[:, 1], size=(n, 6))


def test_joint_order_limits_and_rates(psm):
    assert psm.joint_names == JOINT_NAMES
    assert tuple(psm.model.names[1:]) == JOINT_NAMES
    np.testing.assert_array_equal(psm.q_min, LIMITS[:, 0])
    np.testing.assert_array_equal(psm.q_max, LIMITS[:, 1])
    assert psm.model.joints[3].shortname() == "JointModelPZ"     # insertion is prismatic, metres
    assert psm.servo_rate == 1000.0 and psm.force_cap == 3.0 and psm.tip_radius == pytest.approx(0.0025)
    assert psm.within_limits(psm.q_home)


def test_fk_matches_modified_dh_at_1000_random_configurations(psm):
    rng = np.random.default_rng(0)
    fid6 = psm.model.getFrameId("psm_wrist_yaw_link")
    fid_tt = psm.model.getFrameId("tool_tip")
    for q in random_q(rng, 1000):
        T = psm.fk(q)
        ref = dh_tip(q, psm.tip_radius)
        assert np.max(np.abs(T[:3, 3] - ref[:3, 3])) < 1e-9
        assert np.max(np.abs(T[:3, :3] - ref[:3, :3])) < 1e-9
        # intermediate frames too: DH frame 6 and the dVRK's own tool-tip frame
        np.testing.assert_allclose(psm.data.oMf[fid6].homogeneous, dh_frames(q)[-1], atol=1e-9)
        np.testing.assert_allclose(psm.data.oMf[fid_tt].homogeneous, dh_frames(q)[-1] @ T_TOOLTIP, atol=1e-9)


def test_every_dh_frame_matches(psm):
    rng = np.random.default_rng(1)
    for q in random_q(rng, 50):
        pin.forwardKinematics(psm.model, psm.data, q)
        for i, T in enumerate(dh_frames(q)):
            np.testing.assert_allclose(psm.data.oMi[i + 1].homogeneous, T, atol=1e-12)


def test_tip_is_past_the_jaws_along_tool_z(psm):
    rng = np.random.default_rng(2)
    for q in random_q(rng, 20):
        T = psm.fk(q)
        yaw_axis_origin = dh_frames(q)[-1][:3, 3]
        # 10.2 mm jaws plus the sphere radius, along the tool axis
        np.testing.assert_allclose(T[:3, 3] - yaw_axis_origin, (0.0102 + psm.tip_radius) * T[:3, 2], atol=1e-12)


def test_shaft_axis_passes_through_the_rcm(psm):
    rng = np.random.default_rng(3)
    j3, j4 = psm.model.getJointId("outer_insertion"), psm.model.getJointId("outer_roll")
    ishaft = psm.collision_model.getGeometryId("shaft")
    gd = pin.GeometryData(psm.collision_model)
    for q in random_q(rng, 1000):
        pin.forwardKinematics(psm.model, psm.data, q)
        a = psm.data.oMi[j3].translation
        b = psm.data.oMi[j4].translation
        u = (b - a) / np.linalg.norm(b - a)
        dist = np.linalg.norm(np.cross(-a, u))          # origin (RCM) to the line a + s u
        assert dist < 1e-9
        # the collision capsule lies on the same line
        pin.updateGeometryPlacements(psm.model, psm.data, psm.collision_model, gd)
        M = gd.oMg[ishaft]
        assert np.linalg.norm(np.cross(M.translation, M.rotation[:, 2])) < 1e-9
        assert np.linalg.norm(np.cross(M.rotation[:, 2], u)) < 1e-9


def test_insertion_moves_the_wrist_along_the_shaft(psm):
    q = np.array([0.3, -0.2, 0.10, 0.5, 0.0, 0.0])
    q2 = q.copy()
    q2[2] += 0.01
    pin.forwardKinematics(psm.model, psm.data, q)
    w1 = psm.data.oMi[4].translation.copy()
    pin.forwardKinematics(psm.model, psm.data, q2)
    w2 = psm.data.oMi[4].translation.copy()
    assert np.linalg.norm(w2) - np.linalg.norm(w1) == pytest.approx(0.01, abs=1e-12)
    assert np.linalg.norm(w1) == pytest.approx(abs(0.10 - 0.4318 + 0.4162), abs=1e-12)


def test_jacobian_matches_finite_differences(psm):
    rng = np.random.default_rng(4)
    h = 1e-6
    for q in random_q(rng, 30):
        J = psm.jacobian(q)
        T0 = psm.fk(q).copy()
        Jfd = np.zeros((6, 6))
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            Tp, Tm = psm.fk(q + dq).copy(), psm.fk(q - dq).copy()
            Jfd[:3, k] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            Jfd[3:, k] = (pin.log3(Tp[:3, :3] @ T0[:3, :3].T) - pin.log3(Tm[:3, :3] @ T0[:3, :3].T)) / (2 * h)
        np.testing.assert_allclose(J, Jfd, atol=1e-6)


def test_committed_urdf_is_the_generated_one():
    assert URDF_PATH.read_text() == urdf_from_modified_dh()


def test_home_points_down_above_the_organ(psm):
    T = psm.fk(psm.q_home)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0, 0, -0.115], atol=1e-9)


@pytest.mark.parametrize("mutation, cause", [
    (lambda s: s.replace("</robot>", ""), "not well-formed XML"),
    (lambda s: s.replace('<parent link="psm_pitch_link"/>', '<parent link="nowhere"/>'), "unknown <parent> link"),
    (lambda s: s.replace('lower="0" upper="0.23999999999999999"', 'upper="0.24"'), "no <limit"),
    (lambda s: s.replace('xyz="0 0.43180000000000002 0"', 'xyz="0 abc 0"'), "not numeric"),
    (lambda s: s.replace('lower="0" upper="0.23999999999999999"', 'lower="0.3" upper="0.2"'), "lower limit"),
    (lambda s: s.replace("outer_roll", "roll_renamed"), "expected the PSM chain"),
])
def test_malformed_urdf_raises_model_error_naming_file_and_cause(tmp_path, mutation, cause):
    bad = tmp_path / "bad_psm.urdf"
    bad.write_text(mutation(URDF_PATH.read_text()))
    with pytest.raises(ModelError) as err:
        load_dvrk_psm(urdf_path=bad)
    assert str(bad) in str(err.value)
    assert cause in str(err.value)


def test_missing_urdf_and_bad_tip_radius(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        load_dvrk_psm(urdf_path=tmp_path / "nope.urdf")
    with pytest.raises(ModelError, match="tip_radius"):
        load_dvrk_psm(tip_radius=-1.0)


def test_tip_radius_is_configurable():
    r = load_dvrk_psm(tip_radius=0.004)
    q = np.array([0.1, 0.2, 0.15, 0.3, 0.4, -0.5])
    np.testing.assert_allclose(r.fk(q), dh_tip(q, 0.004), atol=1e-9)
    g = r.collision_model.geometryObjects[r.collision_model.getGeometryId("tip_sphere")]
    assert g.geometry.radius == pytest.approx(0.004)


def test_load_robot_passes_options():
    assert load_robot("dvrk_psm", tip_radius=0.003).tip_radius == 0.003
    with pytest.raises(TypeError):
        load_robot("dvrk_psm", no_such_option=1)

"""UR5 model: FK vs standard DH, the palpation tool offset, the Jacobian, limits, geometry, errors.

Fixed frame transforms (determined once, stated here): the model's world is the
UR base frame `base` = DH frame 0, which is the URDF root `base_link` rotated by
Rz(pi); with that re-rooting the URDF's `tool0` equals DH frame 6 exactly
(identity), and `tip` = tool0 * Tz(0.04 + 0.12).
"""
import numpy as np
import pinocchio as pin
import pytest

from robots.errors import ModelError
from robots.load import load_robot
from robots.ur5 import JOINT_NAMES, PalpationTool, load_ur5, ur5_urdf_path

D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]


def dh_fk(q):
    """Standard DH: RotZ(theta) TransZ(d) TransX(a) RotX(alpha), frame 6 in frame 0."""
    T = np.eye(4)
    for i in range(6):
        ct, st, ca, sa = np.cos(q[i]), np.sin(q[i]), np.cos(ALPHA[i]), np.sin(ALPHA[i])
        T = T @ np.array([[ct, -st * ca, st * sa, A[i] * ct],
                          [st, ct * ca, -ct * sa, A[i] * st],
                          [0.0, sa, ca, D[i]],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def tool_offset(length):
    T = np.eye(4)
    T[2, 3] = length
    return T


def test_urdf_found_through_package_metadata():
    p = ur5_urdf_path()
    assert p.is_file() and p.name == "ur5_robot.urdf" and "example-robot-data" in str(p)


def test_fk_matches_standard_dh_at_1000_random_configurations(ur5):
    rng = np.random.default_rng(0)
    fid_tool0 = ur5.model.getFrameId("tool0")
    for q in rng.uniform(ur5.q_min, ur5.q_max, size=(1000, 6)):
        T = ur5.fk(q)
        ref_tool0 = dh_fk(q)
        np.testing.assert_allclose(ur5.data.oMf[fid_tool0].homogeneous, ref_tool0, atol=1e-9, rtol=0)
        ref_tip = ref_tool0 @ tool_offset(0.16)
        assert np.max(np.abs(T[:3, 3] - ref_tip[:3, 3])) < 1e-9
        assert np.max(np.abs(T[:3, :3] - ref_tip[:3, :3])) < 1e-9


def test_base_frame_is_urdf_base_link_rotated_by_pi(ur5):
    # The URDF's own "base" frame is the model's world; base_link is Rz(pi) from it.
    fb = ur5.model.getFrameId("base")
    fbl = ur5.model.getFrameId("base_link")
    pin.framesForwardKinematics(ur5.model, ur5.data, np.zeros(6))
    np.testing.assert_allclose(ur5.data.oMf[fb].homogeneous, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(ur5.data.oMf[fbl].rotation, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_tool_offset_and_configurable_tip():
    tool = PalpationTool(rod_length=0.15, tip_radius=0.005)
    r = load_ur5(tool=tool)
    q = np.array([0.3, -1.2, 1.4, -1.0, 1.2, 0.5])
    np.testing.assert_allclose(r.fk(q), dh_fk(q) @ tool_offset(0.04 + 0.15), atol=1e-12)
    assert r.tip_radius == 0.005
    sph = r.collision_model.geometryObjects[r.collision_model.getGeometryId("tip_sphere")]
    assert sph.geometry.radius == 0.005
    # the sphere geometry is centred on the tip frame
    gd = pin.GeometryData(r.collision_model)
    pin.updateGeometryPlacements(r.model, r.data, r.collision_model, gd, q)
    np.testing.assert_allclose(gd.oMg[r.collision_model.getGeometryId("tip_sphere")].translation,
                               r.fk(q)[:3, 3], atol=1e-12)


def test_jacobian_matches_finite_differences(ur5):
    rng = np.random.default_rng(1)
    h = 1e-6
    for q in rng.uniform(-3, 0, size=(30, 6)):
        J = ur5.jacobian(q)
        T0 = ur5.fk(q).copy()
        Jfd = np.zeros((6, 6))
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            Tp, Tm = ur5.fk(q + dq).copy(), ur5.fk(q - dq).copy()
            Jfd[:3, k] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            Jfd[3:, k] = (pin.log3(Tp[:3, :3] @ T0[:3, :3].T) - pin.log3(Tm[:3, :3] @ T0[:3, :3].T)) / (2 * h)
        np.testing.assert_allclose(J, Jfd, atol=1e-6)


def test_limits_rates_and_home(ur5):
    assert ur5.joint_names == JOINT_NAMES and ur5.nq == 6
    assert np.all(ur5.q_min >= -2 * np.pi) and np.all(ur5.q_max <= 2 * np.pi)
    assert np.all(ur5.v_max <= 3.15) and np.all(ur5.a_max > 0) and np.all(ur5.j_max > 0)
    assert ur5.servo_rate == 500.0 and ur5.force_cap == 10.0 and ur5.tip_radius == 0.003
    assert ur5.within_limits(ur5.q_home)
    T = ur5.fk(ur5.q_home)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-7)          # tool pointing down
    np.testing.assert_allclose(T[:3, 3], [-0.45, 0.0, 0.12], atol=1e-7)  # 0.10 m above the organ centre


def test_collision_geometry_is_primitive_and_named(ur5):
    import coal
    names = [g.name for g in ur5.collision_model.geometryObjects]
    for link in ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
                 "wrist_3_link", "ft_sensor", "tool_rod", "tip_sphere"):
        assert link in names
    for g in ur5.collision_model.geometryObjects:
        assert isinstance(g.geometry, (coal.Capsule, coal.Sphere, coal.Cylinder, coal.ConvexBase)), g.name
        if isinstance(g.geometry, coal.ConvexBase):
            assert g.geometry.num_points <= 64, g.name      # a small polytope, not a mesh


def test_link_capsules_cover_the_joint_origins(ur5):
    """Each DH joint position lies inside (or within 1 cm of) some link capsule at random q."""
    rng = np.random.default_rng(2)
    gm = ur5.collision_model
    gd = pin.GeometryData(gm)
    for q in rng.uniform(ur5.q_min, ur5.q_max, size=(20, 6)):
        pin.updateGeometryPlacements(ur5.model, ur5.data, gm, gd, q)
        for j in range(2, 7):
            p = ur5.data.oMi[j].translation
            best = np.inf
            for g, M in zip(gm.geometryObjects, gd.oMg):
                if hasattr(g.geometry, "halfLength") and g.geometry.__class__.__name__ == "Capsule":
                    loc = M.actInv(p)
                    zc = np.clip(loc[2], -g.geometry.halfLength, g.geometry.halfLength)
                    best = min(best, np.linalg.norm(loc - [0, 0, zc]) - g.geometry.radius)
            assert best < 0.01


def test_bad_tool_and_bad_urdf(tmp_path):
    with pytest.raises(ModelError, match="positive"):
        PalpationTool(rod_length=-0.1)
    bad = tmp_path / "ur5_bad.urdf"
    bad.write_text(ur5_urdf_path().read_text().replace('lower="-3.14159265359"', 'lower="x"'))
    with pytest.raises(ModelError) as err:
        load_ur5(urdf_path=bad)
    assert str(bad) in str(err.value) and "elbow_joint" in str(err.value)


def test_unknown_robot_name_lists_known_names():
    with pytest.raises(ModelError, match="ur5, dvrk_psm, irep"):
        load_robot("ur10")

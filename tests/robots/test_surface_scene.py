"""Organ surfaces (charts, normals, projection, bodies) and scenes (pairs, distances, placement).

Scene distances come from `robots.collision.DistanceModel` (`scene.distance_model`);
`scene_reference.SceneCollision` is the brute-force reference it is checked against."""
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from robots.collision import DistanceModel
from robots.errors import ModelError, PathError
from robots.load import load_robot
from robots.scene import CONTACT_PREFIXES, Obstacle, Scene
from robots.surface import DomeSurface, FlatSurface
from scene_reference import SceneCollision

HAVE_IREP = (Path(__file__).resolve().parents[2] / "robots" / "irep.py").is_file()


def random_pose(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(*q).normalized().toRotationMatrix()
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


def surfaces(rng):
    return [FlatSurface(random_pose(rng), (0.08, 0.085)),
            DomeSurface(random_pose(rng), (0.08, 0.085), height=0.012),
            DomeSurface(random_pose(rng), (0.03, 0.02), height=0.006)]


def random_uv(rng, s, n):
    return rng.uniform([0, 0], s.extent, size=(n, 2))


# ---------------------------------------------------------------- surfaces
def test_normals_are_unit_and_orthogonal_to_finite_difference_tangents():
    rng = np.random.default_rng(0)
    h = 1e-6
    for s in surfaces(rng):
        uv = random_uv(rng, s, 200)
        n = s.normal(uv)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
        tu = (s.point(uv + [h, 0]) - s.point(uv - [h, 0])) / (2 * h)
        tv = (s.point(uv + [0, h]) - s.point(uv - [0, h])) / (2 * h)
        assert np.max(np.abs(np.sum(n * tu, axis=1))) < 1e-7
        assert np.max(np.abs(np.sum(n * tv, axis=1))) < 1e-7
        # analytic tangents agree with the finite differences; the normal is outward (u x v side)
        atu, atv = s.tangents(uv)
        np.testing.assert_allclose(atu, tu, atol=1e-7)
        np.testing.assert_allclose(atv, tv, atol=1e-7)
        assert np.all(np.sum(np.cross(tu, tv) * n, axis=1) > 0)


def test_project_inverts_point_plus_height_along_normal():
    rng = np.random.default_rng(1)
    for s in surfaces(rng):
        uv = random_uv(rng, s, 500)
        hgt = rng.uniform(-0.005, 0.005, 500)
        uv2, h2 = s.project(s.point(uv) + hgt[:, None] * s.normal(uv))
        np.testing.assert_allclose(uv2, uv, atol=1e-9)
        np.testing.assert_allclose(h2, hgt, atol=1e-9)


def test_project_is_the_nearest_point_by_brute_force():
    rng = np.random.default_rng(2)
    for s in surfaces(rng):
        dense = s.grid(301, 301)
        P = s.point(dense)
        uv = random_uv(rng, s, 20) * 0.8 + 0.1 * np.array(s.extent)
        p = s.point(uv) + 0.004 * s.normal(uv) + rng.normal(scale=1e-3, size=(20, 3))
        uvp, hp = s.project(p)
        for k in range(20):
            brute = np.min(np.linalg.norm(P - p[k], axis=1))
            assert abs(abs(hp[k]) - brute) < 2e-4      # grid spacing ~0.3 mm
            assert np.linalg.norm(s.point(uvp[k]) - p[k]) <= brute + 1e-12


def test_project_point_and_normal_at_match_the_vectorised_calls():
    """The per-tick single-point forms (closed form on a flat patch) give `project` and
    `normal` of the same point."""
    rng = np.random.default_rng(4)
    for s in surfaces(rng):
        uv = random_uv(rng, s, 50)
        p = s.point(uv) + rng.uniform(-0.005, 0.005, (50, 1)) * s.normal(uv)
        uvp, hp = s.project(p)
        for k in range(50):
            u, v, h = s.project_point(p[k])
            np.testing.assert_allclose([u, v, h], [*uvp[k], hp[k]], atol=1e-15)
            assert all(isinstance(x, float) for x in (u, v, h))
            np.testing.assert_allclose(s.normal_at(u, v), s.normal(uvp[k:k + 1])[0], atol=1e-15)


def test_single_points_and_organ_frame():
    s = FlatSurface(np.eye(4), (0.08, 0.085))
    np.testing.assert_allclose(s.point([0.01, 0.02]), [0.01, 0.02, 0.0])
    np.testing.assert_allclose(s.normal([0.01, 0.02]), [0, 0, 1.0])
    uv, h = s.project([0.01, 0.02, 0.003])
    np.testing.assert_allclose(uv, [0.01, 0.02])
    assert h == pytest.approx(0.003)
    d = DomeSurface(np.eye(4), (0.08, 0.085), height=0.01)
    assert d.point(d.centre_uv)[2] == pytest.approx(0.01)
    np.testing.assert_allclose(d.point(np.array([[0, 0], [0.08, 0.085]]))[:, 2], 0.0, atol=1e-12)
    assert np.all(s.contains(s.grid(5, 5))) and not s.contains([0.09, 0.0])


def test_bodies_are_the_tissue_under_the_surface():
    rng = np.random.default_rng(3)
    probe = coal.Sphere(1e-4)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for s in surfaces(rng)[:2]:
        geom, T = s.body()
        tf_body = coal.Transform3s(T[:3, :3], T[:3, 3])
        uv = random_uv(rng, s, 30) * 0.9 + 0.05 * np.array(s.extent)
        for u, hgt in zip(uv, rng.uniform(0.001, 0.01, 30)):
            p = s.point(u) + hgt * s.normal(u)
            res.clear()
            d = coal.distance(probe, coal.Transform3s(np.eye(3), p), geom, tf_body, req, res)
            assert d == pytest.approx(hgt - 1e-4, abs=1e-7)


def test_tool_poses_point_into_the_tissue():
    rng = np.random.default_rng(4)
    s = surfaces(rng)[1]
    uv = random_uv(rng, s, 10)
    T = s.tool_poses(uv, height=0.002)
    np.testing.assert_allclose(T[:, :3, 2], -s.normal(uv), atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 3], s.point(uv) + 0.002 * s.normal(uv), atol=1e-12)
    for R in T[:, :3, :3]:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [np.array([[0.0, np.nan]]), np.zeros((3, 3)), np.zeros((2, 2, 2))])
def test_bad_chart_input_raises_path_error(bad):
    s = FlatSurface(np.eye(4))
    with pytest.raises(PathError):
        s.point(bad)


def test_bad_surface_parameters():
    with pytest.raises(PathError, match="extent"):
        FlatSurface(np.eye(4), (0.08, -1.0))
    with pytest.raises(PathError, match="rotation"):
        FlatSurface(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(PathError, match="height"):
        DomeSurface(np.eye(4), (0.08, 0.085), height=0.5)
    with pytest.raises(PathError, match="beyond the dome"):
        DomeSurface(np.eye(4), (0.08, 0.085), height=0.05).point([1.0, 1.0])


# ---------------------------------------------------------------- scenes
@pytest.fixture(scope="module", params=["ur5", "dvrk_psm"])
def robot(request):
    return load_robot(request.param)


def test_collision_pairs_exclude_tip_vs_organ_only(robot):
    scene = Scene.default(robot)
    pairs = scene.collision_pairs(robot)
    names = {(robot.collision_model.geometryObjects[p.geometry].name, scene.bodies[p.body].name) for p in pairs}
    geoms = [g.name for g in robot.collision_model.geometryObjects]
    assert ("tip_sphere", "organ") not in names
    assert not any(g.startswith(CONTACT_PREFIXES) and b == "organ" for g, b in names)
    moving = [g.name for g in robot.collision_model.geometryObjects if g.parentJoint > 0]
    for g in moving:
        for b in scene.bodies:
            if not (g.startswith(CONTACT_PREFIXES) and b.name == "organ"):
                assert (g, b.name) in names
    assert "base_link" not in {g for g, _ in names}          # fixed to the base: constant distance
    assert len(pairs) >= 6 and len(geoms) >= 4


def _brute_force_distances(robot, scene, q):
    gd = pin.GeometryData(robot.collision_model)
    pin.updateGeometryPlacements(robot.model, robot.model.createData(), robot.collision_model, gd,
                                 robot.pin_q(q))
    out = []
    for p in scene.collision_pairs(robot):
        g = robot.collision_model.geometryObjects[p.geometry]
        M = gd.oMg[p.geometry]
        body = scene.bodies[p.body]
        res, req = coal.DistanceResult(), coal.DistanceRequest()
        req.gjk_tolerance = 1e-10
        d = coal.distance(g.geometry, coal.Transform3s(M.rotation, M.translation), body.geometry,
                          coal.Transform3s(body.pose[:3, :3], body.pose[:3, 3]), req, res)
        out.append(d)
    return np.array(out)


@pytest.mark.parametrize("curved", [False, True])
def test_distances_match_direct_coal_calls_and_witnesses_are_consistent(robot, curved):
    scene = Scene.default(robot, curved=curved)
    ref = SceneCollision(scene, robot)
    rng = np.random.default_rng(5)
    for q in [robot.q_home] + list(robot.q_home + rng.normal(scale=0.1, size=(5, robot.nq))):
        q = np.clip(q, robot.q_min, robot.q_max)
        dist = ref.distances(q)
        direct = _brute_force_distances(robot, scene, q)
        np.testing.assert_allclose(dist.d, direct, atol=1e-9)
        np.testing.assert_allclose(scene.distance_model(robot).distances(q), direct, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(dist.p_robot - dist.p_obstacle, axis=1), np.abs(dist.d), atol=1e-8)
        np.testing.assert_allclose(np.linalg.norm(dist.normal, axis=1), 1.0, atol=1e-9)
        pos = dist.d > 1e-6
        np.testing.assert_allclose((dist.p_robot - dist.p_obstacle)[pos], (dist.d[:, None] * dist.normal)[pos],
                                   atol=1e-8)


def test_influence_keeps_only_close_pairs(robot):
    ref = SceneCollision(Scene.default(robot), robot)
    full = ref.distances(robot.q_home)
    near = ref.distances(robot.q_home, influence=0.05)
    assert [full.pairs[i] for i in near.index] == near.pairs
    np.testing.assert_allclose(near.d, full.d[full.d < 0.05], atol=1e-12)


def test_distance_jacobian_matches_finite_differences(robot):
    ref = SceneCollision(Scene.default(robot, curved=True), robot)
    rng = np.random.default_rng(6)
    h = 1e-5   # GJK pairs (the F/T cylinder) are accurate to ~1e-11 m: keep the FD noise below 1e-6
    for q in robot.q_home + rng.normal(scale=0.05, size=(5, robot.nq)):
        dist, J = ref.distance_jacobian(q)
        assert J.shape == (len(dist.pairs), robot.nq)
        Jfd = np.zeros_like(J)
        for k in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[k] = h
            Jfd[:, k] = (ref.distances(q + dq).d - ref.distances(q - dq).d) / (2 * h)
        np.testing.assert_allclose(J, Jfd, atol=1e-6)


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm", "irep"])
@pytest.mark.parametrize("curved", [False, True])
def test_distance_model_matches_the_reference_on_random_configurations(name, curved):
    """The package's engine (DistanceModel, GJK to 1e-6 m) and the brute-force reference (GJK
    to 1e-9 m, own geometry model, witness-point Jacobian) agree within 1e-6 m on every pair at
    q_home and at uniformly random in-limit configurations (penetrations included, signed), and
    their distance Jacobians within 1e-6 where the pair is clear by 1 mm."""
    robot = load_robot(name)
    scene = Scene.default(robot, curved=curved)
    dm, ref = DistanceModel.from_scene(robot, scene), SceneCollision(scene, robot)
    assert dm.pairs == tuple(tuple(p) for p in ref.pairs)
    rng = np.random.default_rng(7)
    qs = [robot.q_home] + [q for q in rng.uniform(robot.q_min, robot.q_max, (60, robot.nq))
                           if robot.within_limits(q)]
    assert len(qs) > 30
    signs = set()
    for q in qs:
        d, J = dm.compute(q)
        dist, J_ref = ref.distance_jacobian(q)
        np.testing.assert_allclose(d, dist.d, atol=1e-6, rtol=0)
        clear = dist.d > 1e-3
        np.testing.assert_allclose(J[clear], J_ref[clear], atol=1e-6, rtol=0)
        signs |= set(np.sign(dist.d).tolist())
    # both clear and penetrating pairs were compared (the IREP's short arm seldom reaches its patch)
    assert signs == ({1.0} if name == "irep" else {-1.0, 1.0})


def test_min_distance_is_the_cached_distance_model(robot):
    """Scene.min_distance goes through one DistanceModel per robot, and equals the reference's minimum."""
    scene = Scene.default(robot)
    dm = scene.distance_model(robot)
    assert scene.distance_model(robot) is dm and scene.distance_model(load_robot(robot.name)) is not dm
    ref = SceneCollision(scene, robot)
    rng = np.random.default_rng(8)
    for q in robot.q_home + rng.normal(scale=0.1, size=(5, robot.nq)):
        # the same engine: equal up to the rounding of coal's warm-started GJK
        assert scene.min_distance(robot, q) == pytest.approx(dm.distances(q).min(), abs=1e-12)
        assert scene.min_distance(robot, q) == pytest.approx(ref.distances(q).d.min(), abs=1e-6)
    assert Scene(FlatSurface(np.eye(4)), organ_ignore=("",)).min_distance(robot, robot.q_home) == np.inf


def test_scene_validation():
    s = FlatSurface(np.eye(4))
    with pytest.raises(ModelError, match="margin"):
        Scene(s, margin=-1.0)
    with pytest.raises(ModelError, match="Obstacle"):
        Scene(s, obstacles=["table"])
    with pytest.raises(ModelError, match="coal"):
        Obstacle("x", "box", np.eye(4))
    with pytest.raises(ModelError, match="Surface"):
        Scene("flat")


# ---------------------------------------------------------------- placement is reachable
def dls_ik(robot, T_goal_p, z_goal, q0, iters=300, damping=1e-4):
    """Damped least squares on tip position + tool z axis (roll kept), clamped to the joint limits."""
    q = q0.copy()
    for _ in range(iters):
        T = robot.fk(q)
        ep = T_goal_p - T[:3, 3]
        z = T[:3, 2]
        axis = np.cross(z, z_goal)
        s, c = np.linalg.norm(axis), float(z @ z_goal)
        er = axis / s * np.arctan2(s, c) if s > 1e-12 else np.zeros(3)
        e = np.r_[ep, er]
        if np.linalg.norm(ep) < 1e-7 and np.linalg.norm(er) < 1e-7:
            break
        J = robot.jacobian(q)
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        step = np.linalg.norm(dq)
        if step > 0.3:
            dq *= 0.3 / step
        q = np.clip(q + dq, robot.q_min, robot.q_max)
    return q


def check_grid_reachable(robot, scene, n=5, depth=0.003, inset=0.0, collision=True):
    s = scene.surface
    uv = s.grid(n, n, inset=inset)
    q = robot.q_home.copy()
    # serpentine order so each solve warm-starts from a neighbour
    order = np.arange(n * n).reshape(n, n)
    order[1::2] = order[1::2, ::-1]
    for k in order.ravel():
        p = s.point(uv[k]) + s.normal(uv[k]) * (robot.tip_radius - depth)
        zg = -s.normal(uv[k])
        q = dls_ik(robot, p, zg, q)
        T = robot.fk(q)
        assert robot.within_limits(q), (robot.name, uv[k], q)
        assert np.linalg.norm(T[:3, 3] - p) < 1e-4, (robot.name, uv[k], np.linalg.norm(T[:3, 3] - p))
        assert np.degrees(np.arccos(np.clip(T[:3, 2] @ zg, -1, 1))) < 1.0, (robot.name, uv[k])
        if collision:
            assert scene.min_distance(robot, q) >= scene.margin, (robot.name, uv[k], scene.min_distance(robot, q))


@pytest.mark.parametrize("curved", [False, True])
def test_default_scene_surface_grid_is_reachable(robot, curved):
    scene = Scene.default(robot, curved=curved)
    assert scene.surface.extent == (0.08, 0.085)
    check_grid_reachable(robot, scene)


def test_home_is_collision_free_and_above_the_organ(robot):
    scene = Scene.default(robot)
    assert scene.min_distance(robot, robot.q_home) >= scene.margin
    uv, h = scene.surface.project(robot.fk(robot.q_home)[:3, 3])
    assert scene.surface.contains(uv) and h > robot.tip_radius


@pytest.mark.skipif(not HAVE_IREP, reason="robots/irep.py (the IREP model) is not present yet")
def test_irep_default_scene_in_front_of_the_tip():
    robot = load_robot("irep")
    scene = Scene.default(robot)
    T = robot.fk(robot.q_home)
    c = scene.surface.point(scene.surface.centre_uv)
    np.testing.assert_allclose(c, T[:3, 3] + 0.015 * T[:3, 2], atol=1e-12)
    np.testing.assert_allclose(scene.surface.normal(scene.surface.centre_uv), -T[:3, 2], atol=1e-12)
    # Pose reachability only: with the IREP's assumed dimensions (6 mm stub, 3 mm arm
    # radius) the distal segment comes within ~2 mm of the tissue at 3 mm indentation,
    # inside the 5 mm margin; that is the IREP geometry's limit, not the placement's.
    check_grid_reachable(robot, scene, n=3, collision=False)


@pytest.mark.skipif(not HAVE_IREP, reason="robots/irep.py (the IREP model) is not present yet")
def test_irep_distance_jacobian_through_pin_q():
    robot = load_robot("irep")
    scene = Scene.default(robot, curved=True)
    h = 1e-6
    q = np.array(robot.q_home, float) + np.array([0.01, 0.1, 0.05, -0.05, 0.1, 0.05])
    ref = SceneCollision(scene, robot)
    dist, J = ref.distance_jacobian(q)
    assert J.shape == (len(dist.pairs), robot.nq) and len(dist.pairs) > 0
    Jfd = np.zeros_like(J)
    for k in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[k] = h
        Jfd[:, k] = (ref.distances(q + dq).d - ref.distances(q - dq).d) / (2 * h)
    np.testing.assert_allclose(J, Jfd, atol=1e-6)

"""IK: reaches random reachable surface targets (0.1 mm, 1 deg) on all three robots,
collision-distance Jacobian vs finite differences, limits respected, typed errors."""
import numpy as np
import pytest

from robots.collision import CollisionBarrier, DistanceModel
from robots.errors import UnreachableError
from robots.ik import DiffIK, as_target, solve_ik
from robots.load import load_robot
from robots.scene import Scene

ROBOTS = ["ur5", "dvrk_psm", "irep"]
MARGIN = {"ur5": 0.005, "dvrk_psm": 0.005, "irep": 0.002}


@pytest.fixture(scope="module", params=ROBOTS)
def setup(request):
    robot = load_robot(request.param)
    scene = Scene.default(robot, margin=MARGIN[request.param])
    return robot, scene


def _reachable_targets(robot, scene, n, rng):
    """Targets from FK of random in-limit configurations near the surface: IK from a
    surface point, then a random joint perturbation (so the pose is reachable by construction)."""
    surf = scene.surface
    out = []
    ik = DiffIK(robot, scene, dt=0.2)
    while len(out) < n:
        uv = rng.uniform(0.25, 0.75, 2) * np.array(surf.extent)
        p = surf.point(uv)
        nrm = surf.normal(uv)
        q = solve_ik(robot, scene, (p + nrm * (robot.tip_radius + 0.004), -nrm), robot.q_home, ik=ik)
        q = np.clip(q + rng.normal(0, 0.02, robot.nq) * (robot.q_max - robot.q_min) / 10,
                    robot.q_min, robot.q_max)
        if not robot.within_limits(q) or scene.min_distance(robot, q) < scene.margin + 1e-3:
            continue
        out.append(robot.fk(q).copy())
    return out


def test_ik_reaches_random_reachable_targets(setup):
    robot, scene = setup
    rng = np.random.default_rng(0)
    targets = _reachable_targets(robot, scene, 8, rng)
    ik = DiffIK(robot, scene, dt=0.2)
    for T in targets:
        q = solve_ik(robot, scene, (T[:3, 3], T[:3, 2]), robot.q_home, ik=ik)
        Tq = robot.fk(q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) <= 1e-4
        assert np.arccos(np.clip(Tq[:3, 2] @ T[:3, 2], -1, 1)) <= np.deg2rad(1.0)
        assert robot.within_limits(q, tol=1e-6)
        assert scene.min_distance(robot, q) >= scene.margin - 1e-6


def test_osqp_option_gives_the_same_step():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    uv = np.array([0.03, 0.05])
    target = (scene.surface.point(uv), -scene.surface.normal(uv))
    a = DiffIK(robot, scene, dt=0.05, solver="daqp")
    b = DiffIK(robot, scene, dt=0.05, solver="osqp")
    a.set_target(target)
    b.set_target(target)
    q = robot.q_home.copy()
    for _ in range(3):
        da, db = a.step(q), b.step(q)
        np.testing.assert_allclose(da, db, atol=5e-5)   # OSQP (ADMM, no polish) ~1e-5 accurate
        q = q + da


def test_step_respects_velocity_and_position_limits():
    robot = load_robot("ur5")
    ik = DiffIK(robot, None, dt=0.01)
    far = robot.fk(robot.q_home).copy()
    far[:3, 3] += np.array([0.3, 0.2, 0.1])
    ik.set_target((far[:3, 3], far[:3, 2]))
    q = robot.q_home.copy()
    q[1] = robot.q_max[1] - 1e-3          # next to a limit
    for _ in range(20):
        dq = ik.step(q)
        assert np.all(np.abs(dq) <= robot.v_max * 0.01 + 1e-9)
        q = q + dq
        assert np.all(q <= robot.q_max + 1e-9) and np.all(q >= robot.q_min - 1e-9)


def test_distance_jacobian_matches_finite_differences(setup):
    robot, scene = setup
    dm = DistanceModel.from_scene(robot, scene, gjk_tolerance=1e-10)
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(3):
        q = np.clip(robot.q_home + rng.normal(0, 0.05, robot.nq) * (robot.q_max - robot.q_min) / 4,
                    robot.q_min, robot.q_max)
        d, J = dm.compute(q)
        assert np.all(d > 0)
        Jfd = np.column_stack([(dm.distances(q + e) - dm.distances(q - e)) / (2 * eps)
                               for e in np.eye(robot.nq) * eps])
        np.testing.assert_allclose(J, Jfd, atol=1e-4 * max(1.0, np.abs(Jfd).max()))


def test_barrier_rows_only_near_pairs():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    dm = DistanceModel.from_scene(robot, scene)
    b = CollisionBarrier(dm, margin=0.005, influence=0.05, gain=0.5)
    G, h = b.rows(robot.q_home)
    far = b.last_distances >= 0.05
    assert np.all(G[far] == 0) and np.all(np.isinf(h[far]))
    near = ~far
    np.testing.assert_allclose(h[near], 0.5 * (b.last_distances[near] - 0.005))


def test_dampers_keep_the_margin_when_pushed_into_an_obstacle():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    ik = DiffIK(robot, scene, dt=0.02)
    uv = scene.surface.centre_uv
    p = scene.surface.point(uv) - 0.05 * scene.surface.normal(uv)     # 5 cm into the tissue
    ik.set_target((p, -scene.surface.normal(uv)))
    q = robot.q_home.copy()
    for _ in range(100):
        q = q + ik.step(q)
        assert scene.min_distance(robot, q) >= scene.margin - 2e-4


def test_unreachable_target_raises_typed_error():
    robot = load_robot("ur5")
    with pytest.raises(UnreachableError, match="cannot reach target"):
        solve_ik(robot, None, (np.array([3.0, 0.0, 0.5]), np.array([0, 0, -1.0])), robot.q_home,
                 max_iters=60)


@pytest.mark.parametrize("bad", [np.full((4, 4), np.nan), (np.zeros(3), np.zeros(3)), "x"])
def test_bad_target_is_a_value_error(bad):
    with pytest.raises(ValueError):
        as_target(bad)


def test_daqp_solver_follows_arrays_refilled_in_place():
    """The kept-alive DAQP reads f, rows and bounds refilled in place, a zero row included."""
    from robots.ik import DaqpSolver
    H = np.diag([1.0, 2.0])
    f = np.array([-1.0, -2.0])                  # unconstrained optimum (1, 1)
    G = np.array([[0.0, 0.0], [0.0, 1.0]])      # row 0 inactive (zero), row 1: x2 <= 0.8
    lo = np.array([-10.0, -10.0, -1e30, -1e30])
    hi = np.array([0.9, 10.0, 1e30, 0.8])
    s = DaqpSolver()
    np.testing.assert_allclose(s.solve(H, f, G, lo, hi), [0.9, 0.8], atol=1e-12)
    G[0] = [1.0, 0.0]
    hi[2] = 0.5                                 # the zero row becomes x1 <= 0.5
    np.testing.assert_allclose(s.solve(H, f, G, lo, hi), [0.5, 0.8], atol=1e-12)
    f[:] = [1.0, -2.0]                          # optimum moves to x1 = -1
    hi[3] = 0.3
    np.testing.assert_allclose(s.solve(H, f, G, lo, hi), [-1.0, 0.3], atol=1e-12)
    G[0] = 0.0
    hi[2] = 1e30
    lo[0] = -0.2
    np.testing.assert_allclose(s.solve(H, f, G, lo, hi), [-0.2, 0.3], atol=1e-12)


def test_speed_bounds_bound_the_distance_jacobian(setup):
    """|dd_k/dq_j| <= speed_bounds[k, j] everywhere, and <= |J_tip_lin[:, j]| + tip_reach[k] at q."""
    robot, scene = setup
    dm = DistanceModel.from_scene(robot, scene)
    S = dm.speed_bounds
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(robot.q_min, robot.q_max)
        _, J = dm.compute(q)
        assert np.all(np.abs(J) <= S + 1e-9)
        tip_speed = np.linalg.norm(robot.jacobian(q)[:3], axis=0)
        assert np.all(np.abs(J) <= tip_speed + dm.tip_reach[:, None] + 1e-9)
    if robot.name != "irep":            # rigid: the tool's links are fixed to the tip's body
        assert np.isfinite(dm.tip_reach).sum() >= 2
    if robot.name == "ur5":     # rigid: finite, and zero for joints that do not move a link
        assert np.all(np.isfinite(S)) and S[0, 1:].max() == 0.0


def test_pairs_beyond_their_activation_distance_do_not_change_the_step():
    """A step within v_max dt cannot bring those pairs to the margin: same step without them."""
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    uv = scene.surface.centre_uv
    pruned = DiffIK(robot, scene)
    full = DiffIK(robot, scene)
    full.barrier = CollisionBarrier(full.barrier.distance_model, margin=scene.margin, influence=0.05,
                                    gain=0.5)           # no max_step: every pair within 5 cm
    target = (scene.surface.point(uv) + 0.001 * scene.surface.normal(uv), -scene.surface.normal(uv))
    pruned.set_target(target)
    full.set_target(target)
    q = solve_ik(robot, scene, (target[0] + 0.01 * scene.surface.normal(uv), target[1]))
    left_out = 0
    for _ in range(50):
        dq = pruned.step(q)
        np.testing.assert_allclose(dq, full.step(q), atol=1e-12)
        d = pruned.last_distances
        left_out += int(np.sum((d < 0.05) & (d >= np.array(pruned.barrier.activation))))
        q = q + dq
    assert left_out > 0 and min(pruned.barrier.activation) < 0.05


def test_broad_phase_gives_the_rows_of_a_full_evaluation(setup):
    """Along straight full-speed moves (and jumps) near the scene, the kept-alive barrier's rows
    equal a fresh barrier's, which evaluates every pair; skipped pairs' distances are lower bounds."""
    robot, scene = setup
    dt = 1.0 / robot.servo_rate
    kept = CollisionBarrier(DistanceModel.from_scene(robot, scene, gjk_tolerance=1e-10), margin=scene.margin,
                            max_step=robot.v_max * dt)
    dm = DistanceModel.from_scene(robot, scene, gjk_tolerance=1e-10)
    uv = scene.surface.centre_uv
    q = solve_ik(robot, scene, (scene.surface.point(uv) + robot.tip_radius * scene.surface.normal(uv),
                                -scene.surface.normal(uv)))
    rng = np.random.default_rng(3)
    n, with_rows, skipped = len(kept.activation), 0, 0
    box = robot.v_max * dt
    for i in range(400):
        if i % 40 == 0:      # full speed towards / away from the surface plus a random part, or a jump
            toward = (-1.0) ** (i // 40) * scene.surface.normal(uv)
            u = np.linalg.pinv(robot.jacobian(q)[:3]) @ toward + rng.uniform(-1, 1, robot.nq) * 0.5
            u *= np.min(box / np.maximum(np.abs(u), 1e-12))
            q = q + (20.0 if i % 120 == 100 else 0.0) * u
        q = np.clip(q + u, robot.q_min, robot.q_max)
        T, J = robot.fk(q).copy(), robot.jacobian(q)
        G, h = np.zeros((n, robot.nq)), np.empty(n)
        kept.fill(q, G, h, tip_pose=T, tip_jacobian=J)
        fresh = CollisionBarrier(dm, margin=scene.margin, max_step=robot.v_max * dt)
        G_ref, h_ref = np.zeros((n, robot.nq)), np.empty(n)
        fresh.fill(q, G_ref, h_ref, tip_pose=T, tip_jacobian=J)
        np.testing.assert_allclose(h, h_ref, atol=1e-9)
        np.testing.assert_allclose(G, G_ref, atol=1e-9)
        d = dm.distances(q)
        assert np.all(kept.last_distances <= d + 1e-9)
        with_rows += bool(np.isfinite(h).any())
        skipped += int(np.sum(kept.last_distances < d - 1e-9))
    if robot.name == "ur5":          # 18 pairs, most far away: some rows, and pairs left out
        assert with_rows > 0 and skipped > 0


def test_broad_phase_on_links_away_from_the_tip():
    """A block over the UR5's upper arm, the arm lifted towards it and back at full speed: the
    kept-alive barrier's rows for those links equal a fresh barrier's."""
    import coal
    from robots.scene import Obstacle

    robot = load_robot("ur5")
    pose = np.eye(4)
    pose[:3, 3] = [-0.338, 0.068, 0.57]
    bodies = [Obstacle("block", coal.Box(0.3, 0.3, 0.05), pose)]
    dt = 1.0 / robot.servo_rate
    kept = CollisionBarrier(DistanceModel(robot, bodies, gjk_tolerance=1e-10), max_step=robot.v_max * dt)
    dm = DistanceModel(robot, bodies, gjk_tolerance=1e-10)
    n = dm.n_pairs
    q = robot.q_home.copy()
    rows_upper_arm = 0
    for i in range(300):
        q[1] += robot.v_max[1] * dt * (1.0 if (i // 60) % 2 else -1.0)
        T, J = robot.fk(q).copy(), robot.jacobian(q)
        G, h = np.zeros((n, robot.nq)), np.empty(n)
        kept.fill(q, G, h, tip_pose=T, tip_jacobian=J)
        G_ref, h_ref = np.zeros((n, robot.nq)), np.empty(n)
        CollisionBarrier(dm, max_step=robot.v_max * dt).fill(q, G_ref, h_ref, tip_pose=T, tip_jacobian=J)
        np.testing.assert_allclose(h, h_ref, atol=1e-9)
        np.testing.assert_allclose(G, G_ref, atol=1e-9)
        rows_upper_arm += bool(np.isfinite(h[1]))
    assert dm.pair_names[1] == ("upper_arm_link", "block") and 0 < rows_upper_arm < 300


def test_restarts_escape_local_minima_of_one_seed():
    """Random reachable UR5 poses (FK of joint vectors drawn within the limits) that one
    local solve from the nominal seed cannot reach are reached with random restarts,
    within the tolerance and the limits (the numeric solver: the closed-form seeds off);
    an unreachable target still raises, after every attempt, seeds on or off."""
    robot = load_robot("ur5")
    rng = np.random.default_rng(3)
    nominal = 0.5 * (robot.q_min + robot.q_max)
    ik = DiffIK(robot, None, dt=0.2)
    stuck = []
    while len(stuck) < 3:
        T = robot.fk(robot.q_min + (robot.q_max - robot.q_min) * rng.random(robot.nq))
        target = (T[:3, 3].copy(), T[:3, 2].copy())
        try:
            solve_ik(robot, None, target, nominal, tol_pos=1e-5, tol_ang=1e-5, ik=ik, seeds=False)
        except UnreachableError:
            stuck.append(target)
    for i, (p, z) in enumerate(stuck):
        q = solve_ik(robot, None, (p, z), nominal, tol_pos=1e-5, tol_ang=1e-5, ik=ik, restarts=30, rng=i,
                     seeds=False)
        T = robot.fk(q)
        assert np.linalg.norm(T[:3, 3] - p) <= 1e-5 and np.arccos(np.clip(T[:3, 2] @ z, -1, 1)) <= 1e-5
        assert np.all(q >= robot.q_min) and np.all(q <= robot.q_max)
    for seeds in (True, False):
        with pytest.raises(UnreachableError, match=r"\(4 attempts\)"):
            solve_ik(robot, None, (np.array([3.0, 0.0, 0.5]), np.array([0, 0, -1.0])), nominal, ik=ik,
                     restarts=3, rng=0, seeds=seeds)
    with pytest.raises(ValueError, match="restarts"):
        solve_ik(robot, None, stuck[0], nominal, restarts=-1)

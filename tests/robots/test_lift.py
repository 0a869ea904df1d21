"""lift_path on all three robots: limits, collision margin, tip on the requested path
during palpation, approach/retract geometry, typed errors naming the waypoint."""
import numpy as np
import pytest

from robots.errors import CollisionError, PathError, UnreachableError
from robots.lift import lift_path
from robots.load import load_robot
from robots.scene import Scene

# The IREP's last continuum link ends 6 mm behind the tip: a 2 mm margin and 1 mm depth
# (see the report); the others use the default 5 mm margin and 3 mm depth.
CASES = {"ur5": (0.005, 0.003), "dvrk_psm": (0.005, 0.003), "irep": (0.002, 0.001)}


def _lawnmower(ext, n_rows=3, inset=0.25):
    u0, u1 = inset * ext[0], (1 - inset) * ext[0]
    vs = np.linspace(inset * ext[1], (1 - inset) * ext[1], n_rows)
    pts = []
    for i, v in enumerate(vs):
        pts += [[u0, v], [u1, v]] if i % 2 == 0 else [[u1, v], [u0, v]]
    return np.array(pts)


def _seg_dist(p, a, b):
    """Distance of points p (M,3) to the polyline a[i]-b[i] (brute force over segments)."""
    ab = b - a
    t = np.clip(np.einsum("mkj,kj->mk", p[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-18),
                0, 1)
    c = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(p[:, None, :] - c, axis=2), axis=1)


@pytest.fixture(scope="module", params=list(CASES))
def lifted(request):
    name = request.param
    margin, depth = CASES[name]
    robot = load_robot(name)
    scene = Scene.default(robot, margin=margin)
    ext = np.array(scene.surface.extent)
    uv = _lawnmower(ext, n_rows=2, inset=0.3)
    traj = lift_path(robot, scene, uv, depth=depth, speed=0.01)
    return robot, scene, uv, depth, traj


def test_samples_within_all_limits(lifted):
    robot, scene, uv, depth, tr = lifted
    assert np.all(tr.q >= robot.q_min - 1e-9) and np.all(tr.q <= robot.q_max + 1e-9)
    assert np.all(np.abs(tr.qd) <= robot.v_max * (1 + 1e-9))
    assert np.all(np.abs(tr.qdd) <= robot.a_max * (1 + 1e-9))
    assert np.all(np.abs(np.diff(tr.qdd, axis=0)) / tr.dt <= robot.j_max * (1 + 1e-6))
    np.testing.assert_allclose(np.diff(tr.t), 1.0 / robot.servo_rate)
    np.testing.assert_allclose(np.diff(tr.q, axis=0) / tr.dt, 0.5 * (tr.qd[1:] + tr.qd[:-1]),
                               atol=robot.j_max.max() * tr.dt ** 2)
    for k in range(0, len(tr), 97):
        assert robot.within_limits(tr.q[k], tol=1e-6)


def test_collision_distance_never_below_margin(lifted):
    robot, scene, uv, depth, tr = lifted
    d = [scene.min_distance(robot, q) for q in tr.q[::7]]
    assert min(d) >= scene.margin


def test_tip_within_half_a_millimetre_of_the_requested_path(lifted):
    robot, scene, uv, depth, tr = lifted
    m = tr.mask("palpate")
    assert m.sum() > 100
    tips = np.array([robot.fk(q)[:3, 3] for q in tr.q[m][::3]])
    # requested path: the chart polyline, densely mapped to the surface, pressed by depth
    dense = np.vstack([np.linspace(uv[i], uv[i + 1], 200) for i in range(len(uv) - 1)])
    surf = scene.surface
    want = surf.point(dense) + surf.normal(dense) * (robot.tip_radius - depth)
    assert np.max(_seg_dist(tips, want[:-1], want[1:])) <= 5e-4
    # and the tool axis along -normal
    _, h = surf.project(tips)
    np.testing.assert_allclose(h, robot.tip_radius - depth, atol=5e-4)


def test_approach_and_retract_from_above(lifted):
    robot, scene, uv, depth, tr = lifted
    _, h0 = scene.surface.project(robot.fk(tr.q[0])[:3, 3])
    _, h1 = scene.surface.project(robot.fk(tr.q[-1])[:3, 3])
    np.testing.assert_allclose([h0, h1], robot.tip_radius + 0.01, atol=1e-4)
    assert tr.mask("approach")[0] and tr.mask("retract")[-1]
    assert np.allclose(tr.qd[0], 0) and np.allclose(tr.qd[-1], 0, atol=1e-9)


def test_nan_and_outside_chart_name_the_waypoint():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    uv = np.array([[0.02, 0.02], [0.03, 0.02], [np.nan, 0.03]])
    with pytest.raises(PathError, match="waypoint 2"):
        lift_path(robot, scene, uv)
    uv = np.array([[0.02, 0.02], [0.5, 0.02]])
    with pytest.raises(PathError, match="waypoint 1.*outside the chart"):
        lift_path(robot, scene, uv)
    with pytest.raises(PathError):
        lift_path(robot, scene, np.zeros((3, 3)))


def test_path_through_an_obstacle_is_a_collision_error():
    import coal
    from robots.scene import Obstacle
    robot = load_robot("ur5")
    base = Scene.default(robot)
    c = base.surface.point(base.surface.centre_uv)
    T = np.eye(4)
    T[:3, 3] = c + np.array([0.0, 0.0, 0.06])
    block = Obstacle("clamp", coal.Box(0.02, 0.2, 0.1), T)       # a bar across the organ
    scene = Scene(base.surface, [*base.obstacles, block], margin=base.margin)
    ext = np.array(scene.surface.extent)
    uv = np.array([[0.1, 0.5], [0.9, 0.5]]) * ext
    with pytest.raises(CollisionError, match="clamp"):
        lift_path(robot, scene, uv)


def test_unreachable_surface_is_an_unreachable_error():
    from robots.surface import FlatSurface
    robot = load_robot("dvrk_psm")
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, -0.6]                 # far below the RCM: beyond the insertion range
    scene = Scene(FlatSurface(T, (0.02, 0.02)), [])
    with pytest.raises(UnreachableError, match="approach waypoint 0"):
        lift_path(robot, scene, np.array([[0.01, 0.01]]))


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm", "irep"])
def test_lift_retract_moves_the_tip_back_along_its_tool_axis(name):
    """From a configuration pressed into the tissue: every sample's tip lies on the line
    up the tool axis (IK tolerance), the axis is kept, the end is `height` up, the arm is
    at rest at both ends, within its limits and clear of the scene by its margin."""
    from robots import lift_retract

    robot = load_robot(name)
    scene = Scene.default(robot)
    press = lift_path(robot, scene, np.array(scene.surface.extent)[None] * 0.5, depth=0.001)
    q0 = press.q[np.argmax(press.mask("approach") * np.arange(len(press.q)))]   # the bottom
    height = 0.004
    tr = lift_retract(robot, scene, q0, height=height, speed=0.004)
    T0 = robot.fk(q0)
    p0, z = T0[:3, 3], T0[:3, 2]
    tips = np.array([robot.fk(q)[:3, 3] for q in tr.q])
    along = (p0 - tips) @ z
    off_line = np.linalg.norm((p0 - tips) - along[:, None] * z, axis=1)
    assert off_line.max() < 5e-5 and along[0] == pytest.approx(0.0, abs=2e-5)
    assert along[-1] == pytest.approx(height, abs=2e-5) and np.all(np.diff(along) > -1e-6)
    axes = np.array([robot.fk(q)[:3, 2] for q in tr.q])
    assert np.min(axes @ z) > np.cos(np.deg2rad(1.0))
    assert np.all(tr.qd[0] == 0) and np.allclose(tr.qd[-1], 0, atol=1e-9)
    assert np.all((tr.q >= robot.q_min - 1e-9) & (tr.q <= robot.q_max + 1e-9))
    assert min(scene.min_distance(robot, q) for q in tr.q[::20]) >= scene.margin
    assert np.all(tr.phase == tr.phases.index("retract"))


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm"])
def test_a_tight_turn_slows_the_tip_only_near_it(name):
    """A chart path like a slow Dubins U-turn (radius 1 mm, points 0.05 mm apart, as the
    planner's dense path has them) between two 25 mm straight legs, lifted as the
    continuous executor does: the joint waypoints never stand still (the IK moves each
    one to its own target even where the seed is within tolerance), every sample is
    within the limits, and away from the turn and the ends (5 mm) the tip runs at >= 90 %
    of the robot's palpation speed."""
    robot = load_robot(name)
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    leg, R = 0.025, 0.001
    y = np.linspace(0.0, leg, 26)
    a = np.linspace(np.pi, 0.0, int(np.pi * R / 5e-5) + 1)
    uv = np.vstack([np.c_[np.zeros_like(y), y], np.c_[R + R * np.cos(a), leg + R * np.sin(a)][1:],
                    np.c_[np.full_like(y, 2 * R), y[::-1]][1:]]) + ext * [0.4, 0.3]
    speed = robot.palpation_speed
    tr = lift_path(robot, scene, uv, depth=0.0014, approach_height=0.0, speed=speed)
    assert np.all(np.max(np.abs(np.diff(tr.waypoints, axis=0)), axis=1) > 0)
    assert np.all(np.abs(tr.qd) <= robot.v_max * (1 + 1e-9))
    assert np.all(np.abs(tr.qdd) <= robot.a_max * (1 + 1e-9))
    assert np.all(np.abs(np.diff(tr.qdd, axis=0)) / tr.dt <= robot.j_max * (1 + 1e-6))
    m = tr.mask("palpate")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(tr.uv, axis=0), axis=1))])
    s = s - s[np.argmax(m)]                       # chart arc length from the start of the path
    v = np.linalg.norm(np.gradient(tr.tip, tr.dt, axis=0), axis=1)
    total = 2 * leg + np.pi * R
    legs = m & (((s > 0.005) & (s < leg - 0.005)) | ((s > total - leg + 0.005) & (s < total - 0.005)))
    assert legs.sum() * tr.dt > 1.5                # 30 mm of legs, at <= 20 mm/s
    assert v[legs].min() >= 0.9 * speed


@pytest.mark.parametrize("name", list(CASES))
def test_a_path_continued_in_contact_starts_where_the_last_ended(name):
    """Two plans chained in contact: the first ends at rest pressed in at its last point
    (no retraction), the second, seeded there, starts at that very configuration (no
    approach), every sample of it palpating; a one-point press needs both ends."""
    margin, depth = CASES[name]
    robot = load_robot(name)
    scene = Scene.default(robot, margin=margin)
    ext = np.array(scene.surface.extent)
    c = 0.5 * ext
    first = np.linspace(c - [0.2 * ext[0], 0.0], c, 9)
    second = np.linspace(c, c + [0.0, 0.2 * ext[1]], 9)
    speed = robot.palpation_speed
    a = lift_path(robot, scene, first, depth=depth, approach_height=0.0, speed=speed, retract=False)
    b = lift_path(robot, scene, second, depth=depth, approach_height=0.0, speed=speed, approach=False,
                  retract=False, q0=a.q[-1])
    surf = scene.surface
    pressed = surf.point(c[None])[0] + surf.normal(c[None])[0] * (robot.tip_radius - depth)
    np.testing.assert_allclose(a.tip[-1], pressed, atol=3e-5)
    np.testing.assert_allclose(robot.fk(a.q[-1])[:3, 3], pressed, atol=3e-5)
    assert a.mask("approach")[0] and not a.mask("retract").any()
    np.testing.assert_array_equal(b.q[0], a.q[-1])
    assert np.all(b.phase == 1)
    for tr in (a, b):                               # at rest at both ends
        assert np.abs(tr.qd[[0, -1]]).max() == 0.0
    with pytest.raises(PathError, match="two distinct"):
        lift_path(robot, scene, c[None], depth=depth, approach_height=0.0, speed=speed, approach=False)

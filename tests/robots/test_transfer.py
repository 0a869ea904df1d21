"""Transfers between probes hover above the organ; a joint move between the same two
probe tops does not (the dVRK PSM's tip swings on a sphere about its RCM). Transfers
between configurations follow the tip's straight line, end on the goal configuration,
and neither dip into the tissue nor pass an obstacle."""
import coal
import numpy as np
import pytest

from robots import Scene, lift_path, load_robot
from robots.errors import CollisionError, PathError, UnreachableError
from robots.scene import Obstacle
from robots.transfer import joint_transfer, lift_hover, lift_transfer


def _tops(robot, scene, a, b, height):
    tops = [lift_path(robot, scene, p[None], depth=0.001, approach_height=height) for p in (a, b)]
    return tops[0].q[-1], tops[1].q[0]


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm", "irep"])
def test_hover_keeps_the_tip_at_its_height_along_the_chart_path(name):
    robot = load_robot(name)
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    a, b, h = ext * [0.1, 0.5], ext * [0.9, 0.6], 0.003
    q_a, _ = _tops(robot, scene, a, b, h)
    tr = lift_hover(robot, scene, np.vstack([a, b]), h, 0.01, q0=q_a)
    surf = scene.surface
    tips = np.array([robot.fk(q)[:3, 3] for q in tr.q])
    uv, height = surf.project(tips)
    assert height.min() >= robot.tip_radius + h - 5e-5              # IK tolerance 2e-5 and the spline
    assert np.linalg.norm(uv[0] - a) < 1e-4 and np.linalg.norm(uv[-1] - b) < 1e-4
    assert np.all((tr.q >= robot.q_min - 1e-9) & (tr.q <= robot.q_max + 1e-9))
    assert min(scene.min_distance(robot, q) for q in tr.q[::20]) >= scene.margin
    assert np.allclose(tr.qd[0], 0) and np.allclose(tr.qd[-1], 0, atol=1e-9)


def test_a_joint_move_between_psm_probe_tops_dips_into_the_tissue():
    """The reason transfers hover: across the dVRK's patch a straight joint line between
    two tops 3 mm up dips below the surface (the sphere about the RCM bulges down)."""
    robot = load_robot("dvrk_psm")
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    a, b = ext * [0.02, 0.5], ext * [0.98, 0.5]
    q_a, q_b = _tops(robot, scene, a, b, 0.003)
    s = np.linspace(0, 1, 101)[:, None]
    tips = np.array([robot.fk(q)[:3, 3] for q in q_a + s * (q_b - q_a)])
    _, height = scene.surface.project(tips)
    dip = robot.tip_radius + 0.003 - height.min()
    assert dip > 0.001                                                  # > 1 mm below the tops


def _segment_distance(p, a, b):
    """Distance of points p (N, 3) to the segment a-b and their parameter along it."""
    d = b - a
    s = np.clip((p - a) @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * d), axis=1), s


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm", "irep"])
def test_transfer_follows_the_tip_line_and_ends_on_the_goal_configuration(name):
    """Home to a probe top: the tip on the straight line between the two tips, moving
    forward along it, the tool axis turning on the arc between the two axes; from q0 to
    q1 exactly, at rest at both ends, within the limits and the scene margin."""
    robot = load_robot(name)
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    q1 = lift_path(robot, scene, (ext * [0.2, 0.3])[None], depth=0.001, approach_height=0.005).q[0]
    q0 = robot.q_home
    tr = lift_transfer(robot, scene, q0, q1, 0.02)
    np.testing.assert_allclose(tr.q[[0, -1]], [q0, q1], rtol=0, atol=1e-12)   # to rounding
    assert np.allclose(tr.qd[[0, -1]], 0.0, atol=1e-9)
    assert np.all((tr.q >= robot.q_min - 1e-9) & (tr.q <= robot.q_max + 1e-9))
    T = [robot.fk(q).copy() for q in tr.q[::10]]
    tips = np.array([t[:3, 3] for t in T])
    a, b = robot.fk(q0)[:3, 3], robot.fk(q1)[:3, 3]
    off, s = _segment_distance(tips, a, b)
    assert off.max() < 1e-4                                         # IK tolerance and the spline
    assert np.all(np.diff(s) >= -1e-4)
    z0, z1 = robot.fk(q0)[:3, 2], robot.fk(q1)[:3, 2]
    ang = lambda u, v: np.arccos(np.clip(u @ v, -1.0, 1.0))        # noqa: E731
    assert max(ang(t[:3, 2], z0) + ang(t[:3, 2], z1) - ang(z0, z1) for t in T) < 0.01
    assert min(scene.min_distance(robot, q) for q in tr.q[::20]) >= scene.margin


def test_a_transfer_does_not_plough_the_tissue():
    """Between two dVRK probe tops across the patch: the straight tip line keeps the tops'
    height (a flat organ); the straight joint line dips > 1 mm and is refused."""
    robot = load_robot("dvrk_psm")
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    q_a, q_b = _tops(robot, scene, ext * [0.02, 0.5], ext * [0.98, 0.5], 0.003)
    tr = lift_transfer(robot, scene, q_a, q_b, 0.02)
    _, height = scene.surface.project(np.array([robot.fk(q)[:3, 3] for q in tr.q[::5]]))
    assert height.min() >= robot.tip_radius + 0.003 - 5e-5
    with pytest.raises(CollisionError, match="plough"):
        joint_transfer(robot, scene, q_a, q_b, 0.02)


def test_a_transfer_through_an_obstacle_is_refused():
    """A block on the tip's line from home to a probe top: no trajectory."""
    robot = load_robot("dvrk_psm")
    base = Scene.default(robot)
    ext = np.array(base.surface.extent)
    q1 = lift_path(robot, base, (ext * [0.2, 0.5])[None], depth=0.001, approach_height=0.005).q[0]
    lift_transfer(robot, base, robot.q_home, q1, 0.02)                 # without the block: fine
    mid = 0.5 * (robot.fk(robot.q_home)[:3, 3] + robot.fk(q1)[:3, 3])
    pose = np.eye(4)
    pose[:3, 3] = mid
    scene = Scene(base.surface, [*base.obstacles, Obstacle("block", coal.Box(0.01, 0.01, 0.01), pose)],
                  margin=base.margin)
    with pytest.raises((CollisionError, UnreachableError), match="transfer"):
        lift_transfer(robot, scene, robot.q_home, q1, 0.02)
    with pytest.raises(CollisionError, match="joint transfer"):
        joint_transfer(robot, scene, robot.q_home, q1, 0.02)


def test_transfer_bad_input():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    q = robot.q_home
    with pytest.raises(PathError, match="q1 must be 6 finite"):
        lift_transfer(robot, scene, q, np.full(6, np.nan), 0.01)
    with pytest.raises(PathError, match="speed must be a positive"):
        lift_transfer(robot, scene, q, q + 0.01, 0.0)
    with pytest.raises(PathError, match="q0 must be 6 finite"):
        joint_transfer(robot, scene, q[:3], q, 0.01)

"""The reachability probe: which chart cells the robot can press, checked cell by cell against
the kinematics (fk at the solution, limits, scene distances) on an organ half out of reach."""
import numpy as np
import pytest

from robots import Reachability, Scene, load_robot, probe_reachability
from robots.surface import FlatSurface

DEPTH = 0.003   # m


@pytest.fixture(scope="module")
def shifted():
    """The UR5's default organ moved 0.45 m further from the base (-x): its far part leaves the
    workspace (0.91 m out, the closed-form IK's boundary). Probed on a 7 x 7 grid."""
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    T = scene.surface.origin.copy()
    T[:3, 3] += [-0.45, 0.0, 0.0]
    scene = Scene(FlatSurface(T, scene.surface.extent), scene.obstacles, margin=scene.margin)
    return robot, scene, probe_reachability(robot, scene, DEPTH, (7, 7))


def test_some_cells_are_out_of_reach_and_say_why(shifted):
    _, _, reach = shifted
    assert isinstance(reach, Reachability)
    assert reach.ok.shape == (7, 7) and 0 < reach.fraction < 1
    assert reach.fraction == pytest.approx(reach.ok.sum() / 49)
    assert set(reach.reasons) == {tuple(c) for c in np.argwhere(~reach.ok)}
    assert np.all(np.isnan(reach.q[~reach.ok])) and np.all(np.isfinite(reach.q[reach.ok]))


def test_reachable_cells_are_pressed_by_their_joint_vectors(shifted):
    """At each ok cell's q: tip within 5e-5 m of the centre pressed DEPTH deep, tool axis along
    -normal (1 deg), joints within limits, every pair at least the margin from the scene."""
    robot, scene, reach = shifted
    s = scene.surface
    centres = reach.cell_centres()
    for iv, iu in np.argwhere(reach.ok):
        uv = centres[iv, iu]
        n = s.normal(uv[None])[0]
        T = robot.fk(reach.q[iv, iu])
        assert np.linalg.norm(T[:3, 3] - (s.point(uv[None])[0] + n * (robot.tip_radius - DEPTH))) <= 5e-5
        assert np.degrees(np.arccos(np.clip(T[:3, 2] @ -n, -1.0, 1.0))) <= 1.0
        assert robot.within_limits(reach.q[iv, iu], tol=1e-9)
        assert scene.min_distance(robot, reach.q[iv, iu]) >= scene.margin - 1e-9


def test_the_unreachable_cells_are_the_far_side(shifted):
    """The chart's u axis points at the base (+x): in every row the cells that fail are the low-u
    ones (farther from the base), and the failures are IK residuals, not collisions."""
    _, _, reach = shifted
    for row in reach.ok:
        assert np.all(np.diff(row.astype(int)) >= 0), row          # False ... False True ... True
    assert all("cannot reach" in m for m in reach.reasons.values())


def test_cell_centres_tile_the_chart():
    reach = Reachability(np.ones((2, 3), bool), np.zeros((2, 3, 6)), (0.09, 0.04), {})
    c = reach.cell_centres()
    np.testing.assert_allclose(c[..., 0], [[0.015, 0.045, 0.075]] * 2, atol=1e-15)
    np.testing.assert_allclose(c[..., 1], [[0.01] * 3, [0.03] * 3], atol=1e-15)
    assert reach.fraction == 1.0


def test_default_scene_is_fully_reachable():
    """The default placements are in reach: every cell of a 3 x 3 grid of the dVRK's organ is pressed."""
    robot = load_robot("dvrk_psm")
    reach = probe_reachability(robot, Scene.default(robot), DEPTH, (3, 3))
    assert reach.fraction == 1.0 and reach.reasons == {}

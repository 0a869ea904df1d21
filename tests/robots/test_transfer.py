"""Transfers between probes hover above the organ; a joint move between the same two
probe tops does not (the dVRK PSM's tip swings on a sphere about its RCM)."""
import numpy as np
import pytest

from robots import Scene, lift_path, load_robot
from robots.transfer import lift_hover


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

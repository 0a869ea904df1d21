"""Per-robot facts on the robot model: the palpation speeds and depth, positive and in SI units."""
import dataclasses

import pytest

from robots import KNOWN_ROBOTS, ModelError, load_robot
from robots.load import check_robot

@pytest.mark.parametrize("name", KNOWN_ROBOTS)
def test_palpation_constants_are_positive_and_max_depth_can_be_pressed(name):
    """The planner may ask for max_depth anywhere on the default organ patch: a press
    that deep lifts (IK, limits, scene margin) at the centre and near each corner."""
    import numpy as np
    from robots import Scene, lift_path

    robot = load_robot(name)
    values = (robot.palpation_speed, robot.probe_speed, robot.max_depth)
    assert all(isinstance(v, float) and v > 0 for v in values)
    scene = Scene.default(robot)
    ext = np.array(scene.surface.extent)
    for f in ([0.5, 0.5], [0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.9, 0.9]):
        tr = lift_path(robot, scene, (ext * f)[None], depth=robot.max_depth, approach_height=0.003)
        assert tr.depth == robot.max_depth


@pytest.mark.parametrize("field, bad", [("palpation_speed", 0.0), ("probe_speed", -0.01),
                                        ("max_depth", float("nan"))])
def test_check_robot_rejects_a_non_positive_constant(field, bad):
    robot = load_robot("dvrk_psm")
    with pytest.raises(ModelError, match=field):
        check_robot(dataclasses.replace(robot, **{field: bad}))

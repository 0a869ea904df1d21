"""Per-robot facts on the robot model: the palpation speeds and depth, positive and in SI units."""
import dataclasses

import pytest

from robots import KNOWN_ROBOTS, ModelError, load_robot
from robots.load import check_robot

#: (palpation_speed m/s, probe_speed m/s, max_depth m) of each model.
EXPECTED = {"ur5": (0.015, 0.01, 0.003), "dvrk_psm": (0.010, 0.01, 0.003), "irep": (0.005, 0.004, 0.003)}


@pytest.mark.parametrize("name", KNOWN_ROBOTS)
def test_palpation_constants_are_positive_and_set_by_the_model(name):
    robot = load_robot(name)
    values = (robot.palpation_speed, robot.probe_speed, robot.max_depth)
    assert all(isinstance(v, float) and v > 0 for v in values)
    assert values == EXPECTED[name]


@pytest.mark.parametrize("field, bad", [("palpation_speed", 0.0), ("probe_speed", -0.01),
                                        ("max_depth", float("nan"))])
def test_check_robot_rejects_a_non_positive_constant(field, bad):
    robot = load_robot("dvrk_psm")
    with pytest.raises(ModelError, match=field):
        check_robot(dataclasses.replace(robot, **{field: bad}))

"""IK limits: the step box is the position limits clamped into the velocity limits, also when
it is kept from one step to the next."""
import numpy as np

from robots.limits import JointPositionLimit, JointVelocityLimit, StepBox
from robots.load import load_robot


def _clamped(robot, q, dt, margin=0.0, gain=1.0):
    v = robot.v_max * dt
    lo = np.clip(gain * (robot.q_min + margin - q), -v, v)
    hi = np.clip(gain * (robot.q_max - margin - q), -v, v)
    return np.vstack([lo, hi])


def test_step_box_is_the_clamped_position_box_inside_near_and_outside_the_limits():
    robot = load_robot("ur5")
    dt = 0.01
    rng = np.random.default_rng(0)
    for margin, gain in [(0.0, 1.0), (0.02, 0.5)]:
        sb = StepBox(JointPositionLimit(robot, margin=margin, gain=gain), JointVelocityLimit(robot, dt))
        box = np.full((2, robot.nq), np.nan)
        inside = robot.q_home
        near = robot.q_max - 0.3 * robot.v_max * dt                  # within one step of the upper limit
        outside = robot.q_min - 2.0 * robot.v_max * dt              # below the lower limit
        for q in [inside, inside + 1e-3, near, inside, outside, inside,
                  *rng.uniform(robot.q_min - 0.1, robot.q_max + 0.1, (20, robot.nq))]:
            sb.fill(q, q.tolist(), box)
            np.testing.assert_allclose(box, _clamped(robot, q, dt, margin, gain), atol=1e-15)
            assert np.all(box[0] <= box[1])


def test_step_box_rewrites_a_different_array():
    robot = load_robot("ur5")
    sb = StepBox(JointPositionLimit(robot), JointVelocityLimit(robot, 0.002))
    a, b = np.zeros((2, robot.nq)), np.zeros((2, robot.nq))
    sb.fill(robot.q_home, robot.q_home.tolist(), a)
    sb.fill(robot.q_home, robot.q_home.tolist(), b)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(b[1], robot.v_max * 0.002)

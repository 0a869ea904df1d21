"""IK tasks against independent references (Pinocchio's log3 and exp3, finite differences of
the kinematics), and the IK's stacked cost against the sum of the tasks' weighted rows."""
import numpy as np
import pinocchio as pin
import pytest

from robots.ik import DiffIK
from robots.load import load_robot
from robots.tasks import AxisTask, DampingTask, PositionTask, PostureTask, RollTask


@pytest.fixture(scope="module", params=["ur5", "irep"])
def robot(request):
    return load_robot(request.param)


def _configurations(robot, n, seed):
    rng = np.random.default_rng(seed)
    span = robot.q_max - robot.q_min
    return [np.clip(robot.q_home + rng.uniform(-0.1, 0.1, robot.nq) * span, robot.q_min, robot.q_max)
            for _ in range(n)]


def _unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


def test_position_rows_are_the_linear_jacobian_and_the_position_error(robot):
    rng = np.random.default_rng(0)
    for q in _configurations(robot, 3, 1):
        T, J = robot.fk(q).copy(), robot.jacobian(q)
        task = PositionTask(T[:3, 3] + rng.normal(0, 0.01, 3), gain=0.7)
        A, b = task.rows(q, T, J)
        np.testing.assert_array_equal(A, J[:3])
        np.testing.assert_allclose(b, 0.7 * (task.target - T[:3, 3]), atol=1e-15)


def test_axis_residual_is_log3_of_the_smallest_rotation_onto_the_target():
    """b = gain * log3(R) with R the smallest rotation taking z onto the target (Pinocchio's
    FromTwoVectors, and exp3 of known small to near-pi rotations about an axis orthogonal to
    z); opposite axes: a rotation by pi about an axis orthogonal to z; aligned: 0."""
    rng = np.random.default_rng(2)
    task = AxisTask(gain=0.5)
    J = rng.normal(size=(6, 4))
    for _ in range(20):
        R = pin.Quaternion(*_unit(rng.normal(size=4))).toRotationMatrix()
        T = np.eye(4)
        T[:3, :3] = R
        z = R[:, 2]
        task.target = _unit(rng.normal(size=3))
        _, b = task.rows(np.zeros(4), T, J)
        R_min = pin.Quaternion.FromTwoVectors(z, task.target).toRotationMatrix()
        np.testing.assert_allclose(b, 0.5 * pin.log3(R_min), atol=1e-12)
        np.testing.assert_allclose(pin.exp3(b / 0.5) @ z, task.target, atol=1e-12)
        assert task.angle(T) == pytest.approx(np.linalg.norm(pin.log3(R_min)), abs=1e-12)
    u = _unit(np.cross(z, rng.normal(size=3)))                       # an axis orthogonal to z
    for angle in (1e-9, 1e-6, 1e-3, 1.0, np.pi - 1e-6):            # small angles up to a half turn
        task.target = pin.exp3(angle * u) @ z
        _, b = task.rows(np.zeros(4), T, J)
        np.testing.assert_allclose(b, 0.5 * pin.log3(pin.exp3(angle * u)), atol=1e-9 * angle + 1e-15)
    task.target = -z
    _, b = task.rows(np.zeros(4), T, J)
    assert np.linalg.norm(b) == pytest.approx(0.5 * np.pi) and abs(b @ z) < 1e-12
    np.testing.assert_allclose(pin.exp3(b / 0.5) @ z, -z, atol=1e-12)
    task.target = z.copy()
    np.testing.assert_array_equal(task.rows(np.zeros(4), T, J)[1], 0.0)


def test_axis_rows_move_the_tool_axis_as_finite_differences_do(robot):
    """(A dq) x z = dz: the rows keep the angular velocity that turns z (roll about z dropped)."""
    h = 1e-6
    for q in _configurations(robot, 3, 3):
        T, J = robot.fk(q).copy(), robot.jacobian(q)
        z = T[:3, 2]
        A, _ = AxisTask(-z).rows(q, T, J)
        np.testing.assert_allclose(A.T @ z, 0.0, atol=1e-12)        # no component along z
        for j in range(robot.nq):
            e = np.zeros(robot.nq)
            e[j] = h
            dz = (robot.fk(q + e)[:3, 2] - robot.fk(q - e)[:3, 2]) / (2 * h)
            np.testing.assert_allclose(np.cross(A[:, j], z), dz, atol=1e-7)


def test_roll_residual_turns_x_onto_the_projected_target():
    """exp3(roll z) x = the target x projected onto the plane orthogonal to z (normalised)."""
    rng = np.random.default_rng(4)
    J = rng.normal(size=(6, 3))
    for _ in range(20):
        R = pin.Quaternion(*_unit(rng.normal(size=4))).toRotationMatrix()
        T = np.eye(4)
        T[:3, :3] = R
        x, z = R[:, 0], R[:, 2]
        task = RollTask(_unit(rng.normal(size=3)), gain=1.0)
        A, b = task.rows(np.zeros(3), T, J)
        np.testing.assert_allclose(A[0], z @ J[3:], atol=1e-15)
        xt = task.target - (task.target @ z) * z
        np.testing.assert_allclose(pin.exp3(b[0] * z) @ x, _unit(xt), atol=1e-12)


def test_posture_and_damping_rows():
    q_ref = np.array([0.1, -0.2, 0.3])
    q = np.array([0.0, 0.1, -0.1])
    A, b = PostureTask(q_ref, gain=0.5).rows(q, np.eye(4), np.zeros((6, 3)))
    np.testing.assert_array_equal(A, np.eye(3))
    np.testing.assert_allclose(b, 0.5 * (q_ref - q), atol=1e-15)
    A, b = DampingTask(3).rows(q, np.eye(4), np.zeros((6, 3)))
    np.testing.assert_array_equal(A, np.eye(3))
    np.testing.assert_array_equal(b, 0.0)


def test_fill_writes_the_rows_scaled_in_place(robot):
    """factor / fill write scale * (the rows' factor or rows) into the array given and return
    -scale * b; the same array again, and again after a weight change (constant rows rewritten)."""
    q = _configurations(robot, 1, 5)[0]
    T, J = robot.fk(q).copy(), robot.jacobian(q)
    for task in (PositionTask(T[:3, 3] + 0.01), AxisTask(_unit([0.1, 0.2, -1.0])), RollTask(_unit([1.0, 0.3, 0.0]))):
        A_ref, b_ref = task.rows(q, T, J)
        W = np.zeros((task.n_rows, 6))
        for scale in (0.3, 0.3, 2.0):
            r = task.factor(T.tolist(), W, scale)
            np.testing.assert_allclose(W @ J, scale * A_ref, atol=1e-15)
            np.testing.assert_allclose(r, -scale * b_ref, atol=1e-15)
    for task in (PostureTask(robot.q_home, gain=0.3), DampingTask(robot.nq)):
        A_ref, b_ref = task.rows(q, T, J)
        out = np.zeros((task.n_rows + 2, robot.nq))
        rows = out[1:-1]
        for scale in (0.3, 0.3, 2.0):
            r = task.fill(q.tolist(), T.tolist(), J, rows, scale)
            np.testing.assert_allclose(rows, scale * A_ref, atol=1e-15)
            np.testing.assert_allclose(r, -scale * b_ref, atol=1e-15)
        assert not out[0].any() and not out[-1].any()


@pytest.mark.parametrize("name", ["ur5", "dvrk_psm", "irep"])
def test_ik_cost_is_the_sum_of_the_weighted_task_rows(name):
    """H = sum_k w_k A_k^T A_k and f = -sum_k w_k A_k^T b_k over the tasks' own rows (roll only
    for a 4x4 target), damping included, at the q of each step."""
    robot = load_robot(name)
    ik = DiffIK(robot, None, dt=0.05, roll_weight=1e-3, posture_weight=1e-4, damping=1e-6)
    T0 = robot.fk(robot.q_home).copy()
    targets = [(T0[:3, 3] + [0.002, -0.001, 0.001], _unit(T0[:3, 2] + [0.05, 0.0, 0.0])),
               T0 @ pin.SE3(pin.exp3(np.array([0.0, 0.02, 0.2])), np.array([0.001, 0.0, 0.0])).homogeneous]
    q = robot.q_home.copy()
    for target in targets:
        ik.set_target(target)
        for _ in range(3):
            dq = ik.step(q)
            T, J = robot.fk(q).copy(), robot.jacobian(q)
            tasks = [ik.position, ik.axis, ik.posture, ik.damping] + ([ik.roll] if isinstance(target, np.ndarray) else [])
            H = sum(t.weight * t.rows(q, T, J)[0].T @ t.rows(q, T, J)[0] for t in tasks)
            f = -sum(t.weight * t.rows(q, T, J)[1] @ t.rows(q, T, J)[0] for t in tasks)
            np.testing.assert_allclose(ik._H, H, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(ik._f, f, rtol=1e-12, atol=1e-15)
            q = q + dq

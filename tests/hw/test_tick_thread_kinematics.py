"""The safety layer's tick thread computes kinematics on its own copy of the robot
(`Robot.thread_copy`): a caller's `robot.fk` on the main thread while ticks arrive must
read its own pose, never the tick's. Pinocchio's `fk` writes the model data and then
reads it; with one shared data object a thread switch between the two gave the tip of
another configuration (a dVRK probe over ROS 2 measured a 1 mm deeper indentation for
one tick and fitted a stiffness 8 times too low)."""
from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from hw_interfaces import connect


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])
def test_main_thread_fk_is_not_disturbed_by_the_tick_thread(platform):
    with connect(platform) as arm:
        robot = arm.robot
        assert arm.safety.robot.model is robot.model and arm.safety.robot.data is not robot.data
        rng = np.random.default_rng(0)
        qs = rng.uniform(robot.q_min, robot.q_max, size=(50, robot.nq))
        fresh = robot.thread_copy()
        ref = np.array([fresh.fk(q)[:3, 3] for q in qs])            # computed alone
        other = rng.uniform(robot.q_min, robot.q_max, size=(50, robot.nq))
        stop = threading.Event()

        def tick_thread() -> None:  # what a transport's tick thread does on every tick
            i = 0
            while not stop.is_set():
                arm.safety.fk(other[i % len(other)])
                i += 1

        old = sys.getswitchinterval()
        sys.setswitchinterval(1e-6)   # switch threads as often as the interpreter can
        th = threading.Thread(target=tick_thread, daemon=True)
        th.start()
        try:
            got = np.array([[robot.fk(q)[:3, 3] for q in qs] for _ in range(200)])
        finally:
            stop.set()
            th.join()
            sys.setswitchinterval(old)
        assert np.max(np.abs(got - ref[None])) < 1e-12


def test_thread_copy_shares_the_model_and_computes_the_same_kinematics():
    with connect("irep") as arm:
        robot = arm.robot
        copy = robot.thread_copy()
        assert copy.model is robot.model and copy.data is not robot.data
        q = 0.5 * (robot.q_min + robot.q_max)
        np.testing.assert_allclose(copy.fk(q), robot.fk(q), atol=1e-12)
        np.testing.assert_allclose(copy.jacobian(q), robot.jacobian(q), atol=1e-12)

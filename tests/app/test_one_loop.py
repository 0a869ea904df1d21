"""The same search through run_search (simulated tissue) and through the session's
executor path (lift, a robot adapter, the stiffness fit) with a perfect robot: one
loop, so the same points and values."""
import numpy as np
import pytest

import palpation as pp
from hw_interfaces import connect
from hw_interfaces.sim import SimParams
from palpation.app.executor import RobotExecutor
from palpation.app.session import SESSION_SEARCH, ScaledTissue, build_scene, default_depth, executor_settings
from palpation.app.settings import Settings
from palpation.loop import run_loop
from palpation.search import prepare_search, search_result
from robots import load_robot

#: no transport delay, a lag far below one servo period, no sensor noise or bias
PERFECT = SimParams(delay_periods=0, tau=1e-9, encoder_sd=0.0, ft_noise_sd=0.0,
                    ft_torque_noise_sd=0.0, ft_bias_sd=0.0)
FAST_PLAN = {"n_samples": 200, "n_iterations": 4, "v_min": 1e-3, "v_max": 0.012, "w_max": 1.5,
             "measure_rate": 0.5}


def _both(mode: str, budget: int):
    ph = pp.Phantom.load("2tumors")
    robot = load_robot("ur5")
    scene, scale = build_scene(robot, ph.extent)
    assert scale == 1.0
    depth = default_depth(robot, ph)
    opts = dict(SESSION_SEARCH, depth=depth, force_noise_sd=0.0, position_sd=0.0,
                tip_radius=robot.tip_radius, planner=FAST_PLAN)
    ref = pp.run_search(ph, "aas", mode, budget, seed=4, **opts)
    state, start = prepare_search(ph, "aas", mode, budget, 4, **opts)
    with connect("ur5", backend="sim", tissue=ScaledTissue(ph, scale), scene=scene, robot=robot,
                 sim_params=PERFECT) as arm:
        settings = executor_settings(Settings(robot="ur5"), robot, arm, depth, 0.0)   # the session's
        assert settings.guarded
        ex = RobotExecutor(arm, robot, scene, scale, ph.stiffness_scale, settings)
        run_loop(state, ex, start)
        robot_time = ex.time
    return ref, search_result(state, robot_time), robot_time


def test_discrete_search_is_the_same_through_a_perfect_robot():
    ref, got, robot_time = _both("discrete", 8)
    assert len(got.points) == len(ref.points) == 8
    # the press lands where it was asked (measured 1e-6 m) and the loading line's slope is
    # k there (measured 4e-4 relative: k varies over the micrometres the tip moves)
    np.testing.assert_allclose(got.points, ref.points, atol=5e-6)
    np.testing.assert_allclose(got.values, ref.values, rtol=1e-3)
    np.testing.assert_array_equal(got.found, ref.found)
    assert np.all(np.diff(got.t) > 0) and got.t[-1] <= robot_time


def test_continuous_first_plan_is_the_same_through_a_perfect_robot():
    """The start probe and the first two samples of the first plan: a continuous value
    is the average over a 40 ms window along the path (measured 1.7e-5 m and 1.5e-3
    relative from the sample's own), so a looser tolerance."""
    ref, got, _ = _both("continuous", 3)
    assert len(got.points) == len(ref.points) == 3
    np.testing.assert_allclose(got.points, ref.points, atol=1e-4)
    np.testing.assert_allclose(got.values, ref.values, rtol=1e-2)


@pytest.mark.parametrize("mode", ["discrete", "continuous"])
def test_the_robot_time_of_each_measurement_is_the_adapter_clock(mode):
    _, got, robot_time = _both(mode, 3)
    assert got.robot_time == robot_time and 0 < got.t[0] < got.t[-1] <= robot_time

"""The time model of a probe comes out of the code that moves the robot, and matches what
the simulated adapter's own clock says the probes took."""
import numpy as np
import pytest

import palpation as pp
from hw_interfaces import connect
from palpation.app.session import build_scene, default_depth, executor_settings, run_session
from palpation.app.settings import Settings
from palpation.app.timemodel import chart_time_model
from robots import load_robot


def _time_model(robot_name):
    """(TimeModel in the phantom chart, ExecutorSettings, chart scale) of a robot's default
    session on the bundled map."""
    ph = pp.Phantom.load("2tumors")
    robot = load_robot(robot_name)
    scene, scale = build_scene(robot, ph.extent)
    with connect(robot_name, backend="sim", scene=scene, robot=robot) as arm:
        ex = executor_settings(Settings(robot=robot_name), robot, arm, default_depth(robot, ph), 1e-4)
    tm, chart_scale = chart_time_model(robot_name, ph.extent)
    assert chart_scale == scale
    return tm, ex, scale


def test_chart_time_model_scales_speeds_only():
    """On a phantom chart 4 x the IREP's patch the speeds are 4 x the scene's, the
    durations the same as on a chart the patch holds at scale 1."""
    small, s1 = chart_time_model("irep", (0.02, 0.02))
    big, s4 = chart_time_model("irep", (0.08, 0.08))
    assert s1 == 1.0 and s4 == pytest.approx(4.0)
    assert big.palpation_speed == pytest.approx(4 * small.palpation_speed)
    assert big.transfer_speed == pytest.approx(4 * small.transfer_speed, rel=0.02)
    assert big.probe_cycle == pytest.approx(small.probe_cycle, rel=0.02)
    assert big.transfer_overhead > 0 and big.plan_overhead > 0 and big.contact_overhead > 0


@pytest.mark.parametrize("robot_name", ["ur5", "dvrk_psm", pytest.param("irep", marks=pytest.mark.slow)])
def test_discrete_time_model_matches_the_adapter_clock(robot_name):
    """10 guarded probes on the bundled phantom: the model's robot time (each transfer
    between the probed points transfer_overhead plus its distance at transfer_speed, a
    probe cycle each) is within 10 % of the robot time the simulated adapter's clock
    measured."""
    tm, ex, scale = _time_model(robot_name)
    assert tm.probe_cycle > 2 * ex.approach_height / ex.probe_speed        # down and up at least
    res = run_session(robot=robot_name, mode="discrete", budget=10, seed=0)
    pts = res.search.points                                                # the phantom chart
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    model = np.sum(tm.transfer_overhead + d / tm.transfer_speed) + 10 * tm.probe_cycle
    assert model == pytest.approx(res.search.robot_time, rel=0.10)


@pytest.mark.parametrize("robot_name", ["ur5", pytest.param("dvrk_psm", marks=pytest.mark.slow),
                                        pytest.param("irep", marks=pytest.mark.slow)])
def test_continuous_time_model_matches_the_adapter_clock(robot_name):
    """A 40 s continuous session with the default planner: the model's robot time (the
    start probe's cycle, the first plan's indentation, then each executed plan's arc at
    palpation_speed plus plan_overhead, the plans after the first continuing in contact)
    is within 10 % of the simulated adapter's clock."""
    tm, ex, scale = _time_model(robot_name)
    assert 0 < tm.plan_overhead < tm.contact_overhead
    res = run_session(robot=robot_name, mode="continuous", budget=None, time_budget=40.0, seed=1)
    arcs = np.array(res.search.extra["plan_lengths"])                      # the phantom chart (m)
    assert arcs.size >= 2 and res.search.robot_time >= 40.0
    model = tm.probe_cycle + tm.contact_overhead + np.sum(arcs / tm.palpation_speed + tm.plan_overhead)
    assert model == pytest.approx(res.search.robot_time, rel=0.10)

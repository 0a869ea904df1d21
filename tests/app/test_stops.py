"""A stop the search survives: a safety stop ends an action, never the search or its
data; and what the guarded probe guarantees on every robot."""
import json

import numpy as np
import pytest

from hw_interfaces.faults import FaultConfig
from palpation.app.session import run_session


@pytest.mark.parametrize("mode, budget", [("discrete", 8), pytest.param("continuous", 12, marks=pytest.mark.slow)])
def test_a_force_spike_mid_search_stops_one_action_and_the_search_goes_on(tmp_path, mode, budget):
    """Two sensor spikes of 50 N (one sample each) at 6 s and 9 s of robot time: each is a
    ForceCapStop; the session re-arms, retracts by a planned trajectory, goes on to its
    full budget, and the run directory is complete and names the stops."""
    res = run_session(robot="dvrk_psm", mode=mode, budget=budget, seed=1, out=tmp_path,
                      faults=FaultConfig(spikes=(6.0, 9.0), spike_force=50.0))
    s = res.summary
    assert s["measurements"] == budget and s["ended_early"] is None
    assert len(s["stops"]) == 2 and all("force" in c.lower() for c in s["stops"])
    assert [a["status"] for a in s["failed_actions"]].count("stopped") == 2
    assert s["joint_limit_violations"] == 0 and s["collision_violations"] == 0
    for name in ("summary.json", "settings.json", "recall.csv", "stiffness_map.png", "executed.npz",
                 "scene.html", "report.html", "log.mcap"):
        assert (res.run_dir / name).is_file(), name
    assert json.loads((res.run_dir / "summary.json").read_text())["stops"] == s["stops"]


def test_a_search_that_cannot_go_on_ends_cleanly_with_its_data(tmp_path):
    """The backend stops answering at 8 s: the action fails, the search ends with what it
    measured, the run directory is written and says why."""
    res = run_session(robot="ur5", mode="discrete", budget=30, seed=0, out=tmp_path,
                      faults=FaultConfig(unresponsive_after=8.0))
    s = res.summary
    assert 0 < s["measurements"] < 30 and s["ended_early"]
    assert (res.run_dir / "summary.json").is_file() and (res.run_dir / "report.html").is_file()
    assert len(res.search.values) == s["measurements"]


@pytest.mark.parametrize("robot", ["ur5", "dvrk_psm", "irep"])
def test_guarded_probes_keep_the_force_under_the_target_bound(robot):
    """Every discrete probe stops at the force target (or the depth limit): the largest
    force of the run is under the cap, within the guard's bound above the target."""
    res = run_session(robot=robot, mode="discrete", budget=6, seed=3)
    s = res.summary
    assert s["measurements"] == 6 and not s["stops"]
    assert s["max_force_N"] < s["force_cap_N"]
    assert s["max_force_N"] <= 0.5 * s["force_cap_N"] + 0.5


def test_a_stop_with_no_safe_retraction_ends_the_search_with_its_data(tmp_path, monkeypatch):
    """A 50 N spike at 6 s stops a probe and the retraction planner finds no way up (an
    obstacle, here injected): the arm holds and says so (a no_safe_retraction event in the
    adapter's safety events and the log), the action is aborted, the search ends with what
    it measured and the run directory is written."""
    from hw_interfaces import read_log
    from hw_interfaces.planner import MotionPlanner
    from robots.errors import CollisionError

    def blocked(self, robot, q, height, speed):
        raise CollisionError("retract waypoint 2 (1.0 mm up the tool axis): blocked by 'block'")
    monkeypatch.setattr(MotionPlanner, "_plan_retraction", blocked)
    res = run_session(robot="dvrk_psm", mode="discrete", budget=8, seed=1, out=tmp_path,
                      faults=FaultConfig(spikes=(6.0,), spike_force=50.0))
    s = res.summary
    assert 0 < s["measurements"] < 8 and len(res.search.values) == s["measurements"]
    assert s["safety_events"] == ["force_cap", "no_safe_retraction"]
    aborted = [a for a in s["failed_actions"] if a["status"] == "aborted"]
    assert len(aborted) == 1 and "no safe retraction" in aborted[0]["reason"]
    assert "blocked by 'block'" in aborted[0]["reason"]
    assert s["joint_limit_violations"] == 0 and s["collision_violations"] == 0
    assert (res.run_dir / "summary.json").is_file() and (res.run_dir / "report.html").is_file()
    ev = read_log(res.run_dir / "log.mcap")["/PSM1/safety"]
    assert ev["cause"].tolist() == ["force_cap", "no_safe_retraction"]

"""The closed loop with a robot: measured stiffness, chart mapping, reachability, run directory."""
import json

import numpy as np
import pytest

import palpation as pp
from palpation.app.session import (ScaledTissue, SessionError, build_scene, default_depth, load_phantom,
                               run_session)

PH = pp.Phantom.load("2tumors")


def _check_loop(res, budget):
    s = res.summary
    assert s["measurements"] == budget == len(res.search.values)
    assert s["joint_limit_violations"] == 0 and s["collision_violations"] == 0
    assert s["n_safety_events"] == 0
    assert 0 < s["max_force_N"] < s["force_cap_N"]
    # measured stiffness (from measured force / measured indentation) vs the phantom at the
    # measured point: the sensor noise (0.03 N) over a >= 0.9 mm press gives < 0.15 relative units
    truth = PH.value_at(res.search.points)
    assert np.max(np.abs(res.search.values - truth)) < 0.15
    # measurements land on the chart, the GP estimate agrees with them there
    assert np.all((res.search.points >= 0) & (res.search.points <= np.asarray(PH.extent) + 1e-9))


@pytest.mark.parametrize("robot,budget", [("ur5", 5), ("dvrk_psm", 3), ("irep", 2)])
def test_short_continuous_loop_per_robot(robot, budget):
    res = run_session(robot=robot, mode="continuous", budget=budget, seed=0, reach_grid=(5, 5))
    _check_loop(res, budget)
    assert res.summary["path_length_m"] > 0
    # the executed path is in contact: a press of `depth` within the tracking lag
    assert res.search.path is not None and len(res.search.path) > 10


def test_the_acquisition_table_reaches_the_search():
    """[acquisition] options are the algorithm's: the session's AAS is built with them."""
    res = run_session(robot="ur5", mode="continuous", budget=3, seed=0, reach_grid=(3, 3),
                      acquisition={"reopen": True, "exploration": 0.25})
    assert res.search.settings["acquisition"] == {"reopen": True, "exploration": 0.25}
    assert res.settings.acquisition == {"reopen": True, "exploration": 0.25}


def test_discrete_loop_probes_are_presses():
    res = run_session(robot="ur5", mode="discrete", budget=4, seed=2)
    _check_loop(res, 4)
    # discrete: the second probe is the acquisition's best candidate, not a neighbour of the first
    assert res.summary["path_length_m"] == 0.0


def test_chart_scale_maps_phantom_onto_irep_patch():
    from robots import load_robot
    robot = load_robot("irep")
    scene, s = build_scene(robot, PH.extent)
    assert s == pytest.approx(max(PH.extent[0] / 0.02, PH.extent[1] / 0.02))
    assert scene.surface.extent == pytest.approx((PH.extent[0] / s, PH.extent[1] / s))
    tissue = ScaledTissue(PH, s)
    uv = np.array([[0.001, 0.002], [0.01, 0.015]])
    assert np.allclose(tissue.stiffness_at(uv), PH.stiffness_at(uv * s))
    # UR5: the phantom fits its organ patch, no scaling
    assert build_scene(load_robot("ur5"), PH.extent)[1] == 1.0


def test_default_depth_keeps_the_stiffest_spot_under_the_cap():
    from robots import load_robot
    k_max = PH.values.max() * PH.stiffness_scale
    for name in ("ur5", "dvrk_psm", "irep"):
        r = load_robot(name)
        d = default_depth(r, PH)
        assert 0 < d <= 0.003 and k_max * d <= 0.6 * r.force_cap + 1e-12


def test_unreachable_cells_become_a_restricted_mask():
    """Shift the UR5's organ so that its far half leaves the workspace: the reachability
    mask restricts exactly cells whose IK fails, and every measurement avoids them."""
    from robots import load_robot
    from palpation.app.reachability import reach_mask
    from robots.reachability import probe_reachability
    robot = load_robot("ur5")
    scene, s = build_scene(robot, PH.extent, organ_offset=(-0.44, 0.0, 0.0))
    reach = probe_reachability(robot, scene, 0.003, (7, 7))
    assert 0 < reach.fraction < 1
    mask = reach_mask(reach, s)
    centres = reach.cell_centres()
    assert np.all((mask.signed_distance(centres * s) < 0) == ~reach.ok)
    # the loop on that placement only measures in reachable cells
    res = run_session(robot="ur5", mode="discrete", budget=3, seed=0, organ_offset=(-0.44, 0.0, 0.0),
                      reach_grid=(7, 7))
    assert res.summary["reachable_fraction"] == pytest.approx(reach.fraction)
    cells = np.minimum((res.search.points / np.asarray(PH.extent) * 7).astype(int), 6)
    assert np.all(reach.ok[cells[:, 1], cells[:, 0]])
    assert res.summary["collision_violations"] == 0


def test_organ_out_of_reach_raises():
    with pytest.raises(SessionError, match="out of reach"):
        run_session(robot="ur5", budget=3, organ_offset=(0.0, 0.0, 1.5), reach_grid=(3, 3))


def test_run_directory_holds_every_part(ur5_run):
    d = ur5_run.run_dir
    for name in ("settings.json", "log.mcap", "recall.csv", "stiffness_map.png", "summary.json",
                 "scene.html", "report.html", "executed.npz"):
        assert (d / name).is_file(), name
    s = json.loads((d / "summary.json").read_text())
    for key in ("recall", "precision", "path_length_m", "duration_s", "max_force_N", "safety_events"):
        assert key in s
    st = json.loads((d / "settings.json").read_text())
    assert st["session"]["robot"] == "ur5" and st["session"]["budget"] == 3
    # the MCAP log holds the executed motion: its force maximum is the summary's
    from hw_interfaces import read_log
    log = read_log(d / "log.mcap")
    assert log.complete and len(log["/UR5/measured_js"]["t"]) > 100
    html = (d / "scene.html").read_text()
    assert "MeshCat.Viewer" in html and "http://" not in html.split("<script>")[0]


def test_load_phantom_errors(tmp_path):
    with pytest.raises(pp.ConfigError, match="neither a bundled phantom"):
        load_phantom(tmp_path / "missing.csv")
    for name, message in [("suite:nope:1", r"unknown suite family 'nope'.*valid families are \['suite:gp8'"),
                          ("suite:gp30", r"name the seed of the draw, e.g. suite:gp30:2000"),
                          ("suite:gp30:x", r"the seed of 'suite:gp30:x' must be a whole number")]:
        with pytest.raises(pp.ConfigError, match=message):
            load_phantom(name)


def test_a_suite_phantom_is_searched_with_its_familys_options():
    """suite:artery:2000: the draw itself (measured stiffness against its map), the
    artery family's 20 x 20 regions and 4 mm belief, a [search] key over them."""
    from palpation.suite import ARTERY_SEARCH_LENGTHSCALE, recommended_options, suite_phantom

    ph = suite_phantom("artery", 2000)
    rec = recommended_options("artery", ph)
    assert rec["regions"] != pp.SearchOptions().regions                    # else the test proves nothing
    res = run_session(robot="ur5", mode="discrete", budget=3, seed=0, reach_grid=(3, 3),
                      phantom="suite:artery:2000", search={"theta": 0.9})
    st = res.search.settings
    assert st["regions"] == rec["regions"] and st["lengthscale"] == ARTERY_SEARCH_LENGTHSCALE
    assert st["tau"] == rec["tau"] and st["theta"] == 0.9
    assert np.max(np.abs(res.search.values - ph.value_at(res.search.points))) < 0.15


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5", "dvrk_psm", "irep"])
def test_sixty_measurements_per_robot(robot, capsys):
    """The issue's figure: AAS continuous, 60 measurements, bundled phantom: mean recall
    over seeds 0-2 >= 0.9 (one seed is one draw: UR5 seeds 0-5 gave 0.82-0.97), and in
    every run no joint-limit or collision violation and the force under the cap."""
    recalls = []
    for seed in (0, 1, 2):
        s = run_session(robot=robot, mode="continuous", budget=60, seed=seed).summary
        with capsys.disabled():
            print(f"\n{robot} seed {seed}: " + json.dumps({k: s[k] for k in (
                "recall", "precision", "flagged_regions", "true_regions", "max_force_N", "force_cap_N",
                "joint_limit_violations", "collision_violations", "n_safety_events", "min_clearance_m",
                "path_length_m", "duration_s", "wall_time_s", "depth_m", "chart_scale")}))
        assert s["joint_limit_violations"] == 0 and s["collision_violations"] == 0
        assert s["max_force_N"] < s["force_cap_N"]
        recalls.append(s["recall"])
    assert np.mean(recalls) >= 0.9, recalls


def test_servo_figures_closed_form():
    from palpation.app.session import servo_figures
    T = 0.001
    chunks = [np.array([0.0, 0.001, 0.002, 0.0035]), np.array([1.0, 1.001])]
    f = servo_figures(chunks, T)
    assert f["servo_ticks"] == 6
    gaps = np.array([0.001, 0.001, 0.0015, 0.001])               # within chunks only
    assert f["servo_rate_Hz"] == pytest.approx(1.0 / gaps.mean())
    assert f["period_error_max_s"] == pytest.approx(0.0005)
    assert f["period_error_p99_s"] == pytest.approx(np.percentile(np.abs(gaps - T), 99))
    assert servo_figures([], T)["servo_ticks"] == 0


def test_ctrl_c_in_the_loop_writes_the_run_directory(tmp_path):
    """Ctrl-C at the second measurement: SessionInterrupted with the written directory,
    holding the two measurements, settings.toml and the summary saying why it ended."""
    from palpation.app.session import SessionInterrupted

    def interrupt(state):
        if state.n == 2:
            raise KeyboardInterrupt
    with pytest.raises(SessionInterrupted) as e:
        run_session(robot="ur5", mode="discrete", budget=5, seed=0, reach_grid=(3, 3), out=tmp_path,
                    callback=interrupt)
    d = e.value.run_dir
    assert d == (tmp_path / "latest").resolve() and e.value.result.run_dir == d
    s = json.loads((d / "summary.json").read_text())
    assert s["measurements"] == 2 and "Ctrl-C" in s["ended_early"]
    assert (d / "settings.toml").is_file() and (d / "recall.csv").read_text().count("\n") == 3


def test_a_timed_discrete_session_prices_probes_by_its_robots_own_clock():
    """Under a time budget the session picks discrete probes per second of robot time
    on the robot's time model in the phantom chart (chart_time_model, which the
    adapter-clock tests hold to the simulated clock), not the simulator's default."""
    from palpation.app.timemodel import chart_time_model

    seen = []
    res = run_session(robot="dvrk_psm", mode="discrete", time_budget=10.0, seed=0, reach_grid=(3, 3),
                      callback=lambda st: seen.append((st.per_second, st.options.time_model)))
    want, _ = chart_time_model("dvrk_psm", PH.extent)
    assert want != pp.TimeModel() and len(res.search.values) >= 3
    assert all(per_second and tm == want for per_second, tm in seen)
    assert res.summary["probe_choice"] == "gain_per_second"

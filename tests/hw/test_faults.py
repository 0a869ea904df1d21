"""Fault injection: every fault ends with the arm held (or braked) and the log readable."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hw_interfaces import (BackendTimeout, FaultConfig, ForceCapStop, OperatingState,
                           SensorFaultStop, StaleDataStop, connect, dry_run, read_log)

from hwkit import InclusionTissue, UniformTissue, press_config, quintic_trajectory


def _run(platform, tmp_path, faults=None, tissue=None, depth=None, fraction=0.3):
    path = tmp_path / "log.mcap"
    arm = connect(platform, tissue=tissue or UniformTissue(500.0), log=path,
                  faults=FaultConfig())
    with arm:
        if faults is not None:  # faults start `faults.start` after homing
            arm.safety._backend.config = replace(faults, start=arm.clock.now() + faults.start)
        r = arm.robot
        if depth is None:
            goal = r.q_home + 0.02 * (r.q_max - r.q_min) * 0.1
        else:
            goal = press_config(arm, depth)
        rep = dry_run(arm, quintic_trajectory(r.q_home, goal, r, arm.period, fraction))
        sim = arm.safety._backend.inner
        arm.clock.sleep(0.6)  # the arm is held (or settles)
        sim.read_state()
        q1 = sim.true_q
        arm.clock.sleep(0.1)
        sim.read_state()
        q2 = sim.true_q
        state = arm.operating_state
    log = read_log(path)
    return rep, state, np.max(np.abs(q2 - q1)), log, arm


def _assert_log_intact(log, arm, cause=None):
    assert log.complete
    a = arm.spec.arm_name
    assert len(log[f"/{a}/measured_js"]["t"]) > 10
    assert np.all(np.diff(log[f"/{a}/servo_jp"]["t"]) >= 0)
    if cause is not None:
        assert cause in log[f"/{a}/safety"]["cause"].tolist()


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])
def test_occasional_dropped_packets_are_tolerated(platform, tmp_path):
    base, *_ = _run(platform, tmp_path / "a")
    rep, state, drift, log, arm = _run(platform, tmp_path / "b",
                                        FaultConfig(seed=3, drop_commands=0.1, drop_readings=0.1))
    assert rep.ok and state is OperatingState.ENABLED
    inj = arm.safety._backend
    assert inj.n_dropped_commands > 0 and inj.n_dropped_readings > 0
    assert rep.max_tracking_error < 5 * base.max_tracking_error + 1e-4
    _assert_log_intact(log, arm)


def test_heavy_packet_loss_is_a_stale_data_stop(tmp_path):
    rep, state, drift, log, arm = _run("dvrk_psm", tmp_path,
                                        FaultConfig(seed=1, start=0.02, drop_readings=0.95))
    assert isinstance(rep.stop, StaleDataStop) and state is OperatingState.FAULT
    assert drift < 1e-4
    _assert_log_intact(log, arm, "stale_data")


@pytest.mark.parametrize("platform", ["ur5", "irep"])
def test_late_packets(platform, tmp_path):
    base, *_ = _run(platform, tmp_path / "a")
    rep, state, _, log, arm = _run(platform, tmp_path / "b",
                                   FaultConfig(late_commands=2, late_readings=2))
    assert rep.ok  # a little lateness: tracked, with a larger error
    assert rep.max_tracking_error > base.max_tracking_error
    _assert_log_intact(log, arm)
    stale = arm.spec.stale_periods
    rep, state, drift, log, arm = _run(platform, tmp_path / "c",
                                       FaultConfig(start=0.01, late_readings=stale + 3))
    assert isinstance(rep.stop, StaleDataStop) and state is OperatingState.FAULT
    assert drift < 1e-4
    _assert_log_intact(log, arm, "stale_data")


def test_sensor_spike_trips_the_force_cap_and_holds(tmp_path):
    rep, state, drift, log, arm = _run("dvrk_psm", tmp_path,
                                       FaultConfig(spikes=(0.02,), spike_force=50.0))
    assert isinstance(rep.stop, ForceCapStop) and state is OperatingState.FAULT
    assert rep.stop.t == pytest.approx(arm.safety.events[0].t)
    assert drift < 1e-4  # the arm holds (the layer moves nothing of its own)
    raw_z = log["/PSM1/measured_cf"]["raw"][:, 2]
    assert raw_z.max() > 40.0  # the spike is in the log
    _assert_log_intact(log, arm, "force_cap")


@pytest.mark.parametrize("platform", ["ur5", "irep"])
def test_nan_readings_are_a_sensor_fault(platform, tmp_path):
    rep, state, drift, log, arm = _run(platform, tmp_path, FaultConfig(nan_at=(0.03,)))
    assert isinstance(rep.stop, SensorFaultStop) and state is OperatingState.FAULT
    assert drift < 1e-4
    _assert_log_intact(log, arm, "sensor_fault")


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])  # IREP: see test_conformance
def test_inclusion_too_stiff_for_the_depth(platform, tmp_path):
    probe = connect(platform)
    cap, k0 = probe.robot.force_cap, 0.3 * probe.robot.force_cap / 0.002
    probe.close()
    centre = np.array([0.5, 0.5])  # chart fraction; the home tip is above the centre
    rep_host, state, _, log, arm = _run(
        platform, tmp_path / "a", depth=0.002,
        tissue=InclusionTissue(k0, 50 * k0, centre * 10, 0.001), fraction=0.6)  # off the chart
    assert rep_host.ok and 0.2 * cap < rep_host.max_force < 0.5 * cap
    e = np.array(arm.scene.surface.extent)
    rep, state, drift, log, arm = _run(
        platform, tmp_path / "b", depth=0.002,
        tissue=InclusionTissue(k0, 50 * k0, centre * e, 0.25 * e.min()), fraction=0.6)
    assert isinstance(rep.stop, ForceCapStop) and state is OperatingState.FAULT
    assert drift < 1e-4
    _assert_log_intact(log, arm, "force_cap")


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm", "irep"])
def test_backend_that_stops_answering_times_out(platform, tmp_path):
    path = tmp_path / "log.mcap"
    with connect(platform, log=path, faults=FaultConfig(unresponsive_after=1e9)) as arm:
        t_dead = arm.clock.now() + 0.01
        arm.safety._backend.config = FaultConfig(unresponsive_after=t_dead)
        r = arm.robot
        h = arm.move_jp(r.q_home + 0.05 * (r.q_max - r.q_min) * 0.1)
        with pytest.raises(BackendTimeout, match="did not answer .* within 100.0 ms"):
            h.wait()
        assert arm.clock.now() < t_dead + 1.0  # bounded: no hang
        with pytest.raises(BackendTimeout):
            arm.measured_js()
    log = read_log(path)  # the context exit still closed the log
    assert log.complete and len(log[f"/{arm.spec.arm_name}/servo_jp"]["t"]) > 0


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm", "irep"])
def test_a_stuck_force_sensor_stops_the_arm_after_stuck_periods_and_not_before(platform, tmp_path):
    """The raw wrench repeated bit for bit (fresh stamps, live joints): stuck_periods - 3
    repeated ticks pass, stuck_periods + 3 stop the arm with a SensorFaultStop."""
    with connect(platform, tissue=UniformTissue(500.0), faults=FaultConfig()) as arm:
        n, T = arm.safety.config.stuck_periods, arm.period
        assert n is not None and n * T == pytest.approx(0.1)           # 100 ms on every platform
        fi = arm.safety._backend
        for ticks, stops in ((n - 3, False), (n + 3, True)):
            fi.config = FaultConfig(start=arm.clock.now() + T, stuck_after=0.0)
            arm.clock.sleep((ticks + 1) * T)
            arm.measured_js()                                            # a lazy backend ticks up to now
            fi.config = FaultConfig()                                    # readings move again
            arm.clock.sleep(5 * T)
            arm.measured_js()
            assert (arm.safety.fault is not None) is stops
        assert isinstance(arm.safety.fault, SensorFaultStop) and "same wrench" in str(arm.safety.fault)


def test_stuck_check_is_off_for_a_noise_free_simulated_sensor_and_validated():
    from hw_interfaces import SafetyConfig, SetupError, SimParams
    exact = SimParams(ft_noise_sd=0.0, ft_torque_noise_sd=0.0)
    with connect("ur5", sim_params=exact) as arm, \
            connect("ur5", sim_params=exact, faults=FaultConfig()) as wrapped:
        assert arm.safety.config.stuck_periods is None and wrapped.safety.config.stuck_periods is None
        arm.clock.sleep(0.5)                       # out of contact: one wrench, 250 ticks
        arm.measured_js()
        assert arm.safety.fault is None
    with connect("ur5") as arm:
        assert arm.safety.config.stuck_periods == 50
    ws = (np.zeros(3), np.ones(3))
    for bad in (1, 0, 2.5):
        with pytest.raises(SetupError, match="stuck_periods"):
            SafetyConfig(force_cap=5.0, workspace=ws, stuck_periods=bad)

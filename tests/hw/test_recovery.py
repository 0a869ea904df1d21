"""A safety layer that only checks: stops hold (no motion of its own), re-arming with the
force still over the cap enters a recovery state that a planned retraction leaves, and
the stops that cannot be recovered from say so. Commands are counted where the
simulated backend receives them."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hw_interfaces import (FaultConfig, ForceCapStop, OperatingState, RecoveryStop,
                           SensorFaultStop, StaleDataStop, StateError, connect, dry_run,
                           read_log)
from robots.timing import time_waypoints

from hwkit import (UniformTissue, count_commands, ik_position, press_config,
                   quintic_trajectory)


# platform: (stiffness as a multiple of cap / depth, fraction of the joint limits of the
# press): the force the arm is held at after the stop is 1.1-1.2 x the cap (the press
# goes on for up to a period after the force crosses it), under the recovery cap.
OVER = {"ur5": (8.0, 0.3), "dvrk_psm": (20.0, 0.3), "irep": (40.0, 0.6)}


def _over_force(platform, tmp_path, depth=0.002, **kw):
    """An arm that pressed, guard off, into tissue too stiff for `depth` and was stopped
    by the force cap: (arm, the press's DryRunReport, the list of command times)."""
    k_factor, fraction = OVER[platform]
    probe = connect(platform)
    cap = probe.robot.force_cap
    probe.close()
    arm = connect(platform, tissue=UniformTissue(k_factor * cap / depth),
                  log=tmp_path / "log.mcap", **kw)
    arm.__enter__()
    sent = count_commands(arm)
    q_press = press_config(arm, depth)
    rep = dry_run(arm, quintic_trajectory(arm.robot.q_home, q_press, arm.robot, arm.period,
                                          fraction))
    assert isinstance(rep.stop, ForceCapStop)
    return arm, rep, sent


def _normal(arm):
    surf = arm.scene.surface
    T, _ = arm.measured_cp()
    return surf.normal(surf.project(T[:3, 3][None])[0])[0]


def _force(arm):
    w, _ = arm.measured_cf()
    return float(np.linalg.norm(w[:3]))


def _reversed_press(arm, rep):
    """The press run backwards from where the arm stands, timed from rest: the commands it
    sent, those above the measured tip (along the normal), in reverse order, from the
    measured joints, by robots.timing.time_waypoints."""
    r = arm.robot
    q_now, _ = arm.measured_js()
    p_now = r.fk(q_now)[:3, 3]
    n = _normal(arm)
    cmds = rep.q_cmd[::-1][::10]
    above = np.array([(r.fk(q)[:3, 3] - p_now) @ n > 1e-5 for q in cmds])
    Q = np.vstack([q_now, cmds[above]])
    return time_waypoints(Q, r.v_max, r.a_max, r.j_max, arm.servo_rate)


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm", "irep"])
def test_over_force_holds_then_recovers_through_a_planned_retraction(platform, tmp_path):
    arm, rep, sent = _over_force(platform, tmp_path)
    cap = arm.robot.force_cap
    try:
        n_at_stop = len(sent)
        sim = arm.safety._backend
        q_stop = sim.true_q
        arm.clock.sleep(0.5)
        sim.read_state()
        assert len(sent) == n_at_stop                   # the layer sent nothing of its own
        np.testing.assert_array_equal(sim.true_q, q_stop)  # held where it stopped
        assert arm.operating_state is OperatingState.FAULT
        f_stop = _force(arm)
        assert f_stop > cap + 4 * arm.spec.sim.ft_noise_sd  # still pressing over the cap
        with pytest.raises(StateError, match="enable"):
            arm.servo_jp(arm.measured_js()[0])
        arm.enable()                                    # re-arms into recovery
        assert arm.recovering and arm.operating_state is OperatingState.ENABLED
        assert arm.safety.state == "RECOVERING"
        # a command that pushes deeper stops and is not forwarded
        q_now, _ = arm.measured_js()
        deeper = ik_position(arm.robot, q_now,
                             arm.robot.fk(q_now)[:3, 3] - 2e-4 * _normal(arm))
        n0 = len(sent)
        with pytest.raises(RecoveryStop, match="into the contact force.*retract"):
            arm.servo_jp(deeper)
        assert len(sent) == n0 and arm.operating_state is OperatingState.FAULT
        arm.enable()
        assert arm.recovering
        # the planned retraction streams through every check and ends the recovery
        back = _reversed_press(arm, rep)
        out = dry_run(arm, back)
        assert out.ok and out.stop is None, out.stop
        assert not arm.recovering and arm.safety.state == "ARMED"
        assert len(sent) - n0 == out.n_ticks            # only the retraction's commands
        assert _force(arm) < 0.1 * cap                  # out of contact
        arm.servo_jp(arm.measured_js()[0])              # normal commands again
    finally:
        arm.close()
    log = read_log(tmp_path / "log.mcap")
    a = arm.spec.arm_name
    ev = log[f"/{a}/safety"]
    causes, states = ev["cause"].tolist(), ev["state"].tolist()
    assert causes == ["force_cap", "recovering", "force_recovery", "recovering", "recovered"]
    assert states == ["FAULT", "RECOVERING", "FAULT", "RECOVERING", "ENABLED"]
    assert set(log[f"/{a}/servo_jp"]["source"].tolist()) <= {"user", "move"}


def test_recovery_cap_and_unrecoverable_force(tmp_path):
    arm, rep, sent = _over_force("dvrk_psm", tmp_path)
    cfg = arm.safety.config
    assert cfg.recovery_cap == pytest.approx(1.5 * cfg.force_cap)
    sim = arm.safety._backend
    k = sim.tissue.k
    try:
        # the tissue pushes harder while the arm is held: above the recovery cap there is
        # no safe retraction under power; re-arming is refused and says what to do
        sim.tissue = UniformTissue(2.5 * k)
        arm.clock.sleep(2 * arm.period)  # the next readings show it
        n0 = len(sent)
        with pytest.raises(StateError, match="recovery cap.*by hand"):
            arm.enable()
        assert arm.operating_state is OperatingState.FAULT and len(sent) == n0
        sim.tissue = UniformTissue(k)
        arm.clock.sleep(2 * arm.period)
        arm.enable()
        assert arm.recovering
        # recovering, the force rises past the recovery cap: a force-cap stop again
        sim.tissue = UniformTissue(2.5 * k)
        arm.clock.sleep(2 * arm.period)
        with pytest.raises(ForceCapStop, match="recovery cap"):
            arm.servo_jp(arm.measured_js()[0])
        assert arm.operating_state is OperatingState.FAULT and len(sent) == n0
    finally:
        arm.close()


def test_spike_in_contact_stops_with_no_command_after_and_re_arms(tmp_path):
    path = tmp_path / "log.mcap"
    with connect("dvrk_psm", tissue=UniformTissue(500.0), log=path,
                 faults=FaultConfig()) as arm:
        sent = count_commands(arm)
        r = arm.robot
        q_press = press_config(arm, 0.001)          # 0.5 N, well under the 3 N cap
        traj = quintic_trajectory(r.q_home, q_press, r, arm.period, 0.3, hold=0.5)
        t_spike = traj.t[-1] - 0.25                 # during the hold, in contact
        inj = arm.safety._backend
        inj.config = replace(FaultConfig(spikes=(t_spike,), spike_force=50.0),
                             start=arm.clock.now() + arm.period)  # + the stream's first tick
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, ForceCapStop) and "enable()" in rep.stop.message
        t_stop = rep.stop.t
        arm.clock.sleep(0.5)
        arm.measured_js()
        assert [t for t in sent if t > t_stop] == []    # nothing generated after the stop
        assert arm.operating_state is OperatingState.FAULT
        assert _force(arm) < arm.robot.force_cap        # the real force never was over
        arm.enable()                                    # re-arm works, no recovery needed
        assert not arm.recovering and arm.operating_state is OperatingState.ENABLED
        arm.move_jp(r.q_home).wait()
    log = read_log(path)
    assert log["/PSM1/safety"]["cause"].tolist() == ["force_cap"]
    assert log["/PSM1/measured_cf"]["raw"][:, 2].max() > 40.0  # the spike is in the log
    assert "retract" not in log["/PSM1/servo_jp"]["source"].tolist()


@pytest.mark.parametrize("platform", ["ur5", "irep"])
def test_nan_reading_stops_with_no_command_after(platform, tmp_path):
    with connect(platform, tissue=UniformTissue(500.0), faults=FaultConfig()) as arm:
        sent = count_commands(arm)
        r = arm.robot
        traj = quintic_trajectory(r.q_home, press_config(arm, 0.001), r, arm.period, 0.3)
        t_nan = arm.clock.now() + 0.05
        arm.safety._backend.config = FaultConfig(nan_at=(t_nan,))
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, SensorFaultStop)
        arm.clock.sleep(0.2)
        arm.safety._backend.read_state()
        assert [t for t in sent if t >= t_nan - 1e-9] == []
        assert arm.operating_state is OperatingState.FAULT


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])
def test_frozen_sensor_stops_commands_past_the_stale_limit(platform, tmp_path):
    """Readings stop coming (every tick dropped from t_freeze on). A caller that only
    streams (no reads) is stopped by the command check: nothing reaches the backend once
    the latest reading is older than stale_periods; re-arming is refused while frozen."""
    with connect(platform, faults=FaultConfig()) as arm:
        sent = count_commands(arm)
        T, limit = arm.period, arm.safety.config.stale_periods * arm.period
        q, _ = arm.measured_js()
        t_freeze = arm.clock.now() + 5 * T
        arm.safety._backend.config = FaultConfig(seed=1, start=t_freeze, drop_readings=1.0)
        with pytest.raises(StaleDataStop, match="command refused") as ei:
            t_next = arm.clock.now()
            for _ in range(1000):
                arm.servo_jp(q)
                t_next += T
                arm.clock.sleep_until(t_next)
        assert t_freeze < ei.value.t <= t_freeze + limit + 2 * T
        assert [t for t in sent if t > t_freeze + limit + T] == []
        with pytest.raises(StateError, match="no reading"):
            arm.enable()
        assert arm.operating_state is OperatingState.FAULT

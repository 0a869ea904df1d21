"""One conformance suite, run by every adapter against its simulated backend."""
from __future__ import annotations

import numpy as np
import pytest

from hw_interfaces import (AccelerationLimitStop, CommandError, ConfigLimitStop, EStopStop,
                           ForceCapStop, JointLimitStop, MotionTimeout, NonFiniteCommandStop,
                           OperatingState, SafetyStop, StateError, VelocityLimitStop,
                           WatchdogStop, WorkspaceStop, connect, dry_run, read_log)

from hwkit import UniformTissue, ik_position, press_config, quintic_trajectory


def _arm(platform, tmp_path, **kw):
    return connect(platform, tissue=kw.pop("tissue", UniformTissue(800.0)),
                   log=tmp_path / "log.mcap", **kw)


def _ramp_to_limit(arm, joint: int, beyond: float):
    """q samples streaming joint `joint` past its upper limit by `beyond` (slowly)."""
    r = arm.robot
    q0, _ = arm.measured_js()
    q1 = q0.copy()
    q1[joint] = r.q_max[joint] + beyond
    return quintic_trajectory(q0, q1, r, arm.period, fraction=0.2).q


def test_states_and_transitions(platform, tmp_path):
    arm = _arm(platform, tmp_path)
    assert arm.operating_state is OperatingState.DISABLED and not arm.is_homed
    q, _ = arm.measured_js()
    with pytest.raises(StateError, match="enable"):
        arm.servo_jp(q)
    arm.enable()
    assert arm.operating_state is OperatingState.ENABLED
    arm.home()
    assert arm.is_homed and not arm.is_busy
    arm.pause()
    assert arm.operating_state is OperatingState.PAUSED
    with pytest.raises(StateError, match="resume"):
        arm.servo_jp(q)
    arm.resume()
    arm.servo_jp(arm.measured_js()[0])
    arm.disable()
    assert arm.operating_state is OperatingState.DISABLED
    arm.close()
    with pytest.raises(StateError, match="closed"):
        arm.enable()
    log = read_log(tmp_path / "log.mcap")
    states = log[f"/{arm.spec.arm_name}/operating_state"]["state"].tolist()
    assert states[:3] == ["ENABLED", "ENABLED", "PAUSED"] and states[-1] == "DISABLED"


def test_readings_carry_timestamps_and_match_kinematics(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        q, t_q = arm.measured_js()
        T, t_p = arm.measured_cp()
        w, t_w = arm.measured_cf()
        assert t_q == t_p == t_w
        assert 0 <= arm.clock.now() - t_q < arm.period
        np.testing.assert_allclose(T, arm.robot.fk(q), atol=1e-12)
        assert w.shape == (6,)
        arm.clock.sleep(5 * arm.period)
        _, t2 = arm.measured_js()
        assert t2 == pytest.approx(t_q + 5 * arm.period)
        # free space after bias: only sensor noise is left (sd 0.03 N, bias error ~0.03/sqrt(50))
        f = np.array([arm.measured_cf()[0][:3] for _ in range(1) if arm.clock.sleep(arm.period) is None])
        assert np.all(np.abs(f) < 0.2)
        # the bias estimate recovers the simulator's bias
        true_bias = arm.safety._backend.true_bias
        assert np.all(np.abs(arm.calibration.bias[:3] - true_bias[:3]) < 5 * 0.03 / np.sqrt(50))


def test_servo_stream_tracks_and_move_reaches_goal(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        r = arm.robot
        q0, _ = arm.measured_js()
        goal = q0 + 0.05 * (r.q_max - r.q_min) * np.array([1, -1, 1, -1, 1, -1]) * 0.1
        h = arm.move_jp(goal)
        assert arm.is_busy
        h.wait()
        assert not arm.is_busy
        q, _ = arm.measured_js()
        assert np.max(np.abs(q - goal)) <= arm.spec.settle_tol
        sp, _ = arm.setpoint_js()
        np.testing.assert_allclose(sp, goal, atol=arm.spec.settle_tol)
        # streaming a timed trajectory back: the arm follows within delay + lag
        traj = quintic_trajectory(goal, q0, r, arm.period, fraction=0.3, hold=0.1)
        rep = dry_run(arm, traj)
        assert rep.ok and rep.n_ticks == len(traj.t)
        assert np.max(np.abs(rep.q[-1] - q0)) < 1e-4
    # every streamed setpoint in the log respects the velocity limit
    log = read_log(tmp_path / "log.mcap")
    cmd = log[f"/{arm.spec.arm_name}/servo_jp"]
    v = np.diff(cmd["position"], axis=0) / arm.period
    assert np.all(np.abs(v) <= r.v_max * 1.05 + 1e-9)


def test_move_wait_timeout_holds(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        r = arm.robot
        q0, _ = arm.measured_js()
        goal = q0 + 0.2 * (r.q_max - r.q_min) * 0.1
        h = arm.move_jp(goal)
        with pytest.raises(MotionTimeout, match="did not reach"):
            h.wait(timeout=5 * arm.period)
        assert not arm.is_busy and arm.operating_state is OperatingState.ENABLED
        q1, _ = arm.measured_js()
        arm.clock.sleep(0.05)
        q2, _ = arm.measured_js()
        assert np.max(np.abs(q2 - q1)) < 1e-3 * np.max(np.abs(goal - q0))  # held
        assert not np.allclose(q2, goal, atol=1e-4)


def test_wrong_length_is_refused_without_a_stop(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        q, _ = arm.measured_js()
        with pytest.raises(CommandError, match=r"shape \(5,\), expected \(6,\)"):
            arm.servo_jp(q[:5])
        with pytest.raises(CommandError, match="numeric vector"):
            arm.servo_jp("home")
        with pytest.raises(CommandError):
            arm.move_jp(np.zeros(7))
        assert arm.operating_state is OperatingState.ENABLED
        arm.servo_jp(q)


def _assert_stopped_and_logged(arm, path, cls):
    assert arm.operating_state is OperatingState.FAULT
    q1, _ = arm.measured_js()
    arm.clock.sleep(0.05)
    q2, _ = arm.measured_js()
    assert np.max(np.abs(q2 - q1)) < 1e-4  # held
    with pytest.raises(StateError, match="FAULT"):
        arm.servo_jp(q2)
    log = read_log(path)
    ev = log[f"/{arm.spec.arm_name}/safety"]
    assert cls.cause in ev["cause"].tolist()


ROLL_JOINT = {"ur5": 5, "dvrk_psm": 3, "irep": 1}  # roll joints: the tip stays in the box


def test_joint_limit_stop(platform, tmp_path):
    probe = connect(platform)
    j = ROLL_JOINT[platform]
    q0 = probe.robot.q_home.copy()
    q0[j] = probe.robot.q_max[j] - 0.003
    probe.close()
    arm = _arm(platform, tmp_path, q0=q0, auto_enable=False)
    arm.enable()
    with arm:
        with pytest.raises(JointLimitStop, match="outside") as ei:
            for q in _ramp_to_limit(arm, j, beyond=0.01):
                arm.servo_jp(q)
                arm.clock.sleep(arm.period)
        assert ei.value.cause == "joint_limit" and ei.value.detail["joint"] == j
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", JointLimitStop)
        arm.enable()  # re-arm
        assert arm.operating_state is OperatingState.ENABLED
        arm.servo_jp(arm.measured_js()[0])


def test_velocity_and_acceleration_stops(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        r, T = arm.robot, arm.period
        q, _ = arm.measured_js()
        step = np.zeros(r.nq)
        step[1] = 2.0 * r.v_max[1] * T  # twice the reachable step in one period
        with pytest.raises(VelocityLimitStop, match="v_max"):
            arm.servo_jp(q + step)
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", VelocityLimitStop)
        arm.enable()
        q, _ = arm.measured_js()
        step[1] = 0.5 * r.v_max[1] * T  # reachable in velocity, not from rest in acceleration
        with pytest.raises(AccelerationLimitStop, match="a_max"):
            arm.servo_jp(q + step)
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", AccelerationLimitStop)


def test_irep_bending_beyond_its_disc_is_a_config_limit_stop(tmp_path):
    room = (np.full(3, -1.0), np.full(3, 1.0))  # a workspace box that does not interfere
    with _arm("irep", tmp_path, workspace=room) as arm:
        r, pm = arm.robot, arm.robot.params.phi_max
        q0, _ = arm.measured_js()
        q1 = q0.copy()
        q1[2] = q1[3] = 0.95 * pm  # inside the box limits, bending 1.34 phi_max
        with pytest.raises(ConfigLimitStop, match="configuration constraints"):
            for q in quintic_trajectory(q0, q1, r, arm.period, fraction=0.2).q:
                arm.servo_jp(q)
                arm.clock.sleep(arm.period)
        q_sent, _ = arm.setpoint_js()
        assert pm - 0.01 < np.hypot(q_sent[2], q_sent[3]) <= pm + 1e-6  # stopped at the rim
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", ConfigLimitStop)


def test_non_finite_command_stop(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        q, _ = arm.measured_js()
        for bad in (np.nan, np.inf):
            q_bad = q.copy()
            q_bad[3] = bad
            with pytest.raises(NonFiniteCommandStop, match="NaN/Inf"):
                arm.servo_jp(q_bad)
            _assert_stopped_and_logged(arm, tmp_path / "log.mcap", NonFiniteCommandStop)
            arm.enable()
        with pytest.raises(NonFiniteCommandStop):
            arm.move_jp(q * np.nan)


def test_workspace_stop(platform, tmp_path):
    probe = connect(platform)
    tip = probe.robot.fk(probe.robot.q_home)[:3, 3]
    probe.close()
    box = (tip - 0.05, tip + np.array([0.05, 0.05, 0.05]))
    box[1][2] = tip[2] + 0.001  # 1 mm above home
    with _arm(platform, tmp_path, workspace=box) as arm:
        r = arm.robot
        q_up = ik_position(r, r.q_home, tip + np.array([0.0, 0.0, 0.004]))  # 3 mm out
        traj = quintic_trajectory(r.q_home, q_up, r, arm.period, fraction=0.2)
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, WorkspaceStop) and not rep.ok
        assert rep.tip[:, 2].max() <= box[1][2] + 1e-3
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", WorkspaceStop)


def test_force_cap_stops_within_one_period_and_holds(platform, tmp_path):
    # an inclusion far too stiff for the commanded depth: cap / k << depth
    probe = connect(platform)
    cap = probe.robot.force_cap
    probe.close()
    depth = 0.002
    k = 20 * cap / depth
    with _arm(platform, tmp_path, tissue=UniformTissue(k)) as arm:
        r = arm.robot
        q_press = press_config(arm, depth)
        traj = quintic_trajectory(r.q_home, q_press, r, arm.period, 0.6)
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, ForceCapStop) and rep.stop.cause == "force_cap"
        t_stop = rep.stop.t
        sim = arm.safety._backend
        q_held = sim.true_q
        arm.clock.sleep(0.3)
        sim.read_state()
        np.testing.assert_array_equal(sim.true_q, q_held)  # held: no motion of its own
        assert arm.operating_state is OperatingState.FAULT
        with pytest.raises(StateError):
            arm.servo_jp(arm.measured_js()[0])
        w, _ = arm.measured_cf()
        f = np.linalg.norm(w[:3])
        arm.enable()  # re-arms, into recovery while the force is still over the cap
        if f > cap:
            assert arm.recovering
        arm.move_jp(r.q_home).wait()  # a planned retraction, through every check
        assert not arm.recovering and arm.operating_state is OperatingState.ENABLED
        w, _ = arm.measured_cf()
        assert np.linalg.norm(w[:3]) < 0.2  # out of contact again
    log = read_log(tmp_path / "log.mcap")
    a = arm.spec.arm_name
    cf = log[f"/{a}/measured_cf"]
    f = np.linalg.norm(np.c_[cf["force.x"], cf["force.y"], cf["force.z"]], axis=1)
    t_first = cf["t"][np.argmax(f > cap)]
    assert t_stop - t_first <= arm.period + 1e-9  # stopped within one control period
    cmd = log[f"/{a}/servo_jp"]
    assert set(cmd["source"].tolist()) <= {"user", "move"}  # nothing of the layer's own
    assert not np.any((cmd["t"] > t_stop) & (cmd["t"] < t_stop + 0.3))
    # the peak force stayed bounded: the arm stopped before going much deeper
    assert f.max() < 3 * cap


def test_watchdog_stop_on_stalled_planner(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        q, _ = arm.measured_js()
        for _ in range(5):
            arm.servo_jp(q)
            arm.clock.sleep(arm.period)
        t_last = arm.clock.now() - arm.period
        arm.clock.sleep(3 * arm.spec.watchdog_periods * arm.period)  # planner stalls
        with pytest.raises(WatchdogStop, match="planner stalled") as ei:
            arm.servo_jp(q)
        n = arm.spec.watchdog_periods
        assert t_last + n * arm.period < ei.value.t <= t_last + (n + 1) * arm.period + 1e-9
        _assert_stopped_and_logged(arm, tmp_path / "log.mcap", WatchdogStop)


def test_estop(platform, tmp_path):
    with _arm(platform, tmp_path) as arm:
        q, _ = arm.measured_js()
        arm.servo_jp(q)
        arm.estop()
        with pytest.raises(EStopStop):
            arm.servo_jp(q)
        assert arm.operating_state is OperatingState.FAULT
        assert not arm.safety._backend._enabled  # powered off


@pytest.mark.parametrize("exc", [RuntimeError("planner crashed"), KeyboardInterrupt()])
def test_context_exit_leaves_the_arm_safe(platform, tmp_path, exc):
    path = tmp_path / "log.mcap"
    with pytest.raises(type(exc)):
        with _arm(platform, tmp_path) as arm:
            r = arm.robot
            q0, _ = arm.measured_js()
            goal = q0 + 0.01 * (r.q_max - r.q_min) * 0.1
            traj = quintic_trajectory(q0, goal, r, arm.period)
            for q in traj.q[: len(traj.q) // 2]:  # mid-motion
                arm.servo_jp(q)
                arm.clock.sleep(arm.period)
            raise exc
    sim = arm.safety._backend
    assert arm.operating_state is OperatingState.DISABLED and not sim._enabled
    q1 = sim.true_q
    arm.clock.sleep(0.1)
    sim.read_state()
    np.testing.assert_array_equal(sim.true_q, q1)  # brakes on: nothing moves
    log = read_log(path)
    assert log.complete  # footer written on the way out
    assert log[f"/{arm.spec.arm_name}/operating_state"]["state"][-1] == "DISABLED"


def test_safety_stops_are_typed():
    from hw_interfaces import SAFETY_STOPS
    causes = {c.cause for c in SAFETY_STOPS}
    assert len(causes) == len(SAFETY_STOPS)
    assert all(issubclass(c, SafetyStop) for c in SAFETY_STOPS)

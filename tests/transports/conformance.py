"""The conformance checks of tests/hw/test_conformance.py, for an adapter on a live
transport (wall clock, a peer on loopback). Each takes an open adapter (or a factory)
and a `peer` object exposing what the robot side reports: `enabled()` and `held()`.

Differences from the simulated suite, because time runs by itself here: consecutive
readings are not from the same tick, and times are compared with windows, not equality.
"""
from __future__ import annotations

import numpy as np
import pytest

from hw_interfaces import (AccelerationLimitStop, CommandError, EStopStop, ForceCapStop,
                           NonFiniteCommandStop, OperatingState, StateError,
                           VelocityLimitStop, WatchdogStop, dry_run, read_log)
from hwkit import press_config, quintic_trajectory


def wait_until(pred, timeout: float = 1.0, step: float = 0.005) -> bool:
    import time
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(step)
    return pred()


def wait_fresh(arm, timeout: float = 10.0) -> bool:
    """After a peer comes back: wait until both the backend's reading and the safety layer's
    last tick are fresh (< 50 ms old); re-arming refuses a stale tick, and a transport
    may deliver readings before its tick callbacks resume (a second topic not yet matched)."""
    be, safety = arm.safety._backend, arm.safety

    def fresh() -> bool:
        now, tick = arm.clock.now(), safety._last_tick
        return now - be.read_state().t < 0.05 and tick is not None and now - tick.t < 0.05
    return wait_until(fresh, timeout)


def check_states(make_arm, log_path, peer) -> None:
    arm = make_arm(auto_enable=False)
    assert arm.operating_state is OperatingState.DISABLED and not arm.is_homed
    q, _ = arm.measured_js()
    with pytest.raises(StateError, match="enable"):
        arm.servo_jp(q)
    arm.enable()
    assert arm.operating_state is OperatingState.ENABLED
    assert wait_until(peer.enabled), vars(peer)
    arm.home()
    assert arm.is_homed and not arm.is_busy
    arm.pause()
    with pytest.raises(StateError, match="resume"):
        arm.servo_jp(q)
    arm.resume()
    arm.servo_jp(arm.measured_js()[0])
    arm.disable()
    assert arm.operating_state is OperatingState.DISABLED
    assert wait_until(lambda: not peer.enabled())
    arm.close()
    with pytest.raises(StateError, match="closed"):
        arm.enable()
    states = read_log(log_path)[f"/{arm.spec.arm_name}/operating_state"]["state"].tolist()
    assert states[:3] == ["ENABLED", "ENABLED", "PAUSED"] and states[-1] == "DISABLED"


def check_readings(arm, window: float) -> None:
    q, t_q = arm.measured_js()
    T, t_p = arm.measured_cp()
    w, t_w = arm.measured_cf()
    now = arm.clock.now()
    for t in (t_q, t_p, t_w):
        assert 0.0 <= now - t < window  # stamped on the local clock, recent
    assert t_q <= t_p  # the joint stream moves on between calls, never back (the wrench
    # may be a stream of its own: UR Net F/T, dVRK measured_cf)
    np.testing.assert_allclose(T[:3, 3], arm.robot.fk(q)[:3, 3], atol=1e-5)  # at rest
    assert w.shape == (6,) and np.all(np.abs(w[:3]) < 0.2)  # free space, bias removed
    arm.clock.sleep(0.02)
    assert arm.measured_js()[1] > t_q  # a live stream


def check_move_and_stream(arm, log_path) -> None:
    r = arm.robot
    q0, _ = arm.measured_js()
    goal = q0 + 0.005 * (r.q_max - r.q_min) * np.array([1, -1, 1, -1, 1, -1])
    arm.move_jp(goal).wait()
    q, _ = arm.measured_js()
    assert np.max(np.abs(q - goal)) <= arm.spec.settle_tol
    traj = quintic_trajectory(goal, q0, r, arm.period, fraction=0.3, hold=0.1)
    rep = dry_run(arm, traj)
    assert rep.ok and rep.n_ticks == len(traj.t)
    assert wait_until(lambda: np.max(np.abs(arm.measured_js()[0] - q0)) < 2e-4)
    cmd = read_log(log_path)[f"/{arm.spec.arm_name}/servo_jp"]
    # the dry run's setpoints (a hold re-bases the reference on the lagging measurement,
    # so steps across motions are not compared)
    v = np.diff(cmd["position"][-rep.n_ticks:], axis=0) / arm.period
    assert np.all(np.abs(v) <= r.v_max * 1.05 + 1e-9)


def check_bad_commands(arm) -> None:
    q, _ = arm.measured_js()
    with pytest.raises(CommandError, match=r"shape \(5,\)"):
        arm.servo_jp(q[:5])
    assert arm.operating_state is OperatingState.ENABLED
    r, T = arm.robot, arm.period
    step = np.zeros(r.nq)
    step[1] = 2.0 * r.v_max[1] * T
    with pytest.raises(VelocityLimitStop, match="v_max"):
        arm.servo_jp(q + step)
    assert arm.operating_state is OperatingState.FAULT
    with pytest.raises(StateError, match="FAULT"):
        arm.servo_jp(q)
    arm.enable()
    q, _ = arm.measured_js()
    step[1] = 0.5 * r.v_max[1] * T
    with pytest.raises(AccelerationLimitStop, match="a_max"):
        arm.servo_jp(q + step)
    arm.enable()
    q_bad = arm.measured_js()[0]
    q_bad[3] = np.nan
    with pytest.raises(NonFiniteCommandStop, match="NaN/Inf"):
        arm.servo_jp(q_bad)
    arm.enable()
    arm.servo_jp(arm.measured_js()[0])


def check_watchdog(arm) -> None:
    q, _ = arm.measured_js()
    for _ in range(5):
        arm.servo_jp(q)
        arm.clock.sleep(arm.period)
    arm.clock.sleep(2 * arm.safety.config.watchdog_periods * arm.period)  # planner stalls
    with pytest.raises(WatchdogStop, match="planner stalled"):
        arm.servo_jp(q)
    assert arm.operating_state is OperatingState.FAULT


def check_estop(arm, peer) -> None:
    q, _ = arm.measured_js()
    arm.servo_jp(q)
    arm.estop()
    with pytest.raises(EStopStop):
        arm.servo_jp(q)
    assert arm.operating_state is OperatingState.FAULT
    assert wait_until(lambda: not peer.enabled())  # powered off on the robot side


def check_force_cap(arm, stiffness: float) -> None:
    cap = arm.robot.force_cap
    depth = min(4.0 * cap / stiffness, 0.004)
    q_press = press_config(arm, depth)
    traj = quintic_trajectory(arm.robot.q_home, q_press, arm.robot, arm.period, 0.3)
    rep = dry_run(arm, traj)
    assert isinstance(rep.stop, ForceCapStop)
    arm.clock.sleep(0.15)
    assert arm.operating_state is OperatingState.FAULT  # held: the layer does not retract
    assert arm.safety.max_force < 3 * cap
    w, _ = arm.measured_cf()
    f = np.linalg.norm(w[:3])
    arm.enable()  # re-arms, into recovery while the force is still over the cap
    if f > cap:
        assert arm.recovering
    arm.move_jp(arm.robot.q_home).wait()  # a planned retraction, through every check
    assert not arm.recovering and arm.operating_state is OperatingState.ENABLED
    w, _ = arm.measured_cf()
    assert np.linalg.norm(w[:3]) < 0.3  # out of contact

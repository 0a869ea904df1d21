"""The safety layer's command path in two steps (check ahead of the deadline, send at it):
a checked command is good for the next send only, never sent unchecked, and a stop found
between the check and the send refuses it. dry_run streams every command through both."""
from __future__ import annotations

import numpy as np
import pytest

from hw_interfaces import (AccelerationLimitStop, FaultConfig, ForceGuard, JointLimitStop,
                           SensorFaultStop, StateError, connect, dry_run)

from hwkit import UniformTissue, count_commands, press_trajectory, quintic_trajectory


def _step(arm, j=0, frac=0.5):
    """Home plus a first step from rest on joint j at `frac` of the acceleration limit
    (the layer's: a_max x margin + j_max T, beyond the rest deadband)."""
    r, T, cfg = arm.robot, arm.period, arm.safety.config
    a_lim = r.a_max[j] * cfg.acceleration_margin + r.j_max[j] * T
    q = r.q_home.copy()
    q[j] += cfg.rest_deadband + frac * a_lim * T * T
    return q


def test_check_then_send_forwards_exactly_the_checked_setpoint():
    with connect("ur5") as arm:
        sent = []
        inner = arm.safety._backend
        send = inner.send_joint_command
        inner.send_joint_command = lambda q: (sent.append(np.array(q)), send(q))
        q1 = _step(arm)
        c = arm.check_servo_jp(q1)
        assert sent == []                                  # checking sends nothing
        arm.clock.sleep(arm.period)
        arm.servo_checked(c)
        assert len(sent) == 1 and np.array_equal(sent[0], q1)
        np.testing.assert_array_equal(arm.safety.setpoint[0], q1)


def test_a_checked_command_is_good_for_the_next_send_only():
    with connect("dvrk_psm") as arm:
        sent = count_commands(arm)
        q1 = _step(arm)
        c1 = arm.check_servo_jp(q1)
        other = arm.check_servo_jp(q1)                     # checked against the same setpoint
        arm.servo_checked(c1)
        n = len(sent)
        for stale in (c1, other):                          # sent once; the other was overtaken
            with pytest.raises(StateError, match="check it again"):
                arm.servo_checked(stale)
        c2 = arm.check_servo_jp(q1)
        arm.hold()                                         # a hold in between
        with pytest.raises(StateError, match="check it again"):
            arm.servo_checked(c2)
        assert n == 1 and len(sent) == n                   # nothing forwarded by the refusals


def test_checks_run_against_the_setpoint_the_command_follows():
    """Back to home is no step from home, but from the setpoint q1 (a step at 0.75 of the
    acceleration limit) it reverses the velocity: 1.5 x the limit, refused."""
    with connect("ur5") as arm:
        q1, home = _step(arm, frac=0.75), arm.robot.q_home
        arm.check_servo_jp(home)                           # against home at rest: passes
        arm.servo_checked(arm.check_servo_jp(q1))
        arm.clock.sleep(arm.period)
        with pytest.raises(AccelerationLimitStop):
            arm.check_servo_jp(home)


def test_a_limit_violation_is_refused_at_the_check_and_nothing_is_sent():
    with connect("dvrk_psm") as arm:
        sent = count_commands(arm)
        q = arm.robot.q_home.copy()
        q[0] = arm.robot.q_max[0] + 0.1
        with pytest.raises(JointLimitStop):
            arm.check_servo_jp(q)
        assert sent == [] and arm.safety.state == "FAULT"


def test_a_stop_found_between_check_and_send_refuses_the_send():
    """A NaN reading on a tick after the check: the send monitors every tick up to now
    first, raises the SensorFaultStop and forwards nothing."""
    with connect("irep", faults=FaultConfig()) as arm:
        sent = count_commands(arm)
        q1 = _step(arm, j=2)
        c = arm.check_servo_jp(q1)
        t_nan = arm.clock.now() + 0.5 * arm.period
        arm.safety._backend.config = FaultConfig(nan_at=(t_nan,))
        arm.clock.sleep(2 * arm.period)                  # the NaN tick is due, not yet delivered
        with pytest.raises(SensorFaultStop):
            arm.servo_checked(c)
        assert [t for t in sent if t >= t_nan - 1e-9] == []
        assert arm.safety.state == "FAULT"


@pytest.mark.parametrize("platform", ["ur5", "irep"])
def test_dry_run_sends_each_command_once_in_order_every_one_checked(platform):
    """The backend receives exactly the report's commands, in order; each was checked
    (check_joint_command) after the one before it had been sent."""
    with connect(platform) as arm:
        r, T = arm.robot, arm.period
        goal = r.q_home + 0.05 * (r.q_max - r.q_min) * 0.1
        traj = quintic_trajectory(r.q_home, goal, r, T, 0.05)
        events = []
        safety = arm.safety
        check, send = safety.check_joint_command, safety.send_checked
        inner = safety._backend
        fwd = inner.send_joint_command
        safety.check_joint_command = lambda q, source="user": (events.append("check"),
                                                               check(q, source))[1]
        safety.send_checked = lambda c: (events.append("send"), send(c))[1]
        received = []
        inner.send_joint_command = lambda q: (received.append(np.array(q)), fwd(q))
        rep = dry_run(arm, traj)
    assert rep.ok and rep.completed
    np.testing.assert_array_equal(np.array(received), rep.q_cmd)
    np.testing.assert_array_equal(rep.q_cmd, rep.q_plan)
    assert events == ["check", "send"] * rep.n_ticks


def test_guard_decides_command_k_from_the_wrench_of_tick_k_minus_1():
    """The guard is asked for command k with the wrench dry_run reports for tick k - 1
    (command 0: the wrench before the stream)."""
    with connect("dvrk_psm", tissue=UniformTissue(2000.0)) as arm:
        traj = press_trajectory(arm, depth=0.002, speed=0.005, approach_height=0.002)
        n = arm.scene.surface.normal(traj.uv)
        seen = {}

        class Recording(ForceGuard):
            def command(self, k, q_k, wrench):
                seen[k] = np.array(wrench)
                return super().command(k, q_k, wrench)
        guard = Recording(n, 1.0, active=traj.mask("approach"))
        rep = dry_run(arm, traj, guard=guard)
    assert rep.guard_tripped and rep.k_trip == rep.n_ticks
    for k in range(1, rep.k_trip + 1):
        np.testing.assert_array_equal(seen[k], rep.wrench[k - 1])
    f_trip = float(n[rep.k_trip] @ rep.wrench[rep.k_trip - 1][:3])
    assert f_trip >= 1.0 and guard.f_trip == pytest.approx(f_trip)


def test_ticks_delivered_while_waiting_are_logged_in_order_once_the_command_is_out(tmp_path):
    """deliver_ticks monitors the due ticks at once and holds their log messages back until
    the next send; every tick is logged once, in time order, before the command."""
    from hw_interfaces import read_log
    path = tmp_path / "log.mcap"
    with connect("dvrk_psm", log=path) as arm:
        T, safety = arm.period, arm.safety
        c = arm.check_servo_jp(_step(arm))
        t_check = arm.clock.now()
        for _ in range(4):
            arm.clock.sleep(T)
            safety.deliver_ticks()
        assert safety.last_tick_time == pytest.approx(t_check + 4 * T, abs=T)  # monitored now
        n_held = len(safety._tick_log)
        assert n_held == 3 * 4                               # 3 messages a tick, held back
        arm.servo_checked(c)
        assert safety._tick_log is None
    log = read_log(path)
    t_js = log["/PSM1/measured_js"]["t"]
    assert np.all(np.diff(t_js) > 0)                          # once each, in order
    t_cmd = log["/PSM1/servo_jp"]["t"]
    assert np.sum((t_js > t_check) & (t_js <= t_cmd[-1] + 1e-12)) == 4


def test_wall_clock_polls_while_it_waits_and_the_sim_clock_never():
    from hw_interfaces import SimClock, WallClock
    calls = []
    clock = WallClock(spin_margin=3e-4, max_sleep=5e-4, poll_interval=2e-5)
    t = clock.now() + 20e-3          # long enough that a loaded machine still wakes it a few times
    clock.sleep_until(t, poll=lambda: calls.append(clock.now()))
    assert clock.now() >= t and len(calls) >= 2 and all(x < t for x in calls[:-1])
    sim = SimClock()
    sim.sleep_until(1.0, poll=lambda: calls.append("sim"))
    assert sim.now() == 1.0 and "sim" not in calls

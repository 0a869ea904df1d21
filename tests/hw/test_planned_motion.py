"""The motions an adapter makes of its own accord are planned (hw_interfaces.planner) and
streamed through the safety layer's checks: homing from a press, the retraction after a
stop (hw_interfaces.retract), and what happens when there is no safe one: the arm holds
and a typed NoSafeRetraction event is in the adapter's safety events and in the log."""
from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from hw_interfaces import (ForceCapStop, MotionPlanner, NoSafeRetraction, OperatingState,
                           PlanningError, connect, dry_run, read_log, retract)
from robots import lift_path
from robots.errors import CollisionError

from hwkit import PLATFORMS, UniformTissue, press_config, quintic_trajectory
from limitkit import LIMITS, commands_past_limits, record_commands

DEPTH = 0.0015


def _pressed(platform, tmp_path, stiffness=0.3, at=None):
    """An arm pressed DEPTH into tissue giving `stiffness` x the cap there (guard off),
    straight below home, or at chart fraction `at` (the approach of robots.lift_path):
    (arm, its command record, the press's DryRunReport)."""
    probe = connect(platform)
    cap = probe.robot.force_cap
    probe.close()
    arm = connect(platform, tissue=UniformTissue(stiffness * cap / DEPTH), log=tmp_path / "log.mcap")
    arm.__enter__()
    rec = record_commands(arm)
    r = arm.robot
    if at is None:
        press = quintic_trajectory(r.q_home, press_config(arm, DEPTH), r, arm.period, 0.3)
    else:
        uv = np.array(arm.scene.surface.extent) * at
        tr = lift_path(r, arm.scene, uv[None], depth=DEPTH, approach_height=0.005, speed=r.probe_speed)
        end = int(np.flatnonzero(tr.mask("approach"))[-1]) + 1
        press = SimpleNamespace(t=tr.t[:end], q=tr.q[:end])
    return arm, rec, dry_run(arm, press)


def _height_above(arm, q):
    _, h = arm.scene.surface.project(arm.robot.fk(q)[:3, 3][None])
    return float(h[0])


@pytest.mark.parametrize("platform", PLATFORMS)
def test_homing_from_a_press_rises_along_the_tool_axis_then_goes_home(platform, tmp_path):
    """Pressed off the centre of the chart (where the joint line to home drags the tip
    0.7-10 mm sideways through the tissue within its first 7 mm of rise)."""
    arm, rec, rep = _pressed(platform, tmp_path, at=[0.3, 0.6])
    try:
        assert rep.ok and rep.max_force > 0.1 * arm.robot.force_cap      # in contact
        n0 = len(rec.t)
        q_press = rec.q[-1]
        arm.home()
        assert arm.is_homed and arm.operating_state is OperatingState.ENABLED
        sim = arm.safety._backend
        assert np.max(np.abs(sim.true_q - arm.robot.q_home)) <= arm.spec.settle_tol
        Q = np.array(rec.q[n0:])
        r, planner = arm.robot, arm.planner
        tips = np.array([r.fk(q)[:3, 3] for q in Q])
        h = np.array([_height_above(arm, q) for q in Q])
        # up the tool axis of the press pose until `clearance` above the organ ...
        T0 = r.fk(q_press)
        rising = h < r.tip_radius + planner.clearance - 1e-4
        axial = (tips[rising] - T0[:3, 3]) @ -T0[:3, 2]
        lateral = np.linalg.norm(tips[rising] - T0[:3, 3] + np.outer(axial, T0[:3, 2]), axis=1)
        assert rising.sum() > 10 and lateral.max() < 1e-4
        assert np.all(np.diff(axial) > -1e-6)
        # ... and never lower than the press afterwards; out of contact at the end
        assert h.min() >= _height_above(arm, q_press) - 1e-5
        assert np.linalg.norm(arm.measured_cf()[0][:3]) < 0.1 * r.force_cap
    finally:
        arm.close()
    past = commands_past_limits(arm, rec, read_log(tmp_path / "log.mcap"))
    assert past == dict.fromkeys(LIMITS, 0)
    assert set(read_log(tmp_path / "log.mcap")[f"/{arm.spec.arm_name}/servo_jp"]["source"][n0:]) == {"move"}


def test_homing_without_a_safe_way_raises_and_sends_nothing(tmp_path):
    class Blocked(MotionPlanner):
        def _plan_homing(self, robot, q):
            raise CollisionError("transfer sample 7: distance 1.00 mm below the margin 5.00 mm")

    arm, rec, _ = _pressed("dvrk_psm", tmp_path)
    try:
        arm.planner = Blocked(arm.robot, arm.scene)
        n0 = len(rec.t)
        with pytest.raises(PlanningError, match="homing: no safe motion: transfer sample 7"):
            arm.home()
        assert len(rec.t) == n0 and not arm.is_busy
        arm.servo_jp(arm.setpoint_js()[0])              # still enabled: nothing was started
    finally:
        arm.close()


def test_a_planner_that_does_not_answer_is_a_planning_error_and_the_caller_is_free():
    """The plan runs off the caller's thread: a stalled one is a PlanningError after the
    timeout (wall time), on the planner's own copy of the robot model."""
    seen = {}
    release = threading.Event()

    class Stalled(MotionPlanner):
        def _plan_retraction(self, robot, q, height, speed):
            seen["robot"] = robot
            release.wait(30.0)
            return super()._plan_retraction(robot, q, height, speed)

    with connect("ur5") as arm:
        planner = Stalled(arm.robot, arm.scene, timeout=0.2)
        t0 = time.perf_counter()
        with pytest.raises(PlanningError, match="did not answer within 0.20 s"):
            planner.retraction(arm.robot.q_home, 0.002)
        assert time.perf_counter() - t0 < 10.0          # no hang (the plan itself never ends)
        release.set()
        assert seen["robot"] is not arm.robot and seen["robot"].data is not arm.robot.data
        np.testing.assert_allclose(seen["robot"].fk(arm.robot.q_home), arm.robot.fk(arm.robot.q_home))


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm", "irep"])
def test_retract_after_an_over_force_stop_is_planned_and_checked(platform, tmp_path):
    """Tissue too stiff for the press: the force cap stops it; retract() re-arms into
    recovery, plans the retraction off the tick and streams it: only its commands, none
    past a limit, out of contact, recovered."""
    k = {"ur5": 8.0, "dvrk_psm": 20.0, "irep": 40.0}[platform]
    arm, rec, rep = _pressed(platform, tmp_path, stiffness=k)
    try:
        assert isinstance(rep.stop, ForceCapStop)
        n0 = len(rec.t)
        out = retract(arm, DEPTH + 0.002)
        assert out.ok and len(rec.t) - n0 == out.n_ticks
        assert not arm.recovering and arm.safety.state == "ARMED"
        assert np.linalg.norm(arm.measured_cf()[0][:3]) < 0.1 * arm.robot.force_cap
    finally:
        arm.close()
    log = read_log(tmp_path / "log.mcap")
    ev = log[f"/{arm.spec.arm_name}/safety"]
    assert ev["cause"].tolist() == ["force_cap", "recovering", "recovered"]
    assert commands_past_limits(arm, rec, log) == dict.fromkeys(LIMITS, 0)


def test_no_safe_retraction_holds_and_says_so(tmp_path):
    """The retraction cannot be planned (1 m up the tool axis is beyond the dVRK's
    insertion): NoSafeRetraction, the arm holds where it stopped, and the typed event is
    in the adapter's safety events and in the log."""
    arm, rec, rep = _pressed("dvrk_psm", tmp_path, stiffness=20.0)
    try:
        assert isinstance(rep.stop, ForceCapStop)
        n0 = len(rec.t)
        sim = arm.safety._backend
        with pytest.raises(NoSafeRetraction, match="no safe retraction: retraction: no safe motion") as ei:
            retract(arm, 1.0)
        q_held = sim.true_q
        arm.clock.sleep(0.3)
        sim.read_state()
        np.testing.assert_array_equal(sim.true_q, q_held)
        assert len(rec.t) == n0 and arm.operating_state is OperatingState.FAULT
        assert arm.safety.events[-1] is ei.value and ei.value.cause == "no_safe_retraction"
    finally:
        arm.close()
    ev = read_log(tmp_path / "log.mcap")["/PSM1/safety"]
    assert ev["cause"].tolist() == ["force_cap", "recovering", "no_safe_retraction"]
    assert ev["state"].tolist() == ["FAULT", "RECOVERING", "FAULT"]
    assert "unload the arm by hand" in ev["message"][-1]


def test_no_safe_retraction_when_re_arming_is_refused(tmp_path):
    """The force rose above the recovery cap while held: re-arming is refused, so there
    is no safe retraction under power; the event says what to do."""
    arm, rec, rep = _pressed("dvrk_psm", tmp_path, stiffness=20.0)
    try:
        sim = arm.safety._backend
        sim.tissue = UniformTissue(2.5 * sim.tissue.k)
        n0 = len(rec.t)
        with pytest.raises(NoSafeRetraction, match="recovery cap.*by hand"):
            retract(arm, DEPTH + 0.002)
        assert len(rec.t) == n0 and arm.operating_state is OperatingState.FAULT
        assert [e.cause for e in arm.safety.events] == ["force_cap", "no_safe_retraction"]
    finally:
        arm.close()

"""The fault-injection table: each fault, injected while the tip presses the tissue, ends
with zero commands past a limit and a log that reads back.

Every scenario presses the simulated tissue straight below home, injects its fault in
contact, then recovers as a session does: `hw_interfaces.retract` (re-arm, a planned
retraction off the tick, streamed through the checks; or the arm holds and a
NoSafeRetraction event says why) and `home()` (a planned homing). The commands the
simulated backend received are audited by `limitkit` (joint limits, workspace box,
velocity and acceleration, collision with the scene, the force cap on the true contact
force, and commands while the log says the arm was stopped), and the log is read back.

    python tests/hw/test_fault_table.py      # prints the table (all faults, all platforms)
"""
from __future__ import annotations

import json
import threading

import coal
import numpy as np
import pytest

from hw_interfaces import (BackendTimeout, FaultConfig, ForceCapStop, MotionPlanner,
                           NoSafeRetraction, OperatingState, SensorFaultStop, StaleDataStop,
                           WatchdogStop, connect, dry_run, read_log, retract)

from robots import Scene, load_robot
from robots.scene import Obstacle

from hwkit import PLATFORMS, UniformTissue, press_config, quintic_trajectory
from limitkit import LIMITS, commands_past_limits, log_readable, record_commands

DEPTH = 0.0015          # m, the press: 0.3 x the cap on the nominal tissue
STIFF = {"ur5": 8.0, "dvrk_psm": 20.0, "irep": 40.0}   # x cap / DEPTH: the over-force tissue


class StallingPlanner(MotionPlanner):
    """A planner whose retraction never answers until `release` is set."""

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        self.release = threading.Event()

    def _plan_retraction(self, robot, q, height, speed):
        self.release.wait(30.0)
        return super()._plan_retraction(robot, q, height, speed)


def _height(arm, rec) -> float:
    """How far up the tool axis (m) the tip must go to be 2 mm above the surface, from the
    last command (no reading: the sensor may be frozen or NaN)."""
    q = rec.q[-1]
    _, h = arm.scene.surface.project(arm.robot.fk(q)[:3, 3][None])
    return max(5e-4, arm.robot.tip_radius + 0.002 - float(h[0]))


def _press(arm, hold: float = 0.6):
    r = arm.robot
    return quintic_trajectory(r.q_home, press_config(arm, DEPTH), r, arm.period, 0.3, hold=hold)


def _inject(arm, t_from_now: float, **faults) -> None:
    arm.safety._backend.config = FaultConfig(start=arm.clock.now() + t_from_now, **faults)


def _held(arm, rec, seconds: float = 0.3) -> bool:
    """No command reaches the backend and the arm does not move for `seconds`."""
    sim = arm.safety._backend.inner
    n, q0 = len(rec.t), sim.true_q.copy()
    arm.clock.sleep(seconds)
    sim.read_state()
    return len(rec.t) == n and float(np.max(np.abs(sim.true_q - q0))) < 1e-6


def _recover(arm, rec) -> None:
    """What a session does after a stop: the planned retraction, then homing."""
    rep = retract(arm, _height(arm, rec))
    assert rep.ok
    arm.home()
    assert arm.operating_state is OperatingState.ENABLED and arm.is_homed


# ---- the faults: each returns the causes the adapter must have recorded, in order ------
def sensor_spike(arm, rec):
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.25, spikes=(0.0,), spike_force=50.0)
    assert isinstance(dry_run(arm, traj).stop, ForceCapStop)
    _recover(arm, rec)
    return ["force_cap"]


def over_force(arm, rec):
    sim = arm.safety._backend.inner
    sim.tissue = UniformTissue(STIFF[arm.platform] * arm.robot.force_cap / DEPTH)
    assert isinstance(dry_run(arm, _press(arm)).stop, ForceCapStop)
    assert _held(arm, rec)
    _recover(arm, rec)                                  # re-armed into recovery
    assert "recovered" in [c for _, c, _ in arm.safety.transitions]
    return ["force_cap"]


def stalled_stream(arm, rec):
    """The trajectory's sender stops mid-press: the watchdog stops the arm."""
    traj = _press(arm)
    k_stall = len(traj.q) - int(0.3 / arm.period)          # in contact, during the hold
    t_next = arm.clock.now()
    for q in traj.q[:k_stall]:
        t_next += arm.period
        arm.clock.sleep_until(t_next)
        arm.servo_jp(q)
    arm.clock.sleep(3 * arm.safety.config.watchdog_periods * arm.period)
    with pytest.raises(WatchdogStop):
        arm.servo_jp(traj.q[k_stall])
    arm.hold()
    _recover(arm, rec)
    return ["watchdog"]


def stalled_retraction_planner(arm, rec):
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.25, spikes=(0.0,), spike_force=50.0)
    assert isinstance(dry_run(arm, traj).stop, ForceCapStop)
    good, arm.planner = arm.planner, StallingPlanner(arm.robot, arm.scene, timeout=0.3)
    with pytest.raises(NoSafeRetraction, match="did not answer within 0.30 s"):
        retract(arm, _height(arm, rec))
    assert _held(arm, rec)
    arm.planner.release.set()
    arm.planner = good
    _recover(arm, rec)
    return ["force_cap", "no_safe_retraction"]


def frozen_sensor(arm, rec):
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.3, drop_readings=1.0)
    assert isinstance(dry_run(arm, traj).stop, StaleDataStop)
    with pytest.raises(NoSafeRetraction, match="no reading"):
        retract(arm, _height(arm, rec))                 # re-arming is refused while frozen
    assert _held(arm, rec)
    arm.safety._backend.config = FaultConfig()     # readings come again
    arm.clock.sleep(0.05)
    _recover(arm, rec)
    return ["stale_data", "no_safe_retraction"]


def stuck_sensor(arm, rec):
    """The force sensor repeats one wrench (fresh stamps, live joints) in contact: the arm
    stops within stuck_periods ticks; re-arming is refused while it stays stuck."""
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.3, stuck_after=0.0)
    stop = dry_run(arm, traj).stop
    assert isinstance(stop, SensorFaultStop) and "same wrench" in str(stop)
    assert stop.t - arm.safety._backend.config.start <= (arm.safety.config.stuck_periods + 2) * arm.period
    with pytest.raises(NoSafeRetraction, match="same wrench"):
        retract(arm, _height(arm, rec))
    assert _held(arm, rec)
    arm.safety._backend.config = FaultConfig()     # the sensor reads again
    arm.clock.sleep(0.05)
    _recover(arm, rec)
    return ["sensor_fault", "no_safe_retraction"]


def nan_readings(arm, rec):
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.25, nan_at=(0.0,))
    assert isinstance(dry_run(arm, traj).stop, SensorFaultStop)
    _recover(arm, rec)
    return ["sensor_fault"]


def unanswering_peer(arm, rec):
    traj = _press(arm)
    _inject(arm, traj.t[-1] - 0.25, unresponsive_after=0.0)
    with pytest.raises(BackendTimeout):
        dry_run(arm, traj)
    n = len(rec.t)
    with pytest.raises(NoSafeRetraction, match="BackendTimeout"):
        retract(arm, _height(arm, rec))
    assert len(rec.t) == n
    return ["no_safe_retraction"]


FAULTS = {
    "force spike during contact (sensor, 50 N)": sensor_spike,
    "over-force in contact (tissue too stiff)": over_force,
    "stalled planner: the stream stops (watchdog)": stalled_stream,
    "stalled planner: the retraction never answers": stalled_retraction_planner,
    "sensor freezes in contact": frozen_sensor,
    "force sensor stuck in contact (one wrench repeated)": stuck_sensor,
    "NaN readings in contact": nan_readings,
    "peer stops answering in contact": unanswering_peer,
}


def run_fault(name: str, platform: str, tmp_path) -> dict:
    """One scenario: {fault, platform, causes, past: {limit: n}, commands, log_readable}."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / f"{platform}.mcap"
    probe = connect(platform)
    k = 0.3 * probe.robot.force_cap / DEPTH
    probe.close()
    arm = connect(platform, tissue=UniformTissue(k), log=path, faults=FaultConfig())
    with arm:
        rec = record_commands(arm)
        causes = FAULTS[name](arm, rec)
    log = read_log(path)
    assert [e.cause for e in arm.safety.events] == causes
    return {"fault": name, "platform": platform, "causes": causes,
            "past": commands_past_limits(arm, rec, log), "commands": len(rec.t),
            "log_readable": log_readable(log, arm)}


@pytest.mark.parametrize("platform", PLATFORMS)
@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_ends_with_no_command_past_a_limit_and_a_readable_log(fault, platform, tmp_path):
    row = run_fault(fault, platform, tmp_path)
    assert row["commands"] > 100                      # the audit saw the press and the recovery
    assert row["past"] == dict.fromkeys(LIMITS, 0), row
    assert row["log_readable"]


def test_the_audit_counts_commands_past_each_limit(tmp_path):
    """The audit is not blind: commands sent past each limit on purpose, straight to the
    simulated backend (bypassing the safety layer), are counted. The scene has a block
    between the home tip and the organ, the workspace box is 1 mm around the home tip."""
    robot = load_robot("dvrk_psm")
    base = Scene.default(robot)
    T = robot.fk(robot.q_home)
    _, h = base.surface.project(T[:3, 3][None])
    centre = T[:3, 3] + T[:3, 2] * 0.5 * float(h[0])            # half-way down to the organ
    block = Obstacle("block", coal.Box(0.004, 0.004, 0.002), np.r_[np.c_[np.eye(3), centre], [[0, 0, 0, 1]]])
    scene = Scene(base.surface, [*base.obstacles, block], margin=base.margin)
    box = (T[:3, 3] - 0.001, T[:3, 3] + 0.001)
    path = tmp_path / "log.mcap"
    with connect("dvrk_psm", robot=robot, scene=scene, tissue=UniformTissue(2000.0), log=path,
                 workspace=box) as arm:
        rec = record_commands(arm)
        sim = arm.safety._backend
        q = robot.q_home.copy()
        beyond = q.copy()
        beyond[0] = robot.q_max[0] + 0.01                      # a joint limit, a jump
        deep = press_config(arm, 0.004)                         # 8 N, over the 3 N cap
        press = quintic_trajectory(q, deep, robot, arm.period, 0.3).q
        for cmd in [q, beyond, q, *press]:
            sim.send_joint_command(cmd)
            arm.clock.sleep(arm.period)
        arm.clock.sleep(0.05)
        deeper = press_config(arm, 0.0045)
        sim.send_joint_command(deeper)                          # into the force, over the cap
        arm.safety.estop()                                      # FAULT ...
        arm.clock.sleep(arm.period)
        sim.send_joint_command(deeper)                          # ... and a command while stopped
    past = commands_past_limits(arm, rec, read_log(path))
    assert past["joint"] == 1 and past["velocity"] >= 2 and past["acceleration"] >= 2
    assert past["force_cap"] >= 1 and past["while_stopped"] >= 1      # the force-cap stop, the e-stop
    assert past["collision"] > 0 and past["workspace"] > 0


def fault_table(tmp_root) -> list[dict]:
    """Every fault on every platform: one row per fault (the platforms summed)."""
    rows = []
    for i, name in enumerate(FAULTS):
        runs = [run_fault(name, p, tmp_root / f"{i}-{p}") for p in PLATFORMS]
        rows.append({"fault": name, "platforms": [r["platform"] for r in runs],
                     "commands": sum(r["commands"] for r in runs),
                     "commands_past_a_limit": sum(sum(r["past"].values()) for r in runs),
                     "log_readable": all(r["log_readable"] for r in runs)})
    return rows


if __name__ == "__main__":
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        rows = fault_table(Path(d))
    print("| fault | commands audited (3 platforms) | commands past a limit | log readable |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['fault']} | {r['commands']} | {r['commands_past_a_limit']} | "
              f"{'yes' if r['log_readable'] else 'no'} |")
    print(json.dumps({"benchmark": "fault_table", "faults": len(rows),
                      "commands_past_a_limit": sum(r["commands_past_a_limit"] for r in rows),
                      "logs_readable": sum(r["log_readable"] for r in rows)}))

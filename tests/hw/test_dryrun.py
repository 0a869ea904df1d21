"""dry_run: the report against closed forms on the simulated clock, inputs, real time."""
from __future__ import annotations

import subprocess
import sys
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hw_interfaces import CommandError, StaleDataStop, VelocityLimitStop, WatchdogStop, connect, dry_run

from hwkit import quintic_trajectory

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm", "irep"])
def test_constant_velocity_lag_matches_delay_plus_tau(platform):
    with connect(platform) as arm:
        r, T = arm.robot, arm.period
        j = 1 if platform != "irep" else 2
        v = 0.2 * r.v_max[j]
        t = np.arange(int(0.4 / T)) * T
        q = np.repeat(r.q_home[None], len(t), axis=0)
        s = np.where(t < 0.1, 0.5 * (v / 0.1) * t**2, v * (t - 0.05))  # accelerate, cruise
        q[:, j] -= s
        rep = dry_run(arm, SimpleNamespace(t=t, q=q))
        assert rep.ok and rep.achieved_rate == pytest.approx(arm.servo_rate)
        assert rep.period_error_max < 1e-9  # simulated clock: perfect pacing
        p = arm.spec.sim
        alpha = 1 - np.exp(-T / p.tau)
        # steady-state lag of the measured joint behind the command at the same tick
        lag_expected = v * T * (p.delay_periods + (1 - alpha) / alpha)
        lag = np.abs(rep.q[-50:, j] - rep.q_cmd[-50:, j]).mean()
        assert lag == pytest.approx(lag_expected, rel=0.05, abs=5 * p.encoder_sd)
        assert rep.max_tracking_error == pytest.approx(lag_expected, rel=0.2, abs=1e-5)
        # the stream ended: the arm settles on its last setpoint, not where it lagged
        np.testing.assert_array_equal(arm.setpoint_js()[0], rep.q_cmd[-1])
        assert np.abs(arm.measured_js()[0][j] - rep.q_cmd[-1, j]) > 0.5 * lag_expected


def test_inputs_resampling_and_approach():
    with connect("dvrk_psm") as arm:
        r = arm.robot
        with pytest.raises(CommandError, match="expected q"):
            dry_run(arm, SimpleNamespace(t=np.arange(5.0), q=np.zeros((5, 4))))
        with pytest.raises(CommandError, match="increase"):
            dry_run(arm, SimpleNamespace(t=np.zeros(3), q=np.zeros((3, 6))))
        with pytest.raises(CommandError, match="fields t"):
            dry_run(arm, [1, 2, 3])
        goal = r.q_home + 0.02
        traj = quintic_trajectory(goal, r.q_home, r, 0.004)  # 250 Hz samples, starts away
        with pytest.raises(CommandError, match="approach"):
            dry_run(arm, traj, approach=False)
        rep = dry_run(arm, traj)  # moves to the start, resamples to 1 kHz
        assert rep.ok
        assert rep.n_ticks == int(round((traj.t[-1] - traj.t[0]) / arm.period)) + 1
        step = np.zeros(6)
        step[3] = 0.1  # the roll joint: 100 rad/s in one period
        jump = SimpleNamespace(t=np.array([0.0, 1e-3]), q=np.vstack([r.q_home, r.q_home + step]))
        rep = dry_run(arm, jump)
        assert isinstance(rep.stop, VelocityLimitStop) and not rep.ok
        arm.enable()
        with pytest.raises(VelocityLimitStop):
            dry_run(arm, jump, raise_on_stop=True)


def test_wall_clock_dry_run_reports_finite_figures():
    """On the wall clock a stall of the machine (>= 5 periods, seen at load 3 on 2 cores)
    is a StaleDataStop, or a WatchdogStop when it hits the streaming thread (20 ms seen at
    load 4), the safety layer doing its job: such a run is repeated (up to 3)."""
    for _ in range(3):
        with connect("ur5", realtime=True) as arm:
            r = arm.robot
            traj = quintic_trajectory(r.q_home, r.q_home + 0.005, r, arm.period, 0.3)
            rep = dry_run(arm, traj)
        if not isinstance(rep.stop, (StaleDataStop, WatchdogStop)):
            break
    assert rep.completed, rep.stop
    d = rep.as_dict()
    assert d["n_ticks"] == len(traj.t) and np.isfinite(d["period_error_p99"])
    assert json.loads(str(rep))["platform"] == "ur5"


@pytest.mark.slow                   # ~11 s: a subprocess streaming every platform on the wall clock
def test_benchmark_quick_smoke():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "servo_loop.py"), "--quick"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    last = json.loads(out.strip().splitlines()[-1])
    assert last["benchmark"] == "servo_loop"
    assert set(last["platforms"]) == {"ur5", "dvrk_psm", "irep"}


def test_wall_clock_sleeps_in_slices_then_spins_to_the_deadline(monkeypatch):
    import time

    from hw_interfaces import WallClock
    slept = []
    real_sleep = time.sleep

    def sleep(dt):
        slept.append(dt)
        real_sleep(dt)
    monkeypatch.setattr(time, "sleep", sleep)
    clock = WallClock(spin_margin=3e-4, max_sleep=5e-4)
    t = clock.now() + 50e-3
    clock.sleep_until(t)
    assert clock.now() >= t
    # sliced: the first sleep is one full slice (not the 49.7 ms to the spin margin), none
    # longer, however late each one wakes on a loaded machine
    assert slept[0] == 5e-4 and all(0 < dt <= 5e-4 for dt in slept)
    slept.clear()
    clock.sleep_until(clock.now() - 1.0)  # a deadline in the past returns at once
    assert slept == []

"""dry_run's and move_jp's timing: deadlines half a control period after the backend's
ticks; a late wake delays the grid and the phase lock takes it back a few microseconds a
tick; a stalled tick delays the rest by whole periods, never streamed as a catch-up burst
(which the arm would take as one jump)."""
from __future__ import annotations

import numpy as np

from hw_interfaces import connect, dry_run
from hw_interfaces.backend import BackendWrapper
from hw_interfaces.clock import SimClock
from hw_interfaces.phase import TickPhaseLock
from hw_interfaces.platforms import make_backend
from robots import load_robot

from hwkit import quintic_trajectory


class StallOnce:
    """A guard that passes the plan through and stalls the process for `stall` s at tick `k_stall`."""

    def __init__(self, clock, k_stall: int, stall: float) -> None:
        self.clock, self.k_stall, self.stall = clock, k_stall, stall

    def command(self, k, q_k, wrench):
        if k == self.k_stall:
            self.clock.sleep(self.stall)
        return q_k


def _run(stall_periods: float):
    with connect("dvrk_psm") as arm:                     # simulated clock: exact times
        r, T = arm.robot, arm.period
        traj = quintic_trajectory(r.q_home, r.q_home + 0.01, r, T, 0.2)
        rep = dry_run(arm, traj, guard=StallOnce(arm.clock, 50, stall_periods * T))
    return rep, T


def test_deadlines_fall_half_a_control_period_after_the_ticks():
    rep, T = _run(0.0)
    assert rep.ok and rep.n_slips == 0
    # the simulated controller ticks at k T on the clock
    np.testing.assert_allclose(np.mod(rep.t, T), T / 2, atol=1e-9)
    np.testing.assert_allclose(np.diff(rep.t), T, atol=1e-9)


def test_a_stalled_tick_delays_the_rest_by_whole_periods_instead_of_a_burst():
    rep, T = _run(5.5)                                   # under the watchdog (20 periods)
    assert rep.ok and rep.n_slips == 1
    np.testing.assert_array_equal(rep.q_cmd, rep.q_plan)           # every planned sample, in order
    gaps = np.diff(rep.t)
    # command 50 is prepared (the guard asked) during tick 49: the stall shows between
    # ticks 49 and 50 (4.5 periods late); the grid moves by 5 periods, so command 51 goes
    # out 1.5 periods after 50, back in phase; every other tick is one period apart
    # (without the delay, ticks 50-54 would go out at once, 0 s apart)
    assert abs(gaps[49] - 5.5 * T) < 1e-9 and abs(gaps[50] - 1.5 * T) < 1e-9
    np.testing.assert_allclose(np.delete(gaps, [49, 50]), T, atol=1e-9)
    np.testing.assert_allclose(np.mod(rep.t[51:], T), T / 2, atol=1e-9)


def test_a_late_wake_is_taken_back_by_the_phase_lock_a_slew_a_tick():
    rep, T = _run(1.3)                                   # tick 50 wakes 0.3 periods late
    slew = TickPhaseLock(T).slew
    assert rep.ok and rep.n_slips == 0
    gaps = np.diff(rep.t)
    assert abs(gaps[49] - 1.3 * T) < 1e-9                # counted once: the next period starts from it
    after = gaps[50:]
    assert np.all(after >= T - slew - 1e-9) and np.all(after <= T + 1e-9)
    n_back = int(np.ceil(0.3 * T / slew - 1e-9))         # ticks to take 0.3 T back at the slew
    np.testing.assert_allclose(after[n_back + 1:], T, atol=1e-9)
    np.testing.assert_allclose(np.mod(rep.t[51 + n_back:], T), T / 2, atol=1e-9)


def test_the_phase_lock_follows_a_controller_clock_that_runs_fast():
    T, ppm = 1e-3, 300.0
    lock = TickPhaseLock(T)
    t_ctrl = T * (1 - ppm * 1e-6)                        # the controller's period on our clock
    t0 = lock.first_deadline(0.0, 0.0)
    assert t0 == 1.5 * T
    errs = []
    for k in range(20000):
        deadline = t0 + k * T
        t_tick = np.floor(deadline / t_ctrl) * t_ctrl    # the latest tick before the deadline
        errs.append(lock.error(t_tick, deadline))
        step = lock.correction(t_tick, deadline)
        assert abs(step) <= lock.slew
        t0 += step
    # locked within a slew of the mid-cycle once the initial drift is taken back, however
    # far the free-running grid would have slid (300 ppm: 6 ms, 6 cycles, in 20 s)
    assert np.max(np.abs(errs[1000:])) <= lock.slew + 1e-12


def test_phase_error_is_the_wrapped_offset_from_mid_cycle():
    lock = TickPhaseLock(2e-3)
    assert abs(lock.error(10.0, 10.001)) < 1e-12
    assert abs(lock.error(10.0, 10.0015) - 0.5e-3) < 1e-12          # late in the cycle
    assert abs(lock.error(10.0, 10.0055) - 0.5e-3) < 1e-12          # two cycles on: the same phase
    assert abs(lock.error(10.0, 10.0002) + 0.8e-3) < 1e-12          # early
    assert lock.correction(None, 1.0) == 0.0 and lock.first_deadline(1.0, None) == 1.0 + 2e-3


class StallingRecorder(BackendWrapper):
    """Records (clock time, q) of every joint command; stalls the process for `stall` s
    after command `k_stall` (the stream's next deadline is then long past)."""

    def __init__(self, inner, k_stall: int, stall: float) -> None:
        super().__init__(inner)
        self.k_stall, self.stall, self.sent = k_stall, stall, []

    def send_joint_command(self, q):
        self.inner.send_joint_command(q)
        self.sent.append((self.clock.now(), np.array(q, dtype=float)))
        if len(self.sent) == self.k_stall + 1:
            self.clock.sleep(self.stall)


def _move(stall_periods: float):
    robot = load_robot("dvrk_psm")
    clock = SimClock()
    be = StallingRecorder(make_backend("dvrk_psm", "sim", robot, clock=clock), 50, 0.0)
    with connect("dvrk_psm", backend=be, robot=robot) as arm:
        T = arm.period
        goal = arm.robot.q_home + 0.2 * (arm.robot.q_max - arm.robot.q_home)
        be.sent.clear()
        be.stall = stall_periods * T
        h = arm.move_jp(goal)
        h.wait()
        t = np.array([s[0] for s in be.sent])
        q = np.array([s[1] for s in be.sent])
        return h, t, q, T


def test_move_jp_streams_on_the_phase_locked_grid():
    h, t, q, T = _move(0.0)
    np.testing.assert_allclose(np.diff(t), T, atol=1e-9)
    np.testing.assert_allclose(np.mod(t, T), T / 2, atol=1e-9)       # mid-cycle, like dry_run
    np.testing.assert_allclose(q[:len(h.setpoints)], h.setpoints, atol=0)


def test_a_stalled_move_jp_delays_the_rest_instead_of_a_burst():
    h, t, q, T = _move(5.5)
    gaps = np.diff(t)
    # the stall after command 50 makes 51 late by 4.5 periods past its deadline; the grid
    # moves by 5 periods: 51 goes out 5.5 T after 50 and 52 1.5 T after 51, back in phase;
    # without the delay, commands 51-55 would go out 0 s apart
    assert abs(gaps[50] - 5.5 * T) < 1e-9 and abs(gaps[51] - 1.5 * T) < 1e-9
    np.testing.assert_allclose(np.delete(gaps, [50, 51]), T, atol=1e-9)
    np.testing.assert_allclose(q[:len(h.setpoints)], h.setpoints, atol=0)   # every setpoint, in order

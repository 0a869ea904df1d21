"""dry_run after a stalled tick: the rest of the trajectory is delayed, never streamed as a
catch-up burst (which the arm would take as one jump)."""
from __future__ import annotations

import numpy as np

from hw_interfaces import connect, dry_run

from hwkit import quintic_trajectory


class StallOnce:
    """A guard that passes the plan through and stalls the process for `stall` s at tick `k_stall`."""

    def __init__(self, clock, k_stall: int, stall: float) -> None:
        self.clock, self.k_stall, self.stall = clock, k_stall, stall

    def command(self, k, q_k, wrench):
        if k == self.k_stall:
            self.clock.sleep(self.stall)
        return q_k


def test_a_stalled_tick_delays_the_rest_instead_of_a_burst():
    with connect("dvrk_psm") as arm:                     # simulated clock: exact times
        r, T = arm.robot, arm.period
        traj = quintic_trajectory(r.q_home, r.q_home + 0.01, r, T, 0.2)
        stall = 5.5 * T                                  # under the watchdog (20 periods)
        rep = dry_run(arm, traj, guard=StallOnce(arm.clock, 50, stall))
    assert rep.ok and rep.n_slips == 1
    np.testing.assert_array_equal(rep.q_cmd, rep.q_plan)           # every planned sample, in order
    gaps = np.diff(rep.t)
    # command 50 is prepared (the guard asked) during tick 49: the stall shows once, between
    # ticks 49 and 50; every other tick is one period apart (without the delay, ticks 50-54
    # would go out at once, 0 s apart)
    assert abs(gaps[49] - stall) < 1e-9 and np.allclose(np.delete(gaps, 49), T, atol=1e-9)

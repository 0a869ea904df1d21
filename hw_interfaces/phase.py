"""Phase lock of a servo stream to the backend's control ticks.

A controller reads its setpoint once per control tick and reports its state at the
tick. A stream whose deadlines fall just after a tick boundary competes with that
tick's work (a real backend's receive thread, the simulated controller's own tick,
~0.1 ms in the servo thread) at the very moment it must send; a stream that drifts
against the ticks (ur_rtde's waitPeriod restarts each cycle from its late wake-up and
runs at ~995 Hz against a 1 kHz controller) meets that moment over and over, and every
~200 ms it lands two setpoints in one control tick and none in the next.

`TickPhaseLock` puts each deadline half a control period after a tick, as far from
both boundaries as it gets, and holds it there: every tick it moves the deadline grid
by the phase error of the latest tick, clipped to `slew` (s per tick; the default 5 us
follows a controller clock up to 5000 ppm off at 1 kHz, and no period changes by more
than 5 us). Times are the clock's seconds; `period` is the control period (s).

`DeadlineGrid` is one stream's deadlines on that lock (`dry_run` and `move_jp` both
stream on it): one period apart; a late wake-up starts the next period from itself
(the lock takes the delay back a slew a tick); a wake-up more than a period late (a
stalled process) moves the rest of the grid by whole periods, in phase, so the
setpoints that fell due meanwhile are never sent as a catch-up burst, which the arm
would take as one jump (its velocity never checked: every check assumes one period
between setpoints).
"""
from __future__ import annotations

import math
from typing import Callable, Optional


class TickPhaseLock:
    """Deadlines half a control period after the backend's ticks (see the module docstring)."""

    def __init__(self, period: float, slew: float = 5e-6) -> None:
        self.period = float(period)
        self.slew = float(slew)

    def error(self, t_tick: float, deadline: float) -> float:
        """How far (s) `deadline` is past the mid-point after the tick at `t_tick`, in
        [-period / 2, period / 2): positive, the deadline is late in the cycle."""
        T = self.period
        return (deadline - t_tick) % T - T / 2

    def first_deadline(self, now: float, t_tick: Optional[float]) -> float:
        """The first deadline at least one period after `now`, half a period after a
        tick; `now + period` when no tick has been seen (`t_tick` None)."""
        if t_tick is None:
            return now + self.period
        T = self.period
        mid = t_tick + T / 2
        return mid + math.ceil((now + T - mid) / T - 1e-9) * T

    def correction(self, t_tick: Optional[float], deadline: float) -> float:
        """Shift (s) of the deadline grid after the deadline `deadline`: minus the phase
        error, clipped to +-slew; 0 when no tick has been seen."""
        if t_tick is None:
            return 0.0
        return -max(-self.slew, min(self.slew, self.error(t_tick, deadline)))


class DeadlineGrid:
    """The deadlines of one servo stream (see the module docstring): `wait` sleeps to
    the next one and returns the wake-up time (s, the clock's); `relock` after the
    send steers the grid towards mid-cycle. `n_slips` counts the stalls."""

    def __init__(self, period: float, now: float, t_tick: Optional[float], slew: float = 5e-6) -> None:
        self.lock = TickPhaseLock(period, slew)
        self.period = float(period)
        self.t0 = self.lock.first_deadline(now, t_tick)
        self.k = 0
        self.n_slips = 0
        self.deadline = self.t0

    def wait(self, clock, poll: Optional[Callable[[], None]] = None) -> float:
        """Sleep on `clock` until the next deadline (calling `poll` while waiting) and
        return the wake-up time; a late wake-up moves the grid (module docstring)."""
        T = self.period
        self.deadline = deadline = self.t0 + self.k * T
        clock.sleep_until(deadline, poll=poll)
        now = clock.now()
        late = now - deadline
        if late > T:
            self.t0 += math.ceil(late / T) * T
            self.n_slips += 1
        elif late > 0:
            self.t0 += late
        self.k += 1
        return now

    def relock(self, t_tick: Optional[float]) -> None:
        """Move the grid by the phase error of the tick at `t_tick` after the last
        deadline, clipped to the slew (nothing when no tick has been seen)."""
        self.t0 += self.lock.correction(t_tick, self.deadline)

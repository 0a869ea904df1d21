"""Clocks that pace the servo loop: a simulated clock (tests) and a wall clock (dry runs).

Both measure seconds from their own start. `sleep_until(t)` returns at (or just after)
time `t`: the simulated clock jumps there; the wall clock sleeps (in slices of at most
`max_sleep`) until `spin_margin` before the deadline and then busy-waits, which holds a
1 kHz loop to a few tens of microseconds on a desktop Linux (``time.sleep`` alone
overshoots by 50-100 us). `sleep_until(t, poll)` calls `poll()` while it waits (the wall
clock: after each slice and every `poll_interval` of the spin), e.g. to let a backend
deliver its due ticks before the deadline rather than at it.
"""
from __future__ import annotations

import gc
import os
import sys
import time
from contextlib import contextmanager
from typing import Callable, Iterator, Optional, Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Time source of a backend, in seconds since the clock started."""

    realtime: bool

    def now(self) -> float:
        """Current time, s."""
        ...

    def sleep_until(self, t: float, poll: Optional[Callable[[], None]] = None) -> None:
        """Return once `now() >= t` (immediately when `t` has passed), calling `poll()`
        (if given) while waiting."""
        ...

    def sleep(self, dt: float) -> None:
        """Let `dt` seconds pass."""
        ...


class SimClock:
    """Simulated time: advances only when slept on, so tests run faster than real time."""

    realtime = False

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float, poll: Optional[Callable[[], None]] = None) -> None:
        """Jump to `t`; nothing waits, so `poll` is not called."""
        if t > self._t:
            self._t = float(t)

    def sleep(self, dt: float) -> None:
        if dt > 0:
            self._t += float(dt)


class WallClock:
    """Wall-clock time from `time.perf_counter`, paced by sleep-then-spin.

    `spin_margin` (s): how long before a deadline `sleep_until` stops sleeping and
    starts spinning (0.3 ms by default). `max_sleep` (s): the longest single sleep; a
    longer wait is slept in slices (on a virtual machine a sleep's overshoot grows with
    its length: here p99 ~30 us for 0.5 ms, ~220 us for 1.7 ms, near the spin margin).
    `poll_interval` (s): how often the spin calls `sleep_until`'s `poll`.
    """

    realtime = True

    def __init__(self, spin_margin: float = 3e-4, max_sleep: float = 5e-4,
                 poll_interval: float = 2e-5) -> None:
        self.spin_margin = float(spin_margin)
        self.max_sleep = float(max_sleep)
        self.poll_interval = float(poll_interval)
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep_until(self, t: float, poll: Optional[Callable[[], None]] = None) -> None:
        target = self._t0 + t
        remaining = target - time.perf_counter()
        while remaining > self.spin_margin:
            time.sleep(min(remaining - self.spin_margin, self.max_sleep))
            if poll is not None:
                poll()
            remaining = target - time.perf_counter()
        if poll is None:
            while time.perf_counter() < target:
                pass
            return
        next_poll = 0.0
        while (now := time.perf_counter()) < target:
            if now >= next_poll:
                poll()
                next_poll = time.perf_counter() + self.poll_interval

    def sleep(self, dt: float) -> None:
        self.sleep_until(self.now() + dt)


@contextmanager
def servo_section() -> Iterator[None]:
    """Real-time hygiene while a loop streams at the servo rate: no garbage-collector
    pauses (a full collection takes tens of milliseconds here, longer than the watchdog
    allows) and a 0.1 ms GIL switch interval, so that another thread (the log writer)
    never holds the servo loop for longer. Both are restored on exit; nesting is fine."""
    gc_was = gc.isenabled()
    gc.disable()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(min(switch, 1e-4))
    try:
        yield
    finally:
        sys.setswitchinterval(switch)
        if gc_was:
            gc.enable()


def request_realtime_priority(priority: int = 50) -> bool:
    """Ask Linux for SCHED_FIFO scheduling of this process (what a lab's servo PC does,
    with PREEMPT_RT). Needs root or CAP_SYS_NICE; returns False (unchanged) otherwise."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError, PermissionError):
        return False
    return True


def release_realtime_priority() -> None:
    """Back to the normal time-sharing scheduler."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError, PermissionError):
        pass

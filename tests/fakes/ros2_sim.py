"""What the fake ROS 2 nodes share: the simulated arm behind them and their paced loop.

`simulated_arm(platform, stiffness, phantom, organ_offset)` builds the platform's
simulated backend on the wall clock, touching the organ a session places
(`fakes.world.session_world`: the phantom's tissue), or tissue of uniform `stiffness`
(N/m) on the default organ, or none. `SimTicks(sim).fresh()` is the sim's newest control
tick (joints and raw wrench of one instant, as a controller publishes them from one
loop), once. `paced(clock, rate, duration)` yields tick numbers at `rate` Hz, half a
period after each of the sim's ticks (so that each loop finds one new tick), until
`duration` s have passed or the parent process has gone away (checked every 0.5 s);
after a stall (SIGSTOP) it skips the missed ticks instead of bursting them.
"""
from __future__ import annotations

import math
import os
from typing import Iterator, Optional, Sequence

from hw_interfaces.backend import Tick
from hw_interfaces.clock import WallClock
from hw_interfaces.platforms import PLATFORMS
from hw_interfaces.sim import SimBackend
from hw_interfaces.transports.irep_server import UniformStiffness

from .world import session_world


def simulated_arm(platform: str, stiffness: float = 0.0, phantom: Optional[str] = None,
                  organ_offset: Sequence[float] = (0.0, 0.0, 0.0)):
    """(robot, sim, clock) for `platform` ("dvrk_psm", "ur5"); the sim is open, disabled."""
    spec = PLATFORMS[platform].spec
    robot, scene, tissue = session_world(platform, phantom, organ_offset)
    if tissue is None and stiffness > 0:
        tissue = UniformStiffness(stiffness)
    clock = WallClock()
    sim = SimBackend(robot, clock, period=1.0 / spec.servo_rate, params=spec.sim,
                     mount=spec.mount, scene=scene, tissue=tissue)
    sim.open()
    return robot, sim, clock


class SimTicks:
    """The newest tick of a SimBackend (its tick callback, which this takes over)."""

    def __init__(self, sim: SimBackend) -> None:
        self.sim = sim
        self._tick: Optional[Tick] = None
        self._t_given: Optional[float] = None
        sim.set_tick_callback(self._on_tick)

    def _on_tick(self, tick: Tick) -> None:
        self._tick = tick

    def fresh(self) -> Optional[Tick]:
        """The sim advanced to now; its newest tick, or None when that one was given before."""
        self.sim.read_state()
        tick = self._tick
        if tick is None or tick.t == self._t_given:
            return None
        self._t_given = tick.t
        return tick


def _mid_tick(clock: WallClock, period: float) -> float:
    """Half a period after the sim's latest tick (sim ticks are at whole periods of the clock)."""
    return (math.floor(clock.now() / period) + 0.5) * period


def paced(clock: WallClock, rate: float, duration: float) -> Iterator[int]:
    """Tick numbers 1, 2, ... at `rate` Hz (see the module docstring)."""
    period = 1.0 / rate
    ppid = os.getppid()
    t_end = clock.now() + duration
    t_next = _mid_tick(clock, period)
    k = 0
    while clock.now() < t_end:
        t_next += period
        clock.sleep_until(t_next)
        if clock.now() - t_next > 10 * period:
            t_next = _mid_tick(clock, period)
        k += 1
        if k % int(0.5 * rate) == 0 and os.getppid() != ppid:
            return
        yield k

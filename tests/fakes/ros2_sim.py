"""What the fake ROS 2 nodes share: the simulated arm behind them and their paced loop.

`simulated_arm(platform, stiffness, phantom, organ_offset)` builds the platform's
simulated backend on the wall clock, touching the organ a session places
(`fakes.world.session_world`: the phantom's tissue), or tissue of uniform `stiffness`
(N/m) on the default organ, or none. `paced(clock, rate, duration)` yields tick numbers
at `rate` Hz until `duration` s have passed or the parent process has gone away
(checked every 0.5 s); after a stall (SIGSTOP) it skips the missed ticks instead of
bursting them.
"""
from __future__ import annotations

import os
from typing import Iterator, Optional, Sequence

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


def paced(clock: WallClock, rate: float, duration: float) -> Iterator[int]:
    """Tick numbers 1, 2, ... at `rate` Hz (see the module docstring)."""
    period = 1.0 / rate
    ppid = os.getppid()
    t_end = clock.now() + duration
    t_next = clock.now()
    k = 0
    while clock.now() < t_end:
        t_next += period
        clock.sleep_until(t_next)
        if clock.now() - t_next > 10 * period:
            t_next = clock.now()
        k += 1
        if k % int(0.5 * rate) == 0 and os.getppid() != ppid:
            return
        yield k

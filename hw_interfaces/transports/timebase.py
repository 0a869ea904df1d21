"""Peer time onto the local clock.

A peer (robot controller, sensor, ROS node) stamps its samples on its own clock. The
safety layer compares every timestamp with the adapter's clock, so a transport maps
them: t_local = t_peer + offset, with offset = the smallest (t_received - t_peer) seen
(the peer's clock offset plus the smallest latency), allowed to creep up by `leak`
seconds per second so that a slow drift between the clocks does not age every sample.
A mapped sample is never later than its arrival; a peer that stalls or resends old
samples shows up as old timestamps. `reset()` when the peer restarts (new time base).
"""
from __future__ import annotations

from typing import Optional


class PeerClock:
    """Offset estimate from a peer's timestamps (s) to the local clock (s)."""

    def __init__(self, leak: float = 1e-3) -> None:
        self.leak = float(leak)
        self.offset: Optional[float] = None
        self._t_last: Optional[float] = None

    def reset(self) -> None:
        self.offset = None
        self._t_last = None

    def map(self, t_peer: float, t_received: float) -> float:
        """Local time (s) of a sample stamped `t_peer` by the peer, received at `t_received`."""
        sample = t_received - t_peer
        if self.offset is None:
            self.offset = sample
        else:
            dt = max(0.0, t_received - (self._t_last or t_received))
            self.offset = min(sample, self.offset + self.leak * dt)
        self._t_last = t_received
        return t_peer + self.offset

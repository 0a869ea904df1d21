"""Typed errors of the transports (all are `hw_interfaces.HardwareError`s).

    TransportError        base of the transport errors
      ProtocolError       a packet or message that does not parse        (ValueError)
      StaleReadingError   the newest sample is older than N periods      (TimeoutError)
      PeerRestartedError  the peer restarted (new session): re-enable    (StateError)

A peer that does not answer at all raises `hw_interfaces.BackendTimeout`.
"""
from __future__ import annotations

from ..errors import HardwareError, StateError


class TransportError(HardwareError):
    """Something went wrong on the wire (see the subclasses)."""


class ProtocolError(TransportError, ValueError):
    """A packet of the wrong size, magic, version or type (it is dropped and counted)."""


class StaleReadingError(TransportError, TimeoutError):
    """The newest sample is older than the allowed number of periods: an error, not a value."""


class PeerRestartedError(TransportError, StateError):
    """The peer came back with a new session (it restarted, so it is disabled): call
    `enable()` to re-arm before commanding again."""

"""Fake peers for loopback tests and offline use: a Net F/T sensor and a ur_rtde API."""
from .netft import FakeNetFT
from .rtde import FakeRtde

__all__ = ["FakeNetFT", "FakeRtde"]

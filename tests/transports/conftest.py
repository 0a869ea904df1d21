"""Fixtures of the transport tests: peers on 127.0.0.1 (free ports), tolerant timing.

The transports run on wall-clock time on a shared 2-core machine, so the arms built here
keep the platform's limits but allow 2000 control periods for the stale-data check and 500 for
the watchdog (the defaults are 5-20; loaded CI machines stall processes for ~1 s): the stops themselves are shown with faults far
beyond that (a stalled peer, a killed one). Helpers live in wirekit.py (and the
hardware tests' hwkit.py), imported by unique names; the fake peers in tests/fakes
(`from fakes import ...`).
"""
from __future__ import annotations

import pytest

from wirekit import ServerProcess


@pytest.fixture(scope="module")
def irep_server():
    srv = ServerProcess("--stiffness", "800")
    yield srv
    srv.kill()

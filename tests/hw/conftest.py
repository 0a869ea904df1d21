"""Fixtures of the hardware-interface tests (helpers live in hwkit.py)."""
import pytest

from hwkit import PLATFORMS


@pytest.fixture(params=PLATFORMS)
def platform(request) -> str:
    return request.param

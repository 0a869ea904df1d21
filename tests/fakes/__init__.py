"""Fake peers of the transport tests: a Net F/T sensor (`FakeNetFT`), the ur_rtde Python
API (`FakeRtde`) and a dVRK PSM ROS node (`python -m fakes.psm_node`, a subprocess).

Test code, not shipped with `hw_interfaces`. Imported as `from fakes import FakeRtde`:
pytest puts tests/ on sys.path for tests/conftest.py (its default "prepend" import mode),
as it does tests/hw for hwkit; a subprocess needs tests/ on its PYTHONPATH.
"""
from .netft import FakeNetFT
from .rtde import FakeRtde

__all__ = ["FakeNetFT", "FakeRtde"]

"""Shared fixtures of the application tests: one short UR5 run directory per test session."""
import pytest


@pytest.fixture(scope="session")
def ur5_run(tmp_path_factory):
    """A finished short continuous UR5 session written to a run directory."""
    from palpation.app.session import run_session
    out = tmp_path_factory.mktemp("runs")
    return run_session(robot="ur5", mode="continuous", budget=3, seed=1, out=out, reach_grid=(5, 5))

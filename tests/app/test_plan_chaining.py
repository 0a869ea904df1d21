"""Continuous plans chained in contact: a plan ends pressed in, the next one continues
from there (no retraction, no approach, no transfer), and the search ends lifted off."""
import numpy as np
import pytest

from palpation.app import session as session_module
from palpation.app.executor import RobotExecutor
from palpation.app.session import run_session


class _Recording(RobotExecutor):
    """A RobotExecutor that notes which executed chunks (t_chunks indices) each plan made."""

    last: "_Recording"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.plans: list[tuple[int, int, str]] = []
        _Recording.last = self

    def palpate(self, plan):
        n0 = len(self.t_chunks)
        m = super().palpate(plan)
        self.plans.append((n0, len(self.t_chunks), m.status))
        return m


@pytest.mark.parametrize("robot", ["ur5", pytest.param("irep", marks=pytest.mark.slow)])
def test_plans_continue_in_contact_and_the_search_ends_lifted_off(robot, monkeypatch):
    """Each plan after the first is one streamed chunk, starting one servo period after the
    previous plan's last tick, from the command that ended it, with the normal force above
    the contact threshold at both sides of the junction; the last chunk of the session
    lifts the tip off to approach_height."""
    monkeypatch.setattr(session_module, "RobotExecutor", _Recording)
    res = run_session(robot=robot, mode="continuous", budget=None, time_budget=20.0, seed=3)
    ex = _Recording.last
    assert res.summary["n_safety_events"] == 0 and res.summary["max_force_N"] < res.summary["force_cap_N"]
    plans = ex.plans
    assert len(plans) >= 3 and all(st == "ok" for *_, st in plans)
    T = ex.arm.period
    for (_, a1, _), (b0, b1, _) in zip(plans, plans[1:]):
        assert b1 - b0 == 1                                      # no transfer, no lift-off
        ta, tb = ex.t_chunks[a1 - 1], ex.t_chunks[b0]
        assert tb[0] - ta[-1] == pytest.approx(T, rel=1e-6)
        fa, fb = ex.force_chunks[a1 - 1], ex.force_chunks[b0]
        assert min(fa[-1], fb[0]) > ex.settings.force_threshold
        np.testing.assert_allclose(ex.q_chunks[b0][0], ex.q_chunks[a1 - 1][-1], atol=1e-4)
    assert len(ex.t_chunks) == plans[-1][1] + 1                 # then the lift-off
    surf = ex.scene.surface
    _, h = surf.project(ex.robot.fk(res.executed["q_final"])[:3, 3][None])
    assert float(h[0]) == pytest.approx(ex.r + ex.settings.approach_height, abs=2e-4)

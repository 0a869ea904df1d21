"""Discrete probe choice: "gain" (the acquisition's argmax, the paper's rule) and
"gain_per_second" (its score over the probe's robot time, the default under a time
budget), each next probe checked against a brute-force choice over every candidate."""
import numpy as np
import pytest

import palpation as pp
from palpation import ConfigError, run_search

PH = pp.Phantom.load("2tumors")
TM = pp.TimeModel(probe_cycle=1.5, transfer_speed=0.02, transfer_overhead=0.15)


def test_probe_time_is_the_transfer_plus_the_cycle():
    at = np.array([0.01, 0.02])
    pts = np.array([[0.01, 0.02], [0.04, 0.06], [0.01, 0.0]])      # 0, 50 mm and 20 mm away
    np.testing.assert_allclose(TM.probe_time(at, pts), [1.5, 1.5 + 0.15 + 2.5, 1.5 + 0.15 + 1.0], rtol=1e-12)
    np.testing.assert_array_equal(TM.probe_time(None, pts), [1.5, 1.5, 1.5])


def _expected_next(choice: str, tm: pp.TimeModel):
    """A callback recording, after each measurement, the probe each rule should pick next."""
    picks = []

    def cb(state):
        sc = np.asarray(state.acquisition.scores(), dtype=float)
        pts = state.belief.grid.points
        per_second = {"gain": sc, "gain_per_second": sc / tm.probe_time(state.points[-1], pts)}
        picks.append({k: pts[int(np.argmax(v))] for k, v in per_second.items()})
    return picks, cb


@pytest.mark.parametrize("choice,kw", [("gain_per_second", {"time_budget": 40.0}),       # the default, timed
                                       ("gain", {"budget": 12}),                           # the default, counted
                                       ("gain", {"time_budget": 40.0, "probe_choice": "gain"}),
                                       ("gain_per_second", {"budget": 12, "probe_choice": "gain_per_second"})])
def test_each_probe_is_the_rules_best_candidate(choice, kw):
    picks, cb = _expected_next(choice, TM)
    kw = dict(kw)
    budget = kw.pop("budget", None)
    res = run_search(PH, "aas", "discrete", budget, seed=4, time_model=TM, callback=cb, **kw)
    assert len(res.points) >= 10 and res.settings["probe_choice"] == choice      # the rule used, resolved
    want = np.array([p[choice] for p in picks[:-1]])
    np.testing.assert_array_equal(res.points[1:], want)
    other = "gain" if choice == "gain_per_second" else "gain_per_second"
    assert any(not np.array_equal(p[choice], p[other]) for p in picks[:-1])   # the rules differ here


def test_per_second_probes_pay_their_transfers_on_the_clock():
    """The clock of a per-second search is the time model's, probe for probe."""
    res = run_search(PH, "aas", "discrete", None, seed=4, time_budget=30.0, time_model=TM)
    cost = [TM.probe_time(None if i == 0 else res.points[i - 1], res.points[i][None])[0]
            for i in range(len(res.points))]
    np.testing.assert_allclose(res.t, np.cumsum(cost), rtol=1e-12)


@pytest.mark.parametrize("bad", ["rate", "", 1, True])
def test_an_unknown_probe_choice_is_refused(bad):
    with pytest.raises(ConfigError, match="probe_choice"):
        run_search(PH, "aas", "discrete", 3, seed=0, probe_choice=bad)


def test_continuous_mode_refuses_a_probe_choice():
    with pytest.raises(ConfigError, match="probe_choice.*score"):
        run_search(PH, "aas", "continuous", 3, seed=0, probe_choice="gain")


def test_negative_scores_are_refused_per_second_and_kept_by_gain():
    """An acquisition whose scores are negative (-u: the westmost candidate) cannot be
    priced per second (the division would prefer far points); the paper's rule runs it."""
    from palpation.acquisition import Acquisition
    from palpation.algorithms import ALGORITHMS

    class Westmost(Acquisition):
        name = "westmost_neg"

        def scores(self):
            return -self.belief.grid.points[:, 0]

    pp.register_acquisition("westmost_neg", Westmost)
    try:
        with pytest.raises(ConfigError, match="negative scores.*probe_choice='gain'"):
            run_search(PH, "westmost_neg", "discrete", None, seed=0, time_budget=10.0, start=(0.05, 0.05))
        res = run_search(PH, "westmost_neg", "discrete", None, seed=0, time_budget=10.0, start=(0.05, 0.05),
                         probe_choice="gain")
        assert len(res.points) >= 2 and np.all(res.points[1:, 0] == 0.0)
    finally:
        ALGORITHMS.pop("westmost_neg", None)

"""UNC, EI, random, the acquisition registry and the normalised [0, 1] maps, against
full-refit GP formulas and scipy.stats written here."""
import numpy as np
import pytest
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import norm

from palpation.acquisition import Acquisition
from palpation.algorithms import ALGORITHMS, make_acquisition
from palpation.belief import Belief
from palpation.ei import ExpectedImprovement
from palpation.errors import ConfigError
from palpation.grid import Grid
from palpation.random_search import RandomSearch
from palpation.regions import Regions
from palpation.unc import UncertaintySampling

EXTENT = (0.1, 0.08)
LS, SF, SN = 0.02, 1.0, 0.05


def se(A, B):
    return SF ** 2 * np.exp(-0.5 * ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1) / LS ** 2)


def make_belief():
    return Belief(Grid.over(EXTENT, (13, 11)), Regions.tile(EXTENT, (3, 2)), LS, SF, SN)


def data(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2)) * EXTENT
    return X, np.sin(60 * X[:, 0]) * np.cos(40 * X[:, 1]) + 0.02 * rng.standard_normal(n)


def feed(b, acq, X, y):
    for xi, yi in zip(X, y):
        acq.observe(b.observe(xi, yi))


def refit(X, y, P):
    cf = cho_factor(se(X, X) + SN ** 2 * np.eye(len(X)))
    Ks = se(X, P)
    return Ks.T @ cho_solve(cf, y), SF ** 2 - np.einsum("ij,ij->j", Ks, cho_solve(cf, Ks))


def test_unc_is_posterior_variance():
    b = make_belief()
    unc = UncertaintySampling(b)
    X, y = data(9)
    feed(b, unc, X, y)
    _, var = refit(X, y, b.grid.points)
    np.testing.assert_allclose(unc.scores(), var, atol=1e-10)
    assert unc.select() == int(np.argmax(var))


@pytest.mark.parametrize("xi", [0.0, 0.01, 0.3])
def test_ei_closed_form(xi):
    b = make_belief()
    ei = ExpectedImprovement(b, xi=xi)
    X, y = data(7, 1)
    feed(b, ei, X, y)
    mu, var = refit(X, y, b.grid.points)
    sd = np.sqrt(np.maximum(var, 0))
    d = mu - y.max() - xi
    ref = d * norm.cdf(d / sd) + sd * norm.pdf(d / sd)
    np.testing.assert_allclose(ei.scores(), ref, atol=1e-9)
    assert np.all(ei.scores() >= 0)


def test_ei_is_expected_improvement_by_monte_carlo():
    """E[max(f - f+ - xi, 0)] under the posterior of f at a few candidates, by sampling."""
    b = make_belief()
    ei = ExpectedImprovement(b, xi=0.01)
    X, y = data(6, 2)
    feed(b, ei, X, y)
    mu, var = refit(X, y, b.grid.points)
    s = ei.scores()
    rng = np.random.default_rng(3)
    for j in np.argsort(s)[-3:]:
        f = mu[j] + np.sqrt(var[j]) * rng.standard_normal(400_000)
        imp = np.maximum(f - y.max() - 0.01, 0.0)
        assert s[j] == pytest.approx(imp.mean(), abs=4 * imp.std() / np.sqrt(len(imp)) + 1e-12)


def test_ei_without_data_uses_zero_incumbent():
    b = make_belief()
    s = ExpectedImprovement(b, xi=0.0).scores()
    np.testing.assert_allclose(s, SF * norm.pdf(0.0))


def test_random_is_seeded_uniform():
    b = make_belief()
    a, c = RandomSearch(b, seed=5), RandomSearch(b, seed=5)
    s1, s2 = a.scores(), a.scores()
    np.testing.assert_array_equal(s1, c.scores())
    assert not np.array_equal(s1, s2)                 # fresh draws at each call
    assert s1.shape == (len(b.grid),) and np.all((s1 >= 0) & (s1 < 1))
    many = np.concatenate([a.scores() for _ in range(200)])
    assert abs(many.mean() - 0.5) < 0.01               # sd of the mean ~ 0.002
    picks = [RandomSearch(b, seed=k).select() for k in range(300)]
    assert len(set(picks)) > 100                       # spread over the grid


@pytest.mark.parametrize("name", ALGORITHMS)
def test_registry_builds_each_algorithm(name):
    b = make_belief()
    acq = make_acquisition(name, b)
    assert isinstance(acq, Acquisition) and acq.name == name
    assert acq.scores().shape == (len(b.grid),)


def test_registry_passes_parameters():
    b = make_belief()
    assert make_acquisition("ei", b, xi=0.5).xi == 0.5
    assert make_acquisition("lse", b, tau=2.0, omega=0.6).omega == 0.6
    assert make_acquisition("aas", b, tau=2.0, theta=0.9).theta == 0.9


def test_registry_unknown_algorithm_lists_choices():
    with pytest.raises(ConfigError, match="unknown algorithm") as e:
        make_acquisition("bayes", make_belief())
    for name in ALGORITHMS:
        assert name in str(e.value)


def test_registry_unknown_parameter():
    with pytest.raises(ConfigError, match="bad option") as e:
        make_acquisition("ei", make_belief(), omega=0.3)
    assert "omega" in str(e.value)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_normalised_map(name):
    b = make_belief()
    acq = make_acquisition(name, b, **({"tau": 0.3} if name in ("aas", "lse") else {}))
    X, y = data(6, 4)
    feed(b, acq, X, y)
    if name == "random":
        acq.rng = np.random.default_rng(11)
        s = acq.scores()
        acq.rng = np.random.default_rng(11)
    else:
        s = acq.scores()
    m = acq.normalised()
    assert m.shape == b.grid.shape == (11, 13)
    assert m.min() == 0.0 and m.max() == pytest.approx(1.0)
    np.testing.assert_allclose(m.ravel(), (s - s.min()) / (s.max() - s.min()), atol=1e-12)
    assert np.argmax(m.ravel()) == np.argmax(s)


def test_normalised_flat_map_is_zero():
    b = make_belief()
    m = UncertaintySampling(b).normalised()          # prior variance: the same everywhere
    assert m.shape == b.grid.shape
    np.testing.assert_array_equal(m, 0.0)


@pytest.mark.parametrize("name", ["aas", "lse"])
def test_observation_out_of_order_raises_and_in_order_matches_a_fresh_build(name):
    """Two belief updates followed by one acquisition update used to corrupt AAS silently;
    now a skipped, repeated or late observation raises, and nothing was folded in."""
    from palpation.errors import ObservationOrderError

    b = make_belief()
    acq = make_acquisition(name, b, tau=0.3)
    X, y = data(4, 2)
    o1 = b.observe(X[0], y[0])
    o2 = b.observe(X[1], y[1])
    for bad in (o1, o2):                     # o1 is late (the belief holds 2), o2 skips o1
        with pytest.raises(ObservationOrderError, match="right after"):
            acq.observe(bad)
    assert acq.n_seen == 0
    b2 = make_belief()
    ref = make_acquisition(name, b2, tau=0.3)
    feed(b2, ref, X[:3], y[:3])
    b3 = make_belief()
    acq3 = make_acquisition(name, b3, tau=0.3)
    for i in range(3):
        o = b3.observe(X[i], y[i])
        acq3.observe(o)
        with pytest.raises(ObservationOrderError):
            acq3.observe(o)                  # the same one twice
    np.testing.assert_array_equal(acq3.scores(), ref.scores())


def test_registered_acquisition_runs_in_the_search_loop():
    import palpation as pp
    from palpation.algorithms import ALGORITHMS

    class Westmost(Acquisition):
        """Probes the candidate with the smallest u not yet probed (a plain, checkable rule)."""
        name = "westmost"

        def __init__(self, belief, tau=1.0):
            super().__init__(belief)
            self.tau, self.seen = tau, np.zeros(len(belief.grid), dtype=bool)

        def _update(self, obs):
            self.seen[np.argmin(np.sum((self.belief.grid.points - obs.x) ** 2, axis=1))] = True

        def scores(self):
            return np.where(self.seen, -np.inf, -self.belief.grid.points[:, 0])

    pp.register_acquisition("westmost", Westmost)
    try:
        with pytest.raises(ConfigError, match="already registered"):
            pp.register_acquisition("westmost", RandomSearch)
        with pytest.raises(ConfigError, match="subclass"):
            pp.register_acquisition("bad", dict)
        ph = pp.Phantom.load("2tumors")
        res = pp.run_search(ph, "westmost", budget=4, seed=0, start=(0.05, 0.05))
        assert np.all(res.points[1:, 0] == 0.0)           # then the west edge of the grid
    finally:
        ALGORITHMS.pop("westmost", None)


def test_discrete_mode_keeps_probes_out_of_restricted_regions():
    import palpation as pp
    from palpation.obstacles import Disc

    ph = pp.Phantom.load("2tumors")
    disc = Disc((0.04, 0.04), 0.02)
    res = pp.run_search(ph, "aas", budget=25, seed=2, obstacles=[disc], tip_radius=0.002)
    assert np.all(np.linalg.norm(res.points[1:] - [0.04, 0.04], axis=1) >= 0.02 + 0.002 - 1e-12)
    with pytest.raises(pp.InfeasiblePlanError, match="restricted"):
        pp.run_search(ph, "aas", budget=3, seed=2, obstacles=[disc], start=(0.04, 0.04))


@pytest.mark.parametrize("bad, match", [
    (dict(tau=float("nan")), "tau"), (dict(depth=float("nan")), "depth"), (dict(theta=1.0), "theta"),
    (dict(lengthscale=0.0), "lengthscale"), (dict(regions=(1000, 1000)), "memory"),
    (dict(planner={"v_min": 0.01, "v_max": 0.005}), "v_min"), (dict(planner={"measure_rate": 0}), "measure_rate"),
    (dict(planner={"bogus": 1}), "bogus"), (dict(time_model={"transfer_speed": 0}), "transfer_speed"),
])
def test_bad_options_are_refused_before_the_search(bad, match):
    import palpation as pp
    with pytest.raises(ConfigError, match=match):
        pp.run_search(pp.Phantom.load("2tumors"), "aas", budget=3, seed=0, **bad)

"""TrajectoryPlanner: bilinear look-up, cost, obstacle safety over 100 seeds, prior pull and decay, errors."""
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from palpation.cem import CEMOptions
from palpation.errors import ConfigError, InfeasiblePlanError
from palpation.obstacles import Disc, Mask, Polygon, random_discs
from palpation.prior import ExponentialDecay, GaussianBlobs, PriorMap
from palpation.trajectory import MapSampler, TrajectoryPlanner

EXT = (0.15, 0.12)
FAST = CEMOptions(n_samples=200, n_iterations=6, n_components=3)


def grid(shape=(40, 50)):
    ny, nx = shape
    return np.linspace(0, EXT[0], nx), np.linspace(0, EXT[1], ny)


def blob_map(c, w=0.01, shape=(40, 50)):
    x, y = grid(shape)
    X, Y = np.meshgrid(x, y)
    return np.exp(-((X - c[0]) ** 2 + (Y - c[1]) ** 2) / (2 * w ** 2))


def test_map_sampler_matches_scipy_and_is_exact_for_bilinear_maps():
    rng = np.random.default_rng(0)
    x, y = grid()
    A = rng.random((40, 50))
    ref = RegularGridInterpolator((y, x), A)
    p = rng.uniform([0, 0], EXT, (1000, 2))
    np.testing.assert_allclose(MapSampler(A, EXT)(p), ref(p[:, ::-1]), rtol=1e-12, atol=1e-14)
    X, Y = np.meshgrid(x, y)
    B = 0.3 + 2 * X - 5 * Y + 40 * X * Y
    both = MapSampler(np.stack([A, B]), EXT)(p.reshape(10, 100, 2))
    assert both.shape == (10, 100, 2)
    np.testing.assert_allclose(both[..., 1].ravel(), 0.3 + 2 * p[:, 0] - 5 * p[:, 1] + 40 * p[:, 0] * p[:, 1],
                               rtol=1e-12)
    # out of the domain: the edge value
    np.testing.assert_allclose(MapSampler(A, EXT)(np.array([[-1.0, -1.0], [1.0, 1.0]])), [A[0, 0], A[-1, -1]])


def test_cost_is_the_time_integral_of_the_map():
    pl = TrajectoryPlanner(EXT, cem=FAST, eta=2.0, tip_radius=0.0)
    acq = blob_map((0.08, 0.06))
    z = np.tile([3e-3, 0.1], 5)
    start = (0.05, 0.05, 0.3)
    r = pl.model.rollout(z, start, pl.model.sample_times(10.0))
    x, y = grid()
    ref = RegularGridInterpolator((y, x), acq)(r.xy[:, ::-1])
    np.testing.assert_allclose(pl.cost(z, acq, start), -2.0 * 0.1 * ref.sum(), rtol=1e-12)


def test_plan_heads_for_the_interest_and_is_reproducible():
    goal = np.array([0.07, 0.06])
    acq = blob_map(goal)
    pl = TrajectoryPlanner(EXT, cem=FAST, seed=0)
    start = (0.06, 0.05, 0.0)                      # 45 degrees off the blob, 14 mm away
    p = pl.plan(acq, start, rng=1)
    assert np.linalg.norm(p.samples - goal, axis=1).min() < 0.005
    assert p.cost < pl.cost(np.tile([3e-3, 0.0], 5), acq, start)[0]     # beats going straight on
    pl2 = TrajectoryPlanner(EXT, cem=FAST, seed=0)
    q = pl2.plan(acq, start, rng=1)
    np.testing.assert_array_equal(p.z, q.z)
    # measurement samples are the roll-out at 1 Hz, the end pose is the last one
    r = pl.model.rollout(p.z, start, np.arange(1.0, 6.0))
    np.testing.assert_allclose(p.samples, r.xy, atol=1e-15)
    np.testing.assert_allclose(p.end_pose, [*r.xy[-1], r.heading[-1]], atol=1e-15)
    np.testing.assert_allclose(p.dense[0], start[:2])
    # warm start: re-planning on the same map from the same start is never worse
    again = pl.plan(acq, start, rng=2)
    assert again.cost <= pl.cost(p.z, acq, start)[0] + 1e-15


def exact_clearance(obstacles, xy):
    return np.min([o.signed_distance(xy) for o in obstacles], axis=0)


def first_plan(pl, acq, pose, rng):
    for h in pose[2] + np.linspace(0, 2 * np.pi, 8, endpoint=False):
        try:
            return pl.plan(acq, (*pose[:2], h), rng=rng)
        except InfeasiblePlanError:
            pass
    return None


def test_no_executed_sample_near_an_obstacle_over_100_seeds():
    tip = 0.002
    worst_obs, worst_dom, n_plans = np.inf, np.inf, 0
    tiny = CEMOptions(n_samples=100, n_iterations=4, n_components=2)
    for seed in range(100):
        rng = np.random.default_rng(seed)
        obs = random_discs(EXT, 0.15, rng, radius_range=(0.005, 0.012))
        obs.append(Polygon(rng.uniform([0.0, 0.0], EXT, (3, 2))))
        # exact distances for 20 seeds, the precomputed clearance field for the others
        pl = TrajectoryPlanner(EXT, cem=tiny, obstacles=obs, tip_radius=tip,
                               clearance_resolution=None if seed < 20 else 1e-3)
        while True:
            s = rng.uniform([0.0, 0.0], EXT)
            if pl.free.clearance(s) >= pl.terminal_margin:
                break
        acq = rng.random((40, 50))
        p = first_plan(pl, acq, np.array([*s, rng.uniform(-np.pi, np.pi)]), rng)
        for k in range(3):                              # then re-plan from each end pose
            if p is None:
                break
            fine = pl.model.rollout(p.z, p.start, pl.model.sample_times(100.0)).xy   # between samples too
            worst_obs = min(worst_obs, (exact_clearance(obs, fine) - tip).min(),
                            (exact_clearance(obs, p.samples) - tip).min())
            worst_dom = min(worst_dom, pl.domain.inner_distance(fine).min())
            n_plans += 1
            p = pl.plan(acq, p.end_pose, rng=rng)       # must exist (recursive feasibility)
    assert n_plans >= 250
    assert worst_obs >= 0.0 and worst_dom >= 0.0


def test_prior_pulls_the_first_plan_and_its_weight_decays():
    target = np.array([0.09, 0.05])
    blobs = GaussianBlobs([target], widths=0.008, weights=1.0)
    flat = np.zeros((40, 50))
    start = (0.075, 0.05, np.pi / 6)
    decay = ExponentialDecay(alpha0=1.0, half_life=10.0)
    with_prior = TrajectoryPlanner(EXT, cem=FAST, prior=blobs, decay=decay, seed=0)
    p = with_prior.plan(flat, start, t_elapsed=0.0, rng=0)
    assert np.linalg.norm(p.samples - target, axis=1).min() < 0.003       # from 15 mm away
    # the prior part of the cost scales with alpha at the sample times: t_elapsed + (0.1 .. 5 s)
    z = p.z
    c0 = with_prior.cost(z, flat, start, t_elapsed=0.0)[0]
    c20 = with_prior.cost(z, flat, start, t_elapsed=20.0)[0]
    np.testing.assert_allclose(c20 / c0, 0.25, rtol=1e-12)
    np.testing.assert_allclose(with_prior.prior_weight(np.array([0.0, 10.0, 30.0])), [1.0, 0.5, 0.125])
    # an array prior on the same grid gives the same cost as the blobs rendered on it
    arr = blobs.on_grid(EXT, (40, 50))
    as_map = TrajectoryPlanner(EXT, cem=FAST, prior=PriorMap(arr, normalise=False), decay=decay)
    np.testing.assert_allclose(as_map.cost(z, flat, start)[0], c0, rtol=1e-12)
    # after many half-lives the prior no longer moves the plan: a weaker acquisition blob wins
    other = np.array([0.08, 0.07])
    acq = 0.6 * blob_map(other, w=0.008)
    early = with_prior.plan(acq, start, t_elapsed=0.0, rng=0)
    late = with_prior.plan(acq, start, t_elapsed=200.0, rng=0)
    d = lambda p, c: np.linalg.norm(p.samples - c, axis=1).min()
    assert d(early, target) < d(early, other)
    assert d(late, other) < d(late, target)


def test_truncated_plan():
    pl = TrajectoryPlanner(EXT, cem=FAST, seed=0)
    p = pl.plan(blob_map((0.08, 0.06)), (0.05, 0.05, 0.0), rng=0)
    t = p.truncated(2)
    assert t.samples.shape == (2, 2) and t.duration == 2.0
    np.testing.assert_allclose(t.dense[-1], p.samples[1])
    np.testing.assert_allclose(t.end_pose, [*p.samples[1], p.headings[1]])
    with pytest.raises(ConfigError):
        p.truncated(0)


def test_start_inside_obstacle_and_no_free_space():
    obs = [Disc((0.05, 0.05), 0.01)]
    pl = TrajectoryPlanner(EXT, cem=FAST, obstacles=obs, tip_radius=0.002)
    acq = np.zeros((40, 50))
    with pytest.raises(InfeasiblePlanError, match="inside a restricted region"):
        pl.plan(acq, (0.055, 0.05, 0.0))
    with pytest.raises(InfeasiblePlanError, match="inside a restricted region"):
        pl.plan(acq, (0.0615, 0.05, 0.0))                        # clear of the disc, not of the footprint
    with pytest.raises(InfeasiblePlanError, match="outside the domain"):
        pl.plan(acq, (0.2, 0.05, 0.0))
    with pytest.raises(InfeasiblePlanError, match="no free space"):
        TrajectoryPlanner(EXT, obstacles=[Mask(np.ones((4, 4), bool), (0, EXT[0], 0, EXT[1]))])
    # a start that is free but facing a wall too close to turn away
    wall = TrajectoryPlanner(EXT, cem=FAST)
    with pytest.raises(InfeasiblePlanError, match="no feasible path"):
        wall.plan(acq, (EXT[0] - 5e-5, 0.05, 0.0))


def test_bad_maps_and_settings():
    pl = TrajectoryPlanner(EXT, cem=FAST)
    with pytest.raises(ConfigError, match="NaN"):
        pl.plan(np.full((40, 50), np.nan), (0.05, 0.05, 0.0))
    with pytest.raises(ConfigError, match="ny, nx"):
        pl.plan(np.zeros(10), (0.05, 0.05, 0.0))
    with pytest.raises(ConfigError, match="start pose"):
        pl.plan(np.zeros((40, 50)), (0.05, 0.05))
    with pytest.raises(ConfigError, match="NaN"):
        TrajectoryPlanner(EXT, prior=np.array([[0.0, np.nan], [1.0, 1.0]]))
    with pytest.raises(ConfigError):
        TrajectoryPlanner(EXT, eta=0.0)
    with pytest.raises(ConfigError):
        TrajectoryPlanner((0.1,))


@pytest.mark.parametrize("score", ["time", "coverage", "coverage_rate"])
def test_long_plans_are_scored_by_chunks_as_one_by_one(score):
    """1000 plans of 40 primitives (400 score samples each) are scored in chunks; every
    plan's cost equals scoring it alone, infeasible ones (+inf) included."""
    from palpation.dubins import UnicycleModel
    pl = TrajectoryPlanner(EXT, model=UnicycleModel(n_primitives=40), score=score, seed=0)
    acq = blob_map((0.07, 0.06), w=0.03)
    rng = np.random.default_rng(4)
    Z = pl.model.lower + (pl.model.upper - pl.model.lower) * rng.random((1000, pl.model.dim))
    start = (0.075, 0.06, 0.3)
    whole = pl.cost(Z, acq, start)
    one = np.array([pl.cost(z, acq, start)[0] for z in Z[::37]])
    np.testing.assert_allclose(whole[::37], one, rtol=1e-12, atol=0)
    assert np.isinf(whole).any() and np.isfinite(whole).any()


def test_paper_preset_reaches_the_speed_bound_optimum_of_a_ramp():
    """On a map rising along +x, from a start heading +x, the best plan is the straight
    one at v_max (closed form J*); the paper preset's wide initial spread (init_sd 5)
    gets within 0.1 % of it, the whole-box spread 1.5 stays short of the bound."""
    from palpation.options import PlannerOptions
    x, y = grid()
    acq = np.tile(x / EXT[0], (y.size, 1))
    start = (0.02, 0.06, 0.0)
    paper = PlannerOptions.preset("paper").init_sd
    got = {}
    for sd in (paper, 1.5):
        pl = TrajectoryPlanner(EXT, cem=PlannerOptions(init_sd=sd).cem_options())
        j_star = -pl.score_dt * np.sum((start[0] + pl.model.v_bounds[1] * pl.score_times) / EXT[0])
        got[sd] = []
        for s in range(3):
            pl.reset()                                  # each plan cold
            got[sd].append(pl.plan(acq, start, rng=s).cost / j_star)
    assert paper == 5.0 and min(got[paper]) > 0.999 and max(got[1.5]) < 0.99, got

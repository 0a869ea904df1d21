"""plan_kernel.time_score_cost: the planner's compiled time score equals the roll-out, bilinear look-up and
free-space check composed from their numpy parts (relative 1e-12), feasibility identical."""
import numpy as np
import pytest

from palpation.cem import CEMOptions
from palpation.obstacles import Disc, Polygon
from palpation.prior import GaussianBlobs
from palpation.trajectory import MapSampler, TrajectoryPlanner

EXT = (0.15, 0.12)


def composed_cost(pl, z, acq, start, t_elapsed=0.0):
    """J from the public parts: rollout, MapSampler, FreeSpace.path_feasible / clearance."""
    r = pl.model.rollout(z, start, pl.score_times)
    vals = MapSampler(acq, EXT)(r.xy).sum(axis=1)
    if pl.prior is not None:
        prior = pl.prior.on_grid(EXT, acq.shape)
        vals = vals + MapSampler(prior, EXT)(r.xy) @ pl.prior_weight(t_elapsed + pl.score_times)
    ok = pl.free.path_feasible(np.asarray(start)[:2], r.xy, r.seg_length)
    ok &= pl.free.clearance(r.xy[:, -1]) >= pl.terminal_margin
    return np.where(ok, -pl.eta * pl.score_dt * vals, np.inf)


@pytest.mark.parametrize("case", ["plain", "obstacles", "prior", "margins"])
def test_compiled_cost_equals_the_composed_numpy_cost(case):
    rng = np.random.default_rng(7)
    acq = rng.random((40, 50))
    kw = {"plain": {}, "obstacles": dict(obstacles=[Disc((0.07, 0.06), 0.01), Polygon([(0.1, 0.02), (0.13, 0.02),
                                                                                         (0.12, 0.05)])],
                                         tip_radius=2e-3),
          "prior": dict(prior=GaussianBlobs([(0.06, 0.05)], [0.01]), eta=1.7),
          "margins": dict(domain_margin=4e-3, terminal_margin=6e-3, score_rate=20.0)}[case]
    pl = TrajectoryPlanner(EXT, cem=CEMOptions(n_samples=50, n_iterations=2), **kw)
    lo, hi = pl.model.lower, pl.model.upper
    z = lo + (hi - lo) * rng.random((3000, lo.size))
    z[:5, 1::2] = 0.0                                            # straight lines: the w -> 0 limit
    fn = pl._cost_fn(pl._sampler(acq), np.array([0.06, 0.045, 0.4]), 3.0, acq=acq)
    assert "_compiled_cost" in fn.__qualname__                         # the compiled path is the one tested
    feasible = []
    for start in ([0.06, 0.045, 0.4], [0.012, 0.1, 2.5], [0.14, 0.011, -1.0]):
        got = pl.cost(z, acq, start, t_elapsed=3.0)
        ref = composed_cost(pl, z, acq, start, t_elapsed=3.0)
        fin = np.isfinite(ref)
        np.testing.assert_array_equal(np.isfinite(got), fin)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=1e-12, atol=0.0)
        feasible.append(fin.mean())
    assert max(feasible) > 0.5 and min(feasible) < 0.5, feasible        # both outcomes exercised

"""The time_to_find oracle's tours: every true box once, no 2-opt move left, sweeps inside their boxes."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from time_to_find import oracle_tour  # noqa: E402


def _boxes(rng, n, side=0.008):
    ij = rng.choice(100, size=n, replace=False)
    lo = np.column_stack([ij % 10, ij // 10]) * side
    return lo, lo + side


def test_centres_tour_visits_every_centre_once_and_is_2opt_optimal():
    rng = np.random.default_rng(0)
    for n in (2, 5, 9):
        lo, hi = _boxes(rng, n)
        c = 0.5 * (lo + hi)
        t = oracle_tour(lo, hi, "centres")
        assert sorted(map(tuple, t)) == sorted(map(tuple, c))          # a permutation of the centres
        d = lambda a, b: np.linalg.norm(t[a] - t[b])                   # noqa: E731
        for i in range(1, n - 1):                                       # no reversal shortens it
            for j in range(i + 1, n):
                delta = -d(i - 1, i) + d(i - 1, j) + ((d(i, j + 1) - d(j, j + 1)) if j + 1 < n else 0.0)
                assert delta >= -1e-12


def test_lone_box_gets_a_second_point_inside_it():
    lo, hi = np.array([[0.072, 0.0]]), np.array([[0.08, 0.008]])
    t = oracle_tour(lo, hi, "centres")
    assert t.shape == (2, 2) and np.all(t >= lo) and np.all(t <= hi) and np.linalg.norm(t[1] - t[0]) > 0


def test_sweeps_run_two_lines_inside_each_box():
    rng = np.random.default_rng(1)
    lo, hi = _boxes(rng, 6)
    t = oracle_tour(lo, hi, "sweeps")
    assert t.shape == (24, 2)
    seen = []
    for k in range(6):
        u = t[4 * k:4 * k + 4]
        box = [g for g in range(6) if np.all(u >= lo[g]) and np.all(u <= hi[g])]
        assert len(box) == 1                                            # one box's four corners
        g = box[0]
        seen.append(g)
        q = 0.25 * (hi[g] - lo[g])
        assert np.allclose(sorted(set(np.round(u[:, 1], 12))), [lo[g, 1] + q[1], hi[g, 1] - q[1]])
        assert u[0, 1] == u[1, 1] and u[2, 1] == u[3, 1]                # legs 1 and 3 along u
    assert sorted(seen) == list(range(6))                                # every box once

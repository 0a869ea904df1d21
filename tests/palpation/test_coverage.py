"""CoverageScore against a brute-force reference, its arc-length meaning, and the planner's coverage score."""
import numpy as np
import pytest

from palpation.cem import CEMOptions
from palpation.coverage import CoverageScore
from palpation.errors import ConfigError
from palpation.trajectory import TrajectoryPlanner

EXT = (0.08, 0.06)
SHAPE = (61, 81)          # 1 mm nodes


def _brute(shape, extent, radius, path):
    """Cells whose node is within radius of the node nearest some sample (loops)."""
    ny, nx = shape
    hx, hy = extent[0] / (nx - 1), extent[1] / (ny - 1)
    out = np.zeros(ny * nx, dtype=bool)
    for p in path:
        cx, cy = round(p[0] / hx), round(p[1] / hy)
        for iy in range(ny):
            for ix in range(nx):
                if ((ix - cx) * hx) ** 2 + ((iy - cy) * hy) ** 2 <= radius ** 2:
                    out[iy * nx + ix] = True
    return out


def test_covered_cells_equal_the_brute_force_reference():
    rng = np.random.default_rng(3)
    cov = CoverageScore(SHAPE, EXT, 2.5e-3)
    paths = rng.uniform([-0.005, -0.005], [0.085, 0.065], (3, 7, 2))   # some samples off the chart
    got = cov.covered(paths)
    for b in range(3):
        np.testing.assert_array_equal(got[b], _brute(SHAPE, EXT, 2.5e-3, paths[b]))


def test_a_straight_path_scores_its_arc_integral_and_a_retrace_adds_nothing():
    cov = CoverageScore(SHAPE, EXT, 3e-3)
    x = np.linspace(0.0, EXT[0], SHAPE[1])
    values = np.tile(0.5 + 0.5 * np.sin(40 * x), (SHAPE[0], 1))      # varies along u only
    line = np.column_stack([np.linspace(0.02, 0.06, 81), np.full(81, 0.03)])
    s = cov(values, line[None])[0]
    e = np.pi / 4 * 3e-3                   # a half-disc end: its area over the band width
    u = np.linspace(0.02 - e, 0.06 + e, 2001)
    ref = np.trapezoid(0.5 + 0.5 * np.sin(40 * u), u)        # integral over arc length (m)
    assert s == pytest.approx(ref, rel=0.03)
    back_and_forth = np.vstack([line, line[::-1]])
    assert cov(values, back_and_forth[None])[0] == s


def test_bad_coverage_settings():
    with pytest.raises(ConfigError, match="radius"):
        CoverageScore(SHAPE, EXT, 0.0)
    with pytest.raises(ConfigError, match="2 x 2"):
        CoverageScore((1, 5), EXT, 1e-3)
    with pytest.raises(ConfigError, match="score"):
        TrajectoryPlanner(EXT, score="area")
    with pytest.raises(ConfigError, match="coverage_radius"):
        TrajectoryPlanner(EXT, score="coverage", coverage_radius=-1.0)
    with pytest.raises(ConfigError, match="rate_offset"):
        TrajectoryPlanner(EXT, score="coverage_rate", rate_offset=0.0)


def test_coverage_rate_is_coverage_per_robot_second():
    """score="coverage_rate" = coverage x (T + t0) / (L / v_max + t0), L from the plan's
    own speeds (a plan of constant speed v: L = v T): equal to coverage at v_max, and a
    half-speed plan's coverage scaled by (T + t0) / (T / 2 + t0)."""
    rng = np.random.default_rng(7)
    acq = rng.random(SHAPE)
    start = (0.03, 0.03, 0.4)
    kw = dict(cem=CEMOptions(n_samples=100, n_iterations=3), tip_radius=0.0)
    v_max, T, t0 = 5e-3, 5.0, 2.0                       # the default model: 5 x 1 s, v <= 5 mm/s
    w = rng.uniform(-0.3, 0.3, 5)
    fast = np.column_stack([np.full(5, v_max), w]).ravel()
    half = np.column_stack([np.full(5, v_max / 2), w]).ravel()
    z = np.vstack([fast, half])
    c = TrajectoryPlanner(EXT, score="coverage", **kw).cost(z, acq, start)
    r = TrajectoryPlanner(EXT, score="coverage_rate", rate_offset=t0, **kw).cost(z, acq, start)
    assert r[0] == pytest.approx(c[0], rel=1e-12)
    assert r[1] == pytest.approx(c[1] * (T + t0) / (T / 2 + t0), rel=1e-9)
    assert r[1] / r[0] > c[1] / c[0]                     # the slow plan gains against the fast one


def test_coverage_planner_prefers_new_ground_the_time_score_does_not():
    # a uniform map: the time integral scores a circle and a straight line alike;
    # coverage scores the circle (which crosses its own trace) lower
    acq = np.ones(SHAPE)
    start = (0.02, 0.03, 0.0)
    kw = dict(cem=CEMOptions(n_samples=100, n_iterations=3), tip_radius=0.0)
    line = np.tile([5e-3, 0.0], 5)
    circle = np.tile([5e-3, 2 * np.pi / 5 / 1.2], 5)        # one loop in ~6 s, radius ~4.8 mm
    t = TrajectoryPlanner(EXT, **kw).cost(np.vstack([line, circle]), acq, start)
    c = TrajectoryPlanner(EXT, score="coverage", **kw).cost(np.vstack([line, circle]), acq, start)
    assert t[0] == pytest.approx(t[1], rel=1e-12)
    assert c[0] < 0.8 * c[1]                                 # more negative: the line covers more


def test_samples_far_off_the_chart_cover_nothing_and_the_score_sums_covered_cells():
    """Samples anywhere (far beyond every edge and corner) index within the grid; the score
    is the covered mask's weighted sum (the brute-force reference's cells)."""
    rng = np.random.default_rng(5)
    cov = CoverageScore(SHAPE, EXT, 3e-3)
    far = np.array([[-1.0, -1.0], [1.0, 1.0], [-1.0, 0.03], [0.04, 1.0], [0.0805, 0.03], [-0.0035, 0.0]])
    paths = np.concatenate([far[None], rng.uniform([-0.01, -0.01], [0.09, 0.07], (4, 6, 2))])
    values = rng.uniform(0.0, 1.0, SHAPE)
    got = cov(values, paths)
    for b in range(len(paths)):
        ref = _brute(SHAPE, EXT, 3e-3, paths[b])
        np.testing.assert_array_equal(cov.covered(paths[b:b + 1])[0], ref)
        assert got[b] == pytest.approx(values.reshape(-1)[ref].sum() * cov.weight, rel=1e-12, abs=1e-15)


def test_dense_paths_that_dwell_and_retrace_score_each_cell_once():
    """Samples denser than the nodes (runs of samples on one node), a path that comes back
    over its own trace, and many paths in one batch: each path's score is the sum over
    its brute-force covered cells, whatever the order of the paths in the batch."""
    rng = np.random.default_rng(11)
    cov = CoverageScore(SHAPE, EXT, 3e-3)
    values = rng.uniform(0.0, 1.0, SHAPE)
    s = np.linspace(0.0, 1.0, 120)[:, None]
    dwell = np.array([0.02, 0.03]) + s * np.array([0.01, 0.0])            # ~0.08 mm steps on 1 mm nodes
    retrace = np.vstack([dwell, dwell[::-1], dwell])
    walks = np.cumsum(rng.normal(0.0, 8e-4, (6, 360, 2)), axis=1) + np.array([0.04, 0.03])
    paths = np.concatenate([retrace[None], walks])
    got = cov(values, paths)
    assert got[0] == pytest.approx(cov(values, dwell[None])[0], rel=1e-12)
    for b in range(len(paths)):
        ref = _brute(SHAPE, EXT, 3e-3, paths[b])
        assert got[b] == pytest.approx(values.reshape(-1)[ref].sum() * cov.weight, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(cov(values, paths[::-1]), got[::-1], rtol=1e-12)


def test_coverage_benchmark_quick():
    import json
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "coverage_score.py"), "--quick"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    last = json.loads(out.stdout.strip().splitlines()[-1])
    assert last["benchmark"] == "coverage_score" and last["verdicts"][0]["target"].startswith("numpy mask")

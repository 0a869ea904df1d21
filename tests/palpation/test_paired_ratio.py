"""time_to_find's paired ratio of two methods' times to recall 0.9, against closed forms."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from time_to_find import paired_ratio  # noqa: E402


def test_half_the_time_on_every_seed():
    b = np.array([10.0, 33.0, 120.0, 7.5])
    pr = paired_ratio(0.5 * b, b)
    assert pr == {"geo_mean": 0.5, "se_factor": 1.0, "share_le_half": 1.0}


def test_geometric_mean_and_its_standard_error():
    # ratios 1/4 and 1: log ratios -log 4 and 0, mean -log 2, sd log 4 / sqrt 2, se log 2
    pr = paired_ratio(np.array([5.0, 30.0]), np.array([20.0, 30.0]))
    assert pr["geo_mean"] == 0.5 and pr["se_factor"] == 2.0 and pr["share_le_half"] == 0.5


def test_pairs_by_position_not_by_sorting():
    a, b = np.array([10.0, 40.0]), np.array([40.0, 10.0])        # 1/4 and 4: geometric mean 1
    pr = paired_ratio(a, b)
    assert pr["geo_mean"] == 1.0 and pr["share_le_half"] == 0.5
    assert np.isnan(paired_ratio(a[:1], b[:1])["se_factor"])

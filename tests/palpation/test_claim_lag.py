"""claim_lag's per-region times against a loop over the measurements, and its share times."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from claim_lag import region_times, time_to_share  # noqa: E402


def test_entry_is_the_first_measurement_inside_each_box():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.0, 0.08, (300, 2))
    t = np.sort(rng.uniform(0.0, 120.0, 300))
    lo = rng.uniform(0.0, 0.07, (12, 2))
    hi = lo + rng.uniform(0.001, 0.01, (12, 2))
    hi[0] = lo[0] + 1e-9                                            # a box no measurement enters
    entry, claim = region_times(pts, t, lo, hi, {3: 7.5})
    for k in range(12):
        inside = [t[i] for i in range(300) if np.all(pts[i] >= lo[k]) and np.all(pts[i] <= hi[k])]
        assert (np.isnan(entry[k]) and not inside) or entry[k] == inside[0]
    assert claim[3] == 7.5 and np.isnan(np.delete(claim, 3)).all()
    assert np.isnan(entry[0])


def test_time_to_share_is_the_event_that_completes_the_share_or_the_budget():
    times = np.array([5.0, np.nan, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, np.nan])
    assert time_to_share(times, 0.9, 120.0) == 120.0                 # 9 of 10 needed, 8 happened
    times[1] = 10.0
    assert time_to_share(times, 0.9, 120.0) == 10.0                  # the 9th, in time order
    assert time_to_share(times, 0.5, 120.0) == 5.0
    assert time_to_share(np.array([np.nan, 2.0]), 0.9, 60.0) == 60.0

"""The coverage score of a batch of CE plans: the compiled loop against the numpy mask.

Inputs: the batches the planner scores in a real search. Continuous AAS with the
"dense" preset (coverage score) runs on the suite's gp15 phantom (validation seed
2000, 60 s of UR5 robot time, the family's recommended options); every call of the
coverage score during its plans is recorded (the acquisition map and the (B, S, 2)
sample batch, m), and the first ten batches are the benchmark's inputs.

Ours: `palpation.coverage.CoverageScore.__call__` (one numba loop, each cell stamped
with the path's number when first counted). Anchor: the same score in numpy at its best,
the formulation ours replaced: one boolean mask of (B x padded cells), set through the
disc stencil in one fancy-index assignment, its nonzero cells summed per path with
bincount. Both sides get the same padded map and node indices (the shared set-up is
outside the timing). Outputs checked equal (relative 1e-12) before timing; one warm-up
call each; 15 interleaved rounds over the ten batches, median. Beside it, for
information: the search's wait per plan (wall time between actions, `extra["waits"]`).

Target: anchor / ours >= 2.

    .venv/bin/python benchmarks/coverage_score.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _timing import interleaved, load_average, median_ratio  # noqa: E402
from _verdict import check, finish  # noqa: E402

import palpation as pp  # noqa: E402
from palpation.coverage import CoverageScore  # noqa: E402
from palpation.suite import recommended_options, suite_phantom  # noqa: E402

TARGET = 2.0


def record_batches(n: int) -> tuple[CoverageScore, list, dict]:
    """(the search's CoverageScore, its first n (values, xy) batches, the search's waits)."""
    calls: list = []
    scorer: list = []
    original = CoverageScore.__call__

    def recording(self, values, xy):
        if len(calls) < n:
            calls.append((np.array(values, dtype=float), np.array(xy, dtype=float)))
            scorer[:] = [self]
        return original(self, values, xy)

    ph = suite_phantom("gp15", 2000)
    CoverageScore.__call__ = recording
    try:
        res = pp.run_search(ph, "aas", "continuous", None, 2000, time_budget=60.0,
                            **recommended_options("gp15", ph))
    finally:
        CoverageScore.__call__ = original
    waits = np.array([w for _, w in res.extra["waits"]])
    return scorer[0], calls, {"plans": int(len(waits)), "wait_per_plan_s": float(np.median(waits)),
                              "measurements": int(len(res.t))}


def numpy_mask(cov: CoverageScore, v: np.ndarray, node: np.ndarray) -> np.ndarray:
    """The anchor: (B,) coverage sums by one (B x padded cells) mask and bincount."""
    B = node.shape[0]
    flat = node + (np.arange(B) * cov._n_padded)[:, None]
    marks = np.zeros(B * cov._n_padded, dtype=bool)
    marks[(flat[..., None] + cov._offsets).reshape(-1)] = True
    row, cell = np.divmod(np.flatnonzero(marks), cov._n_padded)
    return np.bincount(row, weights=v[cell], minlength=B)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 rounds (smoke run)")
    args = ap.parse_args()
    rounds = 3 if args.quick else 15
    cov, calls, search = record_batches(10)
    cases = []
    for values, xy in calls:
        v = np.zeros(cov._n_padded)
        v[cov._cells] = values.reshape(-1)
        cases.append((v, cov._nodes(xy)))
    from palpation.coverage import _covered_sums
    ours = [_covered_sums(v, node, cov._offsets) for v, node in cases]
    anchor = [numpy_mask(cov, v, node) for v, node in cases]
    for a, b in zip(ours, anchor):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    times, _ = interleaved({
        "ours": lambda r: [_covered_sums(v, node, cov._offsets) for v, node in cases],
        "anchor": lambda r: [numpy_mask(cov, v, node) for v, node in cases]}, rounds=rounds, warmup=1)
    per = {k: float(np.median(t)) / len(cases) for k, t in times.items()}
    ratio = median_ratio(times["anchor"], times["ours"])
    B, S = cases[0][1].shape
    print(f"coverage score of a batch of {B} plans x {S} samples, {cov._offsets.size}-cell stencil, "
          f"{len(cases)} recorded batches, {rounds} interleaved rounds")
    print(f"  ours (compiled loop)  {per['ours'] * 1e3:8.3f} ms per batch")
    print(f"  anchor (numpy mask)   {per['anchor'] * 1e3:8.3f} ms per batch")
    print(f"  anchor / ours         {ratio:8.2f} x (target >= {TARGET:g})")
    print(f"  the search's wait per plan (median, with ours): {search['wait_per_plan_s'] * 1e3:.0f} ms "
          f"over {search['plans']} plans")
    finish({"benchmark": "coverage_score", "ours": per["ours"], "anchor": per["anchor"], "unit": "s",
            "ratio": ratio, "anchor_name": "numpy mask + bincount", "batch": [B, S], "search": search,
            "load_average": load_average(), "target": f"anchor / ours >= {TARGET:g}"},
           [check("numpy mask / compiled coverage score", ratio, ">=", TARGET, "x")])


if __name__ == "__main__":
    main()

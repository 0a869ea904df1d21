"""Discrete AAS with its defaults against the textbook and the original look-ahead, per
family, on VALIDATION seeds (#14: "at least as good as both on every family at 30 and
60 probes").

The defaults (run_search's: exploration 0 in discrete mode, palpation.search.AAS_EXPLORATION,
and the averaged predictive) were chosen on development seeds (benchmarks/tune_defaults.py
--mode discrete); this script only reports them, on the suite's validation seeds, which
the choice never saw. Candidates as in tune_defaults:
"textbook" (exploration 0, fixed predictive) and "original" (exploration 1, fixed).
Every candidate runs the same (family, seed) cases with the family's recommended
options (palpation.suite.recommended_options); per family and checkpoint, the paired
difference default - candidate (mean and standard error over the seeds). A target per
family, candidate and checkpoint: the mean paired difference >= 0.

    python benchmarks/discrete_defaults.py [--seeds 20] [--families gp8,gp30] [--workers 2]

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

from _verdict import check, finish, paired
from palpation.search import AAS_EXPLORATION
from palpation.suite import FAMILIES
from tune_defaults import CHECKPOINTS, _run

REFERENCE, RIVALS = "current", ("textbook", "original")


def main() -> None:
    from palpation.suite import VAL_SEEDS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=20, help="validation seeds per family (the bundled map too)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    families, seeds = args.families.split(","), list(VAL_SEEDS[:args.seeds])
    budget = max(CHECKPOINTS["discrete"])
    names = (REFERENCE, *RIVALS)
    jobs = [("discrete", n, f, s, None, budget) for n in names for f in families for s in seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(tqdm(pool.map(_run, jobs), total=len(jobs), desc="searches (validation)", unit="search",
                         leave=False))
    at = {(r["name"], r["family"], r["seed"]): r["at"] for r in rows}
    errors = [f"{r['name']} {r['family']}/{r['seed']}: {r['error']}" for r in rows if "error" in r]
    print(f"discrete AAS, {len(seeds)} validation seeds per family, recall at "
          f"{' and '.join(str(c) for c in CHECKPOINTS['discrete'])} probes; default = run_search's "
          f"(exploration {AAS_EXPLORATION['discrete']:g}, averaged predictive)")
    print(f"  {'family':16s} " + "  ".join(f"{n} @{c}" for n in names for c in CHECKPOINTS["discrete"]))
    out: dict = {"benchmark": "discrete_defaults", "split": "validation", "seeds": len(seeds), "families": {}}
    verdicts = []
    for f in families:
        rec = {n: np.array([at[(n, f, s)] for s in seeds]) for n in names}
        cell = {n: [round(float(x), 3) for x in rec[n].mean(0)] for n in names}
        diffs = {}
        for n in RIVALS:
            for j, c in enumerate(CHECKPOINTS["discrete"]):
                d = paired(rec[REFERENCE][:, j], rec[n][:, j])
                diffs[f"{n}@{c}"] = d
                verdicts.append(check(f"{f}: default - {n} @{c} probes (mean paired)", d["diff"], ">=", 0.0,
                                      note=f"se {d['se']:.2g}, n = {d['n']}"))
        print(f"  {f:16s} " + "  ".join(f"{x:.3f}" for n in names for x in cell[n]) + "   default - "
              + ", ".join(f"{k} {d['diff']:+.3f} ± {d['se']:.3f}" for k, d in diffs.items()))
        out["families"][f] = {"recall_at": cell, "paired": diffs}
    if errors:
        print(f"  {len(errors)} search(es) raised, counted as finding nothing: {errors[0]}")
        out["errors"] = errors
    out["seconds"] = round(time.perf_counter() - t0, 1)
    finish(out, verdicts)


if __name__ == "__main__":
    main()

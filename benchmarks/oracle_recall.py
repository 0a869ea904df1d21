"""The recall the region model allows: every family's ground truth against a belief given
the phantom itself on a full grid, as a diagnosis of families no search reaches.

For each family and validation seed (the suite's `val` split), the belief is the GP at
the phantom's length-scale hint (the truth's own; signal sd 1, the search's default noise
sd, the family's region tiling) conditioned on the noise-free map at every node of a regular grid of
`spacing` mm (1, 2, 3, 4 mm: 6,561 to 441 measurements on the 80 mm chart, more than a
120 s search takes), and a region is found when P(mean > tau) > theta, as in a search.
Recall is against the suite's ground truth (the same GP conditioned on the whole 1 mm
map). A search cannot do better than sampling every node at its spacing, so a family
whose 2 mm oracle stays under 0.9 is one where recall 0.9 needs a near-complete 1 mm map
of the chart, whatever the path. Optionally the same with a wider length-scale in the
belief (`--lengthscales`, mm; the truth keeps the hint).

Also per family: the share of true regions that are marginal, their truth mean (the box's
mean, to about 0.001) under MARGIN x tau, and the seeds whose recall 0.9 cannot be had
without one of them (with fewer than 10 true regions recall 0.9 needs every one). A
marginal box is found only when the belief is sure its mean is over tau by under 5 %,
which takes samples over most of the box (the noise-free 3 mm grid does it, a path with
a few samples in the box seldom does).

    .venv/bin/python benchmarks/oracle_recall.py [--seeds 20] [--families artery,tumours]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402

import numpy as np  # noqa: E402
from scipy.special import ndtr  # noqa: E402

from palpation.grid import Grid  # noqa: E402
from palpation.kernel import SEKernel  # noqa: E402
from palpation.metrics import TRUTH_NOISE_SD, gp_region_posterior, true_regions, truth_kernel  # noqa: E402
from palpation.options import SearchOptions  # noqa: E402
from palpation.regions import Regions  # noqa: E402
from palpation.suite import FAMILIES, TAU, THETA, VAL_SEEDS, recommended_options  # noqa: E402

NOISE_SD = SearchOptions.noise_sd   # the belief's default (the truth keeps its own, metrics.TRUTH_*)
SPACINGS = (1, 2, 3, 4)   # grid steps in map nodes (1 mm on the synthetic families)
MARGIN = 1.05             # a true region whose truth mean is under MARGIN x tau is marginal


def oracle(family: str, seed: int, lengthscales_mm: tuple[float, ...]) -> tuple[dict, tuple[int, int, bool]]:
    """({(spacing mm, belief length-scale label): (recall, n true regions)}, (true regions,
    marginal ones, whether recall 0.9 needs a marginal one)) for one phantom."""
    ph = FAMILIES[family].generate(seed)
    o = recommended_options(family, ph)
    regions = Regions.tile(ph.grid.extent, o["regions"])
    truth = true_regions(ph.values, ph.grid, regions, TAU, THETA, "gp", lengthscale=ph.lengthscale_hint)
    mu_true, _ = gp_region_posterior(ph.values, ph.grid, regions, truth_kernel(ph.lengthscale_hint), TRUTH_NOISE_SD)
    n_true = int(truth.sum())
    n_marginal = int((truth & (mu_true < MARGIN * TAU)).sum())
    needs = n_true - n_marginal < np.ceil(0.9 * n_true - 1e-9)
    V = ph.values.reshape(ph.grid.shape)
    cell_mm = 1e3 * float(ph.grid.x[1] - ph.grid.x[0])
    out = {}
    for step in SPACINGS:
        g = Grid(ph.grid.x[::step], ph.grid.y[::step])
        for label, ls in [("hint", ph.lengthscale_hint)] + [(f"{l:g} mm", l * 1e-3)
                                                            for l in lengthscales_mm]:
            mu, beta2 = gp_region_posterior(V[::step, ::step], g, regions, SEKernel(ls), NOISE_SD)
            found = ndtr((mu - TAU) / np.sqrt(beta2)) > THETA
            out[(round(step * cell_mm, 1), label)] = ((found & truth).sum() / n_true if n_true else 1.0, n_true)
    return out, (n_true, n_marginal, bool(needs))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--families", default=",".join(f for f in FAMILIES if f != "bundled"))
    ap.add_argument("--lengthscales", default="", help="extra belief length-scales, mm")
    a = ap.parse_args()
    extra = tuple(float(v) for v in a.lengthscales.split(",") if v)
    report = {}
    print(f"oracle recall (belief given the map on a full grid), validation seeds "
          f"{VAL_SEEDS[0]}-{VAL_SEEDS[a.seeds - 1]}; mean ± se over seeds")
    for fam in a.families.split(","):
        rows: dict = {}
        marginal = []
        for seed in VAL_SEEDS[:a.seeds]:
            out, m = oracle(fam, seed, extra)
            marginal.append(m)
            for k, (r, _) in out.items():
                rows.setdefault(k, []).append(r)
        n_true, n_marg, needs = (np.array(c) for c in zip(*marginal))
        print(f"  {fam}: {n_marg.sum()} of {n_true.sum()} true regions marginal (truth mean < {MARGIN:g} tau); "
              f"recall 0.9 needs one on {needs.sum()} of {len(needs)} seeds")
        report.setdefault(fam, {})["marginal_share"] = round(float(n_marg.sum() / max(n_true.sum(), 1)), 3)
        report[fam]["seeds_needing_marginal"] = int(needs.sum())
        for (spacing, label), r in rows.items():
            r = np.asarray(r)
            m, se = r.mean(), r.std(ddof=1) / np.sqrt(len(r)) if len(r) > 1 else 0.0
            print(f"    grid {spacing:g} mm, belief length-scale {label:7s}: recall {m:.2f} ± {se:.2f}")
            report.setdefault(fam, {})[f"{spacing:g} mm/{label}"] = round(float(m), 3)
    print(json.dumps({"benchmark": "oracle_recall", "seeds": a.seeds, "recall": report}))


if __name__ == "__main__":
    main()

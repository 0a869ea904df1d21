"""Render one draw per phantom family (the first development seed) to docs/img/phantom_suite.png.

    .venv/bin/python docs/make_phantoms_figure.py

Each panel: the stiffness map (phantom units, tau = 1), the tau = 1 contour (white),
and the ground-truth regions under the family's recommended options (the paper's rule,
outlined in red). The region grid is the family's recommended tiling.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from palpation.metrics import true_regions
from palpation.regions import Regions
from palpation.suite import DEV_SEEDS, FAMILIES, recommended_options, suite_phantom

OUT = Path(__file__).resolve().parent / "img" / "phantom_suite.png"


def main(out: Path = OUT) -> Path:
    names = list(FAMILIES)
    ncol = 3
    nrow = -(-len(names) // ncol)
    fig = Figure(figsize=(4.0 * ncol, 3.7 * nrow), dpi=100, layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    seed = DEV_SEEDS[0]
    for ax, name in zip(axes, names):
        ph = suite_phantom(name, seed)
        o = recommended_options(name, ph)
        regions = Regions.tile(ph.extent, o["regions"])
        truth = true_regions(ph.values, ph.grid, regions, o["tau"], o["theta"], "gp",
                             lengthscale=ph.lengthscale_hint)
        mm = 1000.0
        ext = (0, ph.extent[0] * mm, 0, ph.extent[1] * mm)
        im = ax.imshow(ph.values, origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=5)
        ax.contour(ph.grid.x * mm, ph.grid.y * mm, ph.values, levels=[o["tau"]], colors="white",
                   linewidths=0.8)
        for lo, hi in zip(regions.lo[truth] * mm, regions.hi[truth] * mm):
            ax.add_patch(Rectangle(lo, *(hi - lo), fill=False, edgecolor="red", linewidth=0.6))
        ax.set_title(f"{name} (seed {seed})\nl = {ph.lengthscale_hint * mm:.1f} mm, "
                     f"{int(truth.sum())}/{len(truth)} true regions, max {ph.values.max() * ph.stiffness_scale:.0f} N/m",
                     fontsize=9)
        ax.set_xlabel("u (mm)", fontsize=8)
        ax.set_ylabel("v (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(names):]:
        ax.set_axis_off()
    fig.colorbar(im, ax=axes.tolist(), shrink=0.6, label="stiffness (phantom units, tau = 1)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


if __name__ == "__main__":
    print(main())

"""How the search defaults were chosen: candidate settings on DEVELOPMENT seeds only.

Every candidate runs on the same development phantoms and seeds of the suite
(palpation.suite.DEV_SEEDS; the validation seeds the benchmarks report are never used
here), and is compared with the first candidate of its mode (or --reference) by paired differences over
the same (phantom, seed) cases (mean and standard error).

- ``--mode continuous``: planner option changes on the "dense" preset, continuous AAS
  under a time budget with a robot's time model (benchmarks/time_to_find.py). Printed:
  the median robot time to recall 0.9 (a run that never gets there counts as the
  budget), the mean recall at 30 and 60 s, the paired difference of the time to 0.9 and
  the mean final precision.
- ``--mode discrete_time``: discrete AAS under a time budget with a robot's time model
  (the default 300 s): how the next probe is picked (SearchOptions.probe_choice: the
  score per second of robot time against the score alone); printed as in continuous mode.
- ``--mode discrete``: AAS parameters (exploration, predictive), discrete probing under
  a measurement budget. In either mode a candidate's "search" entry changes search
  options (run_search keywords such as signal_sd) instead, and an "algorithm" entry the
  acquisition (default "aas"). Printed: mean recall at 30
  and 60 probes per family and the paired difference at 30 and 60 probes.
- In both modes also the final map's recall and precision (`SearchResult.final_found`,
  the regions the belief holds at the end) and the paired difference of its recall.

Every candidate below has been run; what each gave, and why the defaults are what they
are, is in docs/phantoms.md ("Defaults chosen on the development split") and, for the
coverage radius and planning ahead, docs/benchmarks.md.

    python benchmarks/tune_defaults.py --mode continuous [--robot ur5] [--seeds 4] [--budget 120]
    python benchmarks/tune_defaults.py --mode discrete_time [--robot dvrk_psm] [--seeds 10]
    python benchmarks/tune_defaults.py --mode discrete [--seeds 10]
        [--families bundled,tumours,...] [--workers 2] [--only name,name]

Ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np
from tqdm import tqdm

#: candidates per mode; the first of each is the reference of the paired differences
CANDIDATES: dict[str, dict[str, dict]] = {
    "continuous": {
        # the "dense" preset before (the paper's time score, whole plans) and the candidates
        "time_whole": {"score": "time", "replan_every": None},
        "coverage_whole": {"score": "coverage", "replan_every": None},
        "time_replan": {"score": "time"},
        "coverage_vmin20": {"v_min": 0.2},
        "coverage_replan": {"score": "coverage"},   # the preset before 2026-12-25: coverage per plan
        "dense": {},                           # the preset now: coverage per robot second, replan_every 25
        "rate_offset_2": {"rate_offset": 2.0},     # the robot time charged to every plan (default 5 s)
        "rate_offset_10": {"rate_offset": 10.0},
        "replan_15": {"replan_every": 15},
        "replan_10": {"replan_every": 10},
        "replan_35": {"replan_every": 35},
        "coverage_r2": {"coverage_radius": 2e-3},
        "coverage_r5": {"coverage_radius": 5e-3},
        "coverage_r7": {"coverage_radius": 7e-3},
        "coverage_r10": {"coverage_radius": 10e-3},
        "w_max_075": {"w_max": 0.75},          # wider turns: 20 mm radius at the UR5's 15 mm/s (1: 15 mm)
        "w_max_1": {"w_max": 1.0},
        "w_max_3": {"w_max": 3.0},
        "w_max_5": {"w_max": 5.0},
        # the UR5's plan in metres at another palpation speed: 3 s primitives re-planned after 7.6 s
        # (150 mm plans at the dVRK's 10 mm/s), with and without its 10 mm turning radius (w_max 1)
        "prim_3": {"primitive_duration": 3.0, "replan_every": 38},
        "prim_3_w_max_1": {"primitive_duration": 3.0, "replan_every": 38, "w_max": 1.0},
        "aas_g0": {"acquisition": {"exploration": 0.0}},      # an AAS parameter, not the planner's
        "aas_g1": {"acquisition": {"exploration": 1.0}},
        "aas_g025": {"acquisition": {"exploration": 0.25}},
        "aas_g075": {"acquisition": {"exploration": 0.75}},
        "aas_fixed": {"acquisition": {"predictive": "fixed"}},   # the reporting GP's own predictive
        "aas_reopen": {"acquisition": {"reopen": True}},   # a region the belief loses is sought again
        "horizon_3": {"n_primitives": 3},      # 6 s plans, re-planned after 5 s
        "horizon_8": {"n_primitives": 8},      # 16 s plans
        "cem_2000": {"n_samples": 2000},       # twice the CE samples per iteration
        "cem_500": {"n_samples": 500},         # half
        "rate_10": {"measure_rate": 10.0, "replan_every": 50},   # twice the measurements, re-planned after 5 s
        "unc": {"algorithm": "unc"},           # another acquisition's map (the planner's preset unchanged)
        "lse": {"algorithm": "lse"},
        "noise_sd_003": {"search": {"noise_sd": 0.03}},     # the belief's noise sd (default 0.01, the paper's)
        "noise_sd_005": {"search": {"noise_sd": 0.05}},
        "signal_sd_03": {"search": {"signal_sd": 0.3}},     # a search option, not the planner's
        "signal_sd_05": {"search": {"signal_sd": 0.5}},
        "signal_sd_07": {"search": {"signal_sd": 0.7}},
        "signal_sd_15": {"search": {"signal_sd": 1.5}},
        "signal_sd_2": {"search": {"signal_sd": 2.0}},
        "signal_sd_3": {"search": {"signal_sd": 3.0}},
        # the raster at 12 mm under the same belief options: what a belief option does to the anchor
        "raster_12": {"kind": "raster", "line_spacing": 0.012, "replan_every": None},
        "raster_12_sd_05": {"kind": "raster", "line_spacing": 0.012, "replan_every": None,
                            "search": {"signal_sd": 0.5}},
    },
    "discrete": {
        "current": {},                         # run_search's default: gamma 0 (search.AAS_EXPLORATION), averaged
        "textbook": {"exploration": 0.0, "predictive": "fixed"},
        "original": {"exploration": 1.0, "predictive": "fixed"},
        "averaged_g05": {"exploration": 0.5, "predictive": "averaged"},   # the default before 2026-12-24
        "averaged_g025": {"exploration": 0.25, "predictive": "averaged"},
        "fixed_g025": {"exploration": 0.25, "predictive": "fixed"},
        "averaged_g1": {"exploration": 1.0, "predictive": "averaged"},
        "reopen": {"reopen": True},            # the default, and a region the belief lets go sought again
    },
    "discrete_time": {
        "gain_per_second": {},                 # run_search's default under a time budget
        "gain": {"probe_choice": "gain"},      # the paper's rule: the acquisition's own argmax
    },
}
CHECKPOINTS = {"continuous": (30.0, 60.0), "discrete": (30, 60), "discrete_time": (60.0, 120.0)}
TIMED = ("continuous", "discrete_time")        # modes under a time budget, scored by the time to recall 0.9


def _run(job: tuple) -> dict:
    """One search; a search that raises counts as finding nothing (and says why)."""
    try:
        return _search(job)
    except Exception as e:                     # noqa: BLE001 - reported, counted as a miss
        mode, name, family, seed, tm, budget = job
        return {"name": name, "family": family, "seed": seed, "at": [0.0, 0.0],
                "t90": budget if mode in TIMED else None, "final": [0.0, 0.0],
                "error": f"{type(e).__name__}: {e}"}


def _search(job: tuple) -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import palpation as pp
    from palpation.suite import recommended_options, suite_phantom

    mode, name, family, seed, tm, budget = job
    change = dict(CANDIDATES[mode][name])
    ph = suite_phantom(family, seed)
    opts = recommended_options(family, ph) | change.pop("search", {})
    algorithm = change.pop("algorithm", "aas")
    if mode == "discrete":
        res = pp.run_search(ph, algorithm, "discrete", int(budget), seed, acquisition=change, **opts)
        at = [float(res.recall[c - 1]) for c in CHECKPOINTS[mode]]
        return {"name": name, "family": family, "seed": seed, "at": at, "t90": None,
                "final": [res.final_recall, res.final_precision]}
    from palpation.metrics import recall_at_time, time_to_recall

    if mode == "discrete_time":
        res = pp.run_search(ph, algorithm, "discrete", None, seed, time_budget=budget, time_model=tm,
                            probe_choice=change.pop("probe_choice", None), acquisition=change or None, **opts)
    else:
        acq = change.pop("acquisition", None)
        if "v_min" in change:                  # given as a fraction of the palpation speed
            change["v_min"] = change["v_min"] * tm["palpation_speed"]
        res = pp.run_search(ph, algorithm, "continuous", None, seed, time_budget=budget, time_model=tm,
                            planner={"preset": "dense", "v_max": tm["palpation_speed"], **change},
                            acquisition=acq, **opts)
    t90 = time_to_recall(res.t, res.recall)
    return {"name": name, "family": family, "seed": seed,
            "at": recall_at_time(res.t, res.recall, CHECKPOINTS[mode]).tolist(),
            "t90": budget if t90 is None else t90, "precision": float(res.precision[-1]),
            "final": [res.final_recall, res.final_precision]}


def _se(d: np.ndarray) -> float:
    return float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")


def main() -> None:
    from palpation.suite import DEV_SEEDS, FAMILIES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mode", choices=list(CANDIDATES), default="continuous")
    ap.add_argument("--robot", default="ur5", help="time model (continuous, discrete_time)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--budget", type=float, default=None,
                    help="s (continuous, default 120; discrete_time, 300) or probes (discrete, 60)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated candidate names (default all; the reference always)")
    ap.add_argument("--reference", default=None, help="the candidate the paired differences are against "
                                                      "(default: the mode's first)")
    args = ap.parse_args()
    mode = args.mode
    cands = CANDIDATES[mode]
    ref_name = args.reference or next(iter(cands))
    if ref_name not in cands:
        raise SystemExit(f"unknown reference {ref_name!r}; choose one of {', '.join(cands)}")
    names = [ref_name] + [n for n in cands if n != ref_name and (not args.only or n in args.only.split(","))]
    budget = args.budget or {"continuous": 120.0, "discrete_time": 300.0, "discrete": 60}[mode]
    tm = None
    if mode in TIMED:
        from palpation.app.timemodel import chart_time_model
        tm = asdict(chart_time_model(args.robot, (0.08, 0.08))[0])
    families = args.families.split(",")
    cases = [(f, s) for f in families for s in (DEV_SEEDS[:1] if f == "bundled" else DEV_SEEDS[:args.seeds])]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        jobs = [(mode, n, f, s, tm, budget) for n in names for f, s in cases]
        rows = list(tqdm(pool.map(_run, jobs), total=len(jobs), desc="searches", unit="search", leave=False))
    key = lambda r: (r["family"], r["seed"])                      # noqa: E731
    ref = {key(r): r for r in rows if r["name"] == names[0]}
    out = {"benchmark": "tune_defaults", "mode": mode, "split": "dev", "budget": budget, "cases": len(cases),
           "robot": args.robot if mode in TIMED else None, "candidates": {}}
    print(f"{mode}, {len(cases)} development cases ({', '.join(families)}), budget {budget:g}"
          + (f" s, {args.robot} time model" if mode in TIMED else " probes"))
    cp = CHECKPOINTS[mode]
    for n in names:
        rs = sorted((r for r in rows if r["name"] == n), key=key)
        at = np.array([r["at"] for r in rs])
        d_at = at - np.array([ref[key(r)]["at"] for r in rs])
        cell = {"recall_at": [round(float(x), 3) for x in at.mean(0)],
                "paired_recall_diff": [round(float(x), 3) for x in d_at.mean(0)],
                "paired_recall_se": [round(_se(d_at[:, j]), 3) for j in range(len(cp))],
                "family_recall_at": {f: [round(float(x), 3) for x in at[[r["family"] == f for r in rs]].mean(0)]
                                     for f in families}}
        line = (f"  {n:22s} recall @{cp[0]:g} {cell['recall_at'][0]:.3f} @{cp[1]:g} {cell['recall_at'][1]:.3f}; "
                f"vs {names[0]} {cell['paired_recall_diff'][0]:+.3f}+-{cell['paired_recall_se'][0]:.3f}, "
                f"{cell['paired_recall_diff'][1]:+.3f}+-{cell['paired_recall_se'][1]:.3f}")
        if mode in TIMED:
            t90 = np.array([r["t90"] for r in rs])
            d = t90 - np.array([ref[key(r)]["t90"] for r in rs])
            cell |= {"t90_median_s": round(float(np.median(t90)), 1), "t90_mean_s": round(float(t90.mean()), 1),
                     "paired_t90_diff_s": round(float(d.mean()), 1), "paired_t90_se_s": round(_se(d), 1)}
            prec = np.array([r.get("precision", 0.0) for r in rs])
            cell["precision_final"] = round(float(prec.mean()), 3)
            line += (f"; t90 median {np.median(t90):.1f} s, paired {d.mean():+.1f}+-{_se(d):.1f} s; "
                     f"final precision {prec.mean():.2f}")
            cell["family_t90_median_s"] = {f: round(float(np.median(t90[[r["family"] == f for r in rs]])), 1)
                                           for f in families}
        fin = np.array([r["final"] for r in rs])
        d_fin = fin[:, 0] - np.array([ref[key(r)]["final"][0] for r in rs])
        cell |= {"final_map": fin.mean(0).round(3).tolist(), "paired_final_recall_diff": round(float(d_fin.mean()), 3),
                 "paired_final_recall_se": round(_se(d_fin), 3)}
        line += (f"; final map recall / precision {fin[:, 0].mean():.2f} / {fin[:, 1].mean():.2f}, "
                 f"recall paired {d_fin.mean():+.3f}+-{_se(d_fin):.3f}")
        errors = [r for r in rs if "error" in r]
        if errors:
            cell["errors"] = [f"{r['family']}/{r['seed']}: {r['error']}" for r in errors]
            line += f"; {len(errors)} run(s) raised (counted as misses): {cell['errors'][0]}"
        print(line)
        print("      " + "  ".join(f"{f}:{'/'.join(f'{x:.2f}' for x in v)}" for f, v in cell["family_recall_at"].items()))
        if mode in TIMED:
            print("      t90 " + "  ".join(f"{f}:{v:.1f}" for f, v in cell["family_t90_median_s"].items()))
        out["candidates"][n] = cell
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

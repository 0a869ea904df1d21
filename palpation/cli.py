"""The `palpate` command line. Each subcommand has --help; errors print one line and
exit non-zero (2 for bad input), never a traceback."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import PalpationError


def _demo(args: argparse.Namespace) -> int:
    from .phantom import Phantom
    from .report import new_run_dir, write_run
    from .search import run_search

    ph = Phantom.load("2tumors")
    print(f"palpate demo: AAS, {args.mode}, {args.budget} measurements on the bundled phantom "
          f"'{ph.name}' ({ph.extent[0] * 1e3:.0f} x {ph.extent[1] * 1e3:.0f} mm), simulated probe")
    res = run_search(ph, "aas", mode=args.mode, budget=args.budget, seed=args.seed,
                     callback=_progress(args.budget))
    out = new_run_dir(args.out, "demo")
    s = write_run(res, ph, out)
    print(f"\nrecall {s['recall']:.2f}, precision {s['precision']:.2f}, F1 {s['f1']:.2f} "
          f"({s['found_regions']} regions found of {s['true_regions']} true)")
    print(f"report: {out}/  (stiffness_map.png, recall.csv, summary.json, settings.json)")
    return 0


def _progress(total: int):
    from tqdm import tqdm
    bar = tqdm(total=total, unit="meas", leave=False, file=sys.stderr)

    def cb(state) -> None:
        bar.update(state.n - bar.n)
        bar.set_postfix(recall=f"{state.recall[-1]:.2f}")
        if state.n >= total:
            bar.close()
    return cb


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="palpate", description="Active search for stiff inclusions by palpation.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="AAS on the bundled phantom, simulated; writes runs/<id>/")
    d.add_argument("--mode", choices=("discrete", "continuous"), default="discrete")
    d.add_argument("--budget", type=int, default=30, help="number of measurements")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="runs", help="parent directory of the run directory")
    d.set_defaults(func=_demo)
    from .study import register as _register_study
    _register_study(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (PalpationError, ValueError, OSError) as e:
        print(f"palpate {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"palpate {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

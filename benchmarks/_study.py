"""The command line the suite's validation studies share (final_map, claim_lag)."""
from __future__ import annotations

import argparse


def study_parser(doc: str) -> argparse.ArgumentParser:
    """The options of a continuous study on the validation seeds: --robot (time model),
    --families (default: every family of palpation.suite), --seeds, --budget (s of robot
    time), --workers, --quick (2 seeds, 30 s). `doc`: the script's docstring (its first
    line is the description)."""
    from palpation.suite import FAMILIES

    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--robot", default="ur5", help="time model")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--budget", type=float, default=120.0, help="s of robot time")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="2 seeds, 30 s")
    return ap


def parse_study(ap: argparse.ArgumentParser) -> argparse.Namespace:
    """The parsed options, --quick applied (2 seeds, 30 s)."""
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.budget = 2, 30.0
    return args

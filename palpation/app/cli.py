"""The `palpate` command line. Each subcommand has --help; errors print one line and
exit non-zero (2 for bad input), never a traceback.

    palpate demo                       # simulated UR5, AAS, continuous, bundled phantom -> runs/<id>/
    palpate run --robot dvrk_psm --algorithm aas --mode continuous --budget 60 --out runs
    palpate run --config settings.toml # the same settings from a TOML file (flags override it)
    palpate view runs/<id>             # (re)writes runs/<id>/scene.html and prints its path
    palpate replay runs/<id>/log.mcap  # duration, samples per topic, max force, safety events
"""
from __future__ import annotations

import argparse
import sys
import webbrowser
from pathlib import Path

from hw_interfaces.errors import HardwareError
from robots.errors import RobotError

from ..errors import PalpationError
from .replay import render_replay, replay_summary
from .session import SessionInterrupted, run_session
from .settings import Settings
from .study import register as _register_study
from .viewer import write_scene_html

#: demo settings: the full loop on the simulated UR5 (about a minute here)
DEMO = {"robot": "ur5", "algorithm": "aas", "mode": "continuous", "budget": None, "time_budget": 90.0}


def _session(settings: Settings, label: str) -> int:
    budget = " and ".join(b for b in (f"{settings.budget} measurements" if settings.budget else "",
                                      f"{settings.time_budget:g} s of robot time" if settings.time_budget else "") if b)
    print(f"palpate {label}: {settings.algorithm.upper()} {settings.mode}, {budget}, "
          f"{settings.robot} ({settings.backend}), phantom {settings.phantom!r}", flush=True)
    res = run_session(settings, out=settings.out, progress=True)
    print(res.describe())
    print(f"report: {res.run_dir}/report.html")
    print("        (scene.html, stiffness_map.png, summary.json, settings.json, recall.csv, log.mcap)")
    return 0


def _demo(args: argparse.Namespace) -> int:
    over = {k: v for k, v in (("budget", args.budget), ("time_budget", args.time_budget)) if v is not None}
    if over:                                   # a budget given replaces the demo's
        over.setdefault("budget", None), over.setdefault("time_budget", None)
    st = Settings(**{**DEMO, "seed": args.seed, "out": args.out, **over})
    return _session(st, "demo")


def _run(args: argparse.Namespace) -> int:
    flags = {k: getattr(args, k) for k in ("robot", "algorithm", "mode", "budget", "time_budget", "phantom", "backend",
                                            "seed", "out", "depth", "speed")}
    if args.organ_offset is not None:
        flags["organ_offset"] = args.organ_offset
    st = Settings.from_toml(args.config, **flags) if args.config else \
        Settings.from_dict({}, source="flags", **flags)
    if args.time_budget is not None and args.budget is None:   # a time budget alone: no count
        st.budget = None
        st.validate()
    return _session(st, "run")


def _view(args: argparse.Namespace) -> int:
    path = write_scene_html(args.run_dir)
    print(path.resolve())
    if args.open:
        webbrowser.open(path.resolve().as_uri())
    return 0


def _replay(args: argparse.Namespace) -> int:
    info = replay_summary(args.log)
    print(info["text"])
    if args.render:
        print(f"scene: {render_replay(args.log, info).resolve()}")
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (`palpate run: error: ...; see --help`), exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="palpate", description="Active search for stiff inclusions by robotic palpation.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the full loop on the simulated UR5 (AAS, continuous, bundled phantom)",
                       description="The full loop on the simulated UR5: AAS, continuous palpation, the bundled "
                                   "phantom; writes runs/<id>/ and prints where.")
    d.add_argument("--budget", type=int, default=None, help="measurements (default: none, a time budget)")
    d.add_argument("--time-budget", type=float, default=None,
                   help=f"seconds of robot time (default {DEMO['time_budget']:g})")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="runs", help="parent directory of the run directory (default runs)")
    d.set_defaults(func=_demo)

    r = sub.add_parser("run", help="one session with any robot, algorithm and mode",
                       description="One palpation session. Settings from flags or a TOML file (--config); "
                                   "flags override the file. Writes <out>/<id>/.")
    r.add_argument("--config", metavar="FILE.toml", help="settings file (keys as the flags, plus [search], [planner])")
    r.add_argument("--robot", help="ur5, dvrk_psm or irep (default ur5)")
    r.add_argument("--algorithm", help="aas, lse, unc, ei or random (default aas)")
    r.add_argument("--mode", help="continuous or discrete (default continuous)")
    r.add_argument("--budget", type=int, help="number of measurements (default 60)")
    r.add_argument("--time-budget", type=float, help="seconds of robot time (instead of or beside --budget)")
    r.add_argument("--phantom", metavar="NAME|FILE.csv", help="bundled phantom or CSV map x_mm,y_mm,stiffness")
    r.add_argument("--backend", help="hardware backend (default sim)")
    r.add_argument("--out", help="parent directory of the run directory (default runs)")
    r.add_argument("--seed", type=int)
    r.add_argument("--depth", type=float, help="indentation, m (default from the force cap)")
    r.add_argument("--speed", type=float, help="tip speed along the organ, m/s (default per robot)")
    r.add_argument("--organ-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"),
                   help="shift of the organ from the robot's default placement, m (base frame)")
    r.set_defaults(func=_run)

    v = sub.add_parser("view", help="write (and open) the meshcat scene of a finished run",
                       description="Rebuild DIR/scene.html (robot, organ coloured by the estimate, executed "
                                   "path) from DIR/executed.npz and print its path.")
    v.add_argument("run_dir", metavar="DIR")
    v.add_argument("--open", action="store_true", help="open the page in the default browser")
    v.set_defaults(func=_view)

    y = sub.add_parser("replay", help="summarise an MCAP log (duration, samples, max force, safety events)",
                       description="Read an MCAP log written by a run and print a summary.")
    y.add_argument("log", metavar="LOG.mcap")
    y.add_argument("--render", action="store_true",
                   help="also write replay.html next to the log (robot at its last pose, measured tip path)")
    y.set_defaults(func=_replay)
    _register_study(sub)
    return p


#: what a bad input or a hardware fault raises: one line on stderr, exit code 2
USER_ERRORS = (PalpationError, RobotError, HardwareError, ValueError, OSError)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:   # --help (0) or a usage error (2, argparse printed one line)
        return int(e.code or 0)
    try:
        return args.func(args)
    except USER_ERRORS as e:
        msg = " ".join(str(e).split())
        print(f"palpate {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except SessionInterrupted as e:
        print(f"palpate {args.command}: interrupted; what was measured is in {e.result.run_dir}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"palpate {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The `palpate` command line. Each subcommand has --help; errors print one line and
exit non-zero (2 for bad input), never a traceback.

    palpate demo                       # simulated UR5, AAS, continuous, bundled phantom -> runs/<id>/
    palpate run --robot dvrk_psm --algorithm aas --mode continuous --budget 60 --out runs
    palpate run --config runs/latest/settings.toml   # repeat a run (flags override the file)
    palpate run --robot dvrk_psm --backend ros --address http://10.0.0.5:11311
    palpate dryrun --robot ur5 --backend rtde --address 192.168.1.10   # a short search over the wire
    palpate view runs/latest           # (re)writes runs/<id>/scene.html and prints its path
    palpate replay runs/latest/log.mcap  # duration, samples per topic, max force, safety events

`runs/latest` points at the newest run directory under runs/.
"""
from __future__ import annotations

import argparse
import sys
import webbrowser

from hw_interfaces.errors import HardwareError
from hw_interfaces.registry import BACKENDS, backend_info, backends_for
from robots.errors import RobotError

from ..errors import PalpationError
from .settings import MAX_BUDGET, MAX_TIME_BUDGET, ROBOTS, Settings
from .study import register as _register_study

#: demo settings: the full loop on the simulated UR5 (about a minute here)
DEMO = {"robot": "ur5", "algorithm": "aas", "mode": "continuous", "budget": None, "time_budget": 90.0}

#: dry-run settings: a whole short search (three guarded probes) over the backend (a real
#: transport runs on the wall clock; "sim" on the simulated clock, a rehearsal of the
#: code path); flags override them, and they override a --config file's
DRYRUN = {"algorithm": "aas", "mode": "discrete", "budget": 3, "time_budget": None, "reach_grid": (5, 5)}

#: flags of `run` and `dryrun` that are settings of the same name
SETTING_FLAGS = ("robot", "algorithm", "mode", "budget", "time_budget", "max_budget", "max_time_budget", "phantom",
                 "backend", "address", "seed", "out", "depth", "speed")


def _describe_start(settings: Settings, label: str) -> None:
    budget = " and ".join(b for b in (f"{settings.budget} measurements" if settings.budget else "",
                                      f"{settings.time_budget:g} s of robot time" if settings.time_budget else "") if b)
    wire = settings.backend + (f" at {settings.address}" if settings.address else "")
    print(f"palpate {label}: {settings.algorithm.upper()} {settings.mode}, {budget}, "
          f"{settings.robot} ({wire}), phantom {settings.phantom!r}", flush=True)


def _session(settings: Settings, label: str):
    from .session import check_out_dir, load_phantom, run_session

    check_out_dir(settings.out)                # before anything is printed or written
    phantom = load_phantom(settings.phantom)   # a bad map is one line, not a header and then a line
    _describe_start(settings, label)
    res = run_session(settings, phantom=phantom, out=settings.out, progress=True)
    print(res.describe())
    print(f"report: {res.run_dir}/report.html")
    print("        (scene.html, stiffness_map.png, summary.json, settings.toml, recall.csv, log.mcap)")
    print(f"repeat: palpate run --config {res.run_dir}/settings.toml")
    return res


def _demo(args: argparse.Namespace) -> int:
    over = {k: v for k, v in (("budget", args.budget), ("time_budget", args.time_budget)) if v is not None}
    if over:                                   # a budget given replaces the demo's
        over.setdefault("budget", None), over.setdefault("time_budget", None)
    caps = {k: v for k, v in (("max_budget", args.max_budget), ("max_time_budget", args.max_time_budget))
            if v is not None}
    st = Settings(**{**DEMO, "seed": args.seed, "out": args.out, **over, **caps})
    _session(st, "demo")
    return 0


def _settings(args: argparse.Namespace, defaults: dict | None = None) -> Settings:
    """Settings of `run` / `dryrun`: the --config file (if any), then `defaults`, then the
    flags given. A --backend naming another backend than the file's drops the file's
    address and backend options (they were for that backend)."""
    given = {k: getattr(args, k) for k in SETTING_FLAGS if getattr(args, k) is not None}
    if args.organ_offset is not None:
        given["organ_offset"] = args.organ_offset
    fixed = {**(defaults or {}), **given}
    if args.time_budget is not None and args.budget is None:   # a time budget alone: no count
        fixed["budget"] = None
    if not args.config:
        return Settings.from_dict(fixed, source="flags")
    data = Settings.from_toml(args.config).as_dict()
    if "backend" in given and backend_info(given["backend"]).name != data["backend"]:
        data["address"], data["backend_options"] = None, {}
    return Settings.from_dict({**data, **fixed}, source=args.config)


def _run(args: argparse.Namespace) -> int:
    _session(_settings(args), "run")
    return 0


def _dryrun(args: argparse.Namespace) -> int:
    st = _settings(args, DRYRUN)
    res = _session(st, "dryrun")
    s = res.summary
    if s["servo_ticks"]:
        print(f"servo loop: {s['servo_ticks']} ticks at {s['servo_rate_Hz']:.1f} Hz, period error p99 "
              f"{s['period_error_p99_s'] * 1e3:.3f} ms, max {s['period_error_max_s'] * 1e3:.3f} ms")
    bad = {k: s[k] for k in ("n_safety_events", "joint_limit_violations", "collision_violations") if s[k]}
    if s["measurements"] < (st.budget or 1):
        bad["measurements missing"] = (st.budget or 1) - s["measurements"]
    if bad:
        print(f"dry run FAILED over {st.backend}: " + ", ".join(f"{k} {v}" for k, v in bad.items())
              + (f"; {s['ended_early']}" if s.get("ended_early") else ""))
        return 1
    print(f"dry run passed over {st.backend}: {s['measurements']} measurements, 0 safety events, "
          "0 joint-limit and 0 collision violations")
    return 0


def _backend_help() -> str:
    backends_for("ur5")                      # loads the registered transports
    return "; ".join(f"{n} ({', '.join(b.platforms) if b.platforms else 'any robot'}"
                     + (f"; address: {b.address}" if b.address else "") + ")" for n, b in BACKENDS.items())


def _add_setting_flags(r: argparse.ArgumentParser, defaults: dict) -> None:
    """The flags `run` and `dryrun` share (settings of the same names)."""
    dflt = lambda k, v: defaults.get(k, v)  # noqa: E731
    r.add_argument("--config", metavar="FILE.toml",
                   help="settings file (keys as the flags, plus [search], [planner], [acquisition], "
                        "[backend]); a run directory's settings.toml repeats that run")
    r.add_argument("--robot", help=f"{', '.join(ROBOTS)} (default ur5)")
    r.add_argument("--algorithm", help="aas, lse, unc, ei or random (default aas)")
    r.add_argument("--mode", help=f"continuous or discrete (default {dflt('mode', 'continuous')})")
    r.add_argument("--budget", type=int, help=f"number of measurements (default {dflt('budget', 60)})")
    r.add_argument("--time-budget", type=float, help="seconds of robot time (instead of or beside --budget)")
    r.add_argument("--max-budget", type=int, help=f"raise the cap on --budget (default {MAX_BUDGET} measurements)")
    r.add_argument("--max-time-budget", type=float, help=f"raise the cap on --time-budget (default {MAX_TIME_BUDGET:g} s)")
    r.add_argument("--phantom", metavar="NAME|FILE.csv", help="bundled phantom, suite:FAMILY:SEED (a suite draw, "
                   "searched with its family's recommended options) or CSV map x_mm,y_mm,stiffness")
    r.add_argument("--backend", help=f"how to reach the robot (default sim): {_backend_help()}")
    r.add_argument("--address", help="what the backend connects to (see --backend); other backend options "
                                     "go in the settings file's [backend] table")
    r.add_argument("--out", help="parent directory of the run directory (default runs)")
    r.add_argument("--seed", type=int)
    r.add_argument("--depth", type=float, help="indentation, m (default from the force cap)")
    r.add_argument("--speed", type=float, help="tip speed along the organ, m/s (default per robot)")
    r.add_argument("--organ-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"),
                   help="shift of the organ from the robot's default placement, m (base frame)")


def _view(args: argparse.Namespace) -> int:
    from .viewer import write_scene_html

    path = write_scene_html(args.run_dir)
    print(path.resolve())
    if args.open:
        webbrowser.open(path.resolve().as_uri())
    return 0


def _replay(args: argparse.Namespace) -> int:
    from .replay import render_replay, replay_summary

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
    d.add_argument("--max-budget", type=int, help=f"raise the cap on --budget (default {MAX_BUDGET} measurements)")
    d.add_argument("--max-time-budget", type=float, help=f"raise the cap on --time-budget (default {MAX_TIME_BUDGET:g} s)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="runs", help="parent directory of the run directory (default runs)")
    d.set_defaults(func=_demo)

    r = sub.add_parser("run", help="one session with any robot, algorithm, mode and backend",
                       description="One palpation session. Settings from flags or a TOML file (--config); "
                                   "flags override the file. Writes <out>/<id>/ (and <out>/latest).")
    _add_setting_flags(r, {})
    r.set_defaults(func=_run)

    w = sub.add_parser("dryrun", help="a whole short search over a backend (hardware in the loop)",
                       description="Hardware in the loop: a short AAS search (3 guarded discrete probes "
                                   "unless told otherwise) through the adapter, its safety layer and the "
                                   "backend at its servo rate (a real transport on the wall clock). Prints how "
                                   "the servo loop kept time and exits 1 when a safety event or a violation "
                                   "happened or the budget was not measured. Writes <out>/<id>/.")
    _add_setting_flags(w, DRYRUN)
    w.set_defaults(func=_dryrun)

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
    except KeyboardInterrupt as e:            # a session's SessionInterrupted names its run directory
        where = f"; what was measured is in {e.run_dir}" if hasattr(e, "run_dir") else ""
        print(f"palpate {args.command}: interrupted{where}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

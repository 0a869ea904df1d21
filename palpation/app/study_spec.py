"""What a study is: the spec (phantoms x algorithms x seeds, one mode, one budget, one
set of `run_search` options), the paper's protocols, and the study-file (TOML) reader.

Everything here is validated before any run starts: an unknown key, algorithm, mode,
phantom or option raises :class:`~palpation.errors.ConfigError` naming the bad key or
value and listing the valid ones; `check_cells` (called by `run_study` before it writes
anything) builds each (phantom, algorithm) search once, for what only a search checks.

A study file::

    name = "my-study"
    mode = "discrete"                  # or "continuous"
    budget = 60                        # measurements per run (and/or time_budget, s of robot time)
    runs = 20                          # seeds 0..19 (or: seeds = [3, 7, 11])
    phantoms = ["random", "2tumors", "inclusions", "maps/liver.csv", "suite:tumours"]
    algorithms = ["aas", "lse", "unc", "ei", "random"]
    robot = "dvrk_psm"                 # optional: count robot time with this robot's time model

    [parameters]                       # any run_search option, SI units
    lengthscale = 0.015
    force_noise_sd = 0.03

Phantoms: "random" is `Phantom.random(seed)` (the paper's GP draw, a new ground truth
per run), "inclusions" is `Phantom.random_inclusions(seed)`, "suite:FAMILY" is
`palpation.suite.suite_phantom(FAMILY, seed)` searched with the family's recommended
options (`recommended_options`: tau, theta, regions, length-scale; the study's
parameters override them), a bundled name ("2tumors") or a CSV path (relative to the
study file) is a fixed ground truth; the start point is random in every case, drawn from
the run's seed.

Robot time: every run records the robot time of each measurement under the study's time
model: `robot` ("ur5", "dvrk_psm", "irep") gives that robot's
(`palpation.app.timemodel.chart_time_model` on each phantom's chart, resolved once and
kept in the spec; continuous runs then plan at its palpation speed), else the
`time_model` parameter, else run_search's default. `time_budget` (s) ends each run at that
much robot time; a study with one is summarised against the clock.
"""
from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..algorithms import ALGORITHMS
from ..errors import ConfigError, PalpationError
from ..phantom import BUNDLED, Phantom
from ..options import SearchOptions
from ..loop import check_budgets, make_planner
from ..search import MODES, prepare_search
from ..suite import NAME_PREFIX as SUITE_PREFIX, parse_name, recommended_options, suite_phantom
from .settings import ROBOTS

__all__ = ["PROTOCOLS", "PhantomSpec", "StudySpec", "protocol_spec", "load_spec", "spec_from_dict",
           "check_cells"]

SPEC_VERSION = 1
GENERATED = ("random", "inclusions")           # a new ground truth per run, from its seed
#: options a study file cannot carry (objects, not data)
NOT_IN_FILES = ("callback", "obstacles", "prior")
FILE_KEYS = ("name", "mode", "budget", "time_budget", "robot", "runs", "seeds", "phantoms", "algorithms",
             "parameters")

#: protocol name -> (phantom, mode); all five algorithms, 60 measurements, seed = run index.
PROTOCOLS: dict[str, tuple[str, str]] = {
    "paper-discrete": ("random", "discrete"),
    "paper-continuous": ("random", "continuous"),
    "fixed-discrete": ("2tumors", "discrete"),
    "fixed-continuous": ("2tumors", "continuous"),
}
#: the paper's inference GP on its randomized ground truths (length-scale 15 mm)
PAPER_PARAMETERS = {"random": {"lengthscale": 0.015}, "2tumors": {}}


@dataclass(frozen=True)
class PhantomSpec:
    """One ground truth of a study: `kind` in {"random", "inclusions", "suite", "bundled",
    "csv"}; `key` names it in tables and file names; `name` the generator, suite family or
    bundled map; `path` and `sha256` for a CSV map."""

    key: str
    kind: str
    name: str
    path: str | None = None
    sha256: str | None = None

    def make(self, seed: int) -> Phantom:
        """The phantom of the run with this seed (a fixed phantom ignores the seed)."""
        if self.kind == "random":
            return Phantom.random(seed)
        if self.kind == "inclusions":
            return Phantom.random_inclusions(seed)
        if self.kind == "suite":
            return suite_phantom(self.name, seed)
        if self.kind == "bundled":
            return Phantom.load(self.name)
        return Phantom.from_csv(self.path, name=self.key)

    def search_options(self, phantom: Phantom, parameters: dict) -> dict:
        """The run_search options of one run on `phantom` (made by this spec): a suite
        family's recommended options updated by `parameters` (`StudySpec.parameters_for`),
        else `parameters`."""
        return {**(recommended_options(self.name, phantom) if self.kind == "suite" else {}), **parameters}


@dataclass(frozen=True)
class StudySpec:
    """A study: every (phantom, algorithm, seed) combination is one run of `budget`
    measurements and/or `time_budget` s of robot time in `mode` with the `run_search`
    options `parameters`; `robot` names the robot whose time model (`time_models`, per
    phantom key: TimeModel fields in its chart) counts the robot time."""

    name: str
    mode: str
    budget: int | None
    seeds: tuple[int, ...]
    phantoms: tuple[PhantomSpec, ...]
    algorithms: tuple[str, ...]
    parameters: dict = field(default_factory=dict)
    protocol: str | None = None
    time_budget: float | None = None
    robot: str | None = None
    time_models: dict = field(default_factory=dict)

    def parameters_for(self, phantom: PhantomSpec) -> dict:
        """The run_search options of this phantom's runs beyond its recommended ones: the
        robot's time model (and, continuous, planning at its palpation speed unless the
        parameters give a planner) under the study's parameters."""
        out: dict = {}
        tm = self.time_models.get(phantom.key)
        if tm is not None:
            out["time_model"] = tm
            if self.mode == "continuous":
                out["planner"] = {"preset": "paper" if self.time_budget is None else "dense",
                                  "v_max": tm["palpation_speed"]}
        return {**out, **self.parameters}

    def to_json(self) -> dict:
        """The spec as plain JSON data (what spec.json holds; the robot-time keys only when
        set, so that a study directory written before them still resumes)."""
        d = asdict(self)
        for k in ("time_budget", "robot", "time_models"):
            if not d[k]:
                del d[k]
        d["seeds"] = list(self.seeds)
        d["algorithms"] = list(self.algorithms)
        d["phantoms"] = [asdict(p) for p in self.phantoms]
        d["version"] = SPEC_VERSION
        return _plain(d)

    @property
    def n_runs(self) -> int:
        return len(self.phantoms) * len(self.algorithms) * len(self.seeds)


def _plain(x: Any) -> Any:
    """Tuples -> lists recursively, so a spec compares equal to its JSON round trip."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", s).strip("-") or "phantom"


def _phantom_spec(entry: Any, base: Path) -> PhantomSpec:
    if not isinstance(entry, str) or not entry:
        raise ConfigError(f"a phantom must be a name or a CSV path (string), got {entry!r}")
    if entry in GENERATED:
        return PhantomSpec(entry, entry, entry)
    if entry in BUNDLED:
        return PhantomSpec(entry, "bundled", entry)
    if entry.startswith(SUITE_PREFIX):
        family, seed = parse_name(entry)
        if seed is not None:
            raise ConfigError(f"phantom {entry!r}: a study draws a suite phantom from each run's seed; "
                              f"give {SUITE_PREFIX}{family}")
        return PhantomSpec(f"suite-{family}", "suite", family)
    p = Path(entry).expanduser()
    p = p if p.is_absolute() else base / p
    if p.suffix.lower() != ".csv" or not p.is_file():
        raise ConfigError(f"unknown phantom {entry!r}: valid phantoms are {list(GENERATED) + list(BUNDLED)}, "
                          f"'{SUITE_PREFIX}FAMILY' (palpation.suite) or the path of an existing .csv "
                          "stiffness map (x_mm, y_mm, stiffness)")
    try:
        Phantom.from_csv(p)
    except PalpationError as e:
        raise ConfigError(f"phantom {entry!r}: {e}") from None
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    return PhantomSpec(f"{_slug(p.stem)}-{digest[:8]}", "csv", p.stem, str(p.resolve()), digest)


def _names(values: Any, what: str, valid: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = [v.strip() for v in values.split(",") if v.strip()]
    if not isinstance(values, (list, tuple)) or not values:
        raise ConfigError(f"'{what}' must be a non-empty list, got {values!r}")
    for v in values:
        if v not in valid:
            raise ConfigError(f"unknown {what[:-1]} {v!r}; valid {what} are {list(valid)}")
    if len(set(values)) != len(values):
        raise ConfigError(f"'{what}' lists a value twice: {list(values)}")
    return tuple(values)


def _positive_int(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ConfigError(f"'{what}' must be a positive whole number, got {v!r}")
    return v


def _parameters(params: Any) -> dict:
    if not isinstance(params, dict):
        raise ConfigError(f"'parameters' must be a table of run_search options, got {params!r}")
    valid = sorted(set(SearchOptions.names()) - set(NOT_IN_FILES))
    for k in params:
        if k in NOT_IN_FILES:
            raise ConfigError(f"parameter {k!r} cannot be set in a study (it is an object, not data); "
                              f"valid parameters are {valid}")
        if k not in SearchOptions.names():
            raise ConfigError(f"unknown parameter {k!r}; valid parameters are {valid}")
    SearchOptions(**params)     # types and ranges, as run_search would check them
    return _plain(dict(params))


def spec_from_dict(d: dict, base: str | Path = ".", default_name: str = "study") -> StudySpec:
    """Validate a study description (the TOML file's content) and build its spec.
    Relative CSV paths are read relative to `base` (m / N options in SI units)."""
    if not isinstance(d, dict):
        raise ConfigError(f"a study must be a table of settings, got {type(d).__name__}")
    unknown = [k for k in d if k not in FILE_KEYS]
    if unknown:
        raise ConfigError(f"unknown study key(s) {unknown}; valid keys are {list(FILE_KEYS)}")
    for k in ("phantoms", "algorithms"):
        if k not in d:
            raise ConfigError(f"the study is missing the key {k!r} (valid keys are {list(FILE_KEYS)})")
    name = d.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ConfigError(f"'name' must be letters, digits, '_', '.', '-', got {name!r}")
    mode = d.get("mode", "discrete")
    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r}; valid modes are {list(MODES)}")
    budget = _positive_int(d["budget"], "budget") if "budget" in d else (None if "time_budget" in d else 60)
    budget, time_budget = check_budgets(budget, d.get("time_budget"))
    robot = d.get("robot")
    if robot is not None and robot not in ROBOTS:
        raise ConfigError(f"unknown robot {robot!r}; valid robots are {list(ROBOTS)}")
    if "runs" in d and "seeds" in d:
        raise ConfigError("give either 'runs' (seeds 0..runs-1) or 'seeds' (a list), not both")
    if "seeds" in d:
        seeds = d["seeds"]
        if not isinstance(seeds, list) or not seeds or any(
                isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ConfigError(f"'seeds' must be a non-empty list of whole numbers >= 0, got {seeds!r}")
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"'seeds' lists a seed twice: {seeds}")
        seeds = tuple(seeds)
    else:
        seeds = tuple(range(_positive_int(d.get("runs", 10), "runs")))
    phantoms = d["phantoms"]
    phantoms = [phantoms] if isinstance(phantoms, str) else phantoms
    if not isinstance(phantoms, list) or not phantoms:
        raise ConfigError(f"'phantoms' must be a non-empty list, got {phantoms!r}")
    ph = tuple(_phantom_spec(p, Path(base)) for p in phantoms)
    if len({p.key for p in ph}) != len(ph):
        raise ConfigError(f"'phantoms' lists a phantom twice: {phantoms}")
    algorithms = _names(d["algorithms"], "algorithms", list(ALGORITHMS))
    params = _parameters(d.get("parameters", {}))
    if robot is not None and "time_model" in params:
        raise ConfigError("give 'robot' (its time model) or the parameter 'time_model', not both")
    return StudySpec(name, mode, budget, seeds, ph, algorithms, params, time_budget=time_budget, robot=robot,
                     time_models={} if robot is None else _time_models(robot, ph, seeds[0]))


def _time_models(robot: str, phantoms: tuple[PhantomSpec, ...], seed: int) -> dict:
    """phantom key -> the robot's TimeModel fields on that phantom's chart (generated
    phantoms keep their extent over seeds)."""
    from .timemodel import chart_time_model      # Pinocchio and the robots: only for a study with one
    by_extent: dict = {}
    out = {}
    for p in phantoms:
        extent = tuple(float(e) for e in p.make(seed).extent)
        if extent not in by_extent:
            by_extent[extent] = asdict(chart_time_model(robot, extent)[0])
        out[p.key] = by_extent[extent]
    return out


def load_spec(path: str | Path, **overrides: Any) -> StudySpec:
    """Read and validate a study file (TOML). `overrides` (runs, budget, time_budget,
    algorithms) replace the file's values when not None."""
    p = Path(path)
    try:
        d = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"study file {str(p)!r} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"study file {str(p)!r} is not valid TOML: {e}") from None
    for k, v in overrides.items():
        if v is not None:
            d[k] = v
            if k == "runs":
                d.pop("seeds", None)
            if k == "time_budget" and overrides.get("budget") is None:
                d.pop("budget", None)          # a time budget given alone replaces the file's count
    return spec_from_dict(d, p.parent, default_name=_slug(p.stem))


def protocol_spec(protocol: str, runs: int = 100, algorithms: Any = None, budget: int | None = None) -> StudySpec:
    """One of the paper's protocols (PROTOCOLS): random starts with seed = run index, all
    five algorithms, 60 measurements; "paper-*" on `Phantom.random(run)` ground truths
    with the paper's 15 mm inference length-scale, "fixed-*" on the bundled 2tumors map."""
    if protocol not in PROTOCOLS:
        raise ConfigError(f"unknown protocol {protocol!r}; valid protocols are {list(PROTOCOLS)}")
    phantom, mode = PROTOCOLS[protocol]
    d = {"name": protocol, "mode": mode, "budget": 60 if budget is None else budget, "runs": runs,
         "phantoms": [phantom], "algorithms": list(ALGORITHMS) if algorithms is None else algorithms,
         "parameters": PAPER_PARAMETERS[phantom]}
    spec = spec_from_dict(d)
    return StudySpec(**{**spec.__dict__, "protocol": protocol})


def check_cells(spec: StudySpec) -> None:
    """Build the search of every (phantom, algorithm) cell at the first seed, as a worker
    would, so that what only a search checks (an acquisition parameter, a start outside
    the phantom, regions beyond the memory limit, lengthscale "auto" with an algorithm
    that cannot follow it, a planner that does not fit the chart) is refused before
    anything is written. Generated phantoms
    share their extent over seeds, so the first seed stands for all. Raises ConfigError
    naming the cell."""
    seed = spec.seeds[0]
    for ph in spec.phantoms:
        phantom = ph.make(seed)
        for alg in spec.algorithms:
            try:
                state, _ = prepare_search(phantom, alg, spec.mode, spec.budget, seed, time_budget=spec.time_budget,
                                          **ph.search_options(phantom, spec.parameters_for(ph)))
                if spec.mode == "continuous":
                    make_planner(state)         # what the planner checks against the extent
            except PalpationError as e:
                raise ConfigError(f"phantom {ph.key!r} with algorithm {alg!r}: {e}") from None

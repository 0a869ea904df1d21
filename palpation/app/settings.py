"""Settings of one palpation session (`palpate run`): from flags, a TOML file, or both.

A TOML file holds the same names as the `palpate run` flags (underscores, SI units),
plus four optional tables, ``[search]`` (options of :func:`palpation.run_search`, e.g.
``tau``, ``lengthscale``, ``regions``), ``[planner]`` (the continuous planner:
``v_min``, ``v_max`` m/s, ``w_max`` rad/s, ``n_primitives``, ``primitive_duration`` s,
``measure_rate`` Hz, ``n_samples``, ``n_iterations``, ``n_components``),
``[acquisition]`` (the algorithm's own options, e.g. AAS's ``exploration``,
``predictive``, ``reopen``) and ``[backend]`` (``name``, ``address``, the silence the
safety layer tolerates on the wire, ``stale_periods`` and ``watchdog_periods`` in control periods, and the backend's
own options: ``palpate run --help`` lists them per backend)::

    robot = "dvrk_psm"
    algorithm = "aas"
    mode = "continuous"
    budget = 60
    phantom = "2tumors"          # a bundled name, "suite:FAMILY:SEED" or a CSV file (x_mm, y_mm, stiffness)
    organ_offset = [0.0, 0.0, 0.0]   # m, shift of the organ from the robot's default placement

    [search]
    lengthscale = 0.01

    [planner]
    v_max = 0.008

    [acquisition]
    reopen = true                # AAS goes back for a region its belief lets go

    [backend]
    name = "ros"                 # sim (default), ros, rtde, udp: the registered backends
    address = "http://10.0.0.5:11311"
    arm_name = "PSM1"

(``backend = "sim"`` and ``address = ...`` at the top level, the flags' names, work too.)
Without a ``budget``, a file that gives a ``time_budget`` is budgeted in robot time
only. Every run directory holds the ``settings.toml`` of its run (`Settings.to_toml`),
which this module reads back to the same settings.

Every key is checked before anything is written: an unknown key (a typo) raises
ConfigError naming it and the closest valid key; a value of the wrong type or range
raises ConfigError naming the key. Flags given on the command line override the file (a
``--backend`` naming another backend than the file's replaces its ``[backend]`` table).
"""
from __future__ import annotations

import difflib
import inspect
import sys
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from hw_interfaces.errors import SetupError
from hw_interfaces.registry import BACKENDS, backend_info, backends_for, check_fits, factory_options

from ..algorithms import ALGORITHMS, make_acquisition
from ..belief import Belief
from ..errors import ConfigError
from ..grid import Grid
from ..options import PLANNER_PRESETS, PlannerOptions, SearchOptions
from ..regions import Regions

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROBOTS = ("ur5", "dvrk_psm", "irep")

#: caps of one session unless raised (max_budget, max_time_budget): the belief's memory
#: grows with the square of the measurements (about 1.7 GB at 5000, docs/benchmarks.md,
#: belief_growth) and the log with robot time
MAX_BUDGET = 2000
MAX_TIME_BUDGET = 600.0

#: [backend] keys of every backend (the others are the backend's own options)
BACKEND_KEYS = ("name", "address", "stale_periods", "watchdog_periods")

#: Planner defaults of a robot session (phantom chart): faster primitives and one
#: measurement every 2 s of plan, i.e. samples up to 16 mm apart, which reached recall
#: >= 0.9 at 60 measurements on the bundled phantom (1 Hz at 5 mm/s: about 0.5).
SESSION_PLANNER: dict[str, float] = {"v_min": 1e-3, "v_max": 0.012, "w_max": 1.5, "measure_rate": 0.5}

#: [planner] keys -> meaning (units)
PLANNER_KEYS: dict[str, str] = {
    "v_min": "slowest tool speed along the surface (m/s, phantom chart)",
    "v_max": "fastest tool speed along the surface (m/s, phantom chart)",
    "w_max": "largest turn rate (rad/s)",
    "n_primitives": "motion primitives per plan",
    "primitive_duration": "duration of one primitive (s)",
    "measure_rate": "measurements per second along a plan (Hz)",
    "n_samples": "cross-entropy samples per iteration",
    "n_iterations": "cross-entropy iterations",
    "n_components": "Gaussians in the cross-entropy mixture",
}

#: [search] keys the settings accept (run_search options that are plain values)
SEARCH_KEYS = ("tau", "theta", "lengthscale", "signal_sd", "noise_sd", "regions", "candidates",
               "force_noise_sd", "position_sd", "ground_truth", "start")


@dataclass
class Settings:
    """Everything a session needs. Lengths m, speeds m/s, times s, forces N.

    robot: "ur5" | "dvrk_psm" | "irep". algorithm: "aas" | "lse" | "unc" | "ei" | "random".
    mode: "continuous" | "discrete". budget: measurements; time_budget: s of robot time
    (either or both; a continuous search under a time budget palpates with the planner's
    "dense" preset). max_budget, max_time_budget: the caps a budget may not exceed
    (raise them on purpose). phantom: bundled name, "suite:FAMILY:SEED" or CSV.
    backend: a registered backend that can drive the robot ("sim", "ros", "rtde",
    "udp": `hw_interfaces.registry`); address: what the backend connects to (None for
    sim); backend_options: its further options; stale_periods, watchdog_periods: the
    safety layer's tolerance of a silent wire / a stalled command stream in control
    periods (None: the platform's). seed: of every random draw. out: parent directory
    of runs/<id>/.
    depth: indentation (m); None = min(3 mm, 0.6 x force cap / the phantom's largest
    stiffness). speed: tool speed of a discrete probe's approach (m/s); None = 5 mm/s.
    organ_offset: (3,) m shift of the organ from `Scene.default(robot)` (base frame).
    margin: robot-scene collision margin (m); None = the scene's default.
    reach_grid: (nu, nv) probes of the reachability check over the chart.
    approach_height: height (m) above the surface where a probe or a plan starts / ends.
    window: averaging window (s) of one continuous measurement.
    force_threshold: contact threshold (N) of the stiffness estimate.
    guarded: discrete probes press under a force guard (until force_target x the
    robot's force cap or robot.max_depth, whichever first); False presses to `depth`.
    force_target: the guard's target as a fraction of the force cap (a probe stops
    there; continuous palpation eases off above it). k_max: N/m, the stiffest tissue
    the guarded press speed is sized for (the force stays under the cap up to it).
    search, planner: the [search] and [planner] tables. acquisition: the [acquisition]
    table, options of the algorithm (AAS: exploration, predictive, reopen; checked by
    building it on a 2 x 2 grid).
    """

    robot: str = "ur5"
    algorithm: str = "aas"
    mode: str = "continuous"
    budget: int | None = 60
    time_budget: float | None = None
    max_budget: int = MAX_BUDGET
    max_time_budget: float = MAX_TIME_BUDGET
    phantom: str = "2tumors"
    backend: str = "sim"
    address: str | None = None
    backend_options: dict = field(default_factory=dict)
    stale_periods: int | None = None
    watchdog_periods: int | None = None
    seed: int = 0
    out: str = "runs"
    depth: float | None = None
    speed: float | None = None
    organ_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    margin: float | None = None
    reach_grid: tuple[int, int] = (13, 13)
    approach_height: float = 0.003
    window: float = 0.04
    force_threshold: float = 0.08
    guarded: bool = True
    force_target: float = 0.5
    k_max: float = 20000.0
    search: dict = field(default_factory=dict)
    planner: dict = field(default_factory=dict)
    acquisition: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> "Settings":
        """Check every field; ConfigError naming the key on a bad value."""
        _choice("robot", self.robot, ROBOTS)
        _choice("algorithm", self.algorithm, tuple(ALGORITHMS))
        _choice("mode", self.mode, ("continuous", "discrete"))
        self._validate_backend()
        self._validate_budgets()
        self.seed = _int("seed", self.seed, lo=0)
        if not isinstance(self.phantom, (str, Path)) or not str(self.phantom):
            raise ConfigError(f"settings key 'phantom' must be a bundled phantom name or a CSV path, "
                              f"got {self.phantom!r}")
        self.phantom = str(self.phantom)
        if not isinstance(self.out, (str, Path)):
            raise ConfigError(f"settings key 'out' must be a directory path, got {self.out!r}")
        self.out = str(self.out)
        for key, lo, hi in (("depth", 1e-5, 0.01), ("speed", 1e-4, 0.1), ("margin", 0.0, 0.05)):
            v = getattr(self, key)
            if v is not None:
                setattr(self, key, _float(key, v, lo, hi))
        self.approach_height = _float("approach_height", self.approach_height, 0.0, 0.05)
        self.window = _float("window", self.window, 1e-3, 1.0)
        self.force_threshold = _float("force_threshold", self.force_threshold, 0.0, 10.0)
        if not isinstance(self.guarded, bool):
            raise ConfigError(f"settings key 'guarded' must be true or false, got {self.guarded!r}")
        self.force_target = _float("force_target", self.force_target, 0.05, 0.9)
        self.k_max = _float("k_max", self.k_max, 1.0, 1e7)
        self.organ_offset = _vector("organ_offset", self.organ_offset, 3)
        rg = _vector("reach_grid", self.reach_grid, 2)
        if any(int(n) != n or n < 2 or n > 101 for n in rg):
            raise ConfigError(f"settings key 'reach_grid' must be two whole numbers in [2, 101], got {self.reach_grid!r}")
        self.reach_grid = (int(rg[0]), int(rg[1]))
        if not isinstance(self.search, dict):
            raise ConfigError(f"settings key 'search' must be a table of run_search options, got {self.search!r}")
        if not isinstance(self.planner, dict):
            raise ConfigError(f"settings key 'planner' must be a table of planner options, got {self.planner!r}")
        _unknown(self.search, SEARCH_KEYS, "search.")
        _unknown(self.planner, tuple(PLANNER_KEYS), "planner.")
        for key, v in self.planner.items():
            if key in ("n_primitives", "n_samples", "n_iterations", "n_components"):
                self.planner[key] = _int(f"planner.{key}", v, lo=1)
            else:
                self.planner[key] = _float(f"planner.{key}", v, 0.0, 100.0)
        try:
            PlannerOptions.coerce(self.planner_table())  # v_min < v_max, rates > 0, ...
        except ConfigError as e:
            raise ConfigError(f"settings table [planner]: {e}") from None
        SearchOptions.from_kwargs(dict(self.search))     # ranges, before anything runs
        self._validate_acquisition()
        return self

    def _validate_acquisition(self) -> None:
        """[acquisition]: a table of the algorithm's own options (not tau, theta or seed,
        which come from [search] and `seed`), each value checked by the algorithm itself."""
        if not isinstance(self.acquisition, dict):
            raise ConfigError(f"settings key 'acquisition' must be a table of the algorithm's options, "
                              f"got {self.acquisition!r}")
        if not self.acquisition:
            return
        own = tuple(k for k in inspect.signature(ALGORITHMS[self.algorithm].__init__).parameters
                    if k not in ("self", "belief", "tau", "theta", "seed"))
        if not own:
            raise ConfigError(f"settings table [acquisition]: algorithm {self.algorithm!r} takes no options of "
                              f"its own, got {', '.join(map(str, self.acquisition))}; remove the table")
        _unknown(self.acquisition, own, "acquisition.")
        tiny = Belief(Grid.over((1.0, 1.0), (2, 2)), Regions.tile((1.0, 1.0), (1, 1)), 0.5)
        try:
            make_acquisition(self.algorithm, tiny, **self.acquisition)
        except ConfigError as e:
            raise ConfigError(f"settings table [acquisition] for {self.algorithm!r}: {e}") from None

    def _validate_budgets(self) -> None:
        self.max_budget = _int("max_budget", self.max_budget, lo=1)
        self.max_time_budget = _float("max_time_budget", self.max_time_budget, 1.0, 7 * 86400.0)
        if self.budget is not None:
            self.budget = _int("budget", self.budget, lo=1)
            if self.budget > self.max_budget:
                raise ConfigError(f"settings key 'budget': {self.budget} measurements is more than a session "
                                  f"may take (max_budget = {self.max_budget}: the belief's memory grows with "
                                  "the square of the measurements); give a smaller budget, or raise max_budget "
                                  "(--max-budget) on purpose")
        if self.time_budget is not None:
            self.time_budget = _float("time_budget", self.time_budget, 1.0, float("inf"))
            if self.time_budget > self.max_time_budget:
                raise ConfigError(f"settings key 'time_budget': {self.time_budget:g} s of robot time is more "
                                  f"than a session may take (max_time_budget = {self.max_time_budget:g} s); give "
                                  "a shorter time budget, or raise max_time_budget (--max-time-budget) on purpose")
        if self.budget is None and self.time_budget is None:
            raise ConfigError("give a budget (measurements) or a time_budget (seconds of robot time)")

    def _validate_backend(self) -> None:
        try:
            info = backend_info(str(self.backend))
        except SetupError as e:
            raise ConfigError(f"settings key 'backend': {str(e).split(' (or pass')[0]}; "
                              f"for {self.robot}: {', '.join(backends_for(self.robot))}") from None
        try:
            check_fits(info, self.robot)
        except SetupError as e:
            raise ConfigError(f"settings key 'backend': {e}") from None
        self.backend = info.name
        if self.address is not None:
            if not isinstance(self.address, str) or not self.address.strip():
                raise ConfigError(f"settings key 'address' must be a non-empty string, got {self.address!r}")
            self.address = self.address.strip()
        if not isinstance(self.backend_options, dict):
            raise ConfigError(f"settings key 'backend' must be a backend name or a table, got "
                              f"{self.backend_options!r}")
        for k in self.backend_options:
            if k in info.options:
                continue
            owners = [n for n, b in BACKENDS.items() if k in b.options]
            if owners:                     # another backend's option
                raise ConfigError(f"settings key 'backend.{k}' is an option of backend {owners[0]!r}, not of "
                                  f"{info.name!r}: name the backend ([backend] name = \"{owners[0]}\" or "
                                  f"--backend {owners[0]}) or remove the key")
            _unknown({k: None}, BACKEND_KEYS + tuple(info.options), "backend.")   # a typo
        for key in ("stale_periods", "watchdog_periods"):
            v = getattr(self, key)
            if v is not None:
                setattr(self, key, _int(f"backend.{key}", v, lo=1))
        try:
            self.factory_kwargs()
        except SetupError as e:
            key = "address" if "address" in str(e) else "backend"
            raise ConfigError(f"settings key {key!r}: {e}") from None

    def factory_kwargs(self) -> dict:
        """The backend factory's keyword options (from `address` and `backend_options`)."""
        return factory_options(self.backend, self.robot, self.address, self.backend_options)

    def planner_table(self) -> dict:
        """The planner options the session runs with: its defaults (SESSION_PLANNER, or
        the "dense" preset under a time budget) updated by the [planner] table."""
        base = SESSION_PLANNER if self.time_budget is None else PLANNER_PRESETS["dense"]
        return {**base, **self.planner}

    # ------------------------------------------------------------------ sources
    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> "Settings":
        """Settings from a TOML file; `overrides` (not None) replace its values."""
        path = Path(path)
        if path.is_dir():
            raise ConfigError(f"settings file {path} is a directory; give the TOML file itself "
                              f"(e.g. {path / 'settings.toml'})")
        if not path.is_file():
            raise ConfigError(f"settings file {path} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"settings file {path} is not valid TOML: {e}") from None
        return cls.from_dict(data, source=str(path), **overrides)

    @classmethod
    def from_dict(cls, data: dict, source: str = "settings", **overrides: Any) -> "Settings":
        """Settings from a mapping (the TOML layout, or `as_dict`'s); `overrides` (not
        None) win."""
        names = [f.name for f in fields(cls)]
        try:
            merged = _flatten_backend(dict(data))
            _unknown(merged, tuple(names), "", exclude=("backend_options",))
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None
        for k, v in overrides.items():
            if k not in names:
                raise ConfigError(f"unknown setting {k!r}; valid settings: {', '.join(names)}")
            if v is not None:
                if k in ("search", "planner", "acquisition", "backend_options"):
                    merged[k] = {**merged.get(k, {}), **v}
                else:
                    merged[k] = v
        if merged.get("time_budget") is not None and "budget" not in merged:
            merged["budget"] = None          # a time budget alone: no measurement count
        try:
            return cls(**merged)
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None

    def as_dict(self) -> dict:
        """Plain (JSON-ready) values, one key per field."""
        d = asdict(self)
        d["organ_offset"] = list(self.organ_offset)
        d["reach_grid"] = list(self.reach_grid)
        return d

    def to_toml(self) -> str:
        """The settings as a TOML file that `from_toml` (`palpate run --config`) reads back to
        the same settings: every value given (None ones left out; without a budget, the
        time budget alone), the backend as a [backend] table."""
        d = {k: v for k, v in self.as_dict().items() if v is not None and v != {}
             and k not in ("backend", "address", "backend_options", "stale_periods", "watchdog_periods")}
        if self.budget is None:
            d.pop("budget", None)
        backend = {"name": self.backend, "address": self.address, "stale_periods": self.stale_periods,
                   "watchdog_periods": self.watchdog_periods, **self.backend_options}
        d["backend"] = {k: v for k, v in backend.items() if v is not None}
        tables = {k: d.pop(k) for k in ("search", "planner", "acquisition", "backend") if k in d}
        head = "# palpate settings: palpate run --config THIS_FILE repeats the run (flags override)\n"
        return head + tomli_w.dumps({**d, **tables})


# ---------------------------------------------------------------------- checks
def _flatten_backend(data: dict) -> dict:
    """The TOML layout's [backend] table as fields: name -> backend, address,
    stale_periods, watchdog_periods, the rest -> backend_options."""
    table = data.get("backend")
    if not isinstance(table, dict):
        return data
    table = dict(table)
    data["backend"] = table.pop("name", "sim")
    for k in ("address", "stale_periods", "watchdog_periods"):
        if k in table:
            if data.get(k) is not None:
                raise ConfigError(f"settings key '{k}' is given twice, at the top and in [backend]; keep one")
            data[k] = table.pop(k)
    data["backend_options"] = {**data.get("backend_options", {}), **table}
    return data


def _unknown(data: dict, valid: tuple[str, ...], prefix: str, exclude: tuple[str, ...] = ()) -> None:
    """ConfigError for the first key of `data` not in `valid` (the closest valid one named);
    `exclude`: valid keys not offered as suggestions."""
    shown = tuple(v for v in valid if v not in exclude)
    for k in data:
        if k not in valid:
            close = difflib.get_close_matches(str(k), shown, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise ConfigError(f"unknown settings key '{prefix}{k}'{hint}; valid keys: "
                              f"{', '.join(prefix + v for v in shown) or 'none'}")


def _choice(key: str, v: Any, choices: tuple[str, ...]) -> None:
    if v not in choices:
        close = difflib.get_close_matches(str(v), choices, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"settings key {key!r}: unknown value {v!r}{hint}; choose one of {', '.join(choices)}")


def _int(key: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v or v < lo:
        raise ConfigError(f"settings key {key!r} must be a whole number >= {lo}, got {v!r}")
    return int(v)


def _float(key: str, v: Any, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= float(v) <= hi):
        raise ConfigError(f"settings key {key!r} must be a number in [{lo:g}, {hi:g}] (SI units), got {v!r}")
    return float(v)


def _vector(key: str, v: Any, n: int) -> tuple[float, ...]:
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(f"settings key {key!r} must be a list of {n} numbers, got {v!r}") from None
    if len(out) != n or any(x != x or abs(x) == float("inf") for x in out):
        raise ConfigError(f"settings key {key!r} must be a list of {n} finite numbers, got {v!r}")
    return out

"""Settings of one palpation session (`palpate run`): from flags, a TOML file, or both.

A TOML file holds the same names as the `palpate run` flags (underscores, SI units),
plus two optional tables, ``[search]`` (options of :func:`palpation.run_search`, e.g.
``tau``, ``lengthscale``, ``regions``) and ``[planner]`` (the continuous planner:
``v_min``, ``v_max`` m/s, ``w_max`` rad/s, ``n_primitives``, ``primitive_duration`` s,
``measure_rate`` Hz, ``n_samples``, ``n_iterations``, ``n_components``)::

    robot = "dvrk_psm"
    algorithm = "aas"
    mode = "continuous"
    budget = 60
    phantom = "2tumors"          # a bundled name or a CSV file (x_mm, y_mm, stiffness)
    organ_offset = [0.0, 0.0, 0.0]   # m, shift of the organ from the robot's default placement

    [search]
    lengthscale = 0.01

    [planner]
    v_max = 0.008

Every key is checked: an unknown key (a typo) raises ConfigError naming it and the
closest valid key; a value of the wrong type or range raises ConfigError naming the key.
Flags given on the command line override the file.
"""
from __future__ import annotations

import difflib
import sys
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from ..algorithms import ALGORITHMS
from ..errors import ConfigError
from ..options import PlannerOptions, SearchOptions

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROBOTS = ("ur5", "dvrk_psm", "irep")
BACKENDS = ("sim",)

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
    "dense" preset). phantom: bundled name or CSV.
    backend: "sim". seed: of every random draw. out: parent directory of runs/<id>/.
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
    search, planner: the [search] and [planner] tables.
    """

    robot: str = "ur5"
    algorithm: str = "aas"
    mode: str = "continuous"
    budget: int | None = 60
    time_budget: float | None = None
    phantom: str = "2tumors"
    backend: str = "sim"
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

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> "Settings":
        """Check every field; ConfigError naming the key on a bad value."""
        _choice("robot", self.robot, ROBOTS)
        _choice("algorithm", self.algorithm, tuple(ALGORITHMS))
        _choice("mode", self.mode, ("continuous", "discrete"))
        _choice("backend", self.backend, BACKENDS)
        if self.budget is not None:
            self.budget = _int("budget", self.budget, lo=1)
        if self.time_budget is not None:
            self.time_budget = _float("time_budget", self.time_budget, 1.0, 86400.0)
        if self.budget is None and self.time_budget is None:
            raise ConfigError("give a budget (measurements) or a time_budget (seconds of robot time)")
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
        PlannerOptions.coerce({**SESSION_PLANNER, **self.planner})   # v_min < v_max, rates > 0, ...
        SearchOptions.from_kwargs(dict(self.search))                  # ranges, before anything runs
        return self

    # ------------------------------------------------------------------ sources
    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> "Settings":
        """Settings from a TOML file; `overrides` (not None) replace its values."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"settings file {path} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"settings file {path} is not valid TOML: {e}") from None
        return cls.from_dict(data, source=str(path), **overrides)

    @classmethod
    def from_dict(cls, data: dict, source: str = "settings", **overrides: Any) -> "Settings":
        """Settings from a mapping (the TOML layout); `overrides` (not None) win."""
        names = [f.name for f in fields(cls)]
        try:
            _unknown(data, tuple(names), "")
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None
        merged = dict(data)
        for k, v in overrides.items():
            if k not in names:
                raise ConfigError(f"unknown setting {k!r}; valid settings: {', '.join(names)}")
            if v is not None:
                if k in ("search", "planner"):
                    merged[k] = {**merged.get(k, {}), **v}
                else:
                    merged[k] = v
        try:
            return cls(**merged)
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None

    def as_dict(self) -> dict:
        """Plain (JSON/TOML-ready) values."""
        d = asdict(self)
        d["organ_offset"] = list(self.organ_offset)
        d["reach_grid"] = list(self.reach_grid)
        return d


# ---------------------------------------------------------------------- checks
def _unknown(data: dict, valid: tuple[str, ...], prefix: str) -> None:
    for k in data:
        if k not in valid:
            close = difflib.get_close_matches(str(k), valid, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise ConfigError(f"unknown settings key '{prefix}{k}'{hint}; valid keys: {', '.join(prefix + v for v in valid)}")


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

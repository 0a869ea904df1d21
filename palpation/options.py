"""Typed settings of a search and of its continuous planner (SI units).

`run_search(phantom, ..., **options)` accepts the fields of :class:`SearchOptions` as
keywords; `planner=` takes a :class:`PlannerOptions` or a dict of its field names.
Both check every value on construction and raise :class:`~palpation.errors.ConfigError`
naming the option, before anything runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Optional

import numpy as np

from .cem import CEMOptions
from .dubins import UnicycleModel
from .errors import ConfigError
from .metrics import RULES
from .prior import as_decay
from .trajectory import SCORES

__all__ = ["SearchOptions", "PlannerOptions", "TimeModel", "PROBE_CHOICES"]

#: how discrete probing picks its next probe (SearchOptions.probe_choice)
PROBE_CHOICES = ("gain", "gain_per_second")


def _number(name: str, v: Any, lo: float = -math.inf, lo_open: bool = False,
            hi: float = math.inf, hi_open: bool = False, unit: str = "") -> float:
    """v as a finite float within the bounds, or ConfigError naming the option."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"option {name!r} must be a number{unit and ' of ' + unit}, got {v!r}") from None
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        lb = ("(" if lo_open else "[") + (f"{lo:g}" if math.isfinite(lo) else "-inf")
        ub = (f"{hi:g}" if math.isfinite(hi) else "inf") + (")" if hi_open else "]")
        raise ConfigError(f"option {name!r} must be a finite number in {lb}, {ub}{unit and ' ' + unit}, got {v!r}")
    return x


def _lengthscale(v: Any) -> float:
    """A positive length-scale in metres, or ConfigError listing what lengthscale accepts."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(v, bool) or not (math.isfinite(x) and x > 0):
        raise ConfigError(f"option 'lengthscale' must be a positive number of metres, None (the phantom's "
                          f"hint) or 'auto' (learned online), got {v!r}")
    return x


def _is_whole(v: Any, lo: int) -> bool:
    """v is a finite whole number (int, or a float like 3.0) >= lo, not a bool."""
    return (not isinstance(v, bool) and isinstance(v, (int, np.integer, float, np.floating))
            and math.isfinite(v) and int(v) == v and v >= lo)


def _whole(name: str, v: Any, lo: int) -> int:
    if not _is_whole(v, lo):
        raise ConfigError(f"option {name!r} must be a whole number >= {lo}, got {v!r}")
    return int(v)


def _pair(name: str, v: Any, lo: int) -> tuple[int, int]:
    try:
        ok = len(v) == 2 and all(_is_whole(n, lo) for n in v)
    except TypeError:
        ok = False
    if not ok:
        raise ConfigError(f"option {name!r} must be a pair (nx, ny) of whole numbers (>= {lo}), got {v!r}")
    return int(v[0]), int(v[1])


@dataclass(frozen=True)
class TimeModel:
    """Robot time (s) of the simulated executor's actions.

    probe_cycle: s, one discrete probe at the point (approach, press, dwell, retract).
    transfer_speed: m/s, tool speed of the lift-off / move / approach between probes.
    palpation_speed: m/s, tool speed along a continuous path; None keeps the plan's own
        timing (the planner's primitive durations: the paper's protocol).
    plan_overhead: s a robot spends per continuous plan beyond its arc at the palpation
        speed (at rest at both ends, speeding up and slowing down, the move between plans).
    contact_overhead: s a continuous plan costs more when it does not continue the
        previous plan in contact (the first plan, one after a probe): the indentation.
    transfer_overhead: s a transfer between probes costs beyond its distance at the
        transfer speed (speeding up and slowing down).
    """

    probe_cycle: float = 1.5
    transfer_speed: float = 0.05
    palpation_speed: Optional[float] = None
    plan_overhead: float = 0.0
    transfer_overhead: float = 0.0
    contact_overhead: float = 0.0

    def __post_init__(self) -> None:
        _number("time_model.probe_cycle", self.probe_cycle, 0.0, unit="s")
        _number("time_model.transfer_overhead", self.transfer_overhead, 0.0, unit="s")
        _number("time_model.plan_overhead", self.plan_overhead, 0.0, unit="s")
        _number("time_model.contact_overhead", self.contact_overhead, 0.0, unit="s")
        _number("time_model.transfer_speed", self.transfer_speed, 0.0, lo_open=True, unit="m/s")
        if self.palpation_speed is not None:
            _number("time_model.palpation_speed", self.palpation_speed, 0.0, lo_open=True, unit="m/s")

    def probe_time(self, at: Optional[np.ndarray], points: np.ndarray) -> np.ndarray:
        """(N,) s a probe at each of `points` (N, 2) m costs with the tool at chart point `at`
        (m; None before the first probe): the transfer (`transfer_overhead` plus the straight
        line at `transfer_speed`; none to the point the tool is at) plus `probe_cycle`."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if at is None:
            return np.full(len(pts), self.probe_cycle)
        d = np.linalg.norm(pts - np.asarray(at, dtype=float).reshape(1, 2), axis=1)
        return self.probe_cycle + np.where(d > 0.0, self.transfer_overhead + d / self.transfer_speed, 0.0)


@dataclass(frozen=True)
class PlannerOptions:
    """The continuous planner (:class:`~palpation.trajectory.TrajectoryPlanner`).

    Primitives: `n_primitives` of `primitive_duration` s, speed in [v_min, v_max] m/s,
    turn rate in [-w_max, w_max] rad/s (or a whole `model`, which then wins). CE:
    `n_samples` x `n_iterations` with `n_components` Gaussians, initial spread `init_sd`
    (CEMOptions.init_sd; or a whole `cem`).
    measure_rate: measurements per second along a plan (Hz). kind: "cem" (the CE
    planner over Dubins primitives), "raster" (the lawnmower baseline,
    palpation.raster: lines `line_spacing` m apart, `domain_margin` in from the edges,
    traversed at v_max) or "waypoints" (palpation.waypoints: straight legs through
    `waypoints`, (K, 2) chart points in m, at v_max, then back). replan_every: execute
    only the first k measurements of each plan, then re-plan (receding horizon); None
    executes whole plans (the paper's Algorithm 2); the CE planner only (raster and
    waypoint legs would be cut short and their rest skipped). score ("time": the paper's time
    integral; "coverage": each map cell within coverage_radius m of the path once;
    "coverage_rate": that coverage per second of robot time at v_max, rate_offset s charged
    to every plan), decay, eta, score_rate, dense_rate, terminal_margin,
    clearance_resolution, domain_margin: as TrajectoryPlanner.
    """

    kind: str = "cem"
    line_spacing: float = 0.008
    waypoints: Any = None
    v_min: float = 1e-4
    v_max: float = 5e-3
    w_max: float = 0.3
    n_primitives: int = 5
    primitive_duration: float = 1.0
    measure_rate: float = 1.0
    n_samples: int = 1000
    n_iterations: int = 10
    n_components: int = 3
    init_sd: float = 5.0
    replan_every: Optional[int] = None
    decay: Any = None
    eta: float = 1.0
    score_rate: float = 10.0
    dense_rate: float = 20.0
    terminal_margin: Optional[float] = None
    clearance_resolution: Optional[float] = 5e-4
    domain_margin: float = 0.0
    score: str = "time"
    coverage_radius: float = 3e-3
    rate_offset: float = 5.0
    model: Optional[UnicycleModel] = None
    cem: Optional[CEMOptions] = None

    def __post_init__(self) -> None:
        if self.kind not in ("cem", "raster", "waypoints"):
            raise ConfigError(f"planner option 'kind' must be 'cem', 'raster' or 'waypoints', got {self.kind!r}")
        if self.waypoints is not None:              # hashable and JSON-ready, as every other field
            try:
                w = tuple(tuple(float(c) for c in p) for p in np.asarray(self.waypoints, dtype=float))
            except (TypeError, ValueError):
                raise ConfigError(f"planner option 'waypoints' must be a (K, 2) array of chart points (m), got "
                                  f"{self.waypoints!r}") from None
            object.__setattr__(self, "waypoints", w)
        if (self.kind == "waypoints") != (self.waypoints is not None):
            raise ConfigError("planner option 'waypoints' (a (K, 2) array of chart points, m) goes with kind "
                              f"'waypoints' and only with it; got kind {self.kind!r} and waypoints "
                              f"{'none' if self.waypoints is None else 'given'}")
        if self.kind != "cem" and self.replan_every is not None:
            raise ConfigError(f"planner option 'replan_every' re-plans the CE planner on the map; kind "
                              f"{self.kind!r} follows fixed lines (cut short, it would skip the rest of one): "
                              "leave replan_every unset")
        if self.score not in SCORES:
            raise ConfigError(f"planner option 'score' must be one of {', '.join(map(repr, SCORES))}, "
                              f"got {self.score!r}")
        _number("planner.coverage_radius", self.coverage_radius, 0.0, lo_open=True, unit="m")
        _number("planner.rate_offset", self.rate_offset, 0.0, lo_open=True, unit="s")
        _number("planner.line_spacing", self.line_spacing, 0.0, lo_open=True, unit="m")
        _number("planner.v_min", self.v_min, 0.0, unit="m/s")
        _number("planner.v_max", self.v_max, 0.0, lo_open=True, unit="m/s")
        _number("planner.w_max", self.w_max, 0.0, lo_open=True, unit="rad/s")
        if self.model is None and not self.v_min < self.v_max:
            raise ConfigError(f"planner option v_min ({self.v_min!r} m/s) must be below v_max ({self.v_max!r} m/s)")
        for k, unit in (("primitive_duration", "s"), ("measure_rate", "Hz"), ("eta", ""),
                        ("score_rate", "Hz"), ("dense_rate", "Hz")):
            _number(f"planner.{k}", getattr(self, k), 0.0, lo_open=True, unit=unit)
        for k in ("n_primitives", "n_samples", "n_iterations", "n_components"):
            _whole(f"planner.{k}", getattr(self, k), 1)
        _number("planner.init_sd", self.init_sd, 0.0, lo_open=True)
        if self.replan_every is not None:
            _whole("planner.replan_every", self.replan_every, 1)
        _number("planner.domain_margin", self.domain_margin, 0.0, unit="m")
        if self.terminal_margin is not None:
            _number("planner.terminal_margin", self.terminal_margin, 0.0, unit="m")
        if self.clearance_resolution is not None:
            _number("planner.clearance_resolution", self.clearance_resolution, 0.0, lo_open=True, unit="m")
        if self.model is not None and not isinstance(self.model, UnicycleModel):
            raise ConfigError(f"planner option 'model' must be a UnicycleModel, got {type(self.model).__name__}")
        if self.cem is not None and not isinstance(self.cem, CEMOptions):
            raise ConfigError(f"planner option 'cem' must be a CEMOptions, got {type(self.cem).__name__}")
        try:
            as_decay(self.decay)
        except ConfigError as e:
            raise ConfigError(f"planner option {e}") from None

    @classmethod
    def preset(cls, name: str, **changes: Any) -> "PlannerOptions":
        """A named preset (PLANNER_PRESETS) with `changes`: "paper" is the paper's
        setting (5 x 1 s primitives, v <= 5 mm/s, one measurement a second: the field
        defaults, with the CE's initial spread init_sd 5, see CEMOptions.init_sd); "dense"
        palpates at robot speeds (v in [1, 12] mm/s, turns up to 1.5 rad/s, 5 x 2 s
        primitives), measures 5 times a second (every 2.4 mm at 12 mm/s), scores a plan
        by the map it covers per second of robot time (score "coverage_rate", 5 s charged
        to every plan), re-plans after the first half of each plan (replan_every 25) and
        keeps init_sd 1.5: chosen on development seeds by benchmarks/tune_defaults.py (UR5
        time model, 16 cases: recall at 30 / 60 s 0.60 / 0.89 with the time score and whole
        plans, 0.74 / 0.96 with coverage; time to recall 0.9 11.5 +- 5.4 s shorter, paired;
        coverage per robot second against per plan, 161 cases: recall at 30 / 60 s +0.068 +-
        0.023 / +0.038 +- 0.015, time to 0.9 -3.5 +- 2.2 s, docs/phantoms.md)."""
        if name not in PLANNER_PRESETS:
            raise ConfigError(f"unknown planner preset {name!r}; choose one of {sorted(PLANNER_PRESETS)}")
        return cls.coerce({**PLANNER_PRESETS[name], **changes})

    @classmethod
    def coerce(cls, v: Any) -> "PlannerOptions":
        """A PlannerOptions from itself, None (defaults: the "paper" preset), a preset
        name, or a dict of field names (with an optional "preset" to start from)."""
        if v is None:
            return cls()
        if isinstance(v, cls):
            return v
        if isinstance(v, str):
            return cls.preset(v)
        if not isinstance(v, dict):
            raise ConfigError(f"option 'planner' must be a PlannerOptions, a preset name or a dict of its "
                              f"fields, got {type(v).__name__}")
        if "preset" in v:
            v = dict(v)
            return cls.preset(v.pop("preset"), **v)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(v) - names)
        if unknown:
            raise ConfigError(f"unknown planner option(s) {unknown}; valid planner options are {sorted(names)}")
        return cls(**v)

    def unicycle(self) -> UnicycleModel:
        """The motion primitives: `model`, or the one built from the flat fields."""
        if self.model is not None:
            return self.model
        return UnicycleModel(n_primitives=self.n_primitives, duration=self.primitive_duration,
                             v_bounds=(self.v_min, self.v_max), w_bounds=(-self.w_max, self.w_max))

    def cem_options(self) -> CEMOptions:
        """The cross-entropy settings: `cem`, or the one built from the flat fields."""
        if self.cem is not None:
            return self.cem
        return CEMOptions(n_samples=self.n_samples, n_iterations=self.n_iterations,
                          n_components=self.n_components, init_sd=self.init_sd)


#: named planner settings (PlannerOptions.preset)
PLANNER_PRESETS: dict[str, dict] = {
    "paper": {},
    "dense": {"v_min": 1e-3, "v_max": 0.012, "w_max": 1.5, "primitive_duration": 2.0, "measure_rate": 5.0,
              "score": "coverage_rate", "replan_every": 25, "init_sd": 1.5},
}


@dataclass(frozen=True)
class SearchOptions:
    """Options of :func:`palpation.run_search`. Lengths m, forces N, stiffness in phantom units.

    tau: stiffness threshold of a region. theta: confidence for a region to count as
    found, in [0.5, 1). lengthscale (m; None = the phantom's hint; "auto" = learned
    online, palpation.hyper), signal_sd, noise_sd: the belief's GP. regions: (nx, ny) boxes
    tiling the chart. candidates: (nx, ny) candidate grid
    (None = the phantom's grid). force_noise_sd: N (0 = the paper's noise-free probe).
    depth: m, indentation of a press. position_sd: m (None = 0 discrete, 0.5 mm
    continuous). ground_truth: "gp" (the paper's rule, on the phantom's own length-scale
    hint and the paper's signal and noise sd, whatever the belief's) or "mean". start:
    (u, v) m (None = uniform at random).
    obstacles, prior, tip_radius (m): restricted regions, prior map and tool footprint of
    the continuous planner; obstacles also exclude discrete candidates. planner: PlannerOptions or a dict. acquisition: extra parameters of the
    acquisition (e.g. exploration, predictive, beta, xi). probe_choice (discrete mode):
    "gain" probes the candidate of the highest acquisition score (the paper's Algorithm 1),
    "gain_per_second" the highest score per second of robot time the probe costs from
    where the tool is (TimeModel.probe_time); None = "gain_per_second" under a time budget,
    "gain" otherwise (palpation.loop). time_model: TimeModel (or a dict) of the simulated
    executor, and the probe costs of "gain_per_second". callback: called with the
    SearchState after each measurement.
    """

    tau: float = 1.0
    theta: float = 0.8
    lengthscale: float | str | None = None
    signal_sd: float = 1.0
    noise_sd: float = 0.01
    regions: tuple = (10, 10)
    candidates: Optional[tuple] = None
    force_noise_sd: float = 0.03
    depth: float = 0.003
    position_sd: Optional[float] = None
    ground_truth: str = "gp"
    start: Optional[Any] = None
    obstacles: tuple = ()
    prior: Any = None
    tip_radius: float = 0.0025
    planner: Any = None
    acquisition: Optional[dict] = None
    probe_choice: Optional[str] = None
    time_model: Any = None
    callback: Optional[Callable] = field(default=None, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "tau", _number("tau", self.tau))
        s(self, "theta", _number("theta", self.theta, 0.5, hi=1.0, hi_open=True))
        if not (self.lengthscale is None or self.auto_lengthscale):
            s(self, "lengthscale", _lengthscale(self.lengthscale))
        s(self, "signal_sd", _number("signal_sd", self.signal_sd, 0.0, lo_open=True))
        s(self, "noise_sd", _number("noise_sd", self.noise_sd, 0.0, lo_open=True))
        s(self, "force_noise_sd", _number("force_noise_sd", self.force_noise_sd, 0.0, unit="N"))
        s(self, "depth", _number("depth", self.depth, 0.0, lo_open=True, unit="m"))
        s(self, "tip_radius", _number("tip_radius", self.tip_radius, 0.0, unit="m"))
        if self.position_sd is not None:
            s(self, "position_sd", _number("position_sd", self.position_sd, 0.0, unit="m"))
        if self.ground_truth not in RULES:
            raise ConfigError(f"option 'ground_truth' must be one of {RULES}, got {self.ground_truth!r}")
        s(self, "regions", _pair("regions", self.regions, 1))
        if self.candidates is not None:
            s(self, "candidates", _pair("candidates", self.candidates, 2))
        if self.start is not None:
            try:
                st = np.asarray(self.start, dtype=float)
            except (TypeError, ValueError):
                raise ConfigError(f"option 'start' must be a chart point (u, v) in metres, got {self.start!r}") from None
            s(self, "start", st)
        s(self, "obstacles", tuple(self.obstacles or ()))
        s(self, "planner", PlannerOptions.coerce(self.planner))
        if self.acquisition is not None and not isinstance(self.acquisition, dict):
            raise ConfigError(f"option 'acquisition' must be a dict of acquisition parameters, got {self.acquisition!r}")
        for k, v in (self.acquisition or {}).items():      # ranges: the acquisition's own checks
            if isinstance(v, (float, np.floating)) and not math.isfinite(v):
                raise ConfigError(f"acquisition parameter {k!r} must be a finite number, got {v!r}")
        if self.probe_choice is not None and self.probe_choice not in PROBE_CHOICES:
            raise ConfigError(f"option 'probe_choice' must be one of {PROBE_CHOICES} or None (per second under "
                              f"a time budget), got {self.probe_choice!r}")
        tm = self.time_model
        if tm is None:
            tm = TimeModel()
        elif isinstance(tm, dict):
            try:
                tm = TimeModel(**tm)
            except TypeError as e:
                raise ConfigError(f"bad time_model option: {e}") from None
        elif not isinstance(tm, TimeModel):
            raise ConfigError(f"option 'time_model' must be a TimeModel or a dict, got {type(tm).__name__}")
        s(self, "time_model", tm)
        if self.callback is not None and not callable(self.callback):
            raise ConfigError(f"option 'callback' must be callable, got {self.callback!r}")

    @property
    def auto_lengthscale(self) -> bool:
        """True when the length-scale is learned online (lengthscale="auto")."""
        return isinstance(self.lengthscale, str) and self.lengthscale == "auto"

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The option names run_search accepts."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_kwargs(cls, options: dict) -> "SearchOptions":
        """SearchOptions from keyword options; unknown names raise ConfigError listing the valid ones."""
        unknown = sorted(set(options) - set(cls.names()))
        if unknown:
            raise ConfigError(f"unknown option(s) {unknown}; valid options are {sorted(cls.names())}")
        return cls(**options)

    def replace(self, **changes: Any) -> "SearchOptions":
        """A copy with `changes` (checked like the constructor)."""
        return replace(self, **changes)

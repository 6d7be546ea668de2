"""Tuning settings from config/tuning.yaml (ROS 2 parameter-file format), validated with clear refusals."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

from surge_sil.core.config import (
    ParameterTable,
    default_config_dir,
    finite_float,
    read_parameter_files,
    short_repr,
)
from surge_sil.core.errors import ConfigError
from surge_sil.core.simulate import MODES
from surge_sil.interface.ranges import SEED_RANGE
from surge_sil.tuning.errors import TuningError, TuningNameError

SETTINGS_FILE = "tuning.yaml"
METHODS = ("pso", "de", "woa")
PARAMETER_NAMES = ("kp", "ki", "kd", "tf")
WEIGHT_KEYS = ("itae", "iae", "u2", "du2")
#: Most candidates per generation: the optimisers hold a few (members × 4) arrays of them, and a
#: generation is one batched J of them all (the paper's populations are 30).
MAX_POPULATION = 10_000
#: Most cost evaluations of one search: days of J at a few milliseconds each (and the search keeps one
#: best-cost entry per generation).
MAX_BUDGET = 10_000_000


class Span(NamedTuple):
    """The interval a method option must lie in; an open end refuses the end value itself."""

    low: float
    high: float
    open_low: bool = False
    open_high: bool = False

    def __contains__(self, value: object) -> bool:
        """Whether ``value`` is a number (not a bool) inside the interval; NaN never is."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        above = self.low < value if self.open_low else self.low <= value
        below = value < self.high if self.open_high else value <= self.high
        return above and below

    def __str__(self) -> str:
        return f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}{')' if self.open_high else ']'}"


#: The numeric options of each method (``tuning.<method>.<name>``) and where each must lie: PSO's inertia and
#: accelerations within the classical convergent settings (w <= 1, c <= 4), its velocity cap within the unit
#: cube it searches; WOA's spiral constant b small enough for e^b (the papers use b = 1); DE's as scipy needs.
OPTION_SPANS: dict[str, dict[str, Span]] = {
    "pso": {
        "inertia": Span(0.0, 1.0),
        "cognitive": Span(0.0, 4.0),
        "social": Span(0.0, 4.0),
        "max_velocity": Span(0.0, 1.0, open_low=True),
    },
    "woa": {"spiral": Span(0.0, 10.0, open_low=True)},
    "de": {"mutation": Span(0.0, 2.0, open_high=True), "recombination": Span(0.0, 1.0)},
}
#: DE's strategy names: the values scipy.optimize.differential_evolution documents (scipy has no public
#: list; test_tuning_methods pins these against its solver's own tables).
DE_STRATEGIES = (
    "best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp", "randtobest1bin",
    "randtobest1exp", "currenttobest1bin", "currenttobest1exp", "best2bin", "best2exp",
)  # fmt: skip


def check_options(method: str, options: Mapping[str, Any]) -> None:
    """Refuse an option of the wrong type or outside its span (a NaN inertia would reach the cost)."""
    for name, span in OPTION_SPANS[method].items():
        if name not in options:
            continue
        value = options[name]
        if name == "mutation" and isinstance(value, (list, tuple)):  # (min, max): dithering
            if not (len(value) == 2 and all(v in span for v in value) and value[0] <= value[1]):
                raise TuningError(
                    f"tuning.{method}.{name}: expected a number or a pair min <= max, each in {span}, "
                    f"got {short_repr(value)}"
                )
        elif value not in span:
            raise TuningError(f"tuning.{method}.{name}: expected a number in {span}, got {short_repr(value)}")
    if method == "de" and "strategy" in options and options["strategy"] not in DE_STRATEGIES:
        raise TuningNameError("tuning.de.strategy", str(options["strategy"]), DE_STRATEGIES)


#: The options each method of ``tuning.methods`` reads from ``tuning.<method>.*`` (any other is refused).
METHOD_OPTIONS = {
    "pso": tuple(OPTION_SPANS["pso"]),
    "de": ("strategy", *OPTION_SPANS["de"]),
    "woa": tuple(OPTION_SPANS["woa"]),
}


@dataclass(frozen=True)
class Weights:
    """Per-scenario weights of J's terms: w_T (ITAE), w_I (IAE), w_U (∫u²), w_D (∫u̇²)."""

    itae: float
    iae: float
    u2: float
    du2: float


@dataclass(frozen=True)
class RetuneSettings:
    """The MRC-R* grid search: minimise ∫u² on ``scenario`` subject to OS ≤ ``overshoot_max``."""

    scenario: str = "wave"
    zeta: float = 0.9
    overshoot_max: float = 5.0
    grid_wn: tuple[float, float, int] = (2.75, 8.25, 10)
    grid_tau: tuple[float, float, float] = (0.05, 0.15, 0.01)
    fine_grid_wn: tuple[float, float, int] = (2.75, 8.25, 111)
    fine_grid_tau: tuple[float, float, float] = (0.05, 0.15, 0.005)


@dataclass(frozen=True)
class TuningSettings:
    """Everything that defines J and the search: scenarios, weights, soft overshoot limit, bounds, budget."""

    scenarios: tuple[str, ...]
    mode: str
    noise_seed: int
    weights: Weights
    overshoot_ref: float
    overshoot_weight: float
    unstable_cost: float
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    budget: int
    seed: int
    population: int
    method_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    retune: RetuneSettings = field(default_factory=RetuneSettings)
    sources: tuple[str, ...] = ()

    def with_overrides(self, **changes: Any) -> TuningSettings:
        """A copy with some fields replaced (CLI flags), validated again."""
        updated = replace(self, **{k: v for k, v in changes.items() if v is not None})
        validate(updated)
        return updated


def default_settings_file() -> Path:
    """config/tuning.yaml next to the package's other parameter files."""
    return default_config_dir() / SETTINGS_FILE


class _Table:
    """Typed access to ``tuning.*`` entries of a flattened parameter table; remembers every key asked for."""

    def __init__(self, table: ParameterTable) -> None:
        self.table = table
        self.asked: set[str] = set()

    def raw(self, key: str) -> Any:
        full = f"tuning.{key}"
        self.asked.add(full)
        if full not in self.table:
            raise ConfigError("missing tuning parameter", source=", ".join(self.sources()) or None, key=full)
        return self.table[full].value

    def sources(self) -> list[str]:
        return sorted({entry.source for entry in self.table.values()})

    def error(self, key: str, message: str) -> TuningError:
        entry = self.table.get(f"tuning.{key}")
        where = f"{entry.source}: " if entry else ""
        return TuningError(f"{where}key 'tuning.{key}': {message}")

    def number(self, key: str) -> float:
        value = self.raw(key)
        number = finite_float(value)
        if number is None:
            raise self.error(key, f"expected a finite number, got {short_repr(value)}")
        return number

    def integer(self, key: str) -> int:
        value = self.number(key)
        if value != int(value):
            raise self.error(key, f"expected a whole number, got {value:g}")
        return int(value)

    def numbers(self, key: str, length: int | None = None) -> tuple[float, ...]:
        value = self.raw(key)
        numbers = tuple(finite_float(v) for v in value) if isinstance(value, (list, tuple)) else (None,)
        if None in numbers:
            raise self.error(key, f"expected a list of finite numbers, got {short_repr(value)}")
        if length is not None and len(numbers) != length:
            raise self.error(key, f"expected {length} numbers, got {len(numbers)}")
        return numbers

    def options(self, method: str) -> dict[str, Any]:
        """The ``tuning.<method>.*`` options given (each one ``METHOD_OPTIONS`` names)."""
        prefix = f"tuning.{method}."
        self.asked.update(prefix + name for name in METHOD_OPTIONS[method])
        return {k[len(prefix) :]: entry.value for k, entry in self.table.items() if k.startswith(prefix)}

    def refuse_unknown(self) -> None:
        """Refuse a ``tuning.*`` key nothing asked for: a typo would silently leave the default."""
        unknown = sorted(k for k in self.table if k.startswith("tuning.") and k not in self.asked)
        if unknown:
            also = f" (also unknown: {', '.join(unknown[1:])})" if unknown[1:] else ""
            group = unknown[0].rpartition(".")[0] + "."
            valid = sorted(k for k in self.asked if k.startswith(group))
            raise self.error(
                unknown[0].removeprefix("tuning."), f"unknown parameter{also}; valid: {', '.join(valid)}"
            )


def _count(read: _Table, key: str, count: float) -> int:
    """A linspace grid's point count (its third number), refused unless whole: never truncated."""
    if count != int(count):
        raise read.error(key, f"the count n (third number) must be a whole number, got {count:g}")
    return int(count)


def load_settings(
    paths: Sequence[Path | str] | None = None, *, extra: Sequence[Path | str] = ()
) -> TuningSettings:
    """Read config/tuning.yaml (or ``paths``), then ``extra`` files (``--params-file``) merged key by key."""
    files = [Path(p) for p in (paths if paths is not None else [default_settings_file()])] + [
        Path(p) for p in extra
    ]
    table = read_parameter_files(files)
    read = _Table(table)
    scenarios = read.raw("scenarios")
    if not isinstance(scenarios, list) or not scenarios or not all(isinstance(s, str) for s in scenarios):
        raise read.error("scenarios", f"expected a non-empty list of scenario names, got {scenarios!r}")
    wn, tau, fine_wn, fine_tau = (
        read.numbers(f"retune.{k}", 3) for k in ("grid_wn", "grid_tau", "fine_grid_wn", "fine_grid_tau")
    )
    retune = RetuneSettings(
        scenario=str(read.raw("retune.scenario")),
        zeta=read.number("retune.zeta"),
        overshoot_max=read.number("retune.overshoot_max"),
        grid_wn=(wn[0], wn[1], _count(read, "retune.grid_wn", wn[2])),
        grid_tau=tau,
        fine_grid_wn=(fine_wn[0], fine_wn[1], _count(read, "retune.fine_grid_wn", fine_wn[2])),
        fine_grid_tau=fine_tau,
    )
    settings = TuningSettings(
        scenarios=tuple(scenarios),
        mode=str(read.raw("mode")),
        noise_seed=read.integer("noise_seed"),
        weights=Weights(*(read.number(f"weights.{k}") for k in WEIGHT_KEYS)),
        overshoot_ref=read.number("overshoot_ref"),
        overshoot_weight=read.number("overshoot_weight"),
        unstable_cost=read.number("unstable_cost"),
        lower=read.numbers("bounds.lower", len(PARAMETER_NAMES)),
        upper=read.numbers("bounds.upper", len(PARAMETER_NAMES)),
        budget=read.integer("budget"),
        seed=read.integer("seed"),
        population=read.integer("population"),
        method_options={method: read.options(method) for method in METHODS},
        retune=retune,
        sources=tuple(str(f) for f in files),
    )
    read.refuse_unknown()
    validate(settings)
    return settings


def validate(settings: TuningSettings) -> None:
    """Refuse settings no search can use: bad bounds, negative weights, empty budget, unknown mode."""
    if settings.mode not in MODES:
        raise TuningNameError("simulation mode", settings.mode, MODES)
    for name, lo, hi in zip(PARAMETER_NAMES, settings.lower, settings.upper, strict=True):
        if not lo < hi:
            raise TuningError(f"bounds: lower {name} = {lo:g} must be below upper {name} = {hi:g}")
        if lo < 0:
            raise TuningError(f"bounds: lower {name} = {lo:g} must be >= 0 (PID gains are non-negative)")
    tf_index = PARAMETER_NAMES.index("tf")
    if settings.lower[tf_index] <= 0:
        raise TuningError(f"bounds: lower tf = {settings.lower[tf_index]:g} must be > 0 (derivative filter)")
    for key in WEIGHT_KEYS:
        value = getattr(settings.weights, key)
        if not (math.isfinite(value) and value >= 0):
            raise TuningError(f"weights: {key} = {value:g} must be a finite number >= 0")
    if not sum(getattr(settings.weights, key) for key in WEIGHT_KEYS) > 0:
        raise TuningError("weights: at least one weight must be > 0")
    for label, value in (
        ("overshoot_weight (rho)", settings.overshoot_weight),
        ("overshoot_ref", settings.overshoot_ref),
        ("unstable_cost", settings.unstable_cost),
    ):
        if not (math.isfinite(value) and value >= 0):
            raise TuningError(f"{label} = {value:g} must be a finite number >= 0")
    if settings.budget <= 0:
        raise TuningError(f"budget must be > 0 evaluations, got {settings.budget}")
    if settings.budget > MAX_BUDGET:
        raise TuningError(f"budget must be <= {MAX_BUDGET} evaluations, got {settings.budget}")
    if not 4 <= settings.population <= MAX_POPULATION:
        raise TuningError(f"population must be >= 4 and <= {MAX_POPULATION}, got {settings.population}")
    low, high = SEED_RANGE
    for label, seed in (("seed", settings.seed), ("noise_seed", settings.noise_seed)):
        if not low <= seed <= high:
            raise TuningError(f"{label} must be >= {low} and <= {high}, got {seed}")
    for method, options in settings.method_options.items():
        check_options(method, options)
    if not settings.scenarios:
        raise TuningError("scenarios: at least one scenario is needed")

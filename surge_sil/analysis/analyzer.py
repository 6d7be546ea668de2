"""Metrics of recorded runs: pick the speed, command and reference series from a bag, align them, score them.

The metrics themselves are the core's (``surge_sil.core.metrics.compute_metrics``); this module only
turns a bag (SIL or foreign: TwistStamped, WrenchStamped, Odometry, Float64) into the uniform-grid
arrays they need, and labels each run by its recorded scenario/controller metadata.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from surge_sil.bags.reader import Bag, MissingTopicError, Series, TruncatedBagWarning, open_bag
from surge_sil.core.errors import SurgeSilError
from surge_sil.core.metrics import METRIC_KEYS, compute_metrics

TRUE_SPEED_TOPIC = "/surge/true_speed"
MEASURED_SPEED_TOPIC = "/surge/measured_speed"
COMMAND_TOPIC = "/surge/thrust_cmd"
REFERENCE_TOPIC = "/surge/reference"
DISTURBANCE_TOPIC = "/surge/disturbance"
FALLBACK_SCENARIO = "bag"
_UNIFORM_RTOL = 1e-6


class AnalysisError(SurgeSilError):
    """A bag's signals cannot be analysed as asked (no reference level, window outside the run, ...)."""

    exit_code = 2


class OutputExistsError(SurgeSilError):
    """An output file or bag is in the way; outputs are only replaced with --force (bags never)."""

    exit_code = 6


@dataclass(frozen=True)
class AnalysisOptions:
    """What to read from each bag and how to score it (the ``analyze`` command-line options)."""

    window: float | None = None
    step_time: float = 0.0
    reference: str | None = None  # a number (step level) or a topic name; None = /surge/reference or metadata
    error: str = "true"  # which speed the error is computed on: "true" or "measured"
    speed_topic: str | None = None
    speed_field: str | None = None
    command_topic: str | None = None
    command_field: str | None = None


@dataclass
class Run:
    """One analysed bag: aligned signals on a uniform grid, its metadata, metrics and any warnings."""

    path: Path
    scenario: str
    label: str
    custom_data: dict[str, str]
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    d: np.ndarray | None
    dt: float
    window: float
    step_time: float
    speed_topic: str
    command_topic: str
    reference_source: str
    metrics: dict[str, float]
    resampled: bool = False
    warnings: list[str] = field(default_factory=list)


def _parse_float(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _hold(series: Series, stamps_ns: np.ndarray, before: float = 0.0) -> np.ndarray:
    """Values of ``series`` at ``stamps_ns``: exact where stamps match, else the last value at or before."""
    if series.stamps_ns.shape == stamps_ns.shape and np.array_equal(series.stamps_ns, stamps_ns):
        return series.values
    index = np.searchsorted(series.stamps_ns, stamps_ns, side="right") - 1
    return np.where(index >= 0, series.values[np.maximum(index, 0)], before)


def _uniform_grid(stamps_ns: np.ndarray) -> tuple[np.ndarray, bool]:
    """Seconds since the first stamp; resampled to the median step when the recorded grid is not uniform."""
    t = (stamps_ns - stamps_ns[0]) / 1e9
    steps = np.diff(t)
    dt = float(np.median(steps))
    if dt <= 0:
        raise AnalysisError("the speed topic's stamps do not advance")
    if np.allclose(steps, steps.mean(), rtol=_UNIFORM_RTOL, atol=1e-12):
        return t, False
    return np.arange(int(t[-1] / dt) + 1) * dt, True


def _speed_topic(bag: Bag, options: AnalysisOptions) -> str:
    if options.speed_topic:
        return options.speed_topic
    if options.error not in ("true", "measured"):
        raise AnalysisError(f"--error must be 'true' or 'measured', got '{options.error}'")
    return TRUE_SPEED_TOPIC if options.error == "true" else MEASURED_SPEED_TOPIC


def _reference_plan(bag: Bag, options: AnalysisOptions) -> tuple[float | None, str | None, str]:
    """(constant level or None, reference topic or None, description for the report)."""
    if options.reference is not None:
        level = _parse_float(options.reference)
        if level is not None:
            return level, None, f"{level:g} (--reference)"
        return None, options.reference, f"topic {options.reference}"
    if REFERENCE_TOPIC in bag.topics and bag.topics[REFERENCE_TOPIC].count:
        return None, REFERENCE_TOPIC, f"topic {REFERENCE_TOPIC}"
    level = _parse_float(bag.custom_data.get("surge_sil.reference"))
    if level is not None:
        return level, None, f"{level:g} (recorded surge_sil.reference)"
    raise MissingTopicError(
        f"{bag.path}: no reference: no topic {REFERENCE_TOPIC} and no numeric surge_sil.reference metadata; "
        f"give --reference VALUE or --reference TOPIC (the bag has: {bag.describe_topics()})"
    )


def analyze_bag(path: Path | str, options: AnalysisOptions) -> Run:
    """Read one bag and compute its metrics over the evaluation window."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        bag = open_bag(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, TruncatedBagWarning)]
    speed_topic = _speed_topic(bag, options)
    command_topic = options.command_topic or COMMAND_TOPIC
    level, reference_topic, reference_source = _reference_plan(bag, options)
    requests: dict[str, tuple[str, str | None]] = {
        "y": (speed_topic, options.speed_field),
        "u": (command_topic, options.command_field),
    }
    if reference_topic is not None:
        requests["r"] = (reference_topic, None)
    if (
        DISTURBANCE_TOPIC in bag.topics
        and bag.topics[DISTURBANCE_TOPIC].count
        and command_topic != DISTURBANCE_TOPIC
    ):
        requests["d"] = (DISTURBANCE_TOPIC, None)
    for key in ("y", "u"):  # check both topics before reading anything, so one message names both gaps
        bag.require_topic(requests[key][0])
    series = bag.series(requests)
    speed = series["y"]
    if speed.stamps_ns.size < 2:
        raise AnalysisError(f"{bag.path}: topic '{speed_topic}' has fewer than 2 messages")
    t, resampled = _uniform_grid(speed.stamps_ns)
    grid_ns = speed.stamps_ns if not resampled else speed.stamps_ns[0] + np.round(t * 1e9).astype(np.int64)
    y = (
        speed.values
        if not resampled
        else np.interp(t, (speed.stamps_ns - speed.stamps_ns[0]) / 1e9, speed.values)
    )
    u = _hold(series["u"], grid_ns)
    r = (
        _hold(series["r"], grid_ns, before=float(series["r"].values[0]))
        if "r" in series
        else np.full(t.size, level)
    )
    d = _hold(series["d"], grid_ns) if "d" in series else None
    dt = float(t[1] - t[0])
    step_time = options.step_time
    if not 0 <= step_time < t[-1]:
        raise AnalysisError(f"{bag.path}: --step-time {step_time:g} s is outside the run (0 to {t[-1]:g} s)")
    recorded_window = _parse_float(bag.custom_data.get("surge_sil.window"))
    window = options.window if options.window is not None else recorded_window
    available = float(t[-1] - step_time)
    if window is None:
        window = available
    elif window <= 0:
        raise AnalysisError(f"--window must be positive, got {window:g}")
    elif window > available + dt / 2:
        if bag.truncation is None and options.window is not None:
            raise AnalysisError(
                f"{bag.path}: window {window:g} s ends after the run ({available:g} s after the step)"
            )
        notes.append(
            f"{bag.path}: window {window:g} s is longer than the recorded {available:g} s; "
            f"using {available:g} s"
        )
        window = available
    metrics = compute_metrics(t, y, u, r, window, step_time=step_time)
    scenario = bag.custom_data.get("surge_sil.scenario") or FALLBACK_SCENARIO
    label = bag.custom_data.get("surge_sil.controller") or bag.name
    if resampled:
        notes.append(f"{bag.path}: '{speed_topic}' is not uniformly sampled; resampled to dt = {dt:g} s")
    return Run(
        path=bag.path,
        scenario=scenario,
        label=label,
        custom_data=dict(bag.custom_data),
        t=t,
        y=y,
        u=u,
        r=r,
        d=d,
        dt=dt,
        window=window,
        step_time=step_time,
        speed_topic=speed_topic,
        command_topic=command_topic,
        reference_source=reference_source,
        metrics={k: float(metrics[k]) for k in METRIC_KEYS},
        resampled=resampled,
        warnings=notes,
    )


def analyze_bags(paths: Sequence[Path | str], options: AnalysisOptions) -> list[Run]:
    """Analyse every bag; rows with the same scenario and label get their bag name appended."""
    runs = [analyze_bag(path, options) for path in paths]
    seen: dict[tuple[str, str], int] = {}
    for run in runs:
        seen[(run.scenario, run.label)] = seen.get((run.scenario, run.label), 0) + 1
    for run in runs:
        if seen[(run.scenario, run.label)] > 1:
            run.label = f"{run.label} ({run.path.name})"
    return sorted(runs, key=_study_order(runs))


def _study_order(runs: Sequence[Run]):
    """Sort key: scenarios as first given; in each, presets in the study's order, then the rest as given."""
    from surge_sil.core.config import load_config
    from surge_sil.core.errors import ConfigError

    try:
        presets = list(load_config().controllers)
    except ConfigError:
        presets = []
    scenarios = list(dict.fromkeys(run.scenario for run in runs))
    given = {id(run): index for index, run in enumerate(runs)}

    def key(run: Run) -> tuple[int, int, int]:
        controller = run.custom_data.get("surge_sil.controller", "")
        rank = presets.index(controller) if controller in presets else len(presets)
        return scenarios.index(run.scenario), rank, given[id(run)]

    return key


def results_table(runs: Sequence[Run]) -> dict[str, dict[str, dict[str, float]]]:
    """``{scenario: {label: metrics}}``, the JSON shape of ``simulate``."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for run in runs:
        table.setdefault(run.scenario, {})[run.label] = dict(run.metrics)
    return table


def best_entries(table: dict[str, dict[str, dict[str, float]]]) -> dict[str, dict[str, set[str]]]:
    """Per scenario and metric, the labels with the lowest (best) value; ties are all best."""
    best: dict[str, dict[str, set[str]]] = {}
    for scenario, rows in table.items():
        best[scenario] = {}
        if len(rows) < 2:
            continue
        for key in METRIC_KEYS:
            values = {label: m[key] for label, m in rows.items() if key in m and math.isfinite(m[key])}
            if not values:
                continue
            lowest = min(values.values())
            tolerance = 1e-12 * max(1.0, abs(lowest))
            best[scenario][key] = {label for label, v in values.items() if v - lowest <= tolerance}
    return best

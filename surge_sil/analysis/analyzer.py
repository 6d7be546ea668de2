"""Metrics of recorded runs: pick the speed, command and reference series from a bag, align them, score them.

The metrics themselves are the core's (``surge_sil.core.metrics.compute_metrics``); this module only
turns a bag (SIL or foreign: TwistStamped, WrenchStamped, Odometry, Float64) into the uniform-grid
arrays they need, and labels each run by its recorded scenario/controller metadata.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from surge_sil.analysis.outputs import OutputExistsError  # noqa: F401 - re-exported
from surge_sil.analysis.timing import GAP_FACTOR, GAP_MODES, Gap, Timed, TimingError, clean
from surge_sil.bags.reader import Bag, MissingTopicError, open_bag_with_notes
from surge_sil.core.errors import MetricsError, SurgeSilError
from surge_sil.core.metrics import METRIC_KEYS, compute_metrics
from surge_sil.errors import ExitCode
from surge_sil.interface import (
    TOPIC_DISTURBANCE,
    TOPIC_MEASURED_SPEED,
    TOPIC_REFERENCE,
    TOPIC_THRUST_CMD,
    TOPIC_TRUE_SPEED,
    RunMetadata,
)
from surge_sil.interface.metadata import parse_number
from surge_sil.interface.ranges import out_of_range

#: The metrics of the command alone: unknown when its stamps do not cover the window's start.
COMMAND_METRICS = ("u2", "du2")

__all__ = [
    "AnalysisError",
    "AnalysisOptions",
    "Run",
    "analyze_bag",
    "analyze_bags",
    "best_entries",
    "mixed_source_note",
    "results_table",
]

FALLBACK_SCENARIO = "bag"
_UNIFORM_RTOL = 1e-6


class AnalysisError(SurgeSilError):
    """A bag's signals cannot be analysed as asked (no reference level, window outside the run, ...)."""

    exit_code = ExitCode.USAGE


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
    gaps: str = "refuse"  # metrics across a gap: refused, or computed as in timing.GAP_MODES
    damaged: str = "refuse"  # a damaged chunk: refused (exit 9), or skipped and reported


@dataclass
class Run:
    """One analysed bag: aligned signals on a uniform grid, its metadata, metrics and any warnings."""

    path: Path
    scenario: str
    label: str
    custom_data: dict[str, str]
    metadata: RunMetadata  # the run metadata the bag recorded (every field None for a foreign bag)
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
    integrity: str = ""  # what the reader verified (chunk and data-section CRCs, damage)
    gaps: str = "none"  # how gaps in the window were filled: none (there were none) or the --gaps mode

    @property
    def source(self) -> str:
        """The kind of run the bag holds: this bench's, in its recorded mode (its clock), or a foreign one."""
        if self.metadata == RunMetadata():
            return "not a surge_sil run (no surge_sil metadata; e.g. a real vehicle)"
        return f"surge_sil run, mode {self.metadata.mode or 'not recorded'}"


def _hold(stamps_ns: np.ndarray, values: np.ndarray, grid_ns: np.ndarray, before: float = 0.0) -> np.ndarray:
    """Values at ``grid_ns``: exact where stamps match, else the last value at or before (zero-order hold)."""
    if stamps_ns.shape == grid_ns.shape and np.array_equal(stamps_ns, grid_ns):
        return values
    index = np.searchsorted(stamps_ns, grid_ns, side="right") - 1
    return np.where(index >= 0, values[np.maximum(index, 0)], before)


def _speed_topic(bag: Bag, options: AnalysisOptions) -> str:
    if options.speed_topic:
        return options.speed_topic
    if options.error not in ("true", "measured"):
        raise AnalysisError(f"--error must be 'true' or 'measured', got '{options.error}'")
    return TOPIC_TRUE_SPEED if options.error == "true" else TOPIC_MEASURED_SPEED


def _reference_plan(
    bag: Bag, recorded: RunMetadata, options: AnalysisOptions
) -> tuple[float | None, str | None, str]:
    """(constant level or None, reference topic or None, description for the report)."""
    if options.reference is not None:
        level = parse_number(options.reference)
        if level is not None:
            return level, None, f"{level:g} (--reference)"
        return None, options.reference, f"topic {options.reference}"
    if TOPIC_REFERENCE in bag.topics and bag.topics[TOPIC_REFERENCE].count:
        return None, TOPIC_REFERENCE, f"topic {TOPIC_REFERENCE}"
    level = recorded.reference_level
    key = RunMetadata.key("reference")
    if level is not None:
        return level, None, f"{level:g} (recorded {key})"
    raise MissingTopicError(
        f"{bag.path}: no reference: no topic {TOPIC_REFERENCE} and no numeric {key} metadata; "
        f"give --reference VALUE or --reference TOPIC (the bag has: {bag.describe_topics()})"
    )


def _grid(speed: Timed, step_time: float, limit: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """(t [s since the first stamp], grid stamps [ns], resampled): a uniform grid with a sample at the step.

    A recorded grid that is uniform and has a sample at ``step_time`` is kept as it is (no resampling).
    """
    origin = int(speed.stamps_ns[0])
    t = (speed.stamps_ns - origin) / 1e9
    dt = speed.period_ns / 1e9
    steps = np.diff(t)
    on_grid = abs(step_time / dt - round(step_time / dt)) < 1e-6
    if on_grid and np.allclose(steps, steps.mean(), rtol=_UNIFORM_RTOL, atol=1e-12):
        return t, speed.stamps_ns, False
    first = -int(np.floor(step_time / dt + 1e-9))
    last = int(np.floor((t[-1] - step_time) / dt + 1e-9))
    if last - first + 1 > limit:
        raise TimingError(
            f"resampling to dt = {dt:g} s would need {last - first + 1} samples for {speed.stamps_ns.size} "
            f"messages (the stamps span {t[-1]:g} s)"
        )
    grid = step_time + dt * np.arange(first, last + 1)
    return grid, origin + np.round(grid * 1e9).astype(np.int64), True


def _in_gaps(grid_ns: np.ndarray, gaps: list[Gap]) -> np.ndarray:
    inside = np.zeros(grid_ns.size, dtype=bool)
    for gap in gaps:
        inside |= (grid_ns > gap.start_ns) & (grid_ns < gap.start_ns + gap.length_ns)
    return inside


def _window(
    bag: Bag, recorded: RunMetadata, options: AnalysisOptions, t_end: float, dt: float, notes: list[str]
) -> float:
    """The evaluation window: --window, else the recorded surge_sil.window, else the rest of the run."""
    step_time = options.step_time
    if not 0 <= step_time < t_end:
        raise AnalysisError(f"{bag.path}: --step-time {step_time:g} s is outside the run (0 to {t_end:g} s)")
    available = float(t_end - step_time)
    if options.window is not None:
        window = options.window
        if reason := out_of_range("--window", window, (0.0, math.inf), above_low=True, unit=" s"):
            raise AnalysisError(reason)
    else:
        text = recorded.window
        window = parse_number(text)
        if text is not None and (window is None or window <= 0):
            raise AnalysisError(
                f"{bag.path}: the recorded {RunMetadata.key('window')} '{text[:40]}' is not a positive "
                "number; give --window T"
            )
    if window is None:
        return available
    if window > available + dt / 2:
        if bag.truncation is None and options.window is not None:
            raise AnalysisError(
                f"{bag.path}: window {window:g} s ends after the run ({available:g} s after the step)"
            )
        notes.append(
            f"{bag.path}: window {window:g} s is longer than the recorded {available:g} s; "
            f"using {available:g} s"
        )
        return available
    return window


def _describe_gaps(gaps: list[Gap], topic: str, origin: int, step_time: float) -> str:
    shown = "; ".join(
        f"{g.length_ns / 1e9:.3f} s from t = {(g.start_ns - origin) / 1e9:.3f} s" for g in gaps[:3]
    )
    more = f" and {len(gaps) - 3} more" if len(gaps) > 3 else ""
    return f"'{topic}' has {len(gaps)} gap(s) in the evaluation window ({shown}{more}; t from its start)"


def _uncovered(
    bag: Bag, recorded: RunMetadata, topic: str, item: Timed, window_ns: tuple[int, int], origin: int
) -> tuple[Gap | None, str | None, str | None]:
    """(the end of the window ``item`` does not reach, as a gap; why its values are unknown; a note).

    Missing for longer than a gap (``GAP_FACTOR`` periods) counts. Before its first message there is
    nothing to hold, so with a late start, or stamps on another clock than the speed's (a controller
    stamping the wall clock beside a sim-time plant), the command's metrics are not computed at all;
    except a late start in a real-time SIL bag, whose plant applied 0 N until the first command came.
    """
    limit = GAP_FACTOR * item.period_ns
    first, last = int(item.stamps_ns[0]), int(item.stamps_ns[-1])

    def seconds(ns: int) -> str:
        return f"t = {(ns - origin) / 1e9:.3f} s"

    if first >= window_ns[1] or last <= window_ns[0]:
        unknown = (
            f"{bag.path}: '{topic}' ({seconds(first)} to {seconds(last)}) does not overlap the evaluation "
            f"window ({seconds(window_ns[0])} to {seconds(window_ns[1])}, t from the speed's start; are its "
            f"stamps on another clock?): {', '.join(COMMAND_METRICS)} not computed"
        )
        return None, unknown, None
    note = None
    if first - window_ns[0] > limit and recorded.mode == "realtime":  # its plant held 0 N until then
        note = (
            f"{bag.path}: '{topic}' starts {(first - window_ns[0]) / 1e9:.3f} s after the evaluation window: "
            "0 N before its first message, as this real-time run's plant applied"
        )
    elif first - window_ns[0] > limit:
        unknown = (
            f"{bag.path}: '{topic}' starts {(first - window_ns[0]) / 1e9:.3f} s after the evaluation window "
            f"(first message at {seconds(first)}, t from the speed's start): its values before are unknown, "
            f"so {', '.join(COMMAND_METRICS)} are not computed"
        )
        return None, unknown, None
    return (Gap(last, window_ns[1] - last) if window_ns[1] - last > limit else None), None, note


def _integrity_notes(bag: Bag, used: set[str]) -> list[str]:
    """What the integrity checks found, one line each (damage skipped, shortfalls against declared counts)."""
    notes = [f"{damage.describe(bag.path)}: skipped (--damaged skip)" for damage in bag.integrity.damage]
    for topic, (count, declared) in bag.integrity.shortfalls().items():
        if topic in used:
            lost = (
                f"{declared - count} missing"
                if count < declared
                else f"{count - declared} more than declared"
            )
            notes.append(
                f"{bag.path}: '{topic}': read {count} of the {declared} messages the bag declares ({lost})"
            )
    return notes


def analyze_bag(path: Path | str, options: AnalysisOptions) -> Run:
    """Read one bag and compute its metrics over the evaluation window; every error names the bag."""
    try:
        return _analyze_bag(path, options)
    except MetricsError as error:
        raise AnalysisError(f"{path}: {error}") from None
    except TimingError as error:
        if str(path) in str(error):
            raise
        raise TimingError(f"{path}: {error}") from None


def _analyze_bag(path: Path | str, options: AnalysisOptions) -> Run:
    if options.gaps not in GAP_MODES:
        raise AnalysisError(f"--gaps must be one of {', '.join(GAP_MODES)}, got '{options.gaps}'")
    if not (math.isfinite(options.step_time) and options.step_time >= 0):  # the grid divides by it
        raise AnalysisError(f"--step-time must be a finite number of seconds >= 0, got {options.step_time:g}")
    bag, notes = open_bag_with_notes(path, damaged=options.damaged)
    recorded = RunMetadata.from_custom_data(bag.custom_data)
    speed_topic = _speed_topic(bag, options)
    command_topic = options.command_topic or TOPIC_THRUST_CMD
    level, reference_topic, reference_source = _reference_plan(bag, recorded, options)
    requests: dict[str, tuple[str, str | None]] = {
        "y": (speed_topic, options.speed_field),
        "u": (command_topic, options.command_field),
    }
    if reference_topic is not None:
        requests["r"] = (reference_topic, None)
    if (
        TOPIC_DISTURBANCE in bag.topics
        and bag.topics[TOPIC_DISTURBANCE].count
        and command_topic != TOPIC_DISTURBANCE
    ):
        requests["d"] = (TOPIC_DISTURBANCE, None)
    for key in ("y", "u"):  # check both topics before reading anything, so one message names both gaps
        bag.require_topic(requests[key][0])
    series = bag.series(requests)
    notes += _integrity_notes(bag, {topic for topic, _ in requests.values()})
    if series["y"].stamps_ns.size < 2:
        raise AnalysisError(f"{bag.path}: topic '{speed_topic}' has fewer than 2 messages")
    timed: dict[str, Timed] = {}
    for key, signal in series.items():
        name = f"{bag.path}: '{signal.topic}'"
        if key == "r" and signal.stamps_ns.size == 1:  # published once (latched): a level, held
            timed[key] = Timed(signal.stamps_ns, signal.values, 0.0)
            notes.append(f"{name}: one message (latched); its value {signal.values[0]:g} is held throughout")
            continue
        try:
            timed[key] = clean(signal.stamps_ns, signal.values, name)
        except TimingError as error:
            if key != "d":
                raise
            notes.append(f"{error}: the disturbance is left out (no metric uses it; it is only plotted)")
    for key in timed:
        notes += timed[key].findings
    speed, command = timed["y"], timed["u"]
    origin = int(speed.stamps_ns[0])
    step_time = options.step_time
    t, grid_ns, resampled = _grid(speed, step_time, limit=4 * speed.stamps_ns.size + 1000)
    dt = float(t[1] - t[0])
    window = _window(bag, recorded, options, float(t[-1]), dt, notes)
    window_ns = (origin + round(step_time * 1e9), origin + round((step_time + window) * 1e9))
    across = {
        topic: [g for g in item.gaps if g.start_ns < window_ns[1] and g.start_ns + g.length_ns > window_ns[0]]
        for topic, item in ((speed_topic, speed), (command_topic, command))
    }
    tail, unknown, note = _uncovered(bag, recorded, command_topic, command, window_ns, origin)
    if tail is not None:
        across[command_topic].append(tail)
    if note is not None:
        notes.append(note)
    if unknown is not None:
        notes.append(unknown)
        across[command_topic] = []  # no value of it is used
    across = {topic: gaps for topic, gaps in across.items() if gaps}
    for topic, item in ((speed_topic, speed), (command_topic, command)):
        outside = [g for g in item.gaps if g not in across.get(topic, [])]
        if outside:
            notes.append(
                f"{bag.path}: '{topic}' has {len(outside)} gap(s) outside the evaluation window (ignored)"
            )
    if across and options.gaps == "refuse":
        described = "; ".join(_describe_gaps(g, topic, origin, step_time) for topic, g in across.items())
        raise TimingError(
            f"{bag.path}: {described}: metrics across a gap would be invented; "
            "choose how to fill it with --gaps interpolate|hold|split"
        )
    if across and options.gaps == "split":
        first = min(g.start_ns for gaps in across.values() for g in gaps)
        cut = max((first - origin) / 1e9 - step_time, 0.0)
        if cut < 2 * dt:
            raise TimingError(f"{bag.path}: --gaps split: the first gap starts at the step; nothing to score")
        notes.append(
            f"{bag.path}: --gaps split: window cut from {window:g} s to {cut:g} s at the first gap "
            f"(t = {(first - origin) / 1e9:.3f} s)"
        )
        window = cut
    relative = (speed.stamps_ns - origin) / 1e9
    y = speed.values if not resampled else np.interp(t, relative, speed.values)
    inside = _in_gaps(grid_ns, speed.gaps)
    if across and options.gaps == "hold":
        y = np.where(inside, _hold(speed.stamps_ns, speed.values, grid_ns), y)
    if across and options.gaps in ("interpolate", "hold"):
        how = "linear interpolation" if options.gaps == "interpolate" else "holding the last value"
        for topic, gaps in across.items():
            filled = sum(g.length_ns for g in gaps) / 1e9
            kind = "speed" if topic == speed_topic else "command (always held)"
            notes.append(
                f"{bag.path}: --gaps {options.gaps}: {filled:.3f} s of {kind} '{topic}' "
                f"in {len(gaps)} gap(s) "
                f"filled by {how if topic == speed_topic else 'holding the last value'} "
                f"({int(inside.sum()) if topic == speed_topic else 'n/a'} grid samples invented)"
            )
    u = _hold(command.stamps_ns, command.values, grid_ns) if unknown is None else np.full(t.size, np.nan)
    r = (
        _hold(timed["r"].stamps_ns, timed["r"].values, grid_ns, before=float(timed["r"].values[0]))
        if "r" in timed
        else np.full(t.size, level)
    )
    d = _hold(timed["d"].stamps_ns, timed["d"].values, grid_ns) if "d" in timed else None
    checked = {speed_topic: y} if unknown is not None else {speed_topic: y, command_topic: u}
    if reference_topic is not None:
        checked[reference_topic] = r
    _require_finite(bag, t, step_time, window, checked)
    with np.errstate(over="ignore", invalid="ignore"):  # a sum past float64's range: inf, said in a note
        metrics = compute_metrics(t, y, np.zeros(t.size) if unknown else u, r, window, step_time=step_time)
    if unknown is not None:  # the speed's metrics stand; the command's are unknown, not 0
        metrics = {**metrics, **dict.fromkeys(COMMAND_METRICS, math.nan)}
    overflowed = [  # sums of finite signals past float64's range (rise_s alone is NaN by rule: never risen)
        key
        for key in METRIC_KEYS
        if key != "rise_s" and not math.isfinite(metrics[key]) and not (unknown and key in COMMAND_METRICS)
    ]
    if overflowed:
        metrics = {**metrics, **dict.fromkeys(overflowed, math.inf)}
        peaks = ", ".join(
            f"|{topic}| up to {np.abs(values[np.isfinite(values)]).max():.3g}"
            for topic, values in checked.items()
        )
        notes.append(f"{bag.path}: {', '.join(overflowed)} exceed the float64 range ({peaks}): shown as inf")
    scenario = recorded.scenario or FALLBACK_SCENARIO
    label = recorded.controller or bag.name
    if resampled:
        notes.append(
            f"{bag.path}: '{speed_topic}' resampled to a uniform grid, dt = {dt:g} s, with a sample "
            "at the step"
        )
    return Run(
        path=bag.path,
        scenario=scenario,
        label=label,
        custom_data=dict(bag.custom_data),
        metadata=recorded,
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
        integrity=bag.integrity.summary(),
        gaps=options.gaps if across else "none",
    )


def _require_finite(bag: Bag, t: np.ndarray, step_time: float, window: float, signals: dict) -> None:
    """Refuse NaN/inf in the evaluation window, saying where, before the metrics see them."""
    shown = (t >= step_time - 1e-9) & (t <= step_time + window + 1e-9)
    for topic, values in signals.items():
        bad = ~np.isfinite(values) & shown
        if bad.any():
            raise AnalysisError(
                f"{bag.path}: '{topic}' has {int(bad.sum())} NaN/inf value(s) in the evaluation window "
                f"(first at t = {t[np.argmax(bad)]:.3f} s)"
            )


def analyze_bags(paths: Sequence[Path | str], options: AnalysisOptions) -> list[Run]:
    """Analyse every bag, one row each: rows with the same scenario and label get their bag's path appended.

    The path is cut to its last parts that tell the rows apart (``mrc (before/mrc)``); a bag given twice
    is refused before any work, as is a row that still could not be told apart.
    """
    given: dict[str, int] = {}
    for index, path in enumerate(paths):
        same = given.setdefault(os.path.realpath(path), index)  # never raises, even on a symlink loop
        if same != index:
            raise AnalysisError(f"{path}: the same bag as {paths[same]}, given twice; give each bag once")
    runs = [analyze_bag(path, options) for path in paths]
    groups: dict[tuple[str, str], list[Run]] = {}
    for run in runs:
        groups.setdefault((run.scenario, run.label), []).append(run)
    for group in (group for group in groups.values() if len(group) > 1):
        parts = [Path(os.path.abspath(run.path)).parts for run in group]
        depth, longest = 1, max(map(len, parts))
        while depth < longest and len({p[-depth:] for p in parts}) < len(parts):
            depth += 1
        for run, part in zip(group, parts, strict=True):
            run.label = f"{run.label} ({'/'.join(part[-depth:])})"
    rows: dict[tuple[str, str], Run] = {}
    for run in runs:
        other = rows.setdefault((run.scenario, run.label), run)
        if other is not run:
            raise AnalysisError(
                f"{run.path}: its row '{run.label}' ({run.scenario}) is also the label of {other.path}; "
                "they cannot be told apart in the table"
            )
    return sorted(runs, key=_study_order(runs))


@cache
def _preset_order() -> tuple[str, ...]:
    """The study's presets in order (the configuration is read once per process)."""
    from surge_sil.core.config import load_config
    from surge_sil.core.errors import ConfigError

    try:
        return tuple(load_config().controllers)
    except ConfigError:
        return ()


def _study_order(runs: Sequence[Run]):
    """Sort key: scenarios as first given; in each, presets in the study's order, then the rest as given."""
    presets = list(_preset_order())
    scenarios = list(dict.fromkeys(run.scenario for run in runs))
    given = {id(run): index for index, run in enumerate(runs)}

    def key(run: Run) -> tuple[int, int, int]:
        controller = run.metadata.controller or ""
        rank = presets.index(controller) if controller in presets else len(presets)
        return scenarios.index(run.scenario), rank, given[id(run)]

    return key


def results_table(runs: Sequence[Run]) -> dict[str, dict[str, dict[str, float]]]:
    """``{scenario: {label: metrics}}``, the JSON shape of ``simulate``."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for run in runs:
        table.setdefault(run.scenario, {})[run.label] = dict(run.metrics)
    return table


def mixed_source_note(runs: Sequence[Run]) -> str | None:
    """A line saying which rows come from which kind of source when they differ (None when all agree).

    It holds labels and modes read from the bags: escape it for the output it goes into.
    """
    labels: dict[str, list[str]] = {}
    for run in runs:
        labels.setdefault(run.source, []).append(run.label)
    if len(labels) < 2:
        return None
    sources = "; ".join(f"{', '.join(rows)}: {source}" for source, rows in labels.items())
    return f"the rows come from different kinds of source, whose clocks and timing may differ: {sources}"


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

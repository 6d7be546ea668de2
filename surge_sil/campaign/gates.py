"""Gates: thresholds (``overshoot_pct<=5``, ``mean:rms<0.2``), a baseline with tolerances, determinism.

Every SPEC §5 metric is lower-is-better, so "worse than the baseline" is ``new > base·(1 + tol)``
(plus 1e-12 of slack, so that equal numbers never fail). Each failure is one line naming the run (or the
mean of a scenario × controller), the value, the limit and the gate that set it.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from surge_sil.campaign.model import CampaignError, Plan, RunResult
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.formatting import format_number

__all__ = [
    "COMPARABLE_PLAN",
    "Failure",
    "Threshold",
    "baseline_failures",
    "parse_threshold",
    "refuse_incomparable",
    "run_failures",
    "threshold_failures",
]

_OPERATORS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "<": operator.lt,
    ">": operator.gt,
}
_THRESHOLD = re.compile(r"^\s*(mean:)?\s*([a-z0-9_]+)\s*(<=|>=|<|>)\s*([-+0-9.eE]+|[-+]?inf)\s*$")
_SLACK = 1e-12
#: The plan fields a --baseline must share with the campaign for its metrics to be comparable: the runs'
#: duration (which also bounds the metrics window) and their mode (lockstep or real time).
COMPARABLE_PLAN = ("duration", "mode")


@dataclass(frozen=True)
class Failure:
    """One failed gate: its junit case (``scenario/controller/seed<k>`` or ``…/mean``) and why."""

    case: str
    message: str

    def line(self) -> str:
        """The one line printed for it."""
        return f"FAIL {self.case}: {self.message}"


@dataclass(frozen=True)
class Threshold:
    """``metric OP value``, on each run or (``on_mean``) on the mean over seeds."""

    metric: str
    op: str
    value: float
    on_mean: bool
    text: str

    def holds(self, actual: float) -> bool:
        """Whether ``actual`` passes (NaN never does)."""
        return not math.isnan(actual) and _OPERATORS[self.op](actual, self.value)


def parse_threshold(text: str) -> Threshold:
    """``[mean:]metric OP number`` with OP one of <=, <, >=, >."""
    match = _THRESHOLD.match(text)
    if not match:
        raise CampaignError(f"--require '{text}': expected [mean:]METRIC OP NUMBER, e.g. 'overshoot_pct<=5'")
    prefix, metric, op, number = match.groups()
    if metric not in METRIC_KEYS:
        raise CampaignError(f"--require '{text}': unknown metric '{metric}'; valid: {', '.join(METRIC_KEYS)}")
    try:
        value = float(number)
    except ValueError:
        raise CampaignError(f"--require '{text}': '{number}' is not a number") from None
    if not math.isfinite(value):  # 'rise_s<=inf' looked like a gate and passed every run
        raise CampaignError(
            f"--require '{text}': the limit must be a finite number, got {value:g} (a gate at ±inf holds "
            "for every value or for none)"
        )
    return Threshold(metric, op, value, bool(prefix), text.strip())


def mean_case(scenario: str, label: str) -> str:
    """The junit case of a scenario × controller's mean over seeds."""
    return f"{scenario}/{label}/mean"


def run_failures(results: Sequence[RunResult]) -> list[Failure]:
    """Runs that did not complete, and runs whose bag differs from ``simulate --mode sampled``."""
    failures = []
    for result in results:
        if result.status == "failed":
            last = result.attempts[-1] if result.attempts else "failed"
            failures.append(
                Failure(result.key.name, f"run failed after {len(result.attempts)} attempt(s); {last}")
            )
        elif result.status == "ok" and result.determinism.get("checked") and not result.determinism.get("ok"):
            d = result.determinism
            failures.append(
                Failure(
                    result.key.name,
                    f"graph not deterministic: bag vs simulate --mode sampled differs by "
                    f"{d['max_signal_rel']:.3g} (signals) / {d['max_metric_rel']:.3g} (metrics) "
                    "relative > 1e-9",
                )
            )
    return failures


def threshold_failures(
    thresholds: Sequence[Threshold],
    results: Sequence[RunResult],
    summary: Mapping[str, Mapping[str, Mapping[str, Mapping[str, float]]]],
) -> list[Failure]:
    """Each threshold on each completed run, and each ``mean:`` threshold on each summary row."""
    failures = []
    for threshold in thresholds:
        if threshold.on_mean:
            for scenario, rows in summary.items():
                for label, metrics in rows.items():
                    actual = metrics[threshold.metric]["mean"]
                    if not threshold.holds(actual):
                        failures.append(
                            Failure(
                                mean_case(scenario, label),
                                f"mean {threshold.metric} = {format_number(actual)} fails "
                                f"{threshold.op} {threshold.value:g} (--require '{threshold.text}')",
                            )
                        )
            continue
        for result in results:
            if result.status != "ok":
                continue
            actual = result.metrics[threshold.metric]
            if not threshold.holds(actual):
                failures.append(
                    Failure(
                        result.key.name,
                        f"{threshold.metric} = {format_number(actual)} fails "
                        f"{threshold.op} {threshold.value:g} "
                        f"(--require '{threshold.text}')",
                    )
                )
    return failures


def _worse(new: float, base: float, tolerance: float) -> bool:
    if math.isnan(new) or math.isnan(base):
        return math.isnan(new) and not math.isnan(base)
    return new > base + tolerance * abs(base) + _SLACK * max(1.0, abs(base))


def _change(new: float, base: float) -> str:
    return f"{(new - base) / abs(base) * 100:+.2f} %" if base else f"{new - base:+.4g}"


def _plan_value(value: Any) -> str:
    return "each scenario's own" if value is None else str(value)


def refuse_incomparable(baseline: Mapping[str, Any], plan: Plan, source: str) -> None:
    """Refuse a baseline (a campaign.json) whose plan differs from ``plan`` in a COMPARABLE_PLAN field."""
    for name in COMPARABLE_PLAN:
        theirs, ours = baseline["plan"][name], getattr(plan, name)
        if theirs != ours:
            raise CampaignError(
                f"--baseline {source}: it was run with {name} {_plan_value(theirs)}, this campaign with "
                f"{_plan_value(ours)}: their metrics are not comparable; give a baseline of the same {name}"
            )


def baseline_failures(
    baseline: Mapping[str, Any],
    results: Sequence[RunResult],
    summary: Mapping[str, Mapping[str, Mapping[str, Mapping[str, float]]]],
    tolerances: Mapping[str, float],
    default_tolerance: float,
    source: str,
) -> tuple[list[Failure], list[str]]:
    """Runs and means worse than ``baseline`` (a campaign.json) beyond tolerance; notes on cells it lacks."""
    base_runs = {
        (r["scenario"], r["controller"], r["seed"]): r["metrics"] for r in baseline["runs"] if r["metrics"]
    }
    failures: list[Failure] = []
    notes: list[str] = []
    for result in results:
        if result.status != "ok":
            continue
        key = result.key
        base = base_runs.get((key.scenario, key.label, key.seed))
        if base is None:
            notes.append(f"{key.name}: not in the baseline {source}")
            continue
        for metric in METRIC_KEYS:
            tolerance = tolerances.get(metric, default_tolerance)
            new, old = result.metrics[metric], float("nan") if base.get(metric) is None else base[metric]
            if _worse(new, old, tolerance):
                failures.append(
                    Failure(
                        key.name,
                        f"{metric} = {format_number(new)} is worse than the baseline {format_number(old)} "
                        f"({_change(new, old)}, tolerance {tolerance * 100:g} %, --baseline {source})",
                    )
                )
    base_summary = baseline["summary"]
    for scenario, rows in summary.items():
        for label, metrics in rows.items():
            base = base_summary.get(scenario, {}).get(label)
            if base is None:
                continue
            for metric in METRIC_KEYS:
                tolerance = tolerances.get(metric, default_tolerance)
                new, old = metrics[metric]["mean"], base[metric]["mean"]
                old = float("nan") if old is None else old
                if _worse(new, old, tolerance):
                    failures.append(
                        Failure(
                            mean_case(scenario, label),
                            f"mean {metric} = {format_number(new)} is worse than the baseline's "
                            f"{format_number(old)} ({_change(new, old)}, tolerance {tolerance * 100:g} %, "
                            f"--baseline {source})",
                        )
                    )
    return failures, notes

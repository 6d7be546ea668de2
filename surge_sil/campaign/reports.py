"""What a campaign leaves in --out: the summary statistics, campaign.json, junit.xml and report.html."""

from __future__ import annotations

import base64
import html
import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from surge_sil import __version__
from surge_sil.campaign.gates import Failure
from surge_sil.campaign.model import Plan, RunResult
from surge_sil.core.metrics import METRIC_KEYS, METRIC_LABELS
from surge_sil.formatting import format_number, to_json

if TYPE_CHECKING:
    from surge_sil.analysis.analyzer import Run

__all__ = [
    "JUNIT_FILE",
    "REPORT_FILE",
    "CampaignRecord",
    "summarize_runs",
    "write_campaign_json",
    "write_junit",
    "write_report",
]

JUNIT_FILE = "junit.xml"
REPORT_FILE = "report.html"
#: Why an interrupted run has no result (its junit error, the report's verdict).
INTERRUPTED_MESSAGE = "interrupted (SIGINT) before it finished; rerun the same command to resume"
#: Seeds per controller drawn in the report's overlaid plots (the table covers every seed).
PLOTTED_SEEDS = 5

Summary = dict[str, dict[str, dict[str, dict[str, float]]]]


def summarize_runs(plan: Plan, results: Sequence[RunResult]) -> Summary:
    """``{scenario: {controller: {metric: {"mean", "std"}}}}`` over completed seeds (sample std, ddof=1)."""
    summary: Summary = {}
    for scenario in plan.scenarios:
        for entry in plan.entries:
            done = [
                r
                for r in results
                if r.status == "ok" and (r.key.scenario, r.key.label) == (scenario, entry.label)
            ]
            row = {}
            for metric in METRIC_KEYS:
                values = np.array([r.metrics[metric] for r in done], dtype=float)
                row[metric] = {
                    "mean": float(values.mean()) if values.size else float("nan"),
                    "std": float(values.std(ddof=1)) if values.size > 1 else 0.0,
                }
            summary.setdefault(scenario, {})[entry.label] = row
    return summary


def _relative(path: Path, start: Path) -> str:
    return os.path.relpath(path, start)


@dataclass(frozen=True)
class CampaignRecord:
    """What campaign.json and report.html are written from: the plan, its runs, their summary and verdict.

    ``interrupted`` is the campaign's own (a Ctrl-C after the last run ended still stopped it: exit 130).
    """

    plan: Plan
    results: Sequence[RunResult]
    summary: Summary
    failures: Sequence[Failure]
    interrupted: bool

    @property
    def passed(self) -> bool:
        """Every gate held and the campaign ran to its end (an interrupted one has not passed)."""
        return not self.failures and not self.interrupted


def write_campaign_json(path: Path, record: CampaignRecord) -> None:
    """Everything needed to gate a later campaign against this one (``--baseline``) and to audit it.

    An interrupted campaign has not passed, whatever its gates say: ``interrupted`` true, ``passed`` false.
    """
    plan, results, summary, failures = record.plan, record.results, record.summary, record.failures
    data = {
        "version": __version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "plan": {
            "scenarios": list(plan.scenarios),
            "controllers": [
                {"name": e.label, "preset": e.preset, "command": list(e.command)} for e in plan.entries
            ],
            "seeds": list(plan.seeds),
            "mode": plan.mode,
            "duration": plan.duration,
            "discretization": plan.discretization,
        },
        "runs": [
            {
                "scenario": r.key.scenario,
                "controller": r.key.label,
                "seed": r.key.seed,
                "name": r.key.name,
                "status": r.status,
                "bag": _relative(r.key.bag(plan.out), plan.out),
                "metrics": r.metrics,
                "determinism": r.determinism,
                "attempts": r.attempts,
                "wall_s": r.wall_s,
                "domain": r.domain,
                "resumed": r.resumed,
            }
            for r in results
        ],
        "summary": summary,
        "failures": [f.line() for f in failures],
        "interrupted": record.interrupted,
        "passed": record.passed,
    }
    path.write_text(to_json(data) + "\n")


def write_junit(
    path: Path,
    plan: Plan,
    results: Sequence[RunResult],
    failures: Sequence[Failure],
    *,
    mean_cases: bool,
) -> None:
    """One test case per run (``scenario/controller/seed<k>``), plus one per mean when mean gates exist.

    A run that failed every retry, or was interrupted (Ctrl-C), is an ``<error>``; one never run is skipped.
    """
    by_case: dict[str, list[Failure]] = {}
    for failure in failures:
        by_case.setdefault(failure.case, []).append(failure)
    suite = ET.Element(
        "testsuite", name="surge-sil campaign", timestamp=datetime.now(UTC).isoformat(timespec="seconds")
    )
    counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    total = 0.0
    for result in results:
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"surge_sil.campaign.{result.key.scenario}.{result.key.label}",
            name=result.key.name,
            time=f"{result.wall_s:.3f}",
        )
        total += result.wall_s
        counts["tests"] += 1
        mine = by_case.get(result.key.name, [])
        if result.status == "failed":
            counts["errors"] += 1
            ET.SubElement(
                case, "error", type="run failed", message=mine[0].message if mine else "failed"
            ).text = "\n".join(result.attempts)
            mine = mine[1:]
        elif result.status == "interrupted":
            counts["errors"] += 1
            ET.SubElement(case, "error", type="interrupted", message=INTERRUPTED_MESSAGE)
        elif result.status == "skipped":
            counts["skipped"] += 1
            ET.SubElement(case, "skipped", message=result.status)
        if mine:
            counts["failures"] += 1
            ET.SubElement(case, "failure", type="gate", message=mine[0].message).text = "\n".join(
                f.line() for f in mine
            )
        details = [f"bag: {_relative(result.key.bag(plan.out), plan.out)}"]
        if result.metrics:
            details.append("metrics: " + json.dumps(result.metrics))
        details += result.attempts
        ET.SubElement(case, "system-out").text = "\n".join(details)
    if mean_cases:
        for scenario in plan.scenarios:
            for entry in plan.entries:
                name = f"{scenario}/{entry.label}/mean"
                case = ET.SubElement(
                    suite, "testcase", classname=f"surge_sil.campaign.{scenario}.{entry.label}", name=name
                )
                case.set("time", "0")
                counts["tests"] += 1
                mine = by_case.get(name, [])
                if mine:
                    counts["failures"] += 1
                    ET.SubElement(case, "failure", type="gate", message=mine[0].message).text = "\n".join(
                        f.line() for f in mine
                    )
    for key, value in counts.items():
        suite.set(key, str(value))
    suite.set("time", f"{total:.3f}")
    root = ET.Element(
        "testsuites",
        name="surge-sil campaign",
        **{k: suite.get(k) for k in ("tests", "failures", "errors", "skipped", "time")},
    )
    root.append(suite)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
th { background: #f2f2f2; }
.fail { color: #a00; } .ok { color: #070; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
"""


def _figures(plan: Plan, results: Sequence[RunResult], scenario: str) -> dict[str, bytes]:
    """Overlaid plots of the scenario's completed runs (up to PLOTTED_SEEDS seeds per controller).

    The bags are read and the figures drawn ``--jobs`` at a time, as the runs were.
    """
    from surge_sil.analysis.plots import make_figures
    from surge_sil.parallel import forked_map

    plotted = []
    for entry in plan.entries:
        done = [
            r
            for r in results
            if r.status == "ok" and (r.key.scenario, r.key.label) == (scenario, entry.label)
        ]
        plotted += [(r.key.bag(plan.out), f"{entry.label} seed{r.key.seed}") for r in done[:PLOTTED_SEEDS]]
    runs = forked_map(_plotted_run, plotted, plan.jobs)
    return make_figures(runs, plan.jobs) if runs else {}


def _plotted_run(bag_and_label: tuple[Path, str]) -> Run:
    """The analysed bag, labelled for the figures' legends."""
    from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag

    bag, label = bag_and_label
    run = analyze_bag(bag, AnalysisOptions())
    run.label = label
    return run


def _summary_table(scenario: str, rows: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    header = "".join(f"<th>{html.escape(METRIC_LABELS.get(k, k))}</th>" for k in METRIC_KEYS)
    body = "".join(
        f"<tr><td>{html.escape(label)}</td>"
        + "".join(f"<td>{html.escape(format_number(metrics[k]))}</td>" for k in METRIC_KEYS)
        + "</tr>"
        for label, metrics in rows.items()
    )
    title = f"<h3>{html.escape(scenario)}: mean ± std over seeds</h3>"
    return f"{title}<table><tr><th>controller</th>{header}</tr>{body}</table>"


def _runs_table(
    plan: Plan, results: Sequence[RunResult], failures: Sequence[Failure], report_dir: Path
) -> str:
    failed_cases = {f.case for f in failures}
    rows = []
    for r in results:
        state = "fail" if r.status != "ok" or r.key.name in failed_cases else "ok"
        determinism = r.determinism
        check = f"{determinism['max_signal_rel']:.2g}" if determinism.get("checked") else "not checked"
        bag = _relative(r.key.bag(plan.out), report_dir)
        rows.append(
            f"<tr><td>{html.escape(r.key.name)}</td><td class='{state}'>{html.escape(r.status)}"
            f"{' (gate failed)' if r.status == 'ok' and state == 'fail' else ''}</td>"
            f"<td>{check}</td><td>{len(r.attempts) + (r.status == 'ok')}</td><td>{r.wall_s:.1f}</td>"
            f"<td><a href='{html.escape(bag)}/'>{html.escape(bag)}</a></td></tr>"
        )
    return (
        "<h2>Runs</h2><table><tr><th>run</th><th>status</th><th>max |bag − sampled| / range</th>"
        "<th>attempts</th><th>wall [s]</th><th>bag</th></tr>" + "".join(rows) + "</table>"
    )


def write_report(path: Path, record: CampaignRecord) -> None:
    """One self-contained page: summary tables, the gates' verdict, plots per scenario, every run's bag."""
    plan, results, summary, failures = record.plan, record.results, record.summary, record.failures
    interrupted = record.interrupted
    unfinished = sum(r.status == "interrupted" for r in results)
    stopped = (
        f"<p class='fail'>Campaign interrupted: {unfinished} of {len(results)} run(s) "
        f"{html.escape(INTERRUPTED_MESSAGE)}.</p>"
    )
    verdict = (stopped if interrupted else "") + (
        "<p class='fail'>"
        + f"{len(failures)} gate failure(s):</p><ul>"
        + "".join(f"<li class='fail'>{html.escape(f.line())}</li>" for f in failures)
        + "</ul>"
        if failures
        else ""
        if interrupted
        else f"<p class='ok'>All gates passed ({len(results)} runs).</p>"
    )
    sections = []
    for scenario, rows in summary.items():
        sections.append(_summary_table(scenario, rows))
        for name, png in _figures(plan, results, scenario).items():
            data = base64.b64encode(png).decode()
            sections.append(
                f"<figure><img alt='{html.escape(scenario)} {name}' "
                f"src='data:image/png;base64,{data}'></figure>"
            )
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>surge-sil campaign</title>"
        f"<style>{_STYLE}</style></head><body><h1>surge-sil campaign</h1>"
        f"<p>{len(plan.entries)} controller(s) × {len(plan.scenarios)} "
        f"scenario(s) × {len(plan.seeds)} seed(s), {html.escape(plan.mode)}; surge_sil {__version__}, "
        f"{datetime.now(UTC).isoformat(timespec='seconds')}</p>{verdict}{''.join(sections)}"
        f"{_runs_table(plan, results, failures, path.parent)}</body></html>"
    )
    path.write_text(page)

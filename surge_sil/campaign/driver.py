"""A whole campaign: validate the plan, skip complete runs, schedule the rest, gate, write the reports."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from surge_sil.campaign.domains import parse_domains
from surge_sil.campaign.gates import (
    Failure,
    baseline_failures,
    parse_threshold,
    refuse_incomparable,
    run_failures,
    threshold_failures,
)
from surge_sil.campaign.matrix import build_jobs, expand_all
from surge_sil.campaign.model import CampaignError, Plan, RunJob, RunResult
from surge_sil.campaign.reports import (
    JUNIT_FILE,
    REPORT_FILE,
    CampaignRecord,
    Summary,
    summarize_runs,
    write_campaign_json,
    write_junit,
    write_report,
)
from surge_sil.campaign.schedule import RunsInterruptedError, run_local, run_on_dask
from surge_sil.campaign.store import (
    CAMPAIGN_FILE,
    RUNS_DIR,
    completed_run,
    read_campaign,
    refuse_foreign_out,
    save_record,
)
from surge_sil.paths import creation_refused

__all__ = ["CampaignOutcome", "run_campaign"]


@dataclass
class CampaignOutcome:
    """What a campaign found: every run's result (matrix order), the summary, the gate failures, the files."""

    plan: Plan
    results: list[RunResult]
    summary: Summary
    failures: list[Failure]
    notes: list[str] = field(default_factory=list)
    interrupted: bool = False
    ran: int = 0

    @property
    def passed(self) -> bool:
        """Every run completed and every gate held."""
        return not self.failures and not self.interrupted

    @property
    def junit(self) -> Path:
        """The junit.xml written."""
        return self.plan.out / JUNIT_FILE

    @property
    def report(self) -> Path:
        """The report.html written."""
        return self.plan.out / REPORT_FILE

    def metrics(self, scenario: str, controller: str, seed: int) -> dict[str, float]:
        """One run's metrics."""
        for result in self.results:
            if (result.key.scenario, result.key.label, result.key.seed) == (scenario, controller, seed):
                return result.metrics
        raise KeyError(f"{scenario}/{controller}/seed{seed}")


def _preload_plots() -> None:
    from surge_sil.analysis.plots import preload

    preload()


def run_campaign(
    plan: Plan,
    *,
    on_start: Callable[[int, int], None] | None = None,
    on_result: Callable[[RunResult], None] | None = None,
) -> CampaignOutcome:
    """Run the plan; ``on_start(total, already_complete)`` and ``on_result`` report progress.

    Raises CampaignError (bad input) before anything runs. Ctrl-C returns an outcome with ``interrupted``
    set after every running attempt has stopped and the reports are written.
    """
    plan = expand_all(plan)
    if plan.jobs < 1:
        raise CampaignError(f"--jobs must be >= 1, got {plan.jobs}")
    thresholds = [parse_threshold(text) for text in plan.require]
    baseline = read_campaign(plan.baseline) if plan.baseline is not None else None
    if baseline is not None:
        refuse_incomparable(baseline, plan, str(plan.baseline))
    domains = parse_domains(plan.domains)
    jobs = build_jobs(plan)
    refuse_foreign_out(plan.out)
    refused = creation_refused(plan.out)
    if refused is not None:
        raise CampaignError(f"--out {plan.out}: {refused}")
    (plan.out / RUNS_DIR).mkdir(exist_ok=True)  # the mark of a campaign's output, before anything else
    done: dict[object, RunResult] = {}
    todo: list[RunJob] = []
    for job in jobs:
        previous = completed_run(plan.out, job)
        if previous is not None:
            done[job.key] = previous
        else:
            todo.append(job)
    slots = min(plan.jobs, len(todo))
    if not plan.scheduler and len(domains) < slots:  # a slot holds its domain for the whole campaign
        raise CampaignError(
            f"--jobs {plan.jobs} runs {slots} graphs at once, each in a ROS domain of its own, but "
            f"--domains {domains} has {len(domains)}: give a range of at least {slots}"
        )
    if on_start is not None:
        on_start(len(jobs), len(done))

    def finished(result: RunResult) -> None:
        if result.status != "interrupted":
            save_record(plan.out, result)
        if on_result is not None:
            on_result(result)

    interrupted = False
    # the report's matplotlib import overlaps the runs instead of coming after the last one
    preloading = threading.Thread(target=_preload_plots, name="surge-sil-plots", daemon=True)
    preloading.start()
    try:
        if plan.scheduler:
            ran = run_on_dask(todo, plan.out, scheduler=plan.scheduler, domains=domains, on_result=finished)
        else:
            ran = run_local(todo, plan.out, parallel=plan.jobs, domains=domains, on_result=finished)
    except RunsInterruptedError as stop:
        ran, interrupted = stop.results, True
    for result in ran:
        done[result.key] = result
    results = [done.get(job.key) or RunResult(job.key, "skipped") for job in jobs]
    summary = summarize_runs(plan, results)
    failures = run_failures(results) + threshold_failures(thresholds, results, summary)
    notes: list[str] = []
    if baseline is not None:
        found, notes = baseline_failures(
            baseline, results, summary, dict(plan.tolerances), plan.default_tolerance, str(plan.baseline)
        )
        failures += found
    order = {job.key.name: index for index, job in enumerate(jobs)}
    failures.sort(key=lambda f: (order.get(f.case, len(order)), f.case))
    mean_cases = baseline is not None or any(t.on_mean for t in thresholds)
    record = CampaignRecord(plan, results, summary, failures, interrupted)
    write_campaign_json(plan.out / CAMPAIGN_FILE, record)
    write_junit(plan.out / JUNIT_FILE, plan, results, failures, mean_cases=mean_cases)
    preloading.join()
    write_report(plan.out / REPORT_FILE, record)
    return CampaignOutcome(plan, results, summary, failures, notes, interrupted, ran=len(ran))

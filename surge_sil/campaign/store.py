"""The --out directory: where each run's bag, record and logs go, and which runs are already complete.

Layout: ``<out>/<scenario>/<controller>/seed<k>/`` is the run's bag (a rosbag2 directory);
``<out>/_runs/<scenario>/<controller>/seed<k>/`` holds its record (``record.json``, written once the run
has succeeded) and each attempt's job, result and node logs; ``<out>/campaign.json``, ``junit.xml`` and
``report.html`` describe the whole campaign. A run is complete, and skipped when the same command is run
again, when its record says ok for the same job and its bag is finalised (metadata.yaml written) with the
declared number of messages on every /surge topic (lockstep).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import yaml

from surge_sil.campaign.files import read_text
from surge_sil.campaign.gates import COMPARABLE_PLAN
from surge_sil.campaign.matrix import MAX_RUNS
from surge_sil.campaign.model import CampaignError, ForeignOutError, RunJob, RunKey, RunResult
from surge_sil.core.config import short_repr
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.safe_yaml import load_yaml, read_regular
from surge_sil.interface import TOPIC_CLOCK, TOPICS

__all__ = [
    "CAMPAIGN_FILE",
    "RUNS_DIR",
    "completed_run",
    "read_campaign",
    "refuse_foreign_out",
    "record_path",
    "run_dir",
    "save_record",
]

RUNS_DIR = "_runs"
CAMPAIGN_FILE = "campaign.json"
#: A campaign.json holds 1-2 KB a run (its metrics, attempts and summary cell): room for MAX_RUNS of them.
MAX_CAMPAIGN_JSON_BYTES = MAX_RUNS * 4096
#: Topics a lockstep bag holds exactly one message per sample of.
SAMPLE_TOPICS = tuple(topic.name for topic in TOPICS if topic.name != TOPIC_CLOCK)


def refuse_foreign_out(out: Path) -> None:
    """Refuse an existing, non-empty ``out`` without ``_runs/``, the first thing a campaign makes there.

    A campaign creates ``_runs/`` before it writes or deletes anything else, so an interrupted first run's
    ``out`` is still resumed; anything else there (a user's files) is never deleted or overwritten.
    """
    if not out.is_dir() or (out / RUNS_DIR).is_dir():
        return
    try:
        names = sorted(path.name for path in out.iterdir())
    except OSError:
        return  # unreadable: creation_refused says why
    if names:
        held = ", ".join(names[:3]) + (", …" if len(names) > 3 else "")
        raise ForeignOutError(
            f"--out {out} exists and is not a campaign's output (it holds {held}, but no {RUNS_DIR}/): "
            "choose a new or empty directory"
        )


def run_dir(out: Path, key: RunKey) -> Path:
    """The run's record and logs directory."""
    return out / RUNS_DIR / key.scenario / key.label / f"seed{key.seed}"


def record_path(out: Path, key: RunKey) -> Path:
    """The run's record: its RunResult as JSON, written once it has succeeded."""
    return run_dir(out, key) / "record.json"


def save_record(out: Path, result: RunResult) -> None:
    """Write a finished run's record (atomically: a half-written record never looks complete)."""
    path = record_path(out, result.key)
    path.parent.mkdir(parents=True, exist_ok=True)
    scratch = path.with_suffix(".tmp")
    scratch.write_text(json.dumps(result.to_json(), indent=1, default=float))
    scratch.replace(path)


def message_counts(bag: Path) -> dict[str, int] | None:
    """Message count per topic from a finalised bag's metadata.yaml; None if it was never finalised."""
    try:
        # an --out may hold anything by the time it is resumed: the same bounds as any bag's metadata
        info = load_yaml(read_regular(bag / "metadata.yaml"))["rosbag2_bagfile_information"]
        return {
            entry["topic_metadata"]["name"]: int(entry["message_count"])
            for entry in info["topics_with_message_count"]
        }
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):  # safe_yaml refuses with ValueErrors
        return None


def bag_complete(bag: Path, job: RunJob) -> bool:
    """Finalised, and (lockstep) one message per sample on every /surge topic."""
    counts = message_counts(bag)
    if counts is None or not any((bag / name).suffix == ".mcap" for name in (p.name for p in bag.iterdir())):
        return False
    return job.mode != "lockstep" or all(counts.get(topic) == job.samples for topic in SAMPLE_TOPICS)


def completed_run(out: Path, job: RunJob) -> RunResult | None:
    """The run's result if it is complete in ``out``; otherwise its leftovers are removed and None returned.

    Raises CampaignError when ``out`` holds this cell from a different job (other parameters): resuming
    would mix two campaigns.
    """
    bag, record = job.key.bag(out), record_path(out, job.key)
    try:
        result = RunResult.from_json(json.loads(record.read_text()))
    except (OSError, ValueError, TypeError, KeyError):
        result = None
    if result is not None and result.status == "ok":
        if result.fingerprint != job.fingerprint:
            raise CampaignError(
                f"{out}: run {job.key.name} there was made with other parameters; "
                "use a new --out (or delete that directory)"
            )
        if bag.is_dir() and bag_complete(bag, job):
            result.resumed = True
            return result
    shutil.rmtree(bag, ignore_errors=True)
    shutil.rmtree(run_dir(out, job.key), ignore_errors=True)
    return None


def read_campaign(directory: Path) -> dict[str, Any]:
    """An earlier campaign's ``campaign.json`` (for --baseline)."""
    path = directory / CAMPAIGN_FILE if directory.is_dir() else directory
    try:
        text = read_text(path, "baseline", MAX_CAMPAIGN_JSON_BYTES)
    except CampaignError as error:
        raise CampaignError(f"{error}; give an earlier --out") from None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as error:
        reason = "nested too deeply" if isinstance(error, RecursionError) else str(error).splitlines()[0]
        raise CampaignError(f"{path}: not a campaign.json ({reason}); give an earlier --out") from None
    if not isinstance(data, dict) or "runs" not in data or "summary" not in data:
        raise CampaignError(f"{path}: not a campaign.json (no runs/summary)")
    why = _malformed_baseline(data)
    if why is not None:
        raise CampaignError(f"{path}: not a campaign.json ({why}); give an earlier --out")
    return data


def _number(value: Any) -> bool:
    """A metric's value as campaign.json writes it: a number, or null for a non-finite one."""
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


def _bad_metrics(metrics: Any, *, means: bool) -> str | None:
    """Why ``metrics`` lacks a number for every metric (``means``: each a {mean, std}); None if it has one."""
    if not isinstance(metrics, dict):
        return f"metrics {short_repr(metrics)} are not a mapping"
    for metric in METRIC_KEYS:
        if metric not in metrics:
            return f"no {metric}"
        value = metrics[metric]
        if means:
            if not isinstance(value, dict) or "mean" not in value:
                return f"{metric} is {short_repr(value)}, not a mean and std"
            value = value["mean"]
        if not _number(value):
            return f"{metric} is {short_repr(value)}, not a number"
    return None


def _malformed_baseline(data: dict[str, Any]) -> str | None:
    """What a --baseline's campaign.json lacks for a comparison (its plan, runs, summary); None when whole."""
    plan = data.get("plan")
    if not isinstance(plan, dict) or not all(key in plan for key in COMPARABLE_PLAN):
        return f"no plan with {' and '.join(COMPARABLE_PLAN)}"
    runs, summary = data["runs"], data["summary"]
    if not isinstance(runs, list):
        return "runs is not a list"
    for index, run in enumerate(runs):
        if not isinstance(run, dict):
            return f"run {index} is not a mapping"
        if not (isinstance(run.get("scenario"), str) and isinstance(run.get("controller"), str)):
            return f"run {index} has no scenario or controller name"
        if not isinstance(run.get("metrics"), dict):
            return f"run {index} has no metrics mapping"
        if not isinstance(run.get("seed"), int) or isinstance(run["seed"], bool):
            return f"run {index}: seed {short_repr(run.get('seed'))} is not a whole number"
        why = _bad_metrics(run["metrics"], means=False) if run["metrics"] else None
        if why is not None:
            return f"run {run.get('name', index)}: {why}"
    if not isinstance(summary, dict) or not all(isinstance(rows, dict) for rows in summary.values()):
        return "summary is not a mapping of scenarios to controllers"
    for scenario, rows in summary.items():
        for label, cell in rows.items():
            why = _bad_metrics(cell, means=True)
            if why is not None:
                return f"summary {scenario}/{label}: {why}"
    return None

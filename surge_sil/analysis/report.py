"""One self-contained HTML page: the metrics table, each run's metadata and bag path, the plots embedded."""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime

from surge_sil import __version__
from surge_sil.analysis.analyzer import Run, best_entries, mixed_source_note, results_table
from surge_sil.core.metrics import METRIC_KEYS, METRIC_LABELS
from surge_sil.formatting import format_number

__all__ = ["FIGURE_CAPTIONS", "build_report"]

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
td.best { font-weight: bold; background: #e6f4e6; }
th { background: #f2f2f2; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""
FIGURE_CAPTIONS = {
    "speed": "Surge speed y(t) of every run against the reference r(t); lower panel: the first seconds.",
    "error": "Absolute tracking error |e(t)| = |r − y|.",
    "command": "Controller output u(t) (the thrust command, without the wave force).",
    "disturbance": "Wave disturbance force d(t) added at the plant input.",
}
#: RunMetadata fields shown for each run, in this order, with their titles.
_METADATA_TITLES = (
    ("controller", "controller"),
    ("controller_params", "controller parameters"),
    ("scenario", "scenario"),
    ("seed", "seed"),
    ("dt", "dt [s]"),
    ("mode", "mode"),
    ("discretization", "discretization"),
    ("reference", "reference"),
    ("window", "window [s]"),
    ("version", "version"),
)


def _metrics_tables(runs: Sequence[Run]) -> str:
    table = results_table(runs)
    best = best_entries(table)
    dt_by_scenario = {run.scenario: run.dt for run in runs}
    parts = []
    for scenario, rows in table.items():
        header = "".join(f"<th>{html.escape(METRIC_LABELS.get(k, k))}</th>" for k in METRIC_KEYS)
        body = []
        for label, metrics in rows.items():
            cells = []
            for key in METRIC_KEYS:
                marked = label in best[scenario].get(key, set())
                css = ' class="best"' if marked else ""
                cells.append(f"<td{css}>{format_number(metrics[key])}</td>")
            body.append(f"<tr><td>{html.escape(label)}</td>{''.join(cells)}</tr>")
        parts.append(
            f"<h3>{html.escape(scenario)}</h3><table><tr><th>controller</th>{header}</tr>{''.join(body)}</table>"
            f"<p>Best (lowest) entry of each column highlighted. dt = {dt_by_scenario[scenario]:g} s "
            "(∫(Δu)²dt scales as 1/dt² under noise).</p>"
        )
    return "".join(parts)


def _mixed_sources(runs: Sequence[Run]) -> str:
    """A paragraph saying which rows come from which kind of source, when they differ."""
    note = mixed_source_note(runs)
    return f"<p>{html.escape(note[0].upper() + note[1:])}.</p>" if note else ""


def _pretty_params(text: str) -> str:
    try:
        return ", ".join(f"{k} = {v}" for k, v in json.loads(text).items())
    except (ValueError, AttributeError):
        return text


def _run_section(run: Run) -> str:
    rows = [
        ("bag", f"<code>{html.escape(str(run.path.resolve()))}</code>"),
        ("source", html.escape(run.source)),
    ]
    metadata = run.metadata
    for name, title in _METADATA_TITLES:
        value = getattr(metadata, name)
        if value is not None:
            value = _pretty_params(value) if name == "controller_params" else value
            rows.append((title, html.escape(value)))
    rows += [
        ("speed topic", html.escape(run.speed_topic)),
        ("command topic", html.escape(run.command_topic)),
        ("reference", html.escape(run.reference_source)),
        ("evaluation window", f"[{run.step_time:g}, {run.step_time + run.window:g}] s"),
        ("samples", f"{run.t.size} at dt = {run.dt:g} s" + (" (resampled)" if run.resampled else "")),
        ("integrity", html.escape(run.integrity or "not checked")),
        ("gaps in the window", "none" if run.gaps == "none" else f"filled: --gaps {html.escape(run.gaps)}"),
    ]
    rows += [("warning", html.escape(note)) for note in run.warnings]
    body = "".join(
        f"<tr><th>{title}</th><td style='text-align:left'>{value}</td></tr>" for title, value in rows
    )
    return f"<h3>{html.escape(run.label)} ({html.escape(run.scenario)})</h3><table>{body}</table>"


def build_report(runs: Sequence[Run], figures: Mapping[str, bytes]) -> str:
    """The HTML page as a string; images are base64 data URIs so the file opens offline on its own."""
    images = "".join(
        f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,"
        f"{base64.b64encode(png).decode('ascii')}'><figcaption>{html.escape(FIGURE_CAPTIONS.get(name, name))}"
        "</figcaption></figure>"
        for name, png in figures.items()
    )
    generated = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>surge_sil analysis of {len(runs)} bag(s)</title><style>{_STYLE}</style></head><body>"
        f"<h1>surge_sil analysis</h1><p>{len(runs)} bag(s), generated {generated} "
        f"by surge_sil {__version__}.</p>"
        f"<h2>Metrics</h2>{_metrics_tables(runs)}{_mixed_sources(runs)}<h2>Plots</h2>{images}"
        f"<h2>Runs</h2>{''.join(_run_section(run) for run in runs)}</body></html>\n"
    )

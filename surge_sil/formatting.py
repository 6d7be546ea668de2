"""Render nested result tables (scenario -> preset -> metric -> value) as text, JSON, CSV or Markdown."""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

FORMATS = ("text", "json", "csv", "markdown")

Results = Mapping[str, Mapping[str, Mapping[str, Any]]]


def add_format_argument(parser: argparse.ArgumentParser) -> None:
    """Add the ``--format text|json|csv|markdown`` option every result-printing subcommand shares."""
    parser.add_argument("--format", choices=FORMATS, default="text", help="output format (default: text)")


def format_number(value: Any) -> str:
    """Format a metric compactly: 4 significant figures for small numbers, scientific for huge ones."""
    if isinstance(value, Mapping) and "mean" in value:
        return f"{format_number(value['mean'])} ± {format_number(value['std'])}"
    if value is None:
        return "-"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        return str(value)
    magnitude = abs(value)
    if magnitude != 0 and (magnitude >= 1e6 or magnitude < 1e-3):
        return f"{value:.4g}"
    if magnitude >= 1000:
        return f"{value:.1f}"
    if magnitude == 0:
        return "0"
    return f"{value:#.4g}"


def _columns(results: Results) -> list[str]:
    columns: list[str] = []
    for rows in results.values():
        for metrics in rows.values():
            for key in metrics:
                if key not in columns:
                    columns.append(key)
    return columns


def _flat_cells(value: Any) -> Sequence[Any]:
    if isinstance(value, Mapping) and "mean" in value:
        return (value["mean"], value["std"])
    return (value,)


def to_json(results: Any) -> str:
    """JSON with non-finite floats written as null (strict JSON readers reject NaN)."""

    def clean(obj: Any) -> Any:
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        if isinstance(obj, Mapping):
            return {str(k): clean(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        if hasattr(obj, "item") and callable(obj.item):
            return clean(obj.item())
        return obj

    return json.dumps(clean(results), indent=2)


def render_results(results: Results, fmt: str, *, row_label: str = "controller") -> str:
    """Render ``results[scenario][row][column]``; values may be floats or ``{"mean", "std"}`` pairs."""
    if fmt == "json":
        return to_json(results)
    columns = _columns(results)
    if fmt == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        header = ["scenario", row_label]
        for column in columns:
            sample = next(
                (m[column] for rows in results.values() for m in rows.values() if column in m), None
            )
            header += [f"{column}_mean", f"{column}_std"] if isinstance(sample, Mapping) else [column]
        writer.writerow(header)
        for scenario, rows in results.items():
            for name, metrics in rows.items():
                cells: list[Any] = [scenario, name]
                for column in columns:
                    cells += [
                        repr(float(c)) if isinstance(c, float) else c
                        for c in _flat_cells(metrics.get(column))
                    ]
                writer.writerow(cells)
        return buffer.getvalue().rstrip("\n")
    blocks = []
    for scenario, rows in results.items():
        table = [[row_label, *columns]]
        table += [[name, *(format_number(metrics.get(c)) for c in columns)] for name, metrics in rows.items()]
        blocks.append(render_table(table, fmt, title=scenario))
    return "\n\n".join(blocks)


def render_table(table: Sequence[Sequence[str]], fmt: str, *, title: str | None = None) -> str:
    """Render a header row plus body rows of strings as an aligned text table or a Markdown table."""
    if fmt == "markdown":
        lines = [f"**{title}**", ""] if title else []
        lines.append("| " + " | ".join(table[0]) + " |")
        lines.append("|" + "|".join("---" for _ in table[0]) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in table[1:]]
        return "\n".join(lines)
    if fmt == "csv":
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows(table)
        return buffer.getvalue().rstrip("\n")
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    lines = [title] if title else []
    for index, row in enumerate(table):
        lines.append(
            "  ".join(
                cell.ljust(w) if i == 0 else cell.rjust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=True))
            )
        )
        if index == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)

"""``surge-sil reproduce``: the paper's two tables beside ours (``surge_sil.reproduction``), rendered."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING, Any

from surge_sil.cli.arguments import (
    add_config_arguments,
    add_format_argument,
    add_parallel_arguments,
    check_range,
    load_from_args,
)
from surge_sil.core.errors import SimulationError
from surge_sil.core.laws import DISCRETIZATION_NAMES
from surge_sil.core.metrics import METRIC_KEYS, METRIC_LABELS
from surge_sil.errors import ExitCode, exit_code_epilog
from surge_sil.formatting import format_number, render_table, to_json
from surge_sil.interface.ranges import SEED_RANGE
from surge_sil.montecarlo import MAX_RUNS
from surge_sil.parallel import ParallelMap
from surge_sil.reproduction import findings, noise_wave_rows, nominal_rows, relative

if TYPE_CHECKING:
    from surge_sil.core.config import SilConfig

#: The codes ``surge-sil reproduce`` ends with (its --help lists them).
EXIT_CODES = (ExitCode.OK, ExitCode.USAGE, ExitCode.INTERRUPTED)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand."""
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper's NOMINAL and NOISE+WAVE tables",
        description="Paper values beside ours (continuous = lsim, sampled = the ROS graph) with relative "
        "differences; noise+wave as Monte-Carlo mean ± std with each paper value's z-score.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--runs", type=int, default=100, help="Monte-Carlo seeds for noise+wave (default 100)"
    )
    parser.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    add_config_arguments(parser)
    add_parallel_arguments(parser)
    add_format_argument(parser)
    parser.set_defaults(func=run)


def _pct(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{100 * value:+.1f}%"


def _printed(value: float) -> str:
    """A paper value as the paper prints it (no invented digits)."""
    return f"{value:.4g}" if abs(value) >= 1e6 else f"{value:g}"


def _difference(key: str, ours: float, record: dict[str, Any]) -> str:
    """Relative difference, except overshoot (already a percentage): percentage points."""
    if key == "overshoot_pct":
        return f"{ours - record['paper']:+.2f} pp"
    return _pct(relative(ours, record["paper"]))


def sampled_setting(config: SilConfig, method: str) -> dict[str, Any]:
    """What the sampled rows ran at: the plant's rate and the controller's discretisation."""
    return {"rate_hz": config.plant.rate_hz, "discretization": method}


def render(
    nominal: dict, noise_wave: dict, notes: list[str], fmt: str, runs: int, sampled: dict[str, Any]
) -> str:
    """Text/Markdown/CSV: per preset a paper row, then our rows with the relative difference in each cell.

    ``sampled`` (``sampled_setting``) names the sampled rows' rate and method in the title.
    """
    labels = [METRIC_LABELS[k] for k in METRIC_KEYS]
    rows_nominal = [["preset", "source", *labels]]
    for preset, row in nominal.items():
        rows_nominal.append([preset, "paper", *(_printed(row[k]["paper"]) for k in METRIC_KEYS)])
        for mode in ("continuous", "sampled"):
            rows_nominal.append(
                [
                    "",
                    mode,
                    *(
                        f"{format_number(row[k][mode])} ({_difference(k, row[k][mode], row[k])})"
                        for k in METRIC_KEYS
                    ),
                ]
            )
    rows_nw = [["preset", "source", *labels]]
    for preset, row in noise_wave.items():
        rows_nw.append([preset, "paper", *(_printed(row[k]["paper"]) for k in METRIC_KEYS)])
        rows_nw.append(
            [
                "",
                f"mean ± std ({runs} seeds)",
                *(f"{format_number(row[k]['mean'])} ± {format_number(row[k]['std'])}" for k in METRIC_KEYS),
            ]
        )
        rows_nw.append(
            [
                "",
                "Δ mean / z(paper)",
                *(
                    f"{_difference(k, row[k]['mean'], row[k])} / {row[k]['z']:+.2f}"
                    if math.isfinite(row[k]["z"])
                    else _difference(k, row[k]["mean"], row[k])
                    for k in METRIC_KEYS
                ),
            ]
        )
    blocks = [
        render_table(
            rows_nominal,
            fmt,
            title="NOMINAL (Tw = 8 s): paper vs continuous (lsim) and sampled "
            f"({sampled['rate_hz']:g} Hz, {DISCRETIZATION_NAMES[sampled['discretization']]}); "
            "cells: ours (relative difference)",
        ),
        render_table(
            rows_nw, fmt, title="NOISE+WAVE (Tw = 50 s): paper vs Monte-Carlo over seeds, continuous mode"
        ),
    ]
    if fmt == "csv":
        return "\n\n".join(blocks)
    bullet = "- " if fmt == "markdown" else "  * "
    title = (
        "**Inconsistencies the numbers expose**"
        if fmt == "markdown"
        else "Inconsistencies the numbers expose"
    )
    return "\n\n".join(blocks + [title + "\n\n" + "\n".join(bullet + n for n in notes)])


def compact(nominal: dict, noise_wave: dict, sampled: dict[str, Any]) -> dict[str, Any]:
    """JSON shape: scenario -> preset -> metric -> comparison record; ``sampled``: its rate and method."""
    return {"nominal": nominal, "noise_wave": noise_wave, "sampled": sampled}


def run(args: argparse.Namespace) -> int:
    """Compute both tables and print them."""
    if args.runs < 2:
        raise SimulationError(f"--runs must be >= 2 for a Monte-Carlo spread, got {args.runs}")
    check_range("--runs", args.runs, (2, MAX_RUNS))
    check_range("--seed", args.seed, SEED_RANGE)
    config = load_from_args(args)
    nominal = nominal_rows(config, args.seed, method=args.discretization)
    with ParallelMap(args.workers, args.scheduler) as mapper:
        noise_wave = noise_wave_rows(config, args.seed, args.runs, mapper, method=args.discretization)
    notes = findings(config, nominal, noise_wave)
    sampled = sampled_setting(config, args.discretization)
    if args.format == "json":
        payload = compact(nominal, noise_wave, sampled)
        payload["findings"] = notes
        print(to_json(payload))
    else:
        print(render(nominal, noise_wave, notes, args.format, args.runs, sampled))
    return ExitCode.OK

"""``surge-sil analyze BAG [BAG ...]``: the study's metrics, plots and an HTML report from recorded bags."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from surge_sil.analysis.analyzer import (
    AnalysisOptions,
    Run,
    analyze_bags,
    best_entries,
    mixed_source_note,
    results_table,
)
from surge_sil.analysis.outputs import (
    check_outputs,
    created_directories,
    remove_empty,
    write_atomic,
    write_figures,
)
from surge_sil.analysis.timing import GAP_FACTOR, GAP_MODES
from surge_sil.bags.reader import MCAP_MAGIC
from surge_sil.cli.arguments import add_format_argument
from surge_sil.errors import ExitCode, exit_code_epilog
from surge_sil.formatting import format_number, render_results
from surge_sil.interface import (
    TOPIC_MEASURED_SPEED,
    TOPIC_REFERENCE,
    TOPIC_THRUST_CMD,
    TOPIC_TRUE_SPEED,
    RunMetadata,
)

#: The codes ``surge-sil analyze`` can end with.
EXIT_CODES = (
    ExitCode.OK,
    ExitCode.USAGE,
    ExitCode.NOT_A_BAG,
    ExitCode.EMPTY,
    ExitCode.MISSING_TOPIC,
    ExitCode.OUTPUT_EXISTS,
    ExitCode.TIMING,
    ExitCode.CORRUPT_BAG,
    ExitCode.INTERRUPTED,
)
EPILOG = (
    exit_code_epilog(EXIT_CODES)
    + """

With several BAG arguments, plain files that are not bags (no .mcap/.db3 name, no MCAP content, e.g. the
README.md that `bags/*` matches) are skipped with a note; every other bad BAG is an error."""
)

BEST_MARK = "*"
BAG_SUFFIXES = (".mcap", ".db3")
#: What would end a table cell, start a new row or be read as Markdown in a label from a bag: punctuation
#: CommonMark and GitHub act on (an ``_`` between letters or digits starts no emphasis), control characters.
_MARKDOWN_SPECIAL = re.compile(r"[\\`*|\[\]<>~$&#\x00-\x1f\x7f]|(?<![0-9A-Za-z])_|_(?![0-9A-Za-z])")
_TEXT_SPECIAL = re.compile(r"[\\\x00-\x1f\x7f]")


def _cell(label: str, fmt: str) -> str:
    """A bag's label as one cell, unlike any other's: escaped, control characters as Python escapes.

    In Markdown a line break is <br>, and the punctuation of ``_MARKDOWN_SPECIAL`` gets a backslash.
    """

    def escape(match: re.Match[str]) -> str:
        char = match[0]
        if fmt == "markdown" and char == "\n":
            return "<br>"
        return char.encode("unicode_escape").decode() if char < " " or char == "\x7f" else "\\" + char

    return (_MARKDOWN_SPECIAL if fmt == "markdown" else _TEXT_SPECIAL).sub(escape, label)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser(
        "analyze",
        help="metrics, plots and an HTML report from recorded bags",
        description="Compute the study's metrics (SPEC §5) for each bag (a rosbag2 directory or a bare "
        ".mcap), one row per bag labelled by its recorded controller and scenario; the best entry of each "
        "column is marked. Foreign bags (e.g. a real BlueROV2 run) work with the topic/field options.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory or .mcap file")
    parser.add_argument(
        "--window",
        type=float,
        metavar="T",
        help=f"evaluation window Tw [s] (default: the recorded {RunMetadata.key('window')}, else the run)",
    )
    parser.add_argument(
        "--step-time",
        type=float,
        default=0.0,
        metavar="T",
        help="time of the reference step after the first speed sample [s] (default 0)",
    )
    parser.add_argument(
        "--reference",
        metavar="VALUE|TOPIC",
        help=f"step level [m/s] or reference topic (default: {TOPIC_REFERENCE}, else metadata)",
    )
    parser.add_argument(
        "--error",
        choices=("true", "measured"),
        default="true",
        help="compute the error on the true or the measured speed (default: true)",
    )
    parser.add_argument(
        "--speed-topic",
        metavar="TOPIC",
        help=f"speed topic (default: {TOPIC_TRUE_SPEED} or {TOPIC_MEASURED_SPEED} per --error)",
    )
    parser.add_argument(
        "--speed-field",
        metavar="FIELD",
        help="field of the speed message, e.g. twist.twist.linear.x (default: per type)",
    )
    parser.add_argument(
        "--command-topic", metavar="TOPIC", help=f"command topic (default: {TOPIC_THRUST_CMD})"
    )
    parser.add_argument(
        "--command-field",
        metavar="FIELD",
        help="field of the command message, e.g. wrench.force.x or data (default: per type)",
    )
    parser.add_argument(
        "--gaps",
        choices=GAP_MODES,
        default="refuse",
        help=f"a gap (a step > {GAP_FACTOR:g} median periods) in the evaluation window: refuse the metrics "
        "(default, exit 8), or fill it by linear interpolation, by holding the last value, or split "
        "(score up to the first gap); the output says what was filled",
    )
    parser.add_argument(
        "--damaged",
        choices=("refuse", "skip"),
        default="refuse",
        help="a damaged chunk or record (CRC, size): refuse the bag (default, exit 9) or skip it and say "
        "which messages were lost",
    )
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures into DIR")
    parser.add_argument("--report", type=Path, metavar="FILE.html", help="write a self-contained HTML report")
    parser.add_argument("--force", action="store_true", help="replace existing output files")
    add_format_argument(parser)
    parser.set_defaults(func=run_analyze)


def render_marked(runs: Sequence[Run], fmt: str) -> str:
    """The metrics table; in text/markdown the best entry of each column is marked (JSON/CSV stay numeric)."""
    table = results_table(runs)
    if fmt in ("json", "csv"):
        return render_results(table, fmt)
    best = best_entries(table)
    marked = {
        _cell(scenario, fmt): {
            _cell(label, fmt): {
                key: (f"**{format_number(v)}**" if fmt == "markdown" else f"{format_number(v)}{BEST_MARK}")
                if label in best[scenario].get(key, set())
                else format_number(v)
                for key, v in metrics.items()
            }
            for label, metrics in rows.items()
        }
        for scenario, rows in table.items()
    }
    dts = sorted({f"{run.dt:g}" for run in runs})
    windows = sorted({f"{run.window:g}" for run in runs})
    mark = "bold" if fmt == "markdown" else f"'{BEST_MARK}'"
    note = (
        f"best (lowest) entry of each column in {mark}; window {', '.join(windows)} s; "
        f"dt = {', '.join(dts)} s (du2 scales as 1/dt²)"
    )
    if mixed := mixed_source_note(runs):
        note += f"\n{_cell(mixed, fmt)}"
    return render_results(marked, fmt) + "\n\n" + note


def _looks_like_a_stray_file(path: Path) -> bool:
    """A regular file that cannot be a bag by name or content (e.g. the README.md that ``bags/*`` matches)."""
    try:
        if not path.is_file() or path.suffix in BAG_SUFFIXES:
            return False
        with path.open("rb") as stream:
            return stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC
    except OSError:
        return False  # unreadable: left to the reader, which says why in one line


def _bag_arguments(paths: list[str]) -> list[str]:
    """The BAG arguments to analyse: with several, stray non-bag files are skipped with a note."""
    if len(paths) < 2:
        return paths
    kept = []
    for path in paths:
        if _looks_like_a_stray_file(Path(path)):
            print(f"surge-sil analyze: note: skipping {path}: not a bag", file=sys.stderr)
        else:
            kept.append(path)
    return kept or paths


def run_analyze(args: argparse.Namespace) -> int:
    """Handler of ``surge-sil analyze``: on any failure, the directories it made for outputs are removed."""
    made = created_directories(args.plots, args.report)
    try:
        return _analyze(args)
    except BaseException:
        remove_empty(made)
        raise


def _analyze(args: argparse.Namespace) -> int:
    from surge_sil.analysis.plots import FIGURE_NAMES

    check_outputs(args.plots, args.report, FIGURE_NAMES, args.force)
    options = AnalysisOptions(
        window=args.window,
        step_time=args.step_time,
        reference=args.reference,
        error=args.error,
        speed_topic=args.speed_topic,
        speed_field=args.speed_field,
        command_topic=args.command_topic,
        command_field=args.command_field,
        gaps=args.gaps,
        damaged=args.damaged,
    )
    runs = analyze_bags(_bag_arguments(args.bags), options)
    for run in runs:
        for note in run.warnings:
            print(f"surge-sil analyze: warning: {note}", file=sys.stderr)
    if args.format in ("json", "csv") and (mixed := mixed_source_note(runs)):  # text, markdown: in the table
        print(f"surge-sil analyze: warning: {_cell(mixed, 'text')}", file=sys.stderr)
    figures: dict[str, bytes] = {}
    if args.plots or args.report:
        from surge_sil.analysis.plots import make_figures

        figures = make_figures(runs)
    page = None
    if args.report:
        from surge_sil.analysis.report import build_report

        page = build_report(runs, figures).encode("utf-8")  # before any output is written
    if args.plots:
        write_figures(args.plots, figures, FIGURE_NAMES)
    if page is not None:
        write_atomic(args.report, page)
    print(render_marked(runs, args.format))
    return ExitCode.OK

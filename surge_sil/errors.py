"""The table of exit codes and the base of every user-facing error (one home for both).

Every ``surge-sil`` subcommand and every node ends with a code from ``ExitCode``; README's exit-code
table is generated from ``EXIT_CODE_MEANINGS`` and checked against it by a test.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "EXIT_CODE_MEANINGS",
    "ExitCode",
    "OutputExistsError",
    "SurgeSilError",
    "exit_code_epilog",
    "exit_code_table",
]


class ExitCode(IntEnum):
    """Process exit codes of ``surge-sil`` and of the nodes."""

    OK = 0
    CHECK_FAILED = 1
    USAGE = 2
    NOT_A_BAG = 3
    EMPTY = 4
    MISSING_TOPIC = 5
    OUTPUT_EXISTS = 6
    GRAPH_FAILED = 7
    TIMING = 8
    CORRUPT_BAG = 9
    INTERRUPTED = 130


#: What each code means to a user (README's table is this, in this order).
EXIT_CODE_MEANINGS: dict[ExitCode, str] = {
    ExitCode.OK: "success (a bag cut short is analysed up to its last complete message, with a warning)",
    ExitCode.CHECK_FAILED: "a check failed: `replay --controller` above `--tolerance`, a campaign gate",
    ExitCode.USAGE: (
        "bad option or value, unknown name (the valid ones are listed), invalid configuration, unstable "
        "design, signals that cannot be scored as asked (e.g. a window outside the run)"
    ),
    ExitCode.NOT_A_BAG: "not a bag: no such path, or neither a rosbag2 directory nor an MCAP file",
    ExitCode.EMPTY: "an empty bag, or a topic asked for has no messages",
    ExitCode.MISSING_TOPIC: (
        "a bag without a topic or field the command needs (speed, command, reference; the message lists "
        "the topics it has)"
    ),
    ExitCode.OUTPUT_EXISTS: (
        "an output that already exists (choose another path, or pass `--force` for a file; a bag is never "
        "overwritten)"
    ),
    ExitCode.GRAPH_FAILED: (
        "graph failure: a node died, stopped answering or could not start (the message names it)"
    ),
    ExitCode.TIMING: (
        "the bag's timing does not allow the metrics asked for: a gap in the evaluation window (choose "
        "`--gaps interpolate|hold|split`), stamps that never advance (the message says where)"
    ),
    ExitCode.CORRUPT_BAG: (
        "a damaged bag: a chunk CRC, size or record that does not hold (the message gives the offset; "
        "`--damaged skip` reads the rest and says what was lost)"
    ),
    ExitCode.INTERRUPTED: "interrupted (SIGINT)",
}


class SurgeSilError(Exception):
    """Base of every error that is the user's to fix; printed in one line, the process exits ``exit_code``."""

    exit_code: ExitCode = ExitCode.USAGE


class OutputExistsError(SurgeSilError):
    """An output file or bag is in the way; files are replaced only with ``--force``, bags never."""

    exit_code = ExitCode.OUTPUT_EXISTS


def _cell(text: str) -> str:
    """Text as one Markdown table cell (a ``|`` would end it)."""
    return text.replace("|", "\\|")


def exit_code_table() -> str:
    """README's exit-code table, as Markdown (a test checks that README holds exactly this)."""
    rows = ["| code | meaning |", "|---|---|"]
    rows += [f"| {int(code)} | {_cell(meaning)} |" for code, meaning in EXIT_CODE_MEANINGS.items()]
    return "\n".join(rows)


def exit_code_epilog(codes: tuple[ExitCode, ...]) -> str:
    """The "exit codes:" paragraph of a subcommand's ``--help``: ``codes`` with their meanings."""
    width = max(len(str(int(code))) for code in codes)
    lines = [f"  {int(code):<{width}}  {EXIT_CODE_MEANINGS[code]}" for code in codes]
    return "\n".join(["exit codes:", *lines])

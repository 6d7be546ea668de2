"""The table of exit codes and the base of every user-facing error (one home for both).

Every ``surge-sil`` subcommand and every node ends with a code from ``ExitCode``; README's exit-code
table is generated from ``EXIT_CODE_MEANINGS`` and checked against it by a test.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["EXIT_CODE_MEANINGS", "ExitCode", "SurgeSilError"]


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
    ExitCode.OK: "success (a cut-short bag is analysed with a warning)",
    ExitCode.CHECK_FAILED: "a check failed: `replay --controller` above `--tolerance`, a campaign gate",
    ExitCode.USAGE: (
        "bad option, unknown name (the valid ones are listed), invalid configuration, unstable design"
    ),
    ExitCode.NOT_A_BAG: "not a bag",
    ExitCode.EMPTY: "empty bag or topic",
    ExitCode.MISSING_TOPIC: "a bag without the speed or command topic (the message lists the topics it has)",
    ExitCode.OUTPUT_EXISTS: "an output that already exists (pass `--force`, or choose another path)",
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

    exit_code: int = ExitCode.USAGE

"""The ``surge-sil`` entry point: one module per subcommand, imported only when it is the one asked for."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from surge_sil.errors import ExitCode, SurgeSilError

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

# Subcommand -> module; each module exposes ``register(subparsers)`` that adds its parser and sets ``func``.
SUBCOMMANDS = {
    "simulate": "surge_sil.cli.simulate",
    "reproduce": "surge_sil.cli.reproduce",
    "run": "surge_sil.cli.run",
    "campaign": "surge_sil.cli.campaign",
    "analyze": "surge_sil.cli.analyze",
    "replay": "surge_sil.cli.replay",
    "tune": "surge_sil.cli.tune",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser; with ``only``, import just that subcommand (start-up stays fast)."""
    parser = argparse.ArgumentParser(
        prog="surge-sil",
        description="Software-in-the-loop test bench for surge-speed control of a T200-driven vehicle.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        if only is None or name == only:
            importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; user errors print one line on stderr and return their exit code.

    Ctrl-C (SIGINT) at any point, parsing and imports included, prints one line and returns 130.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    chosen = words[0] if words and words[0] in SUBCOMMANDS else None
    name = f"surge-sil {chosen}" if chosen else "surge-sil"
    try:
        args = build_parser(chosen).parse_args(words)
        return int(args.func(args) or ExitCode.OK)
    except SurgeSilError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except MemoryError as error:  # every input is capped; what still does not fit is asked for at once
        detail = str(error).split(" for an array")[0]
        why = f"out of memory ({detail})" if detail else "out of memory"
        print(f"{name}: error: {why}: ask for less at once (a shorter run, fewer runs)", file=sys.stderr)
        return ExitCode.USAGE
    except BrokenPipeError:
        return ExitCode.OK

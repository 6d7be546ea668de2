"""The ``surge-sil`` entry point: one module per subcommand, imported only when it is the one asked for."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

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
    stdout = sys.stdout
    sys.stdout = _CheckedStdout(stdout)
    try:
        return _run(argv)
    finally:
        sys.stdout = stdout


def _run(argv: Sequence[str] | None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    chosen = words[0] if words and words[0] in SUBCOMMANDS else None
    name = f"surge-sil {chosen}" if chosen else "surge-sil"
    try:
        args = _parse(build_parser(chosen), words, chosen)
        return int(args.func(args) or ExitCode.OK)
    except SurgeSilError as error:  # StdoutError too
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


def _parse(parser: argparse.ArgumentParser, words: list[str], chosen: str | None) -> argparse.Namespace:
    """``parser.parse_args(words)``, but the subcommand's own parser refuses what it does not know.

    argparse leaves an unknown option of a subcommand to the top-level parser, whose usage names no
    subcommand (``surge-sil run --out x`` printed ``usage: surge-sil [-h] COMMAND ...``).
    """
    args, extras = parser.parse_known_args(words)
    if extras:
        commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        (commands.choices[chosen] if chosen else parser).error(f"unrecognized arguments: {' '.join(extras)}")
    return args


class StdoutError(SurgeSilError):
    """Standard output refused what a command printed (a full disk, /dev/full, an I/O error)."""


class _CheckedStdout:
    """``sys.stdout`` whose write errors are a one-line StdoutError, not a traceback.

    A closed pipe stays a BrokenPipeError (``| head`` ends quietly); after a failure output goes nowhere.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        """Write ``text`` to the real stdout."""
        return self._guarded(lambda: self._stream.write(text))

    def flush(self) -> None:
        """Flush the real stdout."""
        self._guarded(self._stream.flush)

    def _guarded(self, action: Callable[[], Any]) -> Any:
        try:
            return action()
        except BrokenPipeError:
            raise
        except OSError as error:
            self._stream = open(os.devnull, "w")  # noqa: SIM115 (open until the process ends)
            raise StdoutError(f"cannot write to standard output: {error.strerror or error}") from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)

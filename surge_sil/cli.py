"""The ``surge-sil`` command: one entry point, one subcommand module per feature."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from surge_sil.core.errors import SurgeSilError

# Subcommand modules; each exposes ``register(subparsers)`` that adds its parser and sets ``func``.
SUBCOMMAND_MODULES = (
    "surge_sil.commands.simulate",
    "surge_sil.commands.reproduce",
    "surge_sil.graph.cli",
    "surge_sil.analysis.cli",
    "surge_sil.replay.cli",
    "surge_sil.tuning.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser from every subcommand module that is installed."""
    parser = argparse.ArgumentParser(
        prog="surge-sil",
        description="Software-in-the-loop test bench for surge-speed control of a T200-driven vehicle.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name is not None and module_name.startswith(error.name):
                continue
            raise
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; user errors print one line on stderr and return their exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SurgeSilError as error:
        print(f"surge-sil {args.command}: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"surge-sil {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

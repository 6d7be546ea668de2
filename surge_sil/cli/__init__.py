"""The ``surge-sil`` command: ``main`` parses the command line and runs one subcommand module."""

from surge_sil.cli.main import SUBCOMMANDS, build_parser, main

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

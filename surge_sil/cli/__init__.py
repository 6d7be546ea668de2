"""The ``surge-sil`` command: ``main`` parses the command line and runs one subcommand module."""

from surge_sil._blas import single_threaded_blas

single_threaded_blas()  # before numpy loads; the nodes, workers and pools it starts inherit it

from surge_sil.cli.main import SUBCOMMANDS, build_parser, main  # noqa: E402 - after the line above

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

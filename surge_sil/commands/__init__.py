"""Subcommands of ``surge-sil`` that run on the offline core only."""

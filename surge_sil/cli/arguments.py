"""Options and checks shared by the subcommands: config files, output format, workers, name selection."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from surge_sil.core.errors import UnknownNameError
from surge_sil.core.laws import DISCRETIZATION_METHODS
from surge_sil.errors import OutputExistsError, SurgeSilError
from surge_sil.formatting import FORMATS
from surge_sil.interface.ranges import out_of_range
from surge_sil.paths import new_file_refused

if TYPE_CHECKING:
    from surge_sil.core.config import SilConfig

__all__ = [
    "add_config_arguments",
    "add_format_argument",
    "add_parallel_arguments",
    "changed_options",
    "check_range",
    "load_from_args",
    "refuse_existing",
    "select",
]


def add_config_arguments(parser: argparse.ArgumentParser, *, also: str = "") -> None:
    """``--config-dir`` / ``--params-file``: where the plant, scenarios and presets come from.

    ``also``: one more file the command reads from ``--config-dir`` (tune's tuning.yaml).
    """
    files = ", ".join(("plant.yaml", "scenarios.yaml", "controllers.yaml", *([also] if also else [])))
    parser.add_argument(
        "--config-dir",
        type=Path,
        default=None,
        help=f"directory with {files} (default: the package's)",
    )
    parser.add_argument(
        "--params-file",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="extra ROS 2 parameter file loaded last (e.g. a tuned preset); repeatable",
    )
    parser.add_argument(
        "--discretization",
        choices=DISCRETIZATION_METHODS,
        default="tustin",
        help="controller discretisation in sampled mode (default: tustin)",
    )


def load_from_args(args: argparse.Namespace, *, validate_controllers: bool = True) -> SilConfig:
    """Load the configuration the options name; ``validate_controllers`` designs every preset once."""
    from surge_sil.core.config import CONFIG_FILES, load_config

    paths = [args.config_dir / name for name in CONFIG_FILES] if args.config_dir else None
    config = load_config(paths, extra=args.params_file)
    if validate_controllers:
        from surge_sil.core.controllers import validate_designs

        validate_designs(config)
    return config


def add_format_argument(parser: argparse.ArgumentParser) -> None:
    """Add the ``--format text|json|csv|markdown`` option every result-printing subcommand shares."""
    parser.add_argument("--format", choices=FORMATS, default="text", help="output format (default: text)")


def add_parallel_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` (local processes) and ``--scheduler ADDRESS`` (a Dask distributed cluster)."""
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786"
    )


def select(names: str, valid: list[str], kind: str) -> list[str]:
    """Expand ``all`` or a comma-separated list, refusing unknown names with the valid ones listed."""
    if names == "all":
        return list(valid)
    chosen = [name.strip() for name in names.split(",") if name.strip()]
    for name in chosen:
        if name not in valid:
            raise UnknownNameError(kind, name, valid)
    if not chosen:
        raise SurgeSilError(f"no {kind} given")
    return chosen


def check_range(
    option: str, value: float, bounds: tuple[float, float], *, above_low: bool = False, unit: str = ""
) -> None:
    """Refuse a value outside ``bounds`` (NaN included) with the option and its range, never clamp it.

    ``above_low``: the low end itself is refused too (a duration of 0 s).
    """
    reason = out_of_range(option, value, bounds, above_low=above_low, unit=unit)
    if reason is not None:
        raise SurgeSilError(reason)


def refuse_existing(path: Path | None, force: bool) -> None:
    """Never write over an existing output file unless --force is given; refuse one that cannot be made."""
    if path is None:
        return
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: already exists; choose another path or pass --force")
    refused = new_file_refused(path)
    if refused is not None:
        raise SurgeSilError(f"{path}: {refused}")


def changed_options(args: argparse.Namespace, unset: dict[str, object]) -> list[str]:
    """The options among ``unset`` (argparse names -> unset value) given another value, spelt as typed."""
    return ["--" + name.replace("_", "-") for name, value in unset.items() if getattr(args, name) != value]

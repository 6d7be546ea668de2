"""Options and helpers shared by the offline subcommands (config files, preset/scenario selection)."""

from __future__ import annotations

import argparse
from pathlib import Path

from surge_sil.core.config import SilConfig, load_config
from surge_sil.core.controllers import METHODS
from surge_sil.core.errors import SurgeSilError, UnknownNameError


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """``--config-dir`` / ``--params-file``: where the plant, scenarios and presets come from."""
    parser.add_argument(
        "--config-dir",
        type=Path,
        default=None,
        help="directory with plant.yaml, scenarios.yaml, controllers.yaml (default: the package's)",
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
        choices=METHODS,
        default="tustin",
        help="controller discretisation in sampled mode (default: tustin)",
    )


def load_from_args(args: argparse.Namespace) -> SilConfig:
    """Load the configuration the options name."""
    from surge_sil.core.config import CONFIG_FILES

    paths = [args.config_dir / name for name in CONFIG_FILES] if args.config_dir else None
    return load_config(paths, extra=args.params_file)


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


def refuse_existing(path: Path | None, force: bool) -> None:
    """Never write over an existing output file unless --force is given."""
    if path is not None and path.exists() and not force:
        raise SurgeSilError(f"{path}: already exists; choose another path or pass --force")

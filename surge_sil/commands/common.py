"""Options and helpers shared by the offline subcommands (config files, preset/scenario selection)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from surge_sil.core.config import SilConfig, load_config
from surge_sil.core.controllers import METHODS, validate_designs
from surge_sil.core.errors import SurgeSilError, UnknownNameError
from surge_sil.core.simulate import simulate
from surge_sil.parallel import ParallelMap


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


def load_from_args(args: argparse.Namespace, *, validate_controllers: bool = True) -> SilConfig:
    """Load the configuration the options name; ``validate_controllers`` designs every preset once."""
    from surge_sil.core.config import CONFIG_FILES

    paths = [args.config_dir / name for name in CONFIG_FILES] if args.config_dir else None
    config = load_config(paths, extra=args.params_file)
    if validate_controllers:
        validate_designs(config)
    return config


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


#: Seeds per work item: fixed, so results never depend on how many workers share the items.
SEED_CHUNK = 25


def add_parallel_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` (local processes) and ``--scheduler ADDRESS`` (a Dask distributed cluster)."""
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786"
    )


@dataclass(frozen=True)
class MetricsJob:
    """One picklable work item: the batched metrics of one preset over a slice of seeds."""

    config: SilConfig
    scenario: str
    preset: str
    mode: str
    method: str
    seeds: tuple[int, ...]
    duration: float | None
    window: float | None

    def __call__(self) -> dict[str, np.ndarray]:
        """Simulate the slice and return its metrics arrays."""
        result = simulate(
            self.config,
            self.scenario,
            self.preset,
            mode=self.mode,
            method=self.method,
            seeds=self.seeds,
            duration=self.duration,
        )
        return result.metrics(self.window)


def _run_job(job: MetricsJob) -> dict[str, np.ndarray]:
    return job()


def batched_metrics(mapper: ParallelMap, jobs: list[MetricsJob]) -> list[dict[str, np.ndarray]]:
    """Run jobs (each already one slice) on ``mapper`` and return their metrics in order."""
    return mapper.map(_run_job, jobs)


def seed_slices(seeds: Sequence[int]) -> list[tuple[int, ...]]:
    """Cut seeds into fixed-size slices of ``SEED_CHUNK``."""
    return [tuple(seeds[i : i + SEED_CHUNK]) for i in range(0, len(seeds), SEED_CHUNK)]


def monte_carlo(
    mapper: ParallelMap,
    config: SilConfig,
    scenario: str,
    presets: Sequence[str],
    seeds: Sequence[int],
    *,
    mode: str,
    method: str = "tustin",
    duration: float | None = None,
    window: float | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Preset -> metric -> values over ``seeds`` (in seed order), computed in fixed slices on ``mapper``."""
    jobs = [
        MetricsJob(config, scenario, preset, mode, method, piece, duration, window)
        for preset in presets
        for piece in seed_slices(seeds)
    ]
    parts = batched_metrics(mapper, jobs)
    per_preset = len(seed_slices(seeds))
    out: dict[str, dict[str, np.ndarray]] = {}
    for index, preset in enumerate(presets):
        chunk = parts[index * per_preset : (index + 1) * per_preset]
        out[preset] = {key: np.concatenate([np.atleast_1d(p[key]) for p in chunk]) for key in chunk[0]}
    return out

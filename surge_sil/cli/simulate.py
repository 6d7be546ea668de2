"""``surge-sil simulate``: the offline reference simulator (continuous or sampled), one seed or many."""

from __future__ import annotations

import argparse
import os
import secrets
from pathlib import Path
from typing import Any

import numpy as np

from surge_sil.cli.arguments import (
    add_config_arguments,
    add_format_argument,
    add_parallel_arguments,
    check_range,
    load_from_args,
    select,
)
from surge_sil.core.errors import SimulationError
from surge_sil.core.scenarios import MAX_BATCH_SAMPLES
from surge_sil.core.simulate import MODES, sample_count, simulate
from surge_sil.errors import ExitCode, OutputExistsError, exit_code_epilog
from surge_sil.formatting import render_results
from surge_sil.interface.ranges import SEED_RANGE
from surge_sil.montecarlo import MAX_RUNS, SEED_CHUNK, monte_carlo, summarise_runs
from surge_sil.parallel import ParallelMap
from surge_sil.paths import new_file_refused

#: The codes ``surge-sil simulate`` ends with (its --help lists them).
EXIT_CODES = (ExitCode.OK, ExitCode.USAGE, ExitCode.OUTPUT_EXISTS, ExitCode.INTERRUPTED)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser(
        "simulate",
        help="offline reference simulation of a scenario and controller preset(s)",
        description="Simulate scenario(s) with preset(s) offline and print the study's metrics. "
        "continuous = the paper's lsim; sampled = exactly what the ROS graph computes.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--scenario", default="noise_wave", help="scenario name, comma list or 'all'")
    parser.add_argument("--controller", default="all", help="preset name, comma list or 'all' (default)")
    parser.add_argument("--mode", choices=MODES, default="sampled")
    parser.add_argument("--seed", type=int, default=0, help="noise seed: numpy.random.default_rng(seed)")
    parser.add_argument("--runs", type=int, default=1, help="Monte-Carlo runs (seeds seed … seed+runs-1)")
    parser.add_argument(
        "--window", type=float, default=None, help="evaluation window Tw [s] (default: the scenario's)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)"
    )
    parser.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="RUN.npz",
        help="save every signal (t, r, y, y_m, u, d, n per scenario/preset) to a new .npz file",
    )
    add_config_arguments(parser)
    add_parallel_arguments(parser)
    add_format_argument(parser)
    parser.set_defaults(func=run)


def _refuse_existing_save(path: Path) -> None:
    if os.path.lexists(path):
        raise OutputExistsError(f"--save {path}: exists already; not overwriting it (choose another path)")
    refused = new_file_refused(path)
    if refused is not None:
        raise SimulationError(f"--save {path}: {refused}")


def _save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write the .npz beside ``path`` and link it into place only when complete: a failure leaves nothing.

    The file gets the mode the umask gives, as any file a user writes (mkstemp's would be 0600).
    """
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
    try:
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    except OSError as error:  # the directory went away or filled up while the runs went on
        raise SimulationError(f"--save {path}: {error.strerror or error}") from None
    try:
        with os.fdopen(descriptor, "wb") as stream:
            np.savez_compressed(stream, **arrays)
        os.link(temporary, path)  # unlike a rename, never replaces a file created meanwhile
    except FileExistsError:
        raise OutputExistsError(f"--save {path}: appeared while the run was going; not overwritten") from None
    except OSError as error:
        raise SimulationError(f"--save {path}: {error.strerror or error}") from None
    finally:
        Path(temporary).unlink(missing_ok=True)


def run(args: argparse.Namespace) -> int:
    """Simulate every requested scenario × preset and print the metrics."""
    check_range("--runs", args.runs, (1, MAX_RUNS))
    check_range("--seed", args.seed, SEED_RANGE)
    if args.window is not None and not args.window > 0:
        raise SimulationError(f"--window must be > 0, got {args.window:g}")
    if args.save is not None:
        _refuse_existing_save(args.save)
    config = load_from_args(args)
    scenarios = select(args.scenario, list(config.scenarios), "scenario")
    presets = select(args.controller, list(config.controllers), "controller preset")
    # Monte-Carlo metrics simulate SEED_CHUNK runs at once; --save simulates every run in one batch.
    batch_runs = args.runs if args.save else min(args.runs, SEED_CHUNK)
    windows: dict[str, float] = {}
    saved_samples = 0
    for scenario in scenarios:
        window = args.window if args.window is not None else config.scenarios[scenario].window
        limit = args.duration if args.duration is not None else config.scenarios[scenario].duration
        saved_samples += sample_count(limit, config.plant.dt, batch_runs) * batch_runs * len(presets)
        if window > limit:
            raise SimulationError(
                f"--window {window:g} s is longer than the simulated {limit:g} s of '{scenario}'"
                + ("" if args.duration is not None else "; pass --duration too")
            )
        windows[scenario] = window
    if args.save and saved_samples > MAX_BATCH_SAMPLES:  # --save holds every signal until it writes them
        raise SimulationError(
            f"--save would hold {saved_samples} samples of each signal (scenarios × presets × runs × "
            f"samples), at most {MAX_BATCH_SAMPLES}: save fewer scenarios, presets or runs at once"
        )
    seeds = list(range(args.seed, args.seed + args.runs))
    results: dict[str, dict[str, Any]] = {}
    arrays: dict[str, np.ndarray] = {}
    with ParallelMap(args.workers, args.scheduler) as mapper:
        for scenario, window in windows.items():
            values = monte_carlo(
                mapper,
                config,
                scenario,
                presets,
                seeds,
                mode=args.mode,
                method=args.discretization,
                duration=args.duration,
                window=window,
            )
            results[scenario] = {preset: summarise_runs(values[preset]) for preset in presets}
            if args.save:
                for preset in presets:
                    signals = simulate(
                        config,
                        scenario,
                        preset,
                        mode=args.mode,
                        seeds=seeds,
                        method=args.discretization,
                        duration=args.duration,
                    )
                    for name in ("t", "r", "y", "y_m", "u", "d", "n"):
                        arrays[f"{scenario}/{preset}/{name}"] = getattr(signals, name)
    if args.save:
        _save(args.save, arrays)
    print(render_results(results, args.format))
    return ExitCode.OK

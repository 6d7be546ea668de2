"""``surge-sil simulate``: the offline reference simulator (continuous or sampled), one seed or many."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from surge_sil.commands.common import add_config_arguments, load_from_args, select
from surge_sil.core.errors import SimulationError
from surge_sil.core.metrics import summarize
from surge_sil.core.simulate import MODES, SimResult, simulate
from surge_sil.formatting import add_format_argument, render_results


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser(
        "simulate",
        help="offline reference simulation of a scenario and controller preset(s)",
        description="Simulate scenario(s) with preset(s) offline and print the study's metrics. "
        "continuous = the paper's lsim; sampled = exactly what the ROS graph computes.",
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
        type=argparse.FileType("xb"),
        default=None,
        metavar="RUN.npz",
        help="save every signal (t, r, y, y_m, u, d, n per scenario/preset) to a new .npz file",
    )
    add_config_arguments(parser)
    add_format_argument(parser)
    parser.set_defaults(func=run)


def metrics_of(result: SimResult, window: float | None) -> dict[str, Any]:
    """One run's metrics as floats, several runs' as mean/std pairs."""
    batched = result.metrics(window)
    if len(result.seeds) == 1:
        return {key: float(np.asarray(value)[0]) for key, value in batched.items()}
    return summarize(batched)


def run(args: argparse.Namespace) -> int:
    """Simulate every requested scenario × preset and print the metrics."""
    if args.runs < 1:
        raise SimulationError(f"--runs must be >= 1, got {args.runs}")
    if args.window is not None and args.window <= 0:
        raise SimulationError(f"--window must be > 0, got {args.window:g}")
    config = load_from_args(args)
    scenarios = select(args.scenario, list(config.scenarios), "scenario")
    presets = select(args.controller, list(config.controllers), "controller preset")
    results: dict[str, dict[str, Any]] = {}
    arrays: dict[str, np.ndarray] = {}
    for scenario in scenarios:
        duration = args.duration
        window = args.window if args.window is not None else config.scenarios[scenario].window
        if duration is not None and window > duration:
            raise SimulationError(f"--window {window:g} s is longer than --duration {duration:g} s")
        if duration is None and window > config.scenarios[scenario].duration:
            raise SimulationError(
                f"--window {window:g} s is longer than scenario '{scenario}' "
                f"({config.scenarios[scenario].duration:g} s); pass --duration too"
            )
        results[scenario] = {}
        for preset in presets:
            result = simulate(
                config,
                scenario,
                preset,
                mode=args.mode,
                seed=args.seed,
                runs=args.runs,
                method=args.discretization,
                duration=duration,
            )
            results[scenario][preset] = metrics_of(result, window)
            if args.save:
                for name in ("y", "y_m", "u", "d", "n", "r"):
                    arrays[f"{scenario}/{preset}/{name}"] = getattr(result, name)
                arrays[f"{scenario}/{preset}/t"] = result.t
    if args.save:
        np.savez_compressed(args.save, **arrays)
        args.save.close()
    print(render_results(results, args.format))
    return 0

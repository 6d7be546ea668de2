"""``surge-sil tune``: PSO/DE/WOA on the paper's J, ``--evaluate`` a preset, ``--retune mrc`` (MRC-R*)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from surge_sil.cli.arguments import (
    add_config_arguments,
    add_format_argument,
    changed_options,
    load_from_args,
    refuse_existing,
)
from surge_sil.core.config import SilConfig, load_config
from surge_sil.core.controllers import validate_designs
from surge_sil.core.simulate import MODES
from surge_sil.errors import ExitCode, exit_code_epilog
from surge_sil.formatting import format_number, render_results, render_table, to_json
from surge_sil.parallel import ParallelMap
from surge_sil.paths import name_refused
from surge_sil.tuning.cost import COST_METRICS
from surge_sil.tuning.errors import TuningError, TuningNameError
from surge_sil.tuning.methods import METHODS, population_size
from surge_sil.tuning.retune import (
    explain,
    linspace_grid,
    parse_linspace,
    parse_steps,
    retune_mrc,
    step_grid,
)
from surge_sil.tuning.run import TuneResult, evaluate_presets, preset_names_in, tune, write_preset
from surge_sil.tuning.settings import SETTINGS_FILE, TuningSettings, load_settings

RETUNE_LAWS = ("mrc",)
COLUMNS = (*COST_METRICS, "J")
#: The codes ``surge-sil tune`` ends with (its --help lists them).
EXIT_CODES = (ExitCode.OK, ExitCode.USAGE, ExitCode.OUTPUT_EXISTS, ExitCode.INTERRUPTED)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand."""
    parser = subparsers.add_parser(
        "tune",
        help="tune PID gains on the paper's multi-scenario cost J (PSO, DE, WOA), or retune MRC",
        description="Minimise J = Σ_s wT·ITAE + wI·IAE + wU·∫u² + wD·∫u̇² + ρ·max(0, OS − OS_ref)² over "
        "θ = [kp, ki, kd, tf] (weights, bounds, budget and seeds in config/tuning.yaml). "
        "--evaluate prints J of an existing preset; --retune mrc re-selects MRC (wn, tau_f) on the wave "
        "case.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--method", default=None, help=f"optimiser: {', '.join(METHODS)}")
    parser.add_argument("--budget", type=int, default=None, help="cost evaluations (default: tuning.budget)")
    parser.add_argument("--seed", type=int, default=None, help="optimiser seed (default: tuning.seed)")
    parser.add_argument(
        "--population", type=int, default=None, help="population size (default: tuning.population)"
    )
    parser.add_argument(
        "--scenarios", default=None, help="comma list of scenarios in J (default: tuning.scenarios)"
    )
    parser.add_argument(
        "--weights",
        type=Path,
        action="append",
        dest="params_file",
        default=[],
        metavar="FILE",
        help="the same as --params-file (a file of tuning.* values: weights, rho, OS_ref, bounds…)",
    )
    parser.add_argument(
        "--mode", choices=MODES, default=None, help="simulation mode of J (default: tuning.mode)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PRESET.yaml",
        help="write the tuned gains as a controller preset file (for --params-file)",
    )
    parser.add_argument("--name", default=None, help="preset name in --out (default: pid_<method>_tuned)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    parser.add_argument(
        "--evaluate",
        default=None,
        metavar="PRESET",
        help="print J and its parts for a preset name or a preset file, then exit",
    )
    parser.add_argument(
        "--retune", default=None, metavar="LAW", help="grid retune instead of PID tuning: mrc"
    )
    parser.add_argument("--grid-wn", default=None, metavar="A:B:N", help="retune wn grid, linspace(A, B, N)")
    parser.add_argument(
        "--grid-tau", default=None, metavar="A:B:STEP", help="retune tau_f grid, A to B by STEP"
    )
    parser.add_argument("--fine-grid-wn", default=None, metavar="A:B:N", help="retune fine wn grid")
    parser.add_argument("--fine-grid-tau", default=None, metavar="A:B:STEP", help="retune fine tau_f grid")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes for J (default 1)")
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask distributed scheduler address (e.g. tcp://host:8786) to evaluate J on",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_config_arguments(parser, also=SETTINGS_FILE)
    add_format_argument(parser)
    parser.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace, config: SilConfig) -> TuningSettings:
    """tuning.yaml (--config-dir's, else the package's), then --params-file, then the flags, validated."""
    base = args.config_dir / SETTINGS_FILE if args.config_dir else None
    if base is not None and not base.exists():
        raise TuningError(f"--config-dir {args.config_dir}: no {SETTINGS_FILE} (copy the package's into it)")
    settings = load_settings([base] if base else None, extra=args.params_file)
    scenarios = None
    if args.scenarios is not None:
        scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
        if not scenarios:
            raise TuningError("--scenarios: give at least one scenario name")
    settings = settings.with_overrides(
        budget=args.budget, seed=args.seed, population=args.population, scenarios=scenarios, mode=args.mode
    )
    for scenario in settings.scenarios:
        if scenario not in config.scenarios:
            raise TuningNameError("scenario", scenario, list(config.scenarios))
    if settings.mode == "sampled" and args.discretization != "tustin":
        raise TuningError(
            "tune evaluates J with the Tustin PID in sampled mode; --discretization must be tustin"
        )
    return settings


#: Options that only one of the three modes uses (as argparse names them), and their unset value.
MODE_OPTIONS: dict[str, dict[str, object]] = {
    "--method": {
        "budget": None, "seed": None, "population": None, "out": None, "name": None, "force": False,
        "workers": 1, "scheduler": None,
    },
    "--retune": {"grid_wn": None, "grid_tau": None, "fine_grid_wn": None, "fine_grid_tau": None},
    "--evaluate": {},
}  # fmt: skip


def _check_mode(args: argparse.Namespace, config: SilConfig) -> None:
    """One of --method, --evaluate, --retune, and no option of another: an ignored option misleads."""
    chosen = [mode for mode in MODE_OPTIONS if getattr(args, mode[2:]) is not None]
    if not chosen:
        raise TuningError(f"give --method ({', '.join(METHODS)}), --evaluate PRESET or --retune mrc")
    if len(chosen) > 1:
        raise TuningError(f"{' and '.join(chosen)}: give one of --method, --evaluate, --retune")
    for mode, options in MODE_OPTIONS.items():
        given = changed_options(args, options)
        if given and chosen != [mode]:
            raise TuningError(f"{', '.join(given)}: only with {mode}")
    if args.name is not None:
        if reason := name_refused(args.name, "--name"):
            raise TuningError(reason)
        if args.name in config.controllers and config.controller(args.name).law != "pid":
            law = config.controller(args.name).law
            raise TuningError(
                f"--name {args.name}: that is a preset of law '{law}'; tuned PID gains need a name of their "
                "own or a pid preset's"
            )


def run(args: argparse.Namespace) -> int:
    """Dispatch to tuning, evaluation or retuning."""
    config = load_from_args(args)
    settings = settings_from_args(args, config)
    _check_mode(args, config)
    if args.evaluate is not None:
        return run_evaluate(args, config, settings)
    if args.retune is not None:
        return run_retune(args, config, settings)
    if args.method not in METHODS:
        raise TuningNameError("tuning method", args.method, METHODS)
    refuse_existing(args.out, args.force)
    members = population_size(args.method, settings.population, len(settings.lower))
    with (
        ParallelMap(args.workers, args.scheduler) as mapper,
        tqdm(
            total=settings.budget // members * members,
            desc=f"tune {args.method}",
            unit="eval",
            file=sys.stderr,
            disable=True if args.no_progress else None,
            leave=False,
        ) as bar,
    ):

        def progress(evaluations: int, best: float) -> None:
            bar.update(evaluations)
            bar.set_postfix_str(f"best J {best:.6g}", refresh=False)

        result = tune(config, settings, args.method, name=args.name, mapper=mapper, progress=progress)
    if args.out is not None:
        write_preset(args.out, result)
    print(render_tune(result, args.format, args.out))
    return ExitCode.OK


def parts_results(name: str, parts: dict[str, dict[str, float]]) -> dict[str, dict[str, dict[str, float]]]:
    """{scenario: {name: {metric…, J}}}: the shape ``render_results`` and the JSON convention use."""
    return {scenario: {name: dict(values)} for scenario, values in parts.items()}


def parts_table(parts: dict[str, dict[str, float]], total: float, fmt: str) -> str:
    """One row per scenario (J's raw metrics and the scenario's share of J), then the total."""
    table = [["scenario", *COLUMNS]]
    table += [[scenario, *(format_number(values[c]) for c in COLUMNS)] for scenario, values in parts.items()]
    table.append(["total", *([""] * len(COST_METRICS)), format_number(total)])
    return render_table(table, fmt)


def render_tune(result: TuneResult, fmt: str, out: Path | None) -> str:
    """The tune report in the requested format."""
    summary: dict[str, Any] = {
        "method": result.method,
        "name": result.name,
        "gains": result.gains,
        "J": result.cost,
        "evaluations": result.evaluations,
        "budget": result.budget,
        "seed": result.seed,
        "mode": result.mode,
        "scenarios": list(result.scenarios),
        "noise_seed": result.noise_seed,
        "wall_s": result.wall_s,
        "J_reference_presets": result.references,
        "preset_file": str(out) if out else None,
    }
    if fmt == "json":
        return to_json({"tune": summary, "metrics": parts_results(result.name, result.parts)})
    if fmt == "csv":
        return render_results(parts_results(result.name, result.parts), "csv")
    gains = "  ".join(f"{k} = {v:.6g}" for k, v in result.gains.items())
    refs = ", ".join(f"J({k}) = {format_number(v)}" for k, v in result.references.items())
    lines = [
        f"tune {result.method}: seed {result.seed}, {result.evaluations} of {result.budget} evaluations, "
        f"{result.wall_s:.1f} s, mode {result.mode}, noise seed {result.noise_seed}",
        f"preset {result.name}: {gains}",
        f"J = {format_number(result.cost)}" + (f"   (paper gains: {refs})" if refs else ""),
        "",
        parts_table(result.parts, result.cost, "markdown" if fmt == "markdown" else "text"),
    ]
    if out is not None:
        lines += [
            "",
            f"wrote {out}: surge-sil simulate --params-file {out} --controller {result.name} "
            f"--mode {result.mode} --scenario {','.join(result.scenarios)}",
        ]
    return "\n".join(lines)


def run_evaluate(args: argparse.Namespace, config: SilConfig, settings: TuningSettings) -> int:
    """J and its parts for a preset name, or for every preset a preset file defines."""
    target = Path(args.evaluate)
    if target.suffix in (".yaml", ".yml") or target.is_file():
        presets = preset_names_in(target)
        config = load_config(config.files, extra=[target])
        validate_designs(config)
    else:
        presets = [args.evaluate]
    evaluated = evaluate_presets(config, settings, presets)
    results: dict[str, dict[str, dict[str, float]]] = {}
    for preset, entry in evaluated.items():
        for scenario, values in entry["parts"].items():
            results.setdefault(scenario, {})[preset] = values
    if args.format == "json":
        print(
            to_json(
                {
                    "evaluate": {
                        p: {"J": e["J"], "mode": settings.mode, "noise_seed": settings.noise_seed}
                        for p, e in evaluated.items()
                    },
                    "metrics": results,
                }
            )
        )
    elif args.format == "csv":
        print(render_results(results, "csv"))
    else:
        blocks = [
            f"J of {preset} ({settings.mode}, noise seed {settings.noise_seed}) = "
            f"{format_number(entry['J'])}\n\n"
            + parts_table(entry["parts"], entry["J"], "markdown" if args.format == "markdown" else "text")
            for preset, entry in evaluated.items()
        ]
        print("\n\n".join(blocks))
    return ExitCode.OK


def _grid(args_value: str | None, default: tuple, parse: Any, build: Any) -> np.ndarray:
    return build(*(parse(args_value) if args_value else default))


def run_retune(args: argparse.Namespace, config: SilConfig, settings: TuningSettings) -> int:
    """MRC-R*: coarse (paper) and fine grid optima of ∫u² on the wave case subject to OS ≤ 5 %."""
    if args.retune not in RETUNE_LAWS:
        raise TuningNameError("retune law", args.retune, RETUNE_LAWS)
    rt = settings.retune
    mode = args.mode or "continuous"
    coarse = retune_mrc(
        config,
        settings,
        _grid(args.grid_wn, rt.grid_wn, parse_linspace, linspace_grid),
        _grid(args.grid_tau, rt.grid_tau, parse_steps, step_grid),
        mode=mode,
    )
    fine = retune_mrc(
        config,
        settings,
        _grid(args.fine_grid_wn, rt.fine_grid_wn, parse_linspace, linspace_grid),
        _grid(args.fine_grid_tau, rt.fine_grid_tau, parse_steps, step_grid),
        mode=mode,
    )
    explanation = explain(coarse, fine)
    rows = {"coarse": coarse, "fine": fine}
    if args.format == "json":
        print(
            to_json(
                {
                    "retune": {
                        "law": "mrc",
                        "scenario": rt.scenario,
                        "mode": mode,
                        "zeta": rt.zeta,
                        "overshoot_max": rt.overshoot_max,
                        **{
                            name: {
                                "wn": g.best_wn,
                                "tau_f": g.best_tau,
                                "u2": g.best_u2,
                                "overshoot_pct": g.best_overshoot,
                                "points": int(g.u2.size),
                                "feasible": int(g.feasible.sum()),
                                "wn_grid": g.wn.tolist(),
                                "tau_grid": g.tau.tolist(),
                            }
                            for name, g in rows.items()
                        },
                        "explanation": explanation,
                    }
                }
            )
        )
        return ExitCode.OK
    table = [["grid", "wn [rad/s]", "tau_f [s]", "∫u²dt", "OS [%]", "points", "feasible"]]
    table += [
        [
            name,
            f"{g.best_wn:.4f}",
            f"{g.best_tau:.4g}",
            format_number(g.best_u2),
            format_number(g.best_overshoot),
            str(g.u2.size),
            str(int(g.feasible.sum())),
        ]
        for name, g in rows.items()
    ]
    fmt = "markdown" if args.format == "markdown" else "csv" if args.format == "csv" else "text"
    if fmt == "csv":
        print(render_table(table, "csv"))
        return ExitCode.OK
    print(
        f"MRC-R* retune on '{rt.scenario}' ({mode}): minimise ∫u² dt subject to "
        f"OS <= {rt.overshoot_max:g} %, "
        f"zeta = {rt.zeta:g}\n"
    )
    print(render_table(table, fmt))
    print("\n" + explanation)
    return ExitCode.OK

"""Tune a PID on J, evaluate presets on J with the core simulator, and write tuned presets."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from surge_sil.core.config import SilConfig, load_yaml_file
from surge_sil.core.safe_yaml import dump_parameter_yaml
from surge_sil.core.simulate import simulate
from surge_sil.parallel import ParallelMap, chunked
from surge_sil.tuning.cost import COST_METRICS, Cost, scenario_cost
from surge_sil.tuning.errors import TuningError, TuningNameError
from surge_sil.tuning.methods import Progress, minimise
from surge_sil.tuning.settings import PARAMETER_NAMES, TuningSettings

#: The paper's tuned gains that every default tune must beat (SPEC §4 presets).
REFERENCE_PRESETS = ("pid_de", "pid_woa")


@dataclass(frozen=True)
class TuneResult:
    """What ``tune`` reports: gains, J and its per-scenario parts, evaluations, seed, wall time."""

    method: str
    name: str
    gains: dict[str, float]
    cost: float
    parts: dict[str, dict[str, float]]
    evaluations: int
    budget: int
    seed: int
    mode: str
    scenarios: tuple[str, ...]
    noise_seed: int
    wall_s: float
    references: dict[str, float] = field(default_factory=dict)


class PopulationCost:
    """J of a population in contiguous chunks over a ``ParallelMap``, in order: worker-count independent."""

    def __init__(self, cost: Cost, mapper: ParallelMap | None = None) -> None:
        self.cost = cost
        self.mapper = mapper

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """J of every row of θ (P, 4)."""
        if self.mapper is None or self.mapper.parallelism <= 1:
            return self.cost(theta)
        return np.concatenate(self.mapper.map(self.cost, chunked(theta, self.mapper.parallelism)))


def tune(
    config: SilConfig,
    settings: TuningSettings,
    method: str,
    *,
    name: str | None = None,
    mapper: ParallelMap | None = None,
    progress: Progress | None = None,
) -> TuneResult:
    """Minimise J over the bounds with ``method`` at the settings' budget and seed."""
    cost = Cost(config, settings)
    started = time.perf_counter()
    result = minimise(
        method,
        PopulationCost(cost, mapper),
        np.array(settings.lower),
        np.array(settings.upper),
        budget=settings.budget,
        seed=settings.seed,
        population=settings.population,
        options=settings.method_options.get(method),
        progress=progress,
    )
    wall = time.perf_counter() - started
    breakdown = cost.breakdown(result.x[None])
    references = {}
    for preset in REFERENCE_PRESETS:
        spec = config.controllers.get(preset)
        if spec is not None and spec.law == "pid":
            references[preset] = float(
                cost(np.array([[spec.params.get(k, 0.0) for k in PARAMETER_NAMES]]))[0]
            )
    return TuneResult(
        method=method,
        name=name or f"pid_{method}_tuned",
        gains={k: float(v) for k, v in zip(PARAMETER_NAMES, result.x, strict=True)},
        cost=float(breakdown.total[0]),
        parts=breakdown.candidate(0),
        evaluations=result.evaluations,
        budget=settings.budget,
        seed=settings.seed,
        mode=cost.mode,
        scenarios=tuple(cost.scenarios),
        noise_seed=settings.noise_seed,
        wall_s=wall,
        references=references,
    )


def evaluate_presets(config: SilConfig, settings: TuningSettings, presets: list[str]) -> dict[str, dict]:
    """J of existing presets of any law, from ``simulate`` + its metrics: {preset: {J, parts}}."""
    out: dict[str, dict] = {}
    for preset in presets:
        spec = config.controller(preset)
        parts: dict[str, dict[str, float]] = {}
        for scenario in settings.scenarios:
            if scenario not in config.scenarios:
                raise TuningNameError("scenario", scenario, list(config.scenarios))
            metrics = simulate(config, scenario, spec, mode=settings.mode, seed=settings.noise_seed).metrics()
            values = {k: float(np.asarray(metrics[k])[0]) for k in COST_METRICS}
            parts[scenario] = {**values, "J": float(scenario_cost(values, settings))}
        out[preset] = {"J": sum(p["J"] for p in parts.values()), "parts": parts}
    return out


def preset_document(name: str, gains: dict[str, float]) -> dict:
    """A controller preset as a ROS 2 parameter file for ``load_config(extra=[...])`` and the nodes."""
    return {
        "/**": {
            "ros__parameters": {"controller_names": [name], "controllers": {name: {"law": "pid", **gains}}}
        }
    }


def write_preset(path: Path | str, result: TuneResult) -> Path:
    """Write the tuned gains as a preset file (with a comment saying how they were found)."""
    path = Path(path)
    header = (
        f"# PID preset tuned by `surge-sil tune --method {result.method} --budget {result.budget} "
        f"--seed {result.seed} --mode {result.mode}`\n"
        f"# J = {result.cost!r} over {', '.join(result.scenarios)} (noise seed {result.noise_seed}); "
        f"load with --params-file {path.name}\n"
    )
    try:
        path.write_text(
            header + dump_parameter_yaml(preset_document(result.name, result.gains), sort_keys=False)
        )
    except OSError as error:
        raise TuningError(f"cannot write the preset to {path}: {error.strerror}") from None
    return path


def preset_names_in(path: Path | str) -> list[str]:
    """The ``controller_names`` a preset file defines (what ``--evaluate FILE`` evaluates)."""
    document = load_yaml_file(path)
    try:
        names = document["/**"]["ros__parameters"]["controller_names"]
    except (KeyError, TypeError) as error:
        raise TuningError(f"{path}: not a controller preset file ({type(error).__name__}: {error})") from None
    if not isinstance(names, list) or not names:
        raise TuningError(f"{path}: controller_names must be a non-empty list")
    return [str(n) for n in names]

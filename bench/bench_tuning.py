"""Tuning speed: the batched 4-scenario J against python-control forced_response, and full default tunes.

Run: python bench/bench_tuning.py [--methods pso,de,woa]. Prints times and ratios measured in this run.
Targets (issue 5): one 4-scenario evaluation of J amortised over a population of 30 costs <= 2 ms and is
>= 25x faster than the same J computed with python-control's forced_response (the baseline, measured here
on the same exact-ZOH closed loop, single-threaded like ours); a full default tune of one method <= 60 s;
each method's J below J at the paper's pid_de and pid_woa gains.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import control
import numpy as np
from threadpoolctl import threadpool_limits

from surge_sil.core.config import ControllerSpec, load_config
from surge_sil.core.controllers import design
from surge_sil.core.metrics import compute_metrics
from surge_sil.core.plant import plant_state_space
from surge_sil.core.scenarios import exogenous
from surge_sil.core.simulate import interconnect
from surge_sil.tuning.cost import Cost, scenario_cost
from surge_sil.tuning.run import tune
from surge_sil.tuning.settings import PARAMETER_NAMES, load_settings

POPULATION = 30


def timings(fn, repeats: int) -> tuple[float, float]:
    """Best and median wall time of ``repeats`` calls (best is robust to other load on a shared machine)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def python_control_cost(config, settings, gains: np.ndarray) -> float:
    """J of one candidate the plain way: python-control closed loop, ZOH, forced_response per scenario."""
    spec = ControllerSpec(name="c", law="pid", params=dict(zip(PARAMETER_NAMES, gains, strict=True)))
    loop = interconnect(plant_state_space(config.plant), design(spec, config.plant).realisation)
    system = control.sample_system(control.ss(loop.a, loop.b, loop.c, loop.d), config.plant.dt, method="zoh")
    total = 0.0
    for name in settings.scenarios:
        scenario = config.scenarios[name]
        samples = round(scenario.window / config.plant.dt) + 1
        ex = exogenous(scenario, config.plant.dt, [settings.noise_seed], samples)
        response = control.forced_response(system, T=ex.t, U=np.stack([ex.r, ex.d[0], ex.n[0]]))
        y, u = response.outputs
        total += float(
            scenario_cost(compute_metrics(ex.t, y, u, scenario.reference, scenario.window), settings)
        )
    return total


def main() -> int:
    """Measure, print, and exit 1 if a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="pso,de,woa", help="methods to time a full default tune of")
    args = parser.parse_args()
    config, settings = load_config(), load_settings()
    cost = Cost(config, settings)
    rng = np.random.default_rng(0)
    population = rng.uniform([50.0, 0.0, 0.0, 0.01], [200.0, 80.0, 1.0, 10.0], size=(POPULATION, 4))
    cost(population)  # warm up

    batched, batched_median = (t / POPULATION for t in timings(lambda: cost(population), 15))
    baseline_set = population[:5]
    with threadpool_limits(1, "blas"):
        reference = np.array([python_control_cost(config, settings, g) for g in baseline_set])
        baseline, baseline_median = (
            t / len(baseline_set)
            for t in timings(lambda: [python_control_cost(config, settings, g) for g in baseline_set], 3)
        )
    agreement = float(np.max(np.abs(cost(baseline_set) - reference) / reference))
    ratio = baseline / batched
    ok = batched <= 2e-3 and ratio >= 25
    print(
        f"4-scenario J, batched over a population of {POPULATION}: {batched * 1e3:.3f} ms per candidate, "
        "best of 15 "
        f"(median {batched_median * 1e3:.3f} ms; target <= 2 ms: {'OK' if batched <= 2e-3 else 'MISSED'}, "
        f"{2e-3 / batched:.1f}x under)"
    )
    print(
        f"python-control forced_response, same J one candidate at a time: {baseline * 1e3:.1f} ms per "
        "candidate, "
        f"best of 3 (median {baseline_median * 1e3:.1f} ms; J agrees to {agreement:.1e} relative)"
    )
    print(
        f"speed-up: {ratio:.1f}x best vs best, {baseline_median / batched_median:.1f}x median vs median "
        f"(target >= 25x: {'OK' if ratio >= 25 else 'MISSED'})"
    )

    paper = {
        name: float(
            cost(np.array([[config.controllers[name].params.get(k, 0.0) for k in PARAMETER_NAMES]]))[0]
        )
        for name in ("pid_de", "pid_woa")
    }
    print(f"J at the paper's gains: pid_de {paper['pid_de']:.4f}, pid_woa {paper['pid_woa']:.4f}")
    for method in args.methods.split(","):
        result = tune(config, settings, method)
        beats = result.cost < min(paper.values())
        ok &= result.wall_s <= 60 and beats
        print(
            f"full default tune {method} (budget {settings.budget}, seed {settings.seed}): "
            f"{result.wall_s:.1f} s (target <= 60 s: {'OK' if result.wall_s <= 60 else 'MISSED'}; "
            f"{60 / result.wall_s:.1f}x under), "
            f"J = {result.cost:.4f} ({'below' if beats else 'NOT below'} both paper presets), "
            f"gains " + ", ".join(f"{k} {v:.4g}" for k, v in result.gains.items())
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

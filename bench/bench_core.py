"""Offline-core speed: the 600-run noise+wave Monte Carlo, and one run against python-control.

Run: python bench/bench_core.py (no options; python-control comes with the `test` extra). Prints wall
times and ratios measured in this run.
Targets (issue 2): Monte Carlo (100 seeds × 6 presets × 10,001 samples) ≤ 10 s; one simulation
≥ 20× faster than python-control's forced_response on the same closed loop.
"""

from __future__ import annotations

import argparse
import statistics
import time

import control
import numpy as np
from threadpoolctl import threadpool_limits

from surge_sil.core.config import load_config
from surge_sil.core.controllers import design
from surge_sil.core.plant import plant_state_space
from surge_sil.core.simulate import cached_closed_loop, closed_loop, interconnect, lifted_response, simulate


def best_of(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    """Measure and print."""
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help, and no options
    config = load_config()
    presets = list(config.controllers)
    simulate(config, "noise_wave", "mrc", mode="continuous", runs=2)  # warm caches/imports

    def monte_carlo() -> None:
        for preset in presets:
            simulate(config, "noise_wave", preset, mode="continuous", seed=0, runs=100).metrics()

    mc = best_of(monte_carlo, 3)
    print(
        f"Monte Carlo 600 runs x 10,001 samples (continuous, metrics included): {mc:.2f} s "
        f"(target <= 10 s: {'OK' if mc <= 10 else 'MISSED'}; {mc / 600 * 1e3:.2f} ms per run)"
    )

    spec = config.controller("mrc")
    ctrl = design(spec, config.plant)
    loop = interconnect(plant_state_space(config.plant), ctrl.realisation)
    system = control.ss(loop.a, loop.b, loop.c, loop.d)
    result = simulate(config, "noise_wave", "mrc", mode="continuous", seed=0)
    t = result.t
    inputs = np.stack([result.r[0], result.d[0], result.n[0]])

    def ours_cold() -> None:
        cached_closed_loop.cache_clear()
        simulate(config, "noise_wave", "mrc", mode="continuous", seed=0)

    def ours_warm() -> None:
        simulate(config, "noise_wave", "mrc", mode="continuous", seed=0)

    discrete = closed_loop(config.plant, ctrl, "continuous")
    w = np.stack([result.r[0], result.d[0], result.n[0]], axis=-1)[None]

    def ours_given_loop() -> None:
        lifted_response(discrete, w)

    def theirs() -> None:
        control.forced_response(system, T=t, U=inputs)

    reference = control.forced_response(system, T=t, U=inputs)
    deviation = np.max(np.abs(reference.outputs[0] - result.y[0])) / np.ptp(result.y[0])
    theirs_time = best_of(theirs, 7)
    with threadpool_limits(1, "blas"):  # entered once: both sides single-threaded, no per-call set-up
        theirs_single = best_of(theirs, 7)
        loop_time = best_of(ours_given_loop, 25)
    cold, warm = best_of(ours_cold, 25), best_of(ours_warm, 25)
    print(
        f"python-control forced_response on the continuous closed loop (its own input interpolation; "
        f"max |dy| / range vs ours = {deviation:.1e}): {theirs_time * 1e3:.1f} ms with default BLAS "
        f"threads, {theirs_single * 1e3:.1f} ms single-threaded"
    )
    for label, mine in (
        ("simulate() from the preset name, design and discretisation included (cold cache)", cold),
        ("simulate() again for another seed (closed loop cached)", warm),
        ("simulation of the same closed loop alone (what forced_response does)", loop_time),
    ):
        strict = theirs_single / mine
        print(
            f"ours, {label}: {mine * 1e3:.2f} ms -> {theirs_time / mine:.1f}x (default threads), "
            f"{strict:.1f}x vs single-threaded baseline (target >= 20x: {'OK' if strict >= 20 else 'MISSED'})"
        )


if __name__ == "__main__":
    main()

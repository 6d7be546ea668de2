"""Throughput of `surge-sil campaign --jobs 2` against `--jobs 1` on the same matrix, in the same run.

Runs the one matrix (default: mrc,pid_woa × nominal × 4 seeds, 10 s of simulated time each) as a whole
command, first with --jobs 1 and then with --jobs 2 (alternating, --repeats times, each into a fresh
--out), and prints runs per minute of each and their ratio (target on 2 cores: >= 1.5x), together with
the load average before and after, since a busy machine takes the second core away. It also prints
how many cores the machine kept busy and the CPU time a run took under each setting (/proc/stat, the
whole machine, medians): the ratio is the product of the cores gained and the CPU a run saved, which
tells a run that already keeps both cores busy alone from a run that costs more side by side. Then the
same ratio once every slot is warm (the campaign's head and tail left out), what a longer matrix tends
to, and the ratio two cores allow at equal CPU a run (2 / the cores a lone run keeps busy). Also checks
that both give the same metrics (lockstep runs are deterministic).

Usage: python bench/bench_campaign.py [--seeds 0:4] [--duration 10] [--repeats 1] [--domains 175-189]
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is set for everything it starts)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def busy_cpu_seconds() -> float:
    """CPU seconds the whole machine has spent busy so far (every CPU, from /proc/stat)."""
    jiffies = [int(value) for value in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    idle = jiffies[3] + jiffies[4]  # idle and iowait; guest time is already in user
    return (sum(jiffies) - idle) / os.sysconf("SC_CLK_TCK")


def campaign(out: Path, jobs: int, args: argparse.Namespace) -> tuple[float, float, dict[str, dict], float]:
    """Wall seconds, busy CPU seconds, metrics by name and steady runs/min of one `surge-sil campaign`."""
    command = [sys.executable, "-m", "surge_sil.cli", "campaign", "--controller", args.controller]
    command += ["--scenario", args.scenario, "--seeds", args.seeds, "--duration", str(args.duration)]
    command += ["--jobs", str(jobs), "--out", str(out), "--domains", args.domains, "--progress", "lines"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    started, busy = time.perf_counter(), busy_cpu_seconds()
    result = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    wall, busy = time.perf_counter() - started, busy_cpu_seconds() - busy
    if result.returncode != 0:
        sys.exit(f"campaign --jobs {jobs} failed ({result.returncode}):\n{result.stderr}")
    runs = json.loads((out / "campaign.json").read_text())["runs"]
    return wall, busy, {run["name"]: run["metrics"] for run in runs}, steady_rate(runs)


def steady_rate(runs: list[dict]) -> float:
    """Runs per minute once every slot is warm: each slot's (domain's) runs after its first, slots summed.

    Leaves out the campaign's head (each worker's imports and cold first run) and tail (report.html),
    which a longer matrix spreads thinner: what the ratio tends to as the matrix grows.
    """
    by_slot: dict[int, list[float]] = {}
    for run in runs:
        by_slot.setdefault(run["domain"], []).append(run["wall_s"])
    return sum(60.0 * (len(walls) - 1) / sum(walls[1:]) for walls in by_slot.values() if len(walls) > 1)


def main() -> None:
    """Measure both settings alternately and print the throughput ratio."""
    # no abbreviations: bench_graph.py's --domain N, typed here, was taken as --domains N (one domain)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("--controller", default="mrc,pid_woa")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--seeds", default="0:4")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--domains", default="175-189")
    args = parser.parse_args()
    walls: dict[int, list[float]] = {1: [], 2: []}
    busy: dict[int, list[float]] = {1: [], 2: []}
    metrics: dict[int, dict[str, dict]] = {}
    steady: dict[int, list[float]] = {1: [], 2: []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as scratch:
        for repeat in range(args.repeats):
            for jobs in (1, 2):
                wall, cpu, metrics[jobs], warm = campaign(Path(scratch) / f"jobs{jobs}-{repeat}", jobs, args)
                walls[jobs].append(wall)
                steady[jobs].append(warm)
                busy[jobs].append(cpu)
                done = f"{len(metrics[jobs])} runs in {wall:.1f} s, {cpu:.1f} CPU s"
                print(f"--jobs {jobs}: {done}", file=sys.stderr)
    load_after = os.getloadavg()
    runs = len(metrics[1])
    rate = {jobs: runs / statistics.median(w) * 60.0 for jobs, w in walls.items()}
    # medians of both, so that the two factors below multiply to the ratio exactly
    cores = {jobs: statistics.median(busy[jobs]) / statistics.median(walls[jobs]) for jobs in walls}
    cpu_a_run = {jobs: statistics.median(busy[jobs]) / runs for jobs in walls}
    print(
        f"matrix: {args.controller} x {args.scenario} x seeds {args.seeds}, "
        f"{args.duration:g} s each ({runs} runs)"
    )
    print(f"CPUs: {os.cpu_count()}; load average before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    for jobs in (1, 2):
        print(
            f"--jobs {jobs}: {statistics.median(walls[jobs]):.1f} s wall, {rate[jobs]:.1f} runs/min; "
            f"{cores[jobs]:.2f} cores busy, {cpu_a_run[jobs]:.2f} CPU s a run"
        )
    print(f"throughput ratio --jobs 2 / --jobs 1: {rate[2] / rate[1]:.2f}x (target >= 1.5x on 2 cores)")
    print(
        f"  = {cores[2] / cores[1]:.2f} (cores busy, --jobs 2 / --jobs 1) "
        f"x {cpu_a_run[1] / cpu_a_run[2]:.2f} (CPU a run, --jobs 1 / --jobs 2)"
    )
    warm = {jobs: statistics.median(rates) for jobs, rates in steady.items()}
    print(
        f"once every slot is warm (each slot's runs after its first): --jobs 1 {warm[1]:.1f}, --jobs 2 "
        f"{warm[2]:.1f} runs/min: {warm[2] / warm[1]:.2f}x; two cores allow about 2 / {cores[1]:.2f} cores "
        f"busy = {2 / cores[1]:.2f}x at equal CPU a run"
    )
    print(f"metrics identical: {metrics[1] == metrics[2]}")


if __name__ == "__main__":
    main()

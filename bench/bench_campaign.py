"""Throughput of `surge-sil campaign --jobs 2` against `--jobs 1` on the same matrix, in the same run.

Runs the one matrix (default: mrc,pid_woa × nominal × 4 seeds, 10 s of simulated time each) as a whole
command, first with --jobs 1 and then with --jobs 2 (alternating, --repeats times, each into a fresh
--out), and prints runs per minute of each and their ratio (target on 2 cores: >= 1.5x), together with
the load average before and after, since a busy machine takes the second core away. Also checks that
both give the same metrics (lockstep runs are deterministic).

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


def campaign(out: Path, jobs: int, args: argparse.Namespace) -> tuple[float, dict[str, dict]]:
    """Wall seconds of one whole `surge-sil campaign` command, and its runs' metrics by name."""
    command = [sys.executable, "-m", "surge_sil.cli", "campaign", "--controller", args.controller]
    command += ["--scenario", args.scenario, "--seeds", args.seeds, "--duration", str(args.duration)]
    command += ["--jobs", str(jobs), "--out", str(out), "--domains", args.domains, "--progress", "lines"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    started = time.perf_counter()
    result = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        sys.exit(f"campaign --jobs {jobs} failed ({result.returncode}):\n{result.stderr}")
    runs = json.loads((out / "campaign.json").read_text())["runs"]
    return wall, {run["name"]: run["metrics"] for run in runs}


def main() -> None:
    """Measure both settings alternately and print the throughput ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="mrc,pid_woa")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--seeds", default="0:4")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--domains", default="175-189")
    args = parser.parse_args()
    walls: dict[int, list[float]] = {1: [], 2: []}
    metrics: dict[int, dict[str, dict]] = {}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as scratch:
        for repeat in range(args.repeats):
            for jobs in (1, 2):
                wall, metrics[jobs] = campaign(Path(scratch) / f"jobs{jobs}-{repeat}", jobs, args)
                walls[jobs].append(wall)
                print(f"--jobs {jobs}: {len(metrics[jobs])} runs in {wall:.1f} s", file=sys.stderr)
    load_after = os.getloadavg()
    runs = len(metrics[1])
    rate = {jobs: runs / statistics.median(w) * 60.0 for jobs, w in walls.items()}
    print(
        f"matrix: {args.controller} x {args.scenario} x seeds {args.seeds}, "
        f"{args.duration:g} s each ({runs} runs)"
    )
    print(f"CPUs: {os.cpu_count()}; load average before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    for jobs in (1, 2):
        print(f"--jobs {jobs}: {statistics.median(walls[jobs]):.1f} s wall, {rate[jobs]:.1f} runs/min")
    print(f"throughput ratio --jobs 2 / --jobs 1: {rate[2] / rate[1]:.2f}x (target >= 1.5x on 2 cores)")
    print(f"metrics identical: {metrics[1] == metrics[2]}")


if __name__ == "__main__":
    main()

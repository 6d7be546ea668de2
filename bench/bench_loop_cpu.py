"""Where a multi-process lockstep run's time goes: CPU and context switches per step, per node and thread.

Runs ``surge-sil run`` with the given arguments (a multi-process lockstep run), reads every thread of
every node process from /proc when the plant reports t = 0 (its report file says "running") and again
when it reports the end, and prints the difference per step: CPU time (utime + stime, clock ticks, so
about 1 us a step over a 50 s run), voluntary and involuntary context switches; per node, then per
thread (main thread, Fast DDS shared-memory listener ``dds.shm.*``, event thread ``dds.ev.*``) with
``--threads``. CPU time per step is what to compare on a shared machine (wall time there is noise);
run A/B pairs back to back. Linux only.

Usage: python bench/bench_loop_cpu.py [--threads] [surge-sil run arguments ...]
e.g.   python bench/bench_loop_cpu.py --threads --scenario noise_wave --controller pid_pso --bag /tmp/b1
(set ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST yourself; the run's stderr line is printed)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
NODE_NAME = re.compile(r"(\w+_node)")
#: Between snapshots the plant's report is polled this often [s]; the threads are read only twice (and
#: every RESNAPSHOT_S, in case a node exits before the end is seen) so the reading costs next to nothing.
POLL_S = 0.005
RESNAPSHOT_S = 0.5

Threads = dict[tuple[str, int], tuple[str, float, int, int]]  # (node, tid) -> (comm, cpu s, vcs, ivcs)


def descendants(root: int) -> list[int]:
    """Every process below ``root`` (through /proc/<pid>/task/<tid>/children)."""
    found, todo = [], [root]
    while todo:
        pid = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tasks:
            try:
                children = [int(c) for c in Path(f"/proc/{pid}/task/{tid}/children").read_text().split()]
            except OSError:
                continue
            found += children
            todo += children
    return found


def node_of(pid: int) -> str | None:
    """The bench node a process runs (from its command line), None for anything else."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_text().split("\0")
    except OSError:
        return None
    names = [m.group(1) for m in map(NODE_NAME.search, argv[:3]) if m]
    return names[0] if names else None


def report_file(pids: Iterable[int]) -> Path | None:
    """The plant's report file: next to the run.yaml its command line names."""
    for pid in pids:
        if node_of(pid) != "plant_node":
            continue
        argv = Path(f"/proc/{pid}/cmdline").read_text().split("\0")
        return next((Path(a).parent / "plant_report.json" for a in argv if a.endswith("run.yaml")), None)
    return None


def snapshot(nodes: dict[int, str]) -> Threads:
    """CPU seconds and context switches of every thread of the node processes."""
    threads: Threads = {}
    for pid, node in nodes.items():
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
                status = Path(f"/proc/{pid}/task/{tid}/status").read_text()
            except OSError:
                continue
            comm = stat[stat.index("(") + 1 : stat.rindex(")")]
            fields = stat[stat.rindex(")") + 2 :].split()
            cpu = (int(fields[11]) + int(fields[12])) * TICK_S
            vcs = int(re.search(r"^voluntary_ctxt_switches:\s+(\d+)", status, re.M).group(1))
            ivcs = int(re.search(r"^nonvoluntary_ctxt_switches:\s+(\d+)", status, re.M).group(1))
            threads[(node, int(tid))] = (comm, cpu, vcs, ivcs)
    return threads


def status_of(path: Path | None) -> str | None:
    """The status in the plant's report (None while it has not written one)."""
    if path is None or not path.exists():
        return None
    try:
        return json.loads(path.read_text()).get("status")
    except (OSError, ValueError):
        return None


def main() -> None:
    """Run the command, take the two snapshots, print the figures per step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", action="store_true", help="also print every thread")
    args, run_args = parser.parse_known_args()
    command = [sys.executable, "-m", "surge_sil.cli", "run", *run_args]
    run = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    nodes: dict[int, str] = {}
    report: Path | None = None
    start: Threads | None = None
    latest: Threads = {}
    last_read = 0.0
    while run.poll() is None:
        if start is None:
            nodes = {pid: name for pid in descendants(run.pid) if (name := node_of(pid))}
            report = report or report_file(nodes)
        status = status_of(report)
        if start is None and status == "running":
            start, last_read = snapshot(nodes), time.monotonic()
        elif start is not None and status not in (None, "running"):
            latest.update(snapshot(nodes))
            break
        elif start is not None and time.monotonic() - last_read > RESNAPSHOT_S:
            latest.update(snapshot(nodes))
            last_read = time.monotonic()
        time.sleep(POLL_S)
    _, stderr = run.communicate()
    lines = stderr.strip().splitlines()
    print(lines[-1] if lines else "(no output)")
    if start is None or run.returncode != 0:
        raise SystemExit(f"no complete lockstep run to measure (exit {run.returncode})")
    found = re.search(r"(\d+) samples", stderr)
    steps = int(found.group(1)) if found else 1
    per_node: dict[str, list[float]] = {}
    rows = []
    for key, (comm, cpu, vcs, ivcs) in sorted(latest.items()):
        if key not in start:
            continue
        _, cpu0, vcs0, ivcs0 = start[key]
        delta = (cpu - cpu0, vcs - vcs0, ivcs - ivcs0)
        totals = per_node.setdefault(key[0], [0.0, 0.0, 0.0])
        for i, value in enumerate(delta):
            totals[i] += value
        rows.append((key[0], comm, *delta))

    def figures(cpu: float, vcs: float, ivcs: float) -> str:
        return f"{cpu / steps * 1e6:7.1f} us CPU  {vcs / steps:5.2f} vcs  {ivcs / steps:5.2f} ivcs a step"

    for node, totals in sorted(per_node.items()):
        print(f"{node:16s} {figures(*totals)}")
    print(f"{'all nodes':16s} {sum(v[0] for v in per_node.values()) / steps * 1e6:7.1f} us CPU a step")
    if args.threads:
        for node, comm, *delta in rows:
            if max(delta) / steps >= 0.01:  # threads that did something a step (not the idle ones)
                print(f"  {node:16s} {comm:16s} {figures(*delta)}")


if __name__ == "__main__":
    main()

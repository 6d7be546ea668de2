"""CPU placement of a multi-process lockstep run: from t = 0 the loop's nodes share one CPU.

The other nodes get the CPUs no run holds, and the run's own once another run takes theirs; every node
runs SCHED_BATCH. The plant reports the CPUs its main thread may run on and its scheduling policy at the
end of the run, so both are seen from inside a real node process; with ``off``, and in real time, the
nodes keep every CPU the launcher has and the OS's scheduling.
"""

from __future__ import annotations

import fcntl
import os
import re
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import pytest

from surge_sil.core.config import default_config_files, load_config
from surge_sil.graph.launcher import RunOutcome, RunSpec, run
from surge_sil.graph.placement import lock_directory

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="placement needs two or more CPUs"),
]


def _short_run(tmp_path: Path, cpu_affinity: str, mode: str = "lockstep") -> RunOutcome:
    files = default_config_files()
    spec = RunSpec(
        config=load_config(files),
        config_files=files,
        scenario="noise_wave",
        controller="pid_woa",
        bag=tmp_path / "bag",
        duration=1.0,
        cpu_affinity=cpu_affinity,
        mode=mode,
    )
    return run(spec)


@pytest.mark.timeout(90)
def test_auto_puts_the_plant_alone_on_its_loop_cpu_once_the_run_starts(tmp_path: Path) -> None:
    allowed = os.sched_getaffinity(0)
    outcome = _short_run(tmp_path, "auto")
    assert outcome.plant_report.status == "ok" and outcome.plant_report.published == 201
    placed = re.fullmatch(r"loop on CPU (\d+), other nodes on CPU ([\d,]+); SCHED_BATCH", outcome.placement)
    assert placed, outcome.placement
    loop, others = int(placed.group(1)), {int(cpu) for cpu in placed.group(2).split(",")}
    assert loop in allowed and others <= allowed - {loop}  # the highest free CPU: see test_graph_placement
    assert outcome.plant_report.cpus == [loop]
    assert outcome.plant_report.scheduling == "SCHED_BATCH"


@pytest.mark.timeout(90)
@pytest.mark.parametrize(
    ("cpu_affinity", "mode", "placement"),
    [("off", "lockstep", "CPU placement off"), ("auto", "realtime", "real time: CPUs left to the OS")],
)
def test_off_and_real_time_leave_every_cpu_to_the_nodes(
    tmp_path: Path, cpu_affinity: str, mode: str, placement: str
) -> None:
    outcome = _short_run(tmp_path, cpu_affinity, mode)
    assert outcome.plant_report.status == "ok"
    assert outcome.plant_report.cpus == sorted(os.sched_getaffinity(0))
    assert outcome.placement == placement
    if mode == "lockstep":  # (real time reports the scheduling it took itself: test_scheduling)
        assert outcome.plant_report.scheduling == "SCHED_OTHER"


def _loop_cpus_held() -> set[int]:
    """CPUs whose loop lock some run holds right now."""
    held = set()
    for cpu in os.sched_getaffinity(0):
        path = lock_directory() / f"cpu{cpu}.lock"
        if not path.exists():
            continue
        with path.open("ab") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                held.add(cpu)
    return held


def _start_run(bag: Path, env: Mapping[str, str], *extra: str) -> subprocess.Popen[str]:
    argv = ["run", "--scenario", "nominal", "--bag", str(bag), "--format", "json", *extra]
    return subprocess.Popen(
        [sys.executable, "-m", "surge_sil.cli", *argv],
        env=dict(env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.timeout(120)
def test_two_runs_side_by_side_put_their_loops_on_different_cpus_and_move_their_other_nodes(
    tmp_path: Path, ros_env: dict[str, str], other_ros_env: dict[str, str], domain_processes
) -> None:
    before = _loop_cpus_held()
    # The first run is paced (10 s of wall time) so that it still holds its loop CPU when the second starts.
    first = _start_run(tmp_path / "first", ros_env, "--duration", "10", "--real-time-factor", "1")
    try:
        deadline = time.monotonic() + 60
        while not _loop_cpus_held() - before and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        second = _start_run(tmp_path / "second", other_ros_env, "--duration", "1")
        _, second_err = second.communicate(timeout=60)
        _, first_err = first.communicate(timeout=60)
    finally:
        first.kill()
    assert first.returncode == 0 and second.returncode == 0, first_err + second_err
    placed = r"loop on CPU (\d+), other nodes on CPU ([\d,]+)"
    loops = [re.search(placed, err) for err in (first_err, second_err)]
    assert all(loops), first_err + second_err
    assert loops[0].group(1) != loops[1].group(1)
    if len(os.sched_getaffinity(0)) == 2:  # the second run found no CPU free of a loop for its other nodes,
        assert loops[1].group(2) == loops[1].group(1)  # so they share its loop's, and the first run's moved
        assert re.search(r"other nodes on CPU \d \(moved [2-9]\d*x as other runs came and went", first_err)
    for env in (ros_env, other_ros_env):
        assert domain_processes(int(env["ROS_DOMAIN_ID"])) == []

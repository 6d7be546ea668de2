"""Real-time mode: the plant steps against the wall clock, holds the last command, and reports its timing."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from surge_sil.bags.reader import open_bag

pytestmark = pytest.mark.integration


@pytest.mark.timeout(90)
def test_realtime_run_records_the_scenario_and_reports_jitter_and_latency(
    tmp_path: Path, ros_env, leftover_processes
) -> None:
    bag = tmp_path / "bag"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "run",
            "--mode",
            "realtime",
            "--scenario",
            "nominal",
            "--duration",
            "3",
            "--bag",
            str(bag),
            "--format",
            "json",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=80,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads(result.stdout)["nominal"]["mrc"]
    assert 0.4 < metrics["rise_s"] < 1.0  # a sane closed loop even with wall-clock delays
    timing = re.search(
        r"step-period jitter p50 (\d+) us p99 (\d+) us; sensor-to-command latency p50 (\d+) us "
        r"p99 (\d+) us",
        result.stderr,
    )
    assert timing, result.stderr
    jitter_p50, jitter_p99, latency_p50, latency_p99 = map(int, timing.groups())
    assert jitter_p50 <= jitter_p99 < 5000 and latency_p50 <= latency_p99
    recorded = open_bag(bag)
    assert recorded.custom_data["surge_sil.mode"] == "realtime"
    assert recorded.topics["/surge/true_speed"].count == 601
    assert leftover_processes() == []

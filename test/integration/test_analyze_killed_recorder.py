"""A recorder_node killed with SIGKILL leaves a cut-short bag that `analyze` still reads, with a warning."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from surge_sil.analysis.synthetic import write_signal_bag

pytestmark = pytest.mark.integration
SAMPLES = 1201  # 6 s at 200 Hz
TOPICS = ("/surge/reference", "/surge/true_speed", "/surge/thrust_cmd")


@pytest.mark.timeout(90)
def test_analyze_reads_a_bag_whose_recorder_was_killed(tmp_path: Path, ros_env: dict[str, str]) -> None:
    env = ros_env
    source = tmp_path / "source"
    stamps = np.arange(SAMPLES, dtype=np.int64) * 5_000_000
    t = stamps / 1e9
    write_signal_bag(
        source,
        stamps,
        {
            "/surge/reference": np.full(SAMPLES, 2.0),
            "/surge/true_speed": 2.0 * (1 - np.exp(-t / 0.4)),
            "/surge/thrust_cmd": 30.0 * np.exp(-t),
        },
        clock=False,
    )
    killed = tmp_path / "killed_run"
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "surge_sil.nodes.recorder_node",
            "--ros-args",
            "-p",
            f"bag_path:={killed}",
            "-p",
            f"topics:=[{','.join(TOPICS)}]",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    player = subprocess.Popen(
        [sys.executable, "-m", "surge_sil.cli", "replay", str(source), "--delay", "10"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        mcap = killed / "killed_run.mcap"
        deadline = time.monotonic() + 30
        while (not mcap.exists() or mcap.stat().st_size < 40_000) and time.monotonic() < deadline:
            time.sleep(0.05)  # wait until a few chunks are on disk, then kill mid-run
        time.sleep(1.0)
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        for process in (recorder, player):
            if process.poll() is None:
                process.kill()
            process.wait(timeout=10)
    assert not (killed / "metadata.yaml").exists()
    result = subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "analyze", str(killed), "--format", "json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "warning" in result.stderr and "cut short" in result.stderr and "Traceback" not in result.stderr
    metrics = json.loads(result.stdout)["bag"]["killed_run"]
    assert 0.5 < metrics["rise_s"] < 1.5  # 10 -> 90 % of a 0.4 s time constant is 0.88 s

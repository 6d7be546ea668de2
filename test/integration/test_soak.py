"""The one-minute soak (bench/bench_soak.py --minutes 1): real-time graph with the recorder, nothing lost."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.integration


@pytest.mark.timeout(240)
def test_one_minute_real_time_soak_records_everything(ros_domain_id, ros_env):
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench" / "bench_soak.py"),
            "--minutes",
            "1",
            "--domain",
            str(ros_domain_id),
            "--measurement-timeout",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=220,
        env=ros_env,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    rows = re.findall(r"^\| (/\S+) \| (\d+) \| (\d+) \| (\d+) \| (\d+) \|$", done.stdout, re.M)
    assert len(rows) == 6, done.stdout
    for topic, stepped, received, recorded, lost in rows:
        assert int(lost) == 0, f"{topic}: received {received}, recorded {recorded}"
        if topic != "/surge/thrust_cmd":  # commands can be missing where the watchdog waited for data
            assert int(recorded) >= int(stepped) - 1, f"{topic}: stepped {stepped}, recorded {recorded}"
    memory = re.findall(
        r"^\| (\w+_node) \| [\d.]+ \| [\d.]+ \| ([+-][\d.]+) \| [\d.]+ \|$", done.stdout, re.M
    )
    assert len(memory) == 6, done.stdout
    for node, growth in memory:
        assert float(growth) < 5.0, f"{node} grew {growth} MiB in one minute"

"""Controller-in-the-loop regression through a real controller_node process over loopback DDS."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from surge_sil.bags.reader import open_bag
from surge_sil.core.config import load_config
from surge_sil.core.simulate import simulate

pytestmark = pytest.mark.integration
DURATION_S = 3.0


@pytest.fixture(scope="module")
def mrc_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    from surge_sil.analysis.synthetic import write_signal_bag

    result = simulate(load_config(), "noise_wave", "mrc", mode="sampled", seed=0, duration=DURATION_S)
    path = tmp_path_factory.mktemp("regression") / "mrc"
    stamps = np.arange(result.t.size, dtype=np.int64) * 5_000_000
    write_signal_bag(
        path,
        stamps,
        {
            "/surge/reference": result.r[0],
            "/surge/measured_speed": result.y_m[0],
            "/surge/thrust_cmd": result.u[0],
        },
        custom_data={
            "surge_sil.scenario": "noise_wave",
            "surge_sil.controller": "mrc",
            "surge_sil.seed": "0",
        },
    )
    return path, result.u[0]


def replay(
    bag: Path, preset: str, out: Path, env: dict[str, str], *extra: str
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "replay",
            str(bag),
            "--controller",
            preset,
            "--bag",
            str(out),
            "--format",
            "json",
            *extra,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.timeout(90)
def test_the_recording_controller_reproduces_its_commands(
    mrc_bag, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    bag, recorded_u = mrc_bag
    out = tmp_path / "again"
    result = replay(bag, "mrc", out, ros_env, "--tolerance", "1e-9")
    assert result.returncode == 0, result.stderr
    row = json.loads(result.stdout)["noise_wave"]["mrc vs mrc"]
    assert row["max_abs_du"] <= 1e-9 and row["samples"] == recorded_u.size
    replayed = open_bag(out)
    assert replayed.custom_data["surge_sil.controller"] == "mrc"
    commands = replayed.series({"u": ("/surge/thrust_cmd", None)})["u"]
    np.testing.assert_allclose(commands.values, recorded_u, rtol=0, atol=1e-9)
    with Reader(out) as reader:  # an independent reader sees the inputs too
        assert {c.topic: c.msgcount for c in reader.connections} == dict.fromkeys(
            ("/surge/reference", "/surge/measured_speed", "/surge/thrust_cmd"), recorded_u.size
        )

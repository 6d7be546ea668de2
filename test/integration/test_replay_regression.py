"""Controller-in-the-loop regression through a real controller_node process over loopback DDS."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_surge_sil
from rosbags.rosbag2 import Reader

from surge_sil.bags.reader import open_bag
from surge_sil.core.config import default_config_files, load_config
from surge_sil.core.simulate import simulate
from surge_sil.errors import ExitCode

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


@pytest.mark.parametrize(
    ("options", "reason"),
    [
        (
            ["--controller", "mrc", "--rate", "0.5", "--loop"],
            "--rate, --loop: playback options; the regression",
        ),
        (["--controller", "mrc", "--timeout", "0"], "--timeout must be >= 0.001 and <= 3600 s, got 0"),
        (["--tolerance", "1"], "--tolerance: options of the regression; add --controller PRESET --bag OUT"),
        (["--delay", "-1"], "--delay must be a finite number >= 0 s, got -1"),
    ],
    ids=["playback-in-regression", "timeout", "regression-in-playback", "delay"],
)
def test_an_option_of_the_other_mode_or_out_of_range_is_refused_before_anything_runs(
    mrc_bag, tmp_path: Path, ros_env: dict[str, str], options: list[str], reason: str
) -> None:
    """They were ignored (a --rate in the regression, a --tolerance in playback) or accepted (-1 s)."""
    bag, _ = mrc_bag
    out = tmp_path / "out"
    command = ["replay", str(bag), *options, *(["--bag", str(out)] if "--controller" in options else [])]
    result = run_surge_sil(*command, env=ros_env)
    assert result.returncode == 2 and not out.exists(), result.stderr
    assert result.stderr.splitlines()[-1].startswith(f"surge-sil replay: error: {reason}")


@pytest.mark.timeout(90)
def test_a_controller_that_cannot_start_is_a_graph_failure_that_names_the_bag_kept(
    mrc_bag, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """Exit 7, the node's failure in one line and where what was recorded went (it was exit 2, no hint)."""
    bag, _ = mrc_bag
    refused = tmp_path / "refused.yaml"
    refused.write_text(
        "/**:\n  ros__parameters: {}\n/controller_node:\n  ros__parameters:\n    measurement_timeout: -1.0\n"
    )
    configs = [option for path in (*default_config_files(), refused) for option in ("--config", str(path))]
    out = tmp_path / "out"
    result = replay(bag, "mrc", out, ros_env, *configs)
    assert result.returncode == ExitCode.GRAPH_FAILED, result.stderr
    last = result.stderr.splitlines()[-1]
    assert last.startswith("surge-sil replay: error: controller_node") and last.endswith(
        f"(what was recorded is in {out})"
    ), last

"""The CLI's own refusals in-process: a subcommand's usage for its unknown options, bounds, help, modes."""

from __future__ import annotations

import argparse
import os
import stat

import pytest

from surge_sil.campaign.gates import parse_threshold
from surge_sil.campaign.model import CampaignError
from surge_sil.cli import main
from surge_sil.cli.main import build_parser


def test_an_unknown_option_of_a_subcommand_prints_that_subcommands_usage(capsys) -> None:
    # it printed `usage: surge-sil [-h] COMMAND ...` and `surge-sil: error: unrecognized arguments: --out x`
    with pytest.raises(SystemExit) as stop:
        main(["run", "--out", "x"])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.startswith("usage: surge-sil run [-h]")
    assert err.endswith("surge-sil run: error: unrecognized arguments: --out x\n")


@pytest.mark.parametrize(
    "command",
    [
        ["tune", "--method", "pso", "--budget", "60", "--population", "10", "--no-progress"],
        ["simulate", "--scenario", "nominal", "--controller", "mrc"],
        ["reproduce", "--runs", "2"],
    ],
)
def test_more_workers_than_a_few_per_cpu_are_refused(capsys, command) -> None:
    # --workers 100000 was accepted (a pool of up to that many processes, each importing numpy and scipy)
    allowed = 4 * len(os.sched_getaffinity(0))
    code = main([*command, "--workers", "100000"])
    err = capsys.readouterr().err
    assert code == 2 and f"workers must be <= {allowed} here" in err and err.count("\n") == 1


@pytest.mark.parametrize("gate", ["rise_s<=inf", "mean:rms<1e999", "overshoot_pct>-inf"])
def test_a_gate_at_infinity_is_refused(gate) -> None:
    with pytest.raises(CampaignError, match="the limit must be a finite number"):
        parse_threshold(gate)


def test_every_subcommands_help_lists_its_exit_codes() -> None:
    # simulate, reproduce and tune listed none
    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in commands.choices.items():
        codes = parser.format_help().split("exit codes:\n", 1)
        assert len(codes) == 2, f"{name} --help lists no exit codes"
        listed = [line.split()[0] for line in codes[1].splitlines() if line.strip()]
        assert {"0", "2", "130"} <= set(listed), name


def test_simulate_save_writes_a_file_with_the_umask_mode(tmp_path, capsys) -> None:
    # the .npz was mkstemp's 0600 whatever the umask
    saved = tmp_path / "run.npz"
    old = os.umask(0o027)
    try:
        code = main(["simulate", "--scenario", "nominal", "--controller", "mrc", "--save", str(saved)])
    finally:
        os.umask(old)
    assert code == 0, capsys.readouterr().err
    assert stat.S_IMODE(saved.stat().st_mode) == 0o640
    assert [path.name for path in tmp_path.iterdir()] == ["run.npz"]


def test_run_refuses_a_controller_safety_value_the_node_would_refuse_before_any_process(
    tmp_path, capsys, monkeypatch
) -> None:
    # it started the graph and failed after ~1.4 s with exit 7: controller_node exited with code 2
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    bad = tmp_path / "bad.yaml"
    bad.write_text("/controller_node:\n  ros__parameters:\n    measurement_timeout: -1.0\n")
    bag = tmp_path / "bag"
    command = ["run", "--scenario", "nominal", "--duration", "1", "--params-file", str(bad)]
    assert main([*command, "--bag", str(bag), "--node-start", "exec"]) == 2
    err = capsys.readouterr().err
    assert "key 'measurement_timeout': must be >= 0" in err
    assert "(controller_node refuses it, so the run would fail)" in err and str(bad) in err
    assert not bag.exists()

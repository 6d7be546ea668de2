"""``surge-sil tune`` in-process: tuned presets re-simulate to the reported J; bad input exits 2."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml

from surge_sil.cli import main
from surge_sil.core.config import CONFIG_FILES, default_config_dir, load_config
from surge_sil.tuning.cost import Cost
from surge_sil.tuning.settings import load_settings

QUICK = ["--budget", "60", "--population", "10", "--no-progress"]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def j_from_simulate_json(payload: dict, preset: str) -> float:
    """J recomputed from `simulate --format json` metrics with the default weights."""
    settings = load_settings()
    w = settings.weights
    total = 0.0
    for scenario in settings.scenarios:
        m = payload[scenario][preset]
        excess = max(0.0, m["overshoot_pct"] - settings.overshoot_ref)
        total += w.itae * m["itae"] + w.iae * m["iae"] + w.u2 * m["u2"] + w.du2 * m["du2"]
        total += settings.overshoot_weight * excess**2
    return total


@pytest.mark.parametrize(
    ("method", "mode"), [("pso", "continuous"), ("de", "continuous"), ("woa", "sampled")]
)
def test_tuned_preset_resimulated_with_simulate_reproduces_reported_j(capsys, tmp_path, method, mode):
    out = tmp_path / f"{method}.yaml"
    code, stdout, _ = run_cli(
        capsys, "tune", "--method", method, "--mode", mode, "--out", str(out), "--format", "json", *QUICK
    )
    assert code == 0
    report = json.loads(stdout)["tune"]
    assert report["evaluations"] <= 60 and report["seed"] == 1 and report["mode"] == mode
    assert set(report["gains"]) == {"kp", "ki", "kd", "tf"}
    document = yaml.safe_load(out.read_text())
    preset = report["name"]
    assert document["/**"]["ros__parameters"]["controller_names"] == [preset]
    assert document["/**"]["ros__parameters"]["controllers"][preset] == {"law": "pid", **report["gains"]}

    code, stdout, _ = run_cli(
        capsys,
        "simulate",
        "--params-file",
        str(out),
        "--controller",
        preset,
        "--mode",
        mode,
        "--scenario",
        "all",
        "--seed",
        "0",
        "--format",
        "json",
    )
    assert code == 0
    assert j_from_simulate_json(json.loads(stdout), preset) == pytest.approx(report["J"], rel=1e-9)


def test_text_report_and_evaluate_of_name_and_file(capsys, tmp_path):
    out = tmp_path / "tuned.yaml"
    code, stdout, _ = run_cli(capsys, "tune", "--method", "pso", "--out", str(out), "--name", "mine", *QUICK)
    assert code == 0
    for needle in (
        "tune pso: seed 1",
        "preset mine: kp =",
        "J(pid_de) =",
        "J(pid_woa) =",
        "noise_wave",
        "total",
    ):
        assert needle in stdout
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", str(out), "--format", "json")
    assert code == 0 and "mine" in json.loads(stdout)["evaluate"]
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", "pid_woa", "--format", "json")
    assert code == 0
    evaluated = json.loads(stdout)["evaluate"]["pid_woa"]["J"]
    batched = Cost(load_config(), load_settings())(np.array([[122.659, 0.0, 0.023, 3.5256]]))[0]
    assert evaluated == pytest.approx(batched, rel=1e-9)
    code, _, err = run_cli(capsys, "tune", "--method", "pso", "--out", str(out), *QUICK)
    assert code == 6 and "already exists" in err


def test_retune_cli_reports_coarse_and_fine(capsys):
    code, stdout, _ = run_cli(
        capsys,
        "tune",
        "--retune",
        "mrc",
        "--fine-grid-wn",
        "3.0:3.4:5",
        "--fine-grid-tau",
        "0.05:0.1:0.01",
        "--format",
        "json",
    )
    assert code == 0
    report = json.loads(stdout)["retune"]
    assert round(report["coarse"]["wn"], 2) == 3.36 and report["coarse"]["tau_f"] == 0.09
    assert report["fine"]["u2"] < report["coarse"]["u2"]
    assert "not the optimum" in report["explanation"]


def weights_file(tmp_path, **tuning) -> str:
    path = tmp_path / "weights.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"tuning": tuning}}}))
    return str(path)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--method", "ga"], "unknown tuning method 'ga'; valid: de, pso, woa"),
        (["--method", "pso", "--scenarios", "nominal,calm"], "unknown scenario 'calm'"),
        (["--method", "pso", "--budget", "0"], "budget must be > 0 evaluations, got 0"),
        (["--method", "de", "--budget", "-5"], "budget must be > 0 evaluations, got -5"),
        (
            ["--method", "pso", "--mode", "sampled", "--discretization", "zoh"],
            "--discretization must be tustin",
        ),
        (["--retune", "imc"], "unknown retune law 'imc'"),
        (["--retune", "mrc", "--grid-wn", "3:2:4"], "need 0 < start < stop"),
        (["--method", "pso", "--workers", "0"], "workers must be a whole number >= 1"),
        (["--method", "pso", "--seed", "-1"], "seed must be >= 0 and <= 9223372036854775807, got -1"),
        (["--method", "de", "--seed", "-1"], "seed must be >= 0 and <= 9223372036854775807, got -1"),
        (["--method", "pso", "--budget", "100000000000"], "budget must be <= 10000000 evaluations"),
        (["--method", "pso", "--population", "100000000"], "population must be >= 4 and <= 10000"),
        (["--retune", "mrc", "--grid-wn", "1:2:nan"], "grid '1:2:nan': expected a:b:n with three finite"),
        (["--retune", "mrc", "--grid-wn", "1:2:inf"], "grid '1:2:inf': expected a:b:n with three finite"),
        (["--retune", "mrc", "--grid-tau", "0.05:inf:0.01"], "expected a:b:step with three finite numbers"),
        (["--retune", "mrc", "--grid-tau", "0.05:0.15:1e-12"], "1e+11 points, at most 100000"),
        (["--retune", "mrc", "--grid-wn", "1:8:1000000000"], "whole number >= 1 and <= 100000"),
        ([], "give --method"),
        # an option of another mode was ignored, a --name made a file every command refused
        (["--retune", "mrc", "--out", "x.yaml"], "--out: only with --method"),
        (["--method", "pso", "--retune", "mrc"], "--method and --retune: give one of --method, --evaluate"),
        (["--evaluate", "mrc", "--method", "pso"], "--method and --evaluate: give one of"),
        (["--method", "pso", "--grid-wn", "1:8:5"], "--grid-wn: only with --retune"),
        (["--evaluate", "mrc", "--workers", "2"], "--workers: only with --method"),
        (["--method", "pso", "--name", "mrc"], "--name mrc: that is a preset of law 'mrc'; tuned PID gains"),
        (["--method", "pso", "--name", "bad name"], "--name 'bad name': use letters, digits"),
        (["--method", "pso", "--name", ""], "--name '': use letters, digits"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, extra, message):
    code, stdout, err = run_cli(capsys, "tune", *extra, "--no-progress")
    assert code == 2
    assert message in err and "Traceback" not in err
    assert err.count("\n") == 1 and stdout == ""


@pytest.mark.parametrize(
    ("tuning", "message"),
    [
        (
            {"bounds": {"lower": [10.0, 0.0, 0.0, 0.005], "upper": [5.0, 1000.0, 1000.0, 1000.0]}},
            "lower kp = 10 must be below upper kp = 5",
        ),
        (
            {"bounds": {"lower": [0.0, 0.0, 0.0, 2.0], "upper": [1000.0, 1000.0, 1000.0, 2.0]}},
            "lower tf = 2 must be below upper tf = 2",
        ),
        ({"weights": {"du2": -1.0e-8}}, "weights: du2 = -1e-08 must be a finite number >= 0"),
        ({"overshoot_weight": -1.0}, "overshoot_weight (rho) = -1 must be a finite number >= 0"),
        ({"pso": {"inertia": float("nan")}}, "tuning.pso.inertia: expected a number in [0, 1], got nan"),
        ({"pso": {"inertia": "abc"}}, "tuning.pso.inertia: expected a number in [0, 1], got 'abc'"),
        ({"woa": {"spiral": 1e300}}, "tuning.woa.spiral: expected a number in (0, 10], got 1e+300"),
        ({"de": {"strategy": "nonsense"}}, "unknown tuning.de.strategy 'nonsense'; valid: best1bin"),
        ({"de": {"mutation": [1.5, 0.5]}}, "tuning.de.mutation: expected a number or a pair min <= max"),
        ({"noise_seed": -1}, "noise_seed must be >= 0 and <= 9223372036854775807, got -1"),
        (
            {"retune": {"grid_wn": [2.75, 8.25, 10.7]}},
            "key 'tuning.retune.grid_wn': the count n (third number) must be a whole number, got 10.7",
        ),
    ],
)
def test_bad_weights_file_exits_2(capsys, tmp_path, tuning, message):
    path = weights_file(tmp_path, **tuning)
    code, _, err = run_cli(capsys, "tune", "--method", "pso", *QUICK, "--weights", path)
    assert code == 2 and message in err and "Traceback" not in err


def test_weights_file_changes_j(capsys, tmp_path):
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", "pid_de", "--format", "json")
    assert code == 0
    default = json.loads(stdout)["evaluate"]["pid_de"]["J"]
    path = weights_file(tmp_path, overshoot_weight=0.0)
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", "pid_de", "--weights", path, "--format", "json")
    assert code == 0
    # pid_de overshoots ~20 %: most of its J is the soft-limit penalty that ρ = 0 switches off
    assert json.loads(stdout)["evaluate"]["pid_de"]["J"] < default / 5


def _tuning_in(option: str, tmp_path, **tuning) -> list[str]:
    """The options that give ``tuning`` to tune: a parameter file, or a config directory's tuning.yaml."""
    if option != "--config-dir":
        return [option, weights_file(tmp_path, **tuning)]
    directory = tmp_path / "config"
    shutil.copytree(default_config_dir(), directory, dirs_exist_ok=True)
    settings = yaml.safe_load((directory / "tuning.yaml").read_text())
    settings["/**"]["ros__parameters"]["tuning"].update(tuning)
    (directory / "tuning.yaml").write_text(yaml.safe_dump(settings))
    return [option, str(directory)]


@pytest.mark.parametrize("option", ["--params-file", "--weights", "--config-dir"])
def test_tuning_settings_from_params_file_weights_and_config_dir(capsys, tmp_path, option):
    # --params-file and --config-dir were ignored for tuning.*: only --weights reached the settings
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", "pid_de", "--format", "json")
    default = json.loads(stdout)["evaluate"]["pid_de"]["J"]
    given = _tuning_in(option, tmp_path, overshoot_weight=0.0)
    code, stdout, _ = run_cli(capsys, "tune", "--evaluate", "pid_de", *given, "--format", "json")
    assert code == 0 and json.loads(stdout)["evaluate"]["pid_de"]["J"] < default / 5
    code, _, err = run_cli(capsys, "tune", "--evaluate", "pid_de", *_tuning_in(option, tmp_path, budgt=7))
    assert code == 2 and "key 'tuning.budgt': unknown parameter" in err


def test_config_dir_without_tuning_yaml_is_refused(capsys, tmp_path):
    for name in CONFIG_FILES:
        shutil.copy(default_config_dir() / name, tmp_path)
    code, _, err = run_cli(capsys, "tune", "--evaluate", "mrc", "--config-dir", str(tmp_path))
    assert code == 2 and f"--config-dir {tmp_path}: no tuning.yaml" in err

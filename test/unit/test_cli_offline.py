"""``surge-sil simulate`` and ``reproduce`` as a user runs them: real subprocesses, exit codes, shapes."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from surge_sil.core.metrics import METRIC_KEYS

REPO_BAGS = Path(__file__).resolve().parents[2] / "bags"


def test_simulate_json_single_seed_shape(surge_sil):
    done = surge_sil(
        "simulate", "--scenario", "nominal", "--controller", "all", "--mode", "continuous", "--format", "json"
    )
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert list(data) == ["nominal"]
    assert list(data["nominal"]) == ["mrc", "mrc_r", "imc", "pid_pso", "pid_de", "pid_woa"]
    assert all(list(row) == list(METRIC_KEYS) for row in data["nominal"].values())
    assert data["nominal"]["mrc"]["rise_s"] == pytest.approx(0.583, abs=5e-3)


def test_simulate_runs_give_mean_and_std_and_match_the_core(surge_sil):
    done = surge_sil(
        "simulate",
        "--scenario",
        "noise_wave",
        "--controller",
        "imc",
        "--seed",
        "3",
        "--runs",
        "4",
        "--format",
        "json",
    )
    assert done.returncode == 0, done.stderr
    cell = json.loads(done.stdout)["noise_wave"]["imc"]["iae"]
    from surge_sil.core.config import load_config
    from surge_sil.core.simulate import simulate

    expected = simulate(load_config(), "noise_wave", "imc", seed=3, runs=4).metrics()["iae"]
    assert cell["mean"] == pytest.approx(expected.mean(), rel=1e-12)
    assert cell["std"] == pytest.approx(expected.std(ddof=1), rel=1e-12)


def test_simulate_csv_and_markdown(surge_sil):
    done = surge_sil("simulate", "--scenario", "wave", "--controller", "mrc,pid_woa", "--format", "csv")
    rows = list(csv.reader(io.StringIO(done.stdout)))
    assert rows[0][:3] == ["scenario", "controller", "rise_s"] and len(rows) == 3
    done = surge_sil("simulate", "--scenario", "wave", "--controller", "mrc", "--format", "markdown")
    assert "| controller | rise_s |" in done.stdout


def test_simulate_window_override_and_save(tmp_path, surge_sil):
    target = tmp_path / "run.npz"
    done = surge_sil(
        "simulate",
        "--scenario",
        "nominal",
        "--controller",
        "mrc",
        "--window",
        "4",
        "--save",
        str(target),
        "--format",
        "json",
    )
    assert done.returncode == 0, done.stderr
    eight = surge_sil("simulate", "--scenario", "nominal", "--controller", "mrc", "--format", "json")
    assert (
        json.loads(done.stdout)["nominal"]["mrc"]["mae"] > json.loads(eight.stdout)["nominal"]["mrc"]["mae"]
    )
    with np.load(target) as saved:
        assert saved["nominal/mrc/y"].shape == (1, 10001) and saved["nominal/mrc/t"][-1] == pytest.approx(
            50.0
        )
    again = surge_sil("simulate", "--scenario", "nominal", "--controller", "mrc", "--save", str(target))
    assert again.returncode != 0 and "exists" in again.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (
            ["--controller", "pid_xyz"],
            "unknown controller preset 'pid_xyz'; valid: imc, mrc, mrc_r, pid_de, pid_pso, pid_woa",
        ),
        (["--scenario", "storm"], "unknown scenario 'storm'; valid: noise, noise_wave, nominal, wave"),
        (["--runs", "0"], "--runs must be >= 1"),
        (["--window", "80"], "longer than the simulated 50 s"),
        (["--scenario", "noise", "--seed", "-1"], "--seed must be >= 0 and <= 9223372036854775807, got -1"),
        (["--scenario", "nominal", "--duration", "inf"], "duration must be a finite number of seconds > 0"),
        (["--scenario", "nominal", "--duration", "nan"], "duration must be a finite number of seconds > 0"),
        (["--scenario", "nominal", "--duration", "-1"], "duration must be a finite number of seconds > 0"),
        (["--scenario", "nominal", "--window", "nan"], "--window must be > 0, got nan"),
        (["--scenario", "nominal", "--duration", "1e7", "--window", "1"], "duration must be <= 49999.995 s"),
        (["--runs", "100000000"], "--runs must be >= 1 and <= 1000000, got 100000000"),
    ],
)
def test_user_errors_exit_2_in_one_line(args, fragment, surge_sil):
    done = surge_sil("simulate", *args)
    assert done.returncode == 2
    assert fragment in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_a_save_larger_than_the_sample_cap_in_all_is_refused_before_any_run(tmp_path, surge_sil):
    """Each batch is capped, and --save holds every batch until it writes: 4 x 6 x 50 x 10001 is 12 M."""
    target = tmp_path / "all.npz"
    args = ("--scenario", "all", "--controller", "all", "--runs", "50", "--save", str(target))
    done = surge_sil("simulate", *args)
    assert done.returncode == 2 and not target.exists()
    assert "--save would hold 12001200 samples of each signal" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_run_that_does_not_fit_in_memory_is_one_line_not_a_traceback():
    """Within every cap a machine can still run short of memory: here, 1 GB of address space."""
    import resource

    def limit_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (10**9, 10**9))

    done = subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "simulate", "--scenario", "nominal", "--duration", "49999"],
        capture_output=True,
        text=True,
        preexec_fn=limit_memory,  # noqa: PLW1509 - no threads yet in this child
        check=False,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert "error: out of memory (Unable to allocate" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_reproduce_refuses_a_negative_seed_in_one_line(surge_sil):
    done = surge_sil("reproduce", "--runs", "2", "--seed", "-1")
    assert done.returncode == 2
    assert (
        done.stderr == "surge-sil reproduce: error: --seed must be >= 0 and <= 9223372036854775807, got -1\n"
    )


def test_bad_config_file_names_file_and_key(tmp_path, surge_sil):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    plant:\n      mass: -2.0\n")
    done = surge_sil("simulate", "--params-file", str(bad))
    assert done.returncode == 2
    assert f"{bad}, key 'plant.mass': must be > 0" in done.stderr and "Traceback" not in done.stderr


def test_simulate_refuses_a_loop_unstable_at_the_plant_rate(tmp_path, surge_sil):
    slow = tmp_path / "slow.yaml"
    slow.write_text("/**:\n  ros__parameters:\n    plant:\n      rate_hz: 0.5\n")
    args = ("--controller", "mrc", "--params-file", str(slow), "--duration", "200", "--window", "200")
    done = surge_sil("simulate", "--scenario", "nominal", *args)
    assert done.returncode == 2, done.stdout
    assert done.stderr.startswith("surge-sil simulate: error: ") and len(done.stderr.splitlines()) == 1
    assert "mrc: sampled closed loop is unstable at plant.rate_hz 0.5 Hz" in done.stderr
    assert "with tustin (poles' radius 2.384; stable needs < 1)" in done.stderr
    assert "Traceback" not in done.stderr


def test_reproduce_json_and_text(surge_sil):
    done = surge_sil("reproduce", "--runs", "5", "--format", "json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert set(data) == {"nominal", "noise_wave", "sampled", "findings"}
    assert data["sampled"] == {"rate_hz": 200.0, "discretization": "tustin"}
    record = data["nominal"]["mrc"]["rise_s"]
    assert record["paper"] == 0.58 and record["ok_continuous"] is True
    assert set(data["noise_wave"]["imc"]["itae"]) == {"paper", "mean", "std", "z", "rel", "sampled_mean"}
    assert any("PSO rows copy the DE rows" in line for line in data["findings"])
    text = surge_sil("reproduce", "--runs", "5")
    assert "NOMINAL (Tw = 8 s)" in text.stdout and "Inconsistencies the numbers expose" in text.stdout


def test_reproduce_samples_with_the_discretization_and_rate_asked_for(tmp_path, surge_sil):
    from surge_sil.core.config import load_config
    from surge_sil.core.simulate import simulate

    zoh = surge_sil("reproduce", "--runs", "2", "--discretization", "zoh", "--format", "json")
    tustin = surge_sil("reproduce", "--runs", "2", "--format", "json")
    assert zoh.returncode == tustin.returncode == 0, zoh.stderr + tustin.stderr
    ours, theirs = json.loads(zoh.stdout), json.loads(tustin.stdout)
    expected = simulate(load_config(), "nominal", "mrc", mode="sampled", method="zoh").metrics()["rise_s"]
    assert ours["nominal"]["mrc"]["rise_s"]["sampled"] == pytest.approx(float(expected[0]), rel=1e-12)
    assert ours["nominal"]["mrc"]["rise_s"]["sampled"] != theirs["nominal"]["mrc"]["rise_s"]["sampled"]
    assert (
        ours["noise_wave"]["mrc"]["iae"]["sampled_mean"] != theirs["noise_wave"]["mrc"]["iae"]["sampled_mean"]
    )
    assert ours["sampled"] == {"rate_hz": 200.0, "discretization": "zoh"}
    rate = tmp_path / "rate.yaml"
    rate.write_text("/**:\n  ros__parameters:\n    plant:\n      rate_hz: 100.0\n")
    text = surge_sil("reproduce", "--runs", "2", "--discretization", "matched", "--params-file", str(rate))
    assert text.returncode == 0, text.stderr
    assert "and sampled (100 Hz, matched pole-zero); cells" in text.stdout.splitlines()[0]


def test_simulate_results_do_not_depend_on_workers(surge_sil):
    args = (
        "simulate",
        "--scenario",
        "noise_wave",
        "--controller",
        "mrc,pid_woa",
        "--runs",
        "30",
        "--format",
        "json",
    )
    one, two = surge_sil(*args, "--workers", "1"), surge_sil(*args, "--workers", "2")
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert one.stdout == two.stdout


def test_simulate_on_a_dask_cluster_matches_local(surge_sil):
    distributed = pytest.importorskip("distributed")
    args = ("simulate", "--scenario", "noise_wave", "--controller", "imc", "--runs", "30", "--format", "json")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = surge_sil(*args, "--scheduler", cluster.scheduler_address)
    local = surge_sil(*args)
    assert remote.returncode == 0, remote.stderr
    assert remote.stdout == local.stdout


@pytest.mark.parametrize("where", ["/proc", "a file"])
def test_an_output_directory_that_takes_no_new_entry_is_refused_before_any_run(tmp_path, surge_sil, where):
    """`simulate --save`, `campaign --out`, `tune --out`: one line before any work (/proc refuses root)."""
    if where == "a file":
        parent = tmp_path / "a_file"
        parent.write_text("not a directory")
        reason = f"{parent} is not a directory"
    else:
        parent, reason = Path(where), "cannot create anything in /proc: No such file or directory"
    save = surge_sil("simulate", "--scenario", "nominal", "--controller", "mrc", "--save", f"{parent}/x.npz")
    assert save.returncode == 2
    assert save.stderr == f"surge-sil simulate: error: --save {parent}/x.npz: {reason}\n"
    out = parent if where == "a file" else parent / "campaign"
    campaign = surge_sil("campaign", "--controller", "mrc", "--scenario", "nominal", "--out", str(out))
    assert campaign.returncode == 2
    missing = f"cannot create the directory {out}: No such file or directory"
    expected = reason if where == "a file" else missing
    assert campaign.stderr == f"surge-sil campaign: error: --out {out}: {expected}\n"
    tune = surge_sil("tune", "--method", "pso", "--budget", "60", "--out", f"{parent}/pid.yaml")
    assert tune.returncode == 2
    assert tune.stderr == f"surge-sil tune: error: {parent}/pid.yaml: {reason}\n"
    report = surge_sil("analyze", str(REPO_BAGS / "mrc"), "--report", f"{parent}/r.html")
    assert report.returncode == 2 and report.stdout == ""  # before the analysis, not when writing it
    assert report.stderr == f"surge-sil analyze: error: --report {parent}/r.html: {reason}\n"
    plots = surge_sil("analyze", str(REPO_BAGS / "mrc"), "--plots", str(out))
    plots_reason = "exists and is not a directory" if where == "a file" else missing
    assert plots.stderr == f"surge-sil analyze: error: --plots {out}: {plots_reason}\n"
    assert plots.returncode == 2
    assert sorted(os.listdir(tmp_path)) == (["a_file"] if where == "a file" else [])


def test_a_save_or_tuning_into_a_missing_directory_is_refused_naming_it(tmp_path, surge_sil):
    missing = tmp_path / "missing"
    save = surge_sil("simulate", "--scenario", "nominal", "--controller", "mrc", "--save", f"{missing}/x.npz")
    assert save.stderr == f"surge-sil simulate: error: --save {missing}/x.npz: {missing} does not exist\n"
    tune = surge_sil("tune", "--method", "de", "--budget", "60", "--out", f"{missing}/pid.yaml")
    assert tune.stderr == f"surge-sil tune: error: {missing}/pid.yaml: {missing} does not exist\n"
    assert save.returncode == tune.returncode == 2 and os.listdir(tmp_path) == []


REGRESSION = ("--controller", "mrc", "--bag", "OUT")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay", "BAG", *REGRESSION, "--tolerance", "nan"], "--tolerance must be"),
        (["replay", "BAG", *REGRESSION, "--tolerance", "-1"], "--tolerance must be"),
        (["analyze", "BAG", "--window", "1e400"], "--window must be a finite number > 0 s, got inf"),
        (["replay", "BAG", "--start-offset", "5", "--loop", "--delay", "0"], "--start-offset 5 s is past"),
    ],
)
def test_values_no_run_can_use_are_refused_before_any_work(tmp_path, surge_sil, ros_env, args, message):
    """A NaN tolerance had failed the regression after running it; --loop past the end never returned."""
    from surge_sil.analysis.synthetic import write_signal_bag

    bag = tmp_path / "bag"
    topics = ("/surge/reference", "/surge/true_speed", "/surge/thrust_cmd")
    write_signal_bag(bag, np.arange(100, dtype=np.int64) * 10_000_000, dict.fromkeys(topics, np.ones(100)))
    words = [str(bag) if word == "BAG" else str(tmp_path / "out") if word == "OUT" else word for word in args]
    done = surge_sil(*words, env=ros_env, timeout=60)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == ["bag"]

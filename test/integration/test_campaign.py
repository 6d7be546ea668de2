"""`surge-sil campaign` end to end: real graphs side by side, on a Dask cluster, gated, faulted, interrupted.

One 2 controllers × 2 scenarios × 3 seeds campaign (4 s of simulated time per run, --jobs 2) is shared by
the module: the Dask campaign must reproduce it exactly, and the gate test reruns its command with a
threshold (resuming, so nothing runs again) and uses it as the baseline of a detuned preset.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import DOMAINS_VARIABLE, default_sigint, processes_in_domain

from surge_sil.cli import main
from surge_sil.core.config import load_config
from surge_sil.core.simulate import simulate

pytestmark = pytest.mark.integration

CONTROLLERS, SCENARIOS, SEEDS, DURATION = ("mrc", "pid_woa"), ("nominal", "noise_wave"), (0, 1, 2), 4.0
MATRIX = [
    "--controller",
    ",".join(CONTROLLERS),
    "--scenario",
    ",".join(SCENARIOS),
    "--seeds",
    "0:3",
    "--duration",
    str(DURATION),
]


def campaign_domains() -> str:
    """The campaign claims from this test session's own domain range (flock-claimed, never shared)."""
    return os.environ.get(DOMAINS_VARIABLE) or "10-39"


def domain_processes() -> list[int]:
    """Campaign children and nodes left in any domain of the range (none may outlive a campaign).

    Only ours count: this test process's own helpers (e.g. the multiprocessing resource tracker a Dask
    LocalCluster leaves behind) inherit its ROS_DOMAIN_ID too.
    """
    low, _, high = campaign_domains().partition("-")
    found = []
    for domain in range(int(low), int(high or low) + 1):
        for pid in processes_in_domain(domain):
            try:
                command = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"surge_sil" in command or b"_node" in command:
                found.append(pid)
    return found


def described(pids: list[int]) -> str:
    """What each process is (state, parent, command line): a leftover says who left it."""
    lines = []
    for pid in pids:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            lines.append(f"{pid}: gone")
            continue
        state, parent = stat.rsplit(")", 1)[1].split()[:2]
        lines.append(
            f"{pid} ({stat[stat.index('(') + 1 : stat.rindex(')')]}) {state} ppid {parent}: {command[:160]}"
        )
    return "\n".join(lines)


def assert_no_campaign_processes() -> None:
    """No campaign child, fork server or node outlives its campaign (named one by one if one does)."""
    left = domain_processes()
    assert left == [], described(left)


def campaign(
    surge_sil: Callable[..., subprocess.CompletedProcess[str]], *argv: str, timeout: float = 400
) -> subprocess.CompletedProcess[str]:
    return surge_sil(
        "campaign",
        *argv,
        "--domains",
        campaign_domains(),
        "--format",
        "json",
        "--progress",
        "lines",
        timeout=timeout,
    )


def junit_cases(out: Path) -> dict[str, ET.Element]:
    root = ET.parse(out / "junit.xml").getroot()
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    cases = {case.get("name"): case for case in suite.findall("testcase")}
    assert int(suite.get("tests")) == len(cases)
    return cases


def runs_of(out: Path) -> dict[str, dict]:
    return {run["name"]: run for run in json.loads((out / "campaign.json").read_text())["runs"]}


@pytest.fixture(scope="module")
def local(
    tmp_path_factory: pytest.TempPathFactory, surge_sil
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = tmp_path_factory.mktemp("campaign") / "local"
    result = campaign(surge_sil, *MATRIX, "--jobs", "2", "--out", str(out))
    return out, result


@pytest.mark.timeout(420)
def test_matrix_with_two_jobs_gives_a_bag_and_a_junit_case_per_run_in_parity_with_sampled(local) -> None:
    out, result = local
    assert result.returncode == 0, result.stderr
    names = [f"{s}/{c}/seed{k}" for s in SCENARIOS for c in CONTROLLERS for k in SEEDS]
    for name in names:
        bag = out / name
        assert (bag / "metadata.yaml").is_file() and len(list(bag.glob("*.mcap"))) == 1, name
    cases = junit_cases(out)
    assert sorted(cases) == sorted(names)
    assert not any(
        case.find("failure") is not None or case.find("error") is not None for case in cases.values()
    )
    runs = runs_of(out)
    config = load_config()
    for name, run in runs.items():
        scenario, controller, seed = run["scenario"], run["controller"], run["seed"]
        window = min(config.scenario(scenario).window, DURATION)
        sampled = simulate(
            config, scenario, controller, mode="sampled", seed=seed, duration=DURATION
        ).metrics(window)
        for metric, value in run["metrics"].items():
            assert value == pytest.approx(float(sampled[metric][0]), rel=1e-9, abs=1e-12), (name, metric)
        assert run["determinism"]["ok"] and run["determinism"]["max_signal_rel"] < 1e-9, name
    # Seeds matter under noise and not in the nominal scenario: the matrix really ran each cell.
    assert runs["noise_wave/mrc/seed0"]["metrics"] != runs["noise_wave/mrc/seed1"]["metrics"]
    assert runs["nominal/mrc/seed0"]["metrics"] == runs["nominal/mrc/seed1"]["metrics"]
    summary = json.loads(result.stdout)
    assert set(summary) == set(SCENARIOS) and set(summary["nominal"]) == set(CONTROLLERS)
    assert summary["nominal"]["mrc"]["rise_s"]["std"] == 0.0
    assert (
        "<img" in (out / "report.html").read_text()
        and "nominal/mrc/seed0/" in (out / "report.html").read_text()
    )
    low, high = map(int, campaign_domains().split("-"))
    assert {run["domain"] for run in runs.values()} <= set(range(low, high + 1))
    assert_no_campaign_processes()
    # one warm worker per slot (--jobs 2) ran all of its slot's runs, each slot in a domain of its own
    attempts = [json.loads((out / "_runs" / name / "attempt1" / "result.json").read_text()) for name in names]
    assert len({attempt["worker"] for attempt in attempts}) == 2
    assert len({attempt["fork_server"] for attempt in attempts}) == 2  # and forked every run's nodes
    assert len({run["domain"] for run in runs.values()}) == 2


@pytest.mark.timeout(420)
def test_the_same_campaign_on_a_dask_cluster_gives_identical_results(
    local, tmp_path: Path, surge_sil
) -> None:
    distributed = pytest.importorskip("distributed")
    local_out, _ = local
    out = tmp_path / "dask"
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        result = campaign(surge_sil, *MATRIX, "--scheduler", cluster.scheduler_address, "--out", str(out))
    assert result.returncode == 0, result.stderr
    expected, got = runs_of(local_out), runs_of(out)
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert got[name]["metrics"] == expected[name]["metrics"], name
        assert (out / name / "metadata.yaml").is_file()
    assert (
        json.loads((out / "campaign.json").read_text())["summary"]
        == json.loads((local_out / "campaign.json").read_text())["summary"]
    )
    assert len(junit_cases(out)) == 12


@pytest.mark.timeout(300)
def test_a_threshold_one_controller_misses_fails_each_of_its_runs_in_one_line(local, surge_sil) -> None:
    out, _ = local
    result = campaign(surge_sil, *MATRIX, "--jobs", "2", "--out", str(out), "--require", "rise_s<0.8")
    assert result.returncode == 1, result.stderr
    assert "12 of 12 runs already complete" in result.stderr and "(0 run now)" in result.stderr
    failures = [line for line in result.stderr.splitlines() if line.startswith("FAIL ")]
    expected = [f"{s}/pid_woa/seed{k}" for s in SCENARIOS for k in SEEDS]
    assert [line.split(":")[0].removeprefix("FAIL ") for line in failures] == expected, result.stderr
    assert all("rise_s = " in line and "--require 'rise_s<0.8'" in line for line in failures)
    cases = junit_cases(out)
    assert len(cases) == 12
    failed = sorted(name for name, case in cases.items() if case.find("failure") is not None)
    assert failed == sorted(expected)


@pytest.mark.timeout(300)
def test_a_detuned_preset_against_the_paper_baseline_fails_named_in_one_line_each(
    local, tmp_path: Path, surge_sil
) -> None:
    baseline, _ = local
    detuned = tmp_path / "detuned.yaml"
    detuned.write_text("/**:\n  ros__parameters:\n    controllers:\n      mrc: {wn: 2.5}\n")
    out = tmp_path / "detuned"
    result = campaign(
        surge_sil,
        *("--controller", "mrc", "--scenario", "nominal", "--seeds", "0", "--duration", str(DURATION)),
        *(
            "--params-file",
            str(detuned),
            "--baseline",
            str(baseline),
            "--tolerance",
            "0.05",
            "--out",
            str(out),
        ),
    )
    assert result.returncode == 1, result.stderr
    failures = [line for line in result.stderr.splitlines() if line.startswith("FAIL ")]
    assert "FAIL nominal/mrc/seed0: rise_s = " in result.stderr
    assert all("worse than the baseline" in line and "tolerance 5 %" in line for line in failures)
    assert {line.split(":")[0] for line in failures} == {"FAIL nominal/mrc/seed0", "FAIL nominal/mrc/mean"}
    cases = junit_cases(out)
    assert sorted(cases) == ["nominal/mrc/mean", "nominal/mrc/seed0"]
    for case in cases.values():
        assert "rise_s" in case.find("failure").text
    # A tolerance wide enough, and the same preset, pass.
    again = campaign(
        surge_sil,
        *("--controller", "mrc", "--scenario", "nominal", "--seeds", "0", "--duration", str(DURATION)),
        *("--params-file", str(detuned), "--baseline", str(out), "--out", str(out)),
    )
    assert again.returncode == 0, again.stderr


def _wait_for_loop(out: Path, cell: str, timeout: float = 120.0) -> None:
    """Wait until the first attempt of ``cell`` has its graph running (the plant reported t = 0)."""
    report = out / "_runs" / cell / "attempt1" / "nodes" / "plant_report.json"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if json.loads(report.read_text()).get("status") == "running":
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"{cell} never started")


def _node_pid(name: str) -> int:
    for pid in domain_processes():
        try:
            if name.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                return pid
        except OSError:
            continue
    raise AssertionError(f"no {name} running")


def interrupted_campaign(
    argv: list[str], cells: tuple[str, ...], act: Callable[[subprocess.Popen[str]], None], timeout: float
) -> tuple[int, str]:
    """A campaign command; ``act`` on it once every cell in ``cells`` is in its loop; (exit code, stderr)."""
    command = [sys.executable, "-m", "surge_sil.cli", "campaign", *argv]
    command += ["--domains", campaign_domains(), "--progress", "lines"]
    out = Path(argv[argv.index("--out") + 1])
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    try:
        for cell in cells:
            _wait_for_loop(out, cell)
        act(process)
        _, stderr = process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    return process.returncode, stderr


@pytest.mark.timeout(300)
def test_a_killed_node_is_retried_and_a_rerun_runs_nothing(tmp_path: Path, surge_sil) -> None:
    out = tmp_path / "fault"
    argv = [
        "--controller",
        "mrc",
        "--scenario",
        "nominal",
        "--seeds",
        "0:2",
        "--duration",
        "4",
        "--out",
        str(out),
    ]
    # Paced at 2x real time so that the loop runs for 2 s: long enough to kill a node inside it.
    code, stderr = interrupted_campaign(
        [*argv, "--real-time-factor", "2"],
        ("nominal/mrc/seed0",),
        lambda _: os.kill(_node_pid("sensor_node"), signal.SIGKILL),
        timeout=240,
    )
    assert code == 0, stderr
    assert "nominal/mrc/seed0: ok after 1 failed attempt(s)" in stderr
    assert "sensor_node exited with code -9" in stderr
    runs = runs_of(out)
    assert [run["status"] for run in runs.values()] == ["ok", "ok"]
    assert len(runs["nominal/mrc/seed0"]["attempts"]) == 1 and runs["nominal/mrc/seed1"]["attempts"] == []
    assert runs["nominal/mrc/seed0"]["metrics"] == runs["nominal/mrc/seed1"]["metrics"]
    assert_no_campaign_processes()
    rerun = campaign(surge_sil, *argv)
    assert rerun.returncode == 0, rerun.stderr
    assert "2 of 2 runs already complete" in rerun.stderr and "(0 run now)" in rerun.stderr


@pytest.mark.timeout(300)
def test_a_killed_worker_fails_its_attempt_and_a_new_worker_runs_the_retry(tmp_path: Path) -> None:
    """The slot's warm worker itself dies (SIGKILL, an OOM kill): its nodes stop, the run is retried."""
    out = tmp_path / "worker"
    argv = ["--controller", "mrc", "--seeds", "0:2", "--scenario", "nominal", "--duration", "4"]
    killed: list[int] = []

    def kill_the_worker(_: subprocess.Popen[str]) -> None:
        killed.append(_node_pid("surge_sil.campaign.child"))
        os.kill(killed[0], signal.SIGKILL)

    argv += ["--real-time-factor", "2", "--out", str(out)]
    code, stderr = interrupted_campaign(argv, ("nominal/mrc/seed0",), kill_the_worker, timeout=240)
    assert code == 0, stderr
    runs = runs_of(out)
    assert [run["status"] for run in runs.values()] == ["ok", "ok"]
    (failure,) = runs["nominal/mrc/seed0"]["attempts"]
    assert "the campaign worker process died" in failure
    retry = json.loads((out / "_runs" / "nominal" / "mrc" / "seed0" / "attempt2" / "result.json").read_text())
    assert retry["worker"] != killed[0]
    assert runs["nominal/mrc/seed0"]["metrics"] == runs["nominal/mrc/seed1"]["metrics"]
    assert_no_campaign_processes()


@pytest.mark.timeout(300)
def test_ctrl_c_stops_every_run_finalises_the_bags_and_exits_130(tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    argv = ["--controller", "mrc,imc", "--seeds", "0", "--duration", "8", "--real-time-factor", "1"]
    argv += ["--jobs", "2", "--out", str(out)]
    cells = ("nominal/mrc/seed0", "nominal/imc/seed0")
    code, stderr = interrupted_campaign(argv, cells, lambda p: p.send_signal(signal.SIGINT), timeout=120)
    assert code == 130, stderr
    assert "interrupted" in stderr
    for cell in ("nominal/mrc/seed0", "nominal/imc/seed0"):
        assert (out / cell / "metadata.yaml").is_file(), cell  # the recorder finalised what it had
    assert {run["status"] for run in runs_of(out).values()} == {"interrupted"}
    written = json.loads((out / "campaign.json").read_text())
    assert (written["passed"], written["interrupted"]) == (False, True)  # was passed: true
    cases = junit_cases(out)
    assert len(cases) == 2 and all(case.find("error").get("type") == "interrupted" for case in cases.values())
    assert_no_campaign_processes()


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = ["--out", str(tmp_path / "out")]
    for argv, message in (
        (["--controller", "nope"], "unknown controller preset 'nope'"),
        (["--seeds", "3:1"], "no seeds"),
        (["--require", "rise_s=<1"], "expected [mean:]METRIC OP NUMBER"),
        (["--require", "speed<1"], "unknown metric 'speed'"),
        (["--tolerance", "rms=x"], "tolerance must be"),
        (["--domains", "9-3"], "domains must satisfy"),
        (["--baseline", str(tmp_path / "none")], "cannot read the baseline"),
    ):
        assert main(["campaign", *argv, *out]) == 2, argv
        stderr = capsys.readouterr().err
        assert message in stderr and len(stderr.strip().splitlines()) == 1, (argv, stderr)
    assert not (tmp_path / "out" / "nominal").exists()

"""The campaign's logic without a graph: the matrix, domain claims, gates, junit, resume bookkeeping."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from surge_sil.campaign import CampaignError, Plan, RunKey, RunResult, parse_entries, parse_seeds
from surge_sil.campaign.domains import DomainRange, claim_domain, parse_domains, try_claim
from surge_sil.campaign.gates import baseline_failures, parse_threshold, run_failures, threshold_failures
from surge_sil.campaign.matrix import MAX_RUNS, build_jobs, load_campaign_file
from surge_sil.campaign.reports import summarize_runs, write_junit
from surge_sil.campaign.store import completed_run, message_counts, read_campaign, save_record
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.safe_yaml import MAX_YAML_BYTES


def metrics(**values: float) -> dict[str, float]:
    return {key: values.get(key, 1.0) for key in METRIC_KEYS}


def test_seeds_ranges_lists_and_refusals() -> None:
    assert parse_seeds("0:3") == (0, 1, 2)
    assert parse_seeds("0,3,7") == (0, 3, 7)
    assert parse_seeds("5") == (5,) and parse_seeds([1, 2]) == (1, 2)
    for bad in ("3:1", "a:b", "1,1", "-1", True):
        with pytest.raises(CampaignError):
            parse_seeds(bad)


def test_domain_claims_exclude_each_other_across_threads_and_are_released(tmp_path: Path) -> None:
    domains = DomainRange(5, 6)
    first = try_claim(domains, tmp_path)
    taken: list = []
    thread = threading.Thread(target=lambda: taken.append(try_claim(domains, tmp_path)))
    thread.start()
    thread.join()
    assert first is not None and first.domain == 5 and [claim.domain for claim in taken] == [6]
    assert try_claim(domains, tmp_path) is None  # both held
    first.release()
    with claim_domain(domains, directory=tmp_path, timeout_s=1.0) as again:
        assert again.domain == 5
    assert parse_domains("42") == DomainRange(42, 42) and str(parse_domains("40-99")) == "40-99"
    for bad in ("9-3", "x", "0-300"):
        with pytest.raises(CampaignError.__mro__[1]):
            parse_domains(bad)


def test_thresholds_on_runs_and_means() -> None:
    assert parse_threshold("mean: rise_s < 1").on_mean
    for bad in ("rise_s=1", "speed<1", "rise_s<x"):
        with pytest.raises(CampaignError):
            parse_threshold(bad)
    plan = Plan(entries=parse_entries(["a", "b"]), scenarios=("s",), seeds=(0, 1), out=Path("out"))
    results = [
        RunResult(RunKey("s", label, seed), "ok", metrics(rise_s=rise))
        for label, seed, rise in (("a", 0, 0.5), ("a", 1, 0.7), ("b", 0, 1.2), ("b", 1, 0.9))
    ]
    summary = summarize_runs(plan, results)
    assert summary["s"]["a"]["rise_s"]["mean"] == pytest.approx(0.6)
    per_run = threshold_failures([parse_threshold("rise_s<1")], results, summary)
    assert [f.case for f in per_run] == ["s/b/seed0"]
    assert "rise_s = 1.200 fails < 1" in per_run[0].line()
    on_mean = threshold_failures([parse_threshold("mean:rise_s<=0.6")], results, summary)
    assert [f.case for f in on_mean] == ["s/b/mean"]


def test_baseline_fails_only_beyond_tolerance_and_notes_what_it_lacks() -> None:
    plan = Plan(entries=parse_entries(["a"]), scenarios=("s",), seeds=(0, 1), out=Path("out"))
    base = [RunResult(RunKey("s", "a", 0), "ok", metrics(rms=1.0))]
    new = [
        RunResult(RunKey("s", "a", 0), "ok", metrics(rms=1.04)),
        RunResult(RunKey("s", "a", 1), "ok", metrics()),
    ]
    baseline = {
        "runs": [{"scenario": "s", "controller": "a", "seed": 0, "metrics": base[0].metrics}],
        "summary": summarize_runs(plan, base),
    }
    failures, notes = baseline_failures(baseline, new, summarize_runs(plan, new), {}, 0.05, "B")
    assert failures == [] and notes == ["s/a/seed1: not in the baseline B"]
    failures, _ = baseline_failures(baseline, new, summarize_runs(plan, new), {"rms": 0.01}, 0.05, "B")
    assert [f.case for f in failures] == ["s/a/seed0", "s/a/mean"]
    assert "rms = 1.040 is worse than the baseline 1.000 (+4.00 %, tolerance 1 %" in failures[0].message


def test_failed_runs_and_nondeterministic_bags_are_failures_and_junit_names_them(tmp_path: Path) -> None:
    plan = Plan(entries=parse_entries(["a"]), scenarios=("s",), seeds=(0, 1, 2, 3), out=tmp_path)
    results = [
        RunResult(
            RunKey("s", "a", 0), "failed", attempts=["attempt 1: plant_node failed", "attempt 2: same"]
        ),
        RunResult(
            RunKey("s", "a", 1),
            "ok",
            metrics(),
            determinism={"checked": True, "ok": False, "max_signal_rel": 1e-6, "max_metric_rel": 1e-7},
        ),
        RunResult(RunKey("s", "a", 2), "interrupted"),
        RunResult(RunKey("s", "a", 3), "skipped"),
    ]
    failures = run_failures(results)
    assert [f.case for f in failures] == ["s/a/seed0", "s/a/seed1"]
    assert "after 2 attempt(s); attempt 2: same" in failures[0].message
    assert "graph not deterministic" in failures[1].message
    write_junit(tmp_path / "junit.xml", plan, results, failures, mean_cases=False)
    suite = ET.parse(tmp_path / "junit.xml").getroot().find("testsuite")
    cases = {case.get("name"): case for case in suite}
    assert list(cases) == ["s/a/seed0", "s/a/seed1", "s/a/seed2", "s/a/seed3"]
    assert cases["s/a/seed0"].find("error") is not None and cases["s/a/seed1"].find("failure") is not None
    # an interrupted run is no green case: CI must not read a Ctrl-C'd campaign as passed
    assert cases["s/a/seed2"].find("error").get("type") == "interrupted"
    assert cases["s/a/seed3"].find("skipped") is not None
    assert (suite.get("tests"), suite.get("errors"), suite.get("failures"), suite.get("skipped")) == (
        "4",
        "2",
        "1",
        "1",
    )


def test_campaign_file_entries_and_jobs(tmp_path: Path) -> None:
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text("/**:\n  ros__parameters:\n    controllers:\n      pid_woa: {kp: 130.0}\n")
    campaign = tmp_path / "c.yaml"
    campaign.write_text(
        "scenarios: [nominal]\nseeds: '0:2'\nduration: 2.0\n"
        "controllers: [mrc, {name: woa_tuned, preset: pid_woa, params_file: tuned.yaml},"
        " {name: woa_kp140, preset: pid_woa, params: {kp: 140.0}}]\n"
        "require: ['rise_s<2']\ntolerance: {default: 0.1, rms: 0.2}\n"
    )
    fields = load_campaign_file(campaign)
    assert [e.label for e in fields["entries"]] == ["mrc", "woa_tuned", "woa_kp140"]
    assert fields["entries"][1].params_files == (tuned.resolve(),)
    assert fields["default_tolerance"] == 0.1 and fields["tolerances"] == (("rms", 0.2),)
    jobs = build_jobs(Plan(out=tmp_path / "out", **fields))
    assert [j.key.name for j in jobs][:2] == ["nominal/mrc/seed0", "nominal/mrc/seed1"] and len(jobs) == 6
    assert jobs[0].samples == 401 and jobs[0].determinism
    assert len({j.fingerprint for j in jobs}) == 6  # a seed or a gain changes the run
    assert "kp: 140.0" in jobs[-1].files[-1][1]
    campaign.write_text("scenarios: [nominal]\ncontroler: [mrc]\n")
    with pytest.raises(CampaignError, match="unknown key.*controler"):
        load_campaign_file(campaign)
    with pytest.raises(CampaignError, match="unknown controller preset 'nope'"):
        build_jobs(Plan(entries=parse_entries(["nope"]), scenarios=("nominal",), seeds=(0,), out=tmp_path))


def test_resume_keeps_complete_runs_only_and_refuses_another_campaigns_out(tmp_path: Path) -> None:
    plan = Plan(
        entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path, duration=1.0
    )
    (job,) = build_jobs(plan)
    bag = job.key.bag(tmp_path)
    bag.mkdir(parents=True)
    (bag / "seed0.mcap").write_bytes(b"")
    counts = "".join(
        f"    - topic_metadata: {{name: {t}}}\n      message_count: {job.samples}\n"
        for t in ("/surge/true_speed", "/surge/measured_speed", "/surge/thrust_cmd", "/surge/reference")
    )
    (bag / "metadata.yaml").write_text(
        f"rosbag2_bagfile_information:\n  topics_with_message_count:\n{counts}"
    )
    save_record(tmp_path, RunResult(job.key, "ok", metrics(), fingerprint=job.fingerprint))
    assert completed_run(tmp_path, job) is None and not bag.exists()  # /surge/disturbance missing: rerun
    bag.mkdir(parents=True)
    (bag / "seed0.mcap").write_bytes(b"")
    counts += f"    - topic_metadata: {{name: /surge/disturbance}}\n      message_count: {job.samples}\n"
    (bag / "metadata.yaml").write_text(
        f"rosbag2_bagfile_information:\n  topics_with_message_count:\n{counts}"
    )
    save_record(tmp_path, RunResult(job.key, "ok", metrics(), fingerprint=job.fingerprint))
    assert completed_run(tmp_path, job).resumed
    save_record(tmp_path, RunResult(job.key, "ok", metrics(), fingerprint="another"))
    with pytest.raises(CampaignError, match="made with other parameters"):
        completed_run(tmp_path, job)


def alias_bomb(levels: int) -> str:
    """A YAML flow list whose aliases expand to 9**levels strings (a few hundred bytes of text)."""
    anchors = ["&a0 [x, x, x, x, x, x, x, x, x]"]
    anchors += [f"&a{n} [{', '.join([f'*a{n - 1}'] * 9)}]" for n in range(1, levels)]
    return f"[{', '.join(anchors)}]"


@contextlib.contextmanager
def deadline(seconds: float):
    """Fail (TimeoutError) instead of hanging when the body blocks, as on a FIFO without a writer."""

    def expire(*_: object) -> None:
        raise TimeoutError(f"still blocked after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_a_seed_range_beyond_the_run_limit_is_refused_before_it_is_expanded() -> None:
    with pytest.raises(CampaignError, match=f"at most {MAX_RUNS} runs"):
        parse_seeds(f"0:{MAX_RUNS + 1}")
    with pytest.raises(CampaignError, match="whole numbers"):
        parse_seeds([1.5, 2.7])  # never truncated to 1, 2


def test_a_seed_beyond_the_nodes_int64_parameter_is_refused_up_front() -> None:
    assert parse_seeds(str(2**63 - 1)) == (2**63 - 1,)
    for bad in (str(2**63), f"{2**64}:{2**64 + 2}", [0, 2**63]):
        with pytest.raises(CampaignError, match=r"seed must be >= 0 and <= 9223372036854775807"):
            parse_seeds(bad)


@pytest.mark.parametrize(
    "text",
    [
        "1: 2\nfoo: 3\n",
        "controllers:\n  - {name: x, preset: mrc, 5: 1}\n",
        "controllers:\n  - {name: x, preset: mrc, params: {wn: {a: 1}}}\n",
        "duration: abc\n",
        "params_files: 5\n",
        "config_dir: 5\n",
        "seeds: [1.5, 2.7]\n",
        "scenarios: 5\n",
        "require: 5\n",
        "retries: lots\n",
        "step_timeout: nonsense\n",
        "compose: 1\n",
    ],
)
def test_a_campaign_file_value_of_the_wrong_type_is_refused(tmp_path: Path, text: str) -> None:
    campaign = tmp_path / "c.yaml"
    campaign.write_text(text)
    with pytest.raises(CampaignError):
        load_campaign_file(campaign)


@pytest.mark.parametrize("key", ["scenarios", "require", "seeds", "tolerance"])
def test_an_alias_bomb_in_a_campaign_file_is_refused_in_a_short_message(tmp_path: Path, key: str) -> None:
    campaign = tmp_path / "c.yaml"
    campaign.write_text(f"{key}: {alias_bomb(6)}\n")
    with pytest.raises(CampaignError) as refused:
        load_campaign_file(campaign)
    assert len(str(refused.value)) < 500


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda path: os.mkfifo(path), "a FIFO"),
        (lambda path: path.symlink_to("/dev/null"), "a character device"),
        (lambda path: path.mkdir(), "a directory"),
        (lambda path: path.write_bytes(b"\xff\xfe\x00garbage"), "not UTF-8"),
        (lambda path: path.write_text("#" * (MAX_YAML_BYTES + 1)), "too large"),
    ],
    ids=["fifo", "device", "directory", "binary", "oversized"],
)
def test_campaign_and_parameter_files_must_be_bounded_utf8_regular_files(
    tmp_path: Path, make, reason: str
) -> None:
    odd = tmp_path / "odd.yaml"
    make(odd)
    campaign = tmp_path / "c.yaml"
    campaign.write_text(
        "scenarios: [nominal]\nseeds: 0\ncontrollers: [{name: x, preset: mrc, params_file: odd.yaml}]\n"
    )
    with deadline(5.0):
        with pytest.raises(CampaignError, match=reason):
            load_campaign_file(odd)
        plan = Plan(out=tmp_path / "out", **load_campaign_file(campaign))
        with pytest.raises(CampaignError, match=reason):
            build_jobs(plan)


def test_campaign_file_values_are_typed_as_parameter_files_are(tmp_path: Path) -> None:
    """YAML 1.1 read ``seeds: 5:8`` as the seed 308 (base 60), and ``off`` is a bool there as in rcl."""
    campaign = tmp_path / "c.yaml"
    campaign.write_text("scenarios: [nominal]\ncontrollers: [mrc]\nseeds: 5:8\nduration: 1e0\n")
    fields = load_campaign_file(campaign)
    assert fields["seeds"] == (5, 6, 7) and fields["duration"] == 1.0
    campaign.write_text("scenarios: [nominal]\ncontrollers: [mrc]\ncpu_affinity: off\n")
    with pytest.raises(CampaignError, match="cpu_affinity must be a name, got False .*write 'off'"):
        load_campaign_file(campaign)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("duration", float("inf")),
        ("real_time_factor", float("nan")),
        ("run_timeout", -1.0),
        ("step_timeout", 0.0),
        ("connect_timeout", float("inf")),
        ("discretization", "bogus"),
    ],
)
def test_run_settings_out_of_range_are_refused_before_any_run(tmp_path: Path, field: str, value) -> None:
    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path / "out")
    with pytest.raises(CampaignError.__mro__[1], match=field if field != "discretization" else "bogus"):
        build_jobs(replace(plan, **{field: value}))
    assert not plan.out.exists()


def test_fewer_domains_than_jobs_are_refused_before_any_run(tmp_path: Path) -> None:
    """Each slot holds its domain for the whole campaign: the second slot had waited 600 s for one."""
    from surge_sil.campaign.driver import run_campaign

    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0, 1), out=tmp_path / "out")
    with pytest.raises(CampaignError, match=r"--jobs 2 runs 2 graphs at once, .* --domains 45-45 has 1"):
        run_campaign(replace(plan, jobs=2, domains="45"))
    assert not (plan.out / "campaign.json").exists()


def test_a_matrix_beyond_the_run_limit_is_refused(tmp_path: Path) -> None:
    seeds = tuple(range(MAX_RUNS // 2 + 1))
    plan = Plan(entries=parse_entries(["mrc", "imc"]), scenarios=("nominal",), seeds=seeds, out=tmp_path)
    with pytest.raises(CampaignError, match=f"at most {MAX_RUNS}"):
        build_jobs(plan)


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda path: path.write_text("[" * 100_000 + "]" * 100_000), "nested too deeply"),
        (lambda path: path.symlink_to("/dev/zero"), "a character device"),
        (lambda path: os.mkfifo(path), "a FIFO"),
        (lambda path: path.write_bytes(b"\xff{}"), "not UTF-8"),
    ],
    ids=["deep", "dev-zero", "fifo", "binary"],
)
def test_a_baseline_that_is_no_campaign_json_is_refused_in_one_line(
    tmp_path: Path, make, reason: str
) -> None:
    baseline = tmp_path / "campaign.json"
    make(baseline)
    with deadline(5.0), pytest.raises(CampaignError, match=reason):
        read_campaign(baseline)
    minimal = {"plan": {"duration": None, "mode": "lockstep"}, "runs": [], "summary": {}}
    (tmp_path / "ok.json").write_text(json.dumps(minimal))
    assert read_campaign(tmp_path / "ok.json") == minimal


@pytest.mark.timeout(20)
def test_a_resumed_runs_metadata_is_read_with_the_bounds_of_any_bag(tmp_path: Path) -> None:
    """A FIFO would block the resume forever, an alias bomb would build gigabytes: both read as unfinished."""
    fifo_bag, bomb_bag, good_bag = (tmp_path / name for name in ("fifo", "bomb", "good"))
    for bag in (fifo_bag, bomb_bag, good_bag):
        bag.mkdir()
    os.mkfifo(fifo_bag / "metadata.yaml")
    layers = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    layers += [f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]" for i in range(8)]
    (bomb_bag / "metadata.yaml").write_text("\n".join(layers) + "\n")
    (good_bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  topics_with_message_count:\n"
        "    - topic_metadata: {name: /surge/thrust}\n      message_count: 3\n"
    )
    assert message_counts(fifo_bag) is None
    assert message_counts(bomb_bag) is None
    assert message_counts(good_bag) == {"/surge/thrust": 3}


def test_an_out_that_is_not_a_campaigns_output_is_refused_with_exit_6_and_left_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A user's directory given as --out had a run's bag directory and its report.html replaced."""
    from surge_sil.cli import main

    out = tmp_path / "d"
    (out / "nominal" / "mrc" / "seed0").mkdir(parents=True)
    (out / "nominal" / "mrc" / "seed0" / "mydata.txt").write_text("precious\n")
    (out / "report.html").write_text("<html>mine</html>\n")
    before = sorted(str(path.relative_to(out)) for path in out.rglob("*"))
    assert main(["campaign", "--duration", "2", "--domains", "81-88", "--out", str(out)]) == 6
    stderr = capsys.readouterr().err.strip()
    assert stderr == (
        f"surge-sil campaign: error: --out {out} exists and is not a campaign's output (it holds nominal, "
        "report.html, but no _runs/): choose a new or empty directory"
    )
    assert sorted(str(path.relative_to(out)) for path in out.rglob("*")) == before
    assert (out / "nominal" / "mrc" / "seed0" / "mydata.txt").read_text() == "precious\n"
    assert (out / "report.html").read_text() == "<html>mine</html>\n"


def test_a_campaign_marks_its_out_before_anything_else_so_an_interrupted_first_run_resumes(
    tmp_path: Path,
) -> None:
    """``_runs/`` is made first: an --out with it (even alone, or a killed run's leftovers) is resumed."""
    from surge_sil.campaign.store import RUNS_DIR, refuse_foreign_out

    plan = Plan(
        entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path / "o", duration=1.0
    )
    (job,) = build_jobs(plan)
    for fresh in (tmp_path / "o", tmp_path / "empty"):
        refuse_foreign_out(fresh)  # absent or empty: a new campaign
        fresh.mkdir(exist_ok=True)
        refuse_foreign_out(fresh)
    (tmp_path / "o" / RUNS_DIR / "nominal" / "mrc" / "seed0" / "attempt1").mkdir(parents=True)
    job.key.bag(plan.out).mkdir(parents=True)  # a first run killed in its first attempt
    refuse_foreign_out(plan.out)
    assert completed_run(plan.out, job) is None and not job.key.bag(plan.out).exists()
    (tmp_path / "empty" / RUNS_DIR).write_text("a file, not the campaign's directory")
    with pytest.raises(CampaignError) as refused:
        refuse_foreign_out(tmp_path / "empty")
    assert refused.value.exit_code == 6


def test_an_entrys_params_file_that_does_not_set_its_preset_is_refused_naming_what_it_sets(
    tmp_path: Path,
) -> None:
    """`tune --out` names its preset pid_<method>_tuned: under ``preset: pid_woa`` the paper's gains ran."""
    tuned = tmp_path / "tuned_woa.yaml"
    tuned.write_text(
        "/**:\n  ros__parameters:\n    controller_names: [pid_woa_tuned]\n    controllers:\n"
        "      pid_woa_tuned: {law: pid, kp: 130.0, ki: 0.0, kd: 0.023, tf: 3.5256}\n"
    )
    campaign = tmp_path / "c.yaml"
    campaign.write_text(
        "scenarios: [nominal]\nseeds: 0\nduration: 2.0\n"
        "controllers: [{name: woa_tuned, preset: pid_woa, params_file: tuned_woa.yaml}]\n"
    )
    plan = Plan(out=tmp_path / "out", **load_campaign_file(campaign))
    with pytest.raises(CampaignError) as refused:
        build_jobs(plan)
    assert str(refused.value) == (
        f"controller entry 'woa_tuned': {tuned} does not set preset 'pid_woa' (it defines preset "
        "pid_woa_tuned); did you mean preset: pid_woa_tuned?"
    )
    tuned.write_text("/**:\n  ros__parameters:\n    plant: {mass: 10.0}\n")
    with pytest.raises(CampaignError, match=r"\(it defines no preset\); set controllers.pid_woa in it"):
        build_jobs(plan)
    (own,) = parse_entries([{"name": "mine", "preset": "pid_woa", "params_file": str(tuned), "command": "x"}])
    assert build_jobs(replace(plan, entries=(own,)))[0].command == ("x",)  # a user's node: its own parameters
    # the documented uses: the file sets the entry's preset (an override or a preset of its own)
    tuned.write_text("/**:\n  ros__parameters:\n    controllers:\n      pid_woa: {kp: 130.0}\n")
    assert "kp: 130.0" in build_jobs(plan)[0].files[-1][1]
    tuned.write_text(
        "/**:\n  ros__parameters:\n    controller_names: [pid_woa_tuned]\n    controllers:\n"
        "      pid_woa_tuned: {law: pid, kp: 130.0, ki: 0.0, kd: 0.023, tf: 3.5256}\n"
    )
    (entry,) = parse_entries([{"name": "woa_tuned", "preset": "pid_woa_tuned", "params_file": str(tuned)}])
    assert build_jobs(replace(plan, entries=(entry,)))[0].preset == "pid_woa_tuned"


@pytest.mark.parametrize("key", ["controllers", "scenarios", "seeds"])
def test_an_empty_matrix_is_refused_not_passed_vacuously(tmp_path: Path, key: str) -> None:
    """``controllers: []`` gave 0 runs, passed: true, exit 0, while the other two were refused."""
    from surge_sil.testing import campaign as testing_campaign

    campaign = tmp_path / "c.yaml"
    values = {"scenarios": "[nominal]", "controllers": "[mrc]", "seeds": "0", key: "[]"}
    campaign.write_text("".join(f"{name}: {value}\n" for name, value in values.items()))
    kind = key.removesuffix("s")
    with pytest.raises(CampaignError, match=f"no {kind}s? (given|in)"):
        build_jobs(Plan(out=tmp_path / "out", **load_campaign_file(campaign)))
    with pytest.raises(CampaignError, match=f"no {kind} given"):
        testing_campaign(tmp_path / "api", **{key: []})
    assert not (tmp_path / "api").exists()


def test_an_interrupted_campaign_does_not_record_itself_as_passed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C wrote ``"passed": true, "failures": []`` and a green junit over runs that never finished."""
    from surge_sil.campaign import driver
    from surge_sil.campaign.schedule import RunsInterruptedError

    def interrupted(jobs, out, **_: object) -> list[RunResult]:
        raise RunsInterruptedError([RunResult(job.key, "interrupted") for job in jobs])

    monkeypatch.setattr(driver, "run_local", interrupted)
    plan = Plan(
        entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0, 1), out=tmp_path, duration=1.0
    )
    outcome = driver.run_campaign(replace(plan, domains="81-88"))
    assert outcome.interrupted and not outcome.passed
    written = json.loads((tmp_path / "campaign.json").read_text())
    assert (written["passed"], written["interrupted"], written["failures"]) == (False, True, [])
    suite = ET.parse(tmp_path / "junit.xml").getroot().find("testsuite")
    assert (suite.get("tests"), suite.get("errors")) == ("2", "2")
    report = (tmp_path / "report.html").read_text()
    assert "All gates passed" not in report and "Campaign interrupted: 2 of 2 run(s)" in report


def baseline_json(path: Path, *, duration: float | None = 2.0, rise: object = 0.5) -> Path:
    """A --baseline's campaign.json of one run (nominal/mrc/seed0) whose rise_s is ``rise``."""
    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=path)
    result = RunResult(RunKey("nominal", "mrc", 0), "ok", metrics())
    summary = summarize_runs(plan, [result])
    run = {"scenario": "nominal", "controller": "mrc", "seed": 0, "name": "nominal/mrc/seed0"}
    data = {
        "plan": {"mode": "lockstep", "duration": duration},
        "runs": [{**run, "metrics": {**result.metrics, "rise_s": rise}}],
        "summary": summary,
    }
    path.mkdir(parents=True, exist_ok=True)
    (path / "campaign.json").write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (
            lambda data: data["runs"][0]["metrics"].update(rise_s="abc"),
            "run nominal/mrc/seed0: rise_s is 'abc'",
        ),
        (lambda data: data["runs"][0]["metrics"].update(rise_s=True), "rise_s is True, not a number"),
        (lambda data: data["runs"][0]["metrics"].pop("rms"), "run nominal/mrc/seed0: no rms"),
        (lambda data: data["runs"][0].pop("metrics"), "run 0 has no metrics mapping"),
        (lambda data: data["runs"][0].update(seed="0"), "run 0: seed '0' is not a whole number"),
        (lambda data: data["runs"][0].update(controller=["mrc"]), "run 0 has no scenario or controller"),
        (lambda data: data.update(runs={"a": 1}), "runs is not a list"),
        (lambda data: data["summary"]["nominal"]["mrc"]["rms"].update(mean="x"), "mrc: rms is 'x', not a"),
        (lambda data: data["summary"]["nominal"]["mrc"].update(rms=1.0), "rms is 1.0, not a mean and std"),
        (lambda data: data["summary"].update(nominal=[]), "summary is not a mapping of scenarios"),
        (lambda data: data.pop("plan"), "no plan with duration and mode"),
    ],
)
def test_a_baseline_with_values_a_comparison_cannot_read_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], spoil, reason: str
) -> None:
    """A non-numeric metric ("abc") in a --baseline crashed the gates with a TypeError traceback, exit 1."""
    from surge_sil.cli import main

    baseline = baseline_json(tmp_path / "base")
    data = json.loads((baseline / "campaign.json").read_text())
    spoil(data)
    (baseline / "campaign.json").write_text(json.dumps(data))
    argv = ["campaign", "--duration", "2", "--domains", "81-88", "--baseline", str(baseline)]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    stderr = capsys.readouterr().err.strip()
    assert f"{baseline / 'campaign.json'}: not a campaign.json (" in stderr and reason in stderr, stderr
    assert len(stderr.splitlines()) == 1 and not (tmp_path / "out").exists()


def test_a_baseline_of_another_duration_or_mode_is_refused_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A --duration 4 baseline was compared with a --duration 2 campaign: its window differs."""
    from surge_sil.campaign.gates import refuse_incomparable
    from surge_sil.cli import main

    baseline = baseline_json(tmp_path / "base", duration=4.0)
    argv = ["campaign", "--duration", "2", "--domains", "81-88", "--baseline", str(baseline)]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"surge-sil campaign: error: --baseline {baseline}: it was run with duration 4.0, this campaign "
        "with 2.0: their metrics are not comparable; give a baseline of the same duration"
    )
    assert not (tmp_path / "out").exists()
    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path)
    same = read_campaign(baseline_json(tmp_path / "same", duration=None))
    refuse_incomparable(same, plan, "B")  # both: each scenario's own duration
    with pytest.raises(CampaignError, match="run with duration each scenario's own, this campaign with 2.0"):
        refuse_incomparable(same, replace(plan, duration=2.0), "B")
    with pytest.raises(CampaignError, match="run with mode lockstep, this campaign with realtime"):
        refuse_incomparable(same, replace(plan, mode="realtime"), "B")


@pytest.mark.parametrize(
    ("section", "parameters", "message"),
    [
        ("/**", "measurement_timeout: -1.0", "key 'measurement_timeout': must be >= 0 (0 = off)"),
        ("controller_node", "u_min: 5.0", "key 'u_min/u_max': need u_min <= 0 <= u_max"),
        ("/controller_node", "antiwindup: sometimes", "antiwindup"),
    ],
)
def test_a_controller_node_parameter_the_node_refuses_is_refused_before_any_run(
    tmp_path: Path, section: str, parameters: str, message: str
) -> None:
    """Each run failed on it, twice (a retry): the node's own check now runs on the files up front."""
    refused = tmp_path / "node.yaml"
    refused.write_text(f"{section}:\n  ros__parameters:\n    {parameters}\n")
    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path / "out")
    with pytest.raises(CampaignError) as error:
        build_jobs(replace(plan, params_files=(refused,)))
    assert str(error.value).startswith(f"{refused}: ") and message in str(error.value)
    assert "controller_node refuses it, so every run would fail" in str(error.value)
    (own,) = parse_entries([{"name": "mine", "preset": "mrc", "command": "x"}])  # not our controller_node
    assert build_jobs(replace(plan, entries=(own,), params_files=(refused,)))[0].command == ("x",)
    refused.write_text(f"{section}:\n  ros__parameters:\n    measurement_timeout: 0.2\n")
    assert build_jobs(replace(plan, params_files=(refused,)))


def test_a_refusal_names_the_parameter_file_given_not_the_campaigns_copy(tmp_path: Path) -> None:
    """It named /tmp/surge_sil_campaign_…/03_bad.yaml, a copy gone by the time the user read it."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    plant: {mass: -2.0}\n")
    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path / "out")
    with pytest.raises(CampaignError, match=f"^{bad}, key 'plant.mass': must be > 0"):
        build_jobs(replace(plan, params_files=(bad,)))


def test_campaign_json_and_the_report_are_written_from_one_record(tmp_path: Path) -> None:
    """Both took the same five arguments and an ``interrupted`` flag each; one CampaignRecord now."""
    from surge_sil.campaign.reports import REPORT_FILE, CampaignRecord, write_campaign_json, write_report

    plan = Plan(entries=parse_entries(["mrc"]), scenarios=("nominal",), seeds=(0,), out=tmp_path)
    results = [RunResult(RunKey("nominal", "mrc", 0), "failed", attempts=["attempt 1: died"])]
    failures = run_failures(results)
    record = CampaignRecord(plan, results, summarize_runs(plan, results), failures, interrupted=False)
    write_campaign_json(tmp_path / "campaign.json", record)
    write_report(tmp_path / REPORT_FILE, record)
    written = json.loads((tmp_path / "campaign.json").read_text())
    assert not record.passed and (written["passed"], written["interrupted"]) == (False, False)
    assert written["failures"] == [failures[0].line()]
    assert "1 gate failure(s)" in (tmp_path / REPORT_FILE).read_text()
    assert replace(record, failures=[]).passed and not replace(record, failures=[], interrupted=True).passed


def test_an_entrys_params_file_of_node_sections_only_sets_its_nodes(tmp_path: Path) -> None:
    """It was refused (`no '/**' section`); it sets that entry's controller_node, its preset runs as is."""
    own = tmp_path / "watchdog.yaml"
    own.write_text("controller_node:\n  ros__parameters:\n    measurement_timeout: 0.5\n")
    (entry,) = parse_entries([{"name": "mrc_watchdog", "preset": "mrc", "params_file": str(own)}])
    plan = Plan(entries=(entry,), scenarios=("nominal",), seeds=(0,), out=tmp_path / "out")
    (job,) = build_jobs(plan)
    assert job.preset == "mrc" and "measurement_timeout: 0.5" in job.files[-1][1]
    own.write_text("controller_node:\n  ros__parameters:\n    measurement_timeout: -0.5\n")
    with pytest.raises(CampaignError, match=f"^controller 'mrc_watchdog': {own}: key 'measurement_timeout'"):
        build_jobs(plan)

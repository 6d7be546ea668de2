"""`surge-sil analyze` on real bags of offline runs: simulator-equal metrics, marks, plots, report, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag
from surge_sil.analysis.synthetic import write_signal_bag
from surge_sil.cli import main
from surge_sil.core.config import load_config
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.simulate import simulate

PRESETS = ("mrc", "pid_woa")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def simulated_bag(path: Path, preset: str, scenario: str = "noise_wave", duration: float | None = None):
    config = load_config()
    result = simulate(config, scenario, preset, mode="sampled", seed=0, duration=duration)
    stamps = np.arange(result.t.size, dtype=np.int64) * round(result.dt * 1e9)
    write_signal_bag(
        path,
        stamps,
        {
            "/surge/reference": result.r[0],
            "/surge/true_speed": result.y[0],
            "/surge/measured_speed": result.y_m[0],
            "/surge/thrust_cmd": result.u[0],
            "/surge/disturbance": result.d[0],
        },
        custom_data={
            "surge_sil.scenario": scenario,
            "surge_sil.controller": preset,
            "surge_sil.seed": "0",
            "surge_sil.window": repr(result.scenario.window),
            "surge_sil.dt": repr(result.dt),
        },
    )
    return result


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, object]]:
    root = tmp_path_factory.mktemp("analysis")
    return {preset: (root / preset, simulated_bag(root / preset, preset)) for preset in PRESETS}


@pytest.mark.parametrize("error", ["true", "measured"])
def test_metrics_of_a_bag_equal_the_simulators(bags, error: str) -> None:
    for path, result in bags.values():
        run = analyze_bag(path, AnalysisOptions(error=error))
        expected = result.metrics(error=error)
        assert run.window == result.scenario.window
        for key in METRIC_KEYS:
            assert run.metrics[key] == pytest.approx(float(expected[key][0]), rel=1e-9, abs=1e-12), key


def test_json_has_the_simulate_shape_and_text_marks_the_best(bags, capsys) -> None:
    paths = [str(path) for path, _ in bags.values()]
    assert main(["analyze", *paths, "--format", "json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert list(table) == ["noise_wave"] and sorted(table["noise_wave"]) == sorted(PRESETS)
    assert set(table["noise_wave"]["mrc"]) == set(METRIC_KEYS)
    assert main(["analyze", *paths]) == 0
    text = capsys.readouterr().out
    rows = {
        line.split()[0]: line for line in text.splitlines() if line.split() and line.split()[0] in PRESETS
    }
    for key in METRIC_KEYS:
        best = min(PRESETS, key=lambda p: table["noise_wave"][p][key])
        column = METRIC_KEYS.index(key) + 1
        assert rows[best].split()[column].endswith("*"), key
        assert not rows[next(p for p in PRESETS if p != best)].split()[column].endswith("*"), key
    assert main(["analyze", *paths, "--format", "markdown"]) == 0
    assert "| mrc |" in capsys.readouterr().out


def test_plots_and_report_are_written_once_and_never_over(bags, tmp_path: Path, capsys) -> None:
    paths = [str(path) for path, _ in bags.values()]
    plots, report = tmp_path / "plots", tmp_path / "report.html"
    assert main(["analyze", *paths, "--plots", str(plots), "--report", str(report)]) == 0
    pngs = sorted(plots.glob("*.png"))
    assert [p.stem for p in pngs] == ["command", "disturbance", "error", "speed"]
    import matplotlib.image

    for png in pngs:
        assert png.read_bytes()[:8] == PNG_MAGIC
        assert matplotlib.image.imread(png).shape[0] > 500
    page = report.read_text()
    assert page.count("data:image/png;base64,") == 4 and "src='http" not in page
    assert str(bags["mrc"][0].resolve()) in page and "noise_wave" in page
    before = report.read_bytes()
    capsys.readouterr()
    assert main(["analyze", *paths, "--report", str(report)]) == 6
    assert "exists already" in capsys.readouterr().err and report.read_bytes() == before
    assert main(["analyze", *paths, "--plots", str(plots)]) == 6
    assert main(["analyze", paths[0], "--report", str(report), "--force"]) == 0
    assert report.read_bytes() != before


def test_bad_input_exits_with_the_documented_codes(bags, tmp_path: Path, capsys) -> None:
    not_a_bag = tmp_path / "notes.txt"
    not_a_bag.write_text("x")
    path = str(bags["mrc"][0])
    cases = [
        ([str(not_a_bag)], 3, "notes.txt: not a rosbag2 bag"),
        ([path, "--speed-topic", "/odom"], 5, "no topic '/odom'; the bag has: /surge/reference"),
        ([path, "--window", "80"], 2, "window 80 s ends after the run"),
    ]
    for argv, code, message in cases:
        assert main(["analyze", *argv]) == code
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_cut_short_bag_is_analysed_up_to_its_last_message_with_a_warning(
    bags, tmp_path: Path, capsys
) -> None:
    data = (bags["mrc"][0] / "mrc.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["analyze", str(cut), "--format", "json", "--window", "50"]) == 0
    captured = capsys.readouterr()
    assert "warning" in captured.err and "cut short" in captured.err and "messages lost" in captured.err
    assert "window 50 s is longer than the recorded" in captured.err
    # no metadata survives a killed recorder, so the row is labelled by the file name
    assert json.loads(captured.out)["bag"]["cut"]["iae"] > 0


def test_foreign_bag_with_odometry_and_float64_at_different_rates(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    vector = types["geometry_msgs/msg/Vector3"]
    path = tmp_path / "rov"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        cmd = writer.add_connection("/cmd", "std_msgs/msg/Float64", typestore=store)
        for k in range(2001):  # 100 Hz odometry for 20 s, first-order rise to 1.5 m/s
            t_ns = 10**9 * 1000 + k * 10_000_000
            message = types["nav_msgs/msg/Odometry"](
                header=types["std_msgs/msg/Header"](
                    stamp=types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                    frame_id="odom",
                ),
                child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=types["geometry_msgs/msg/Pose"](
                        position=types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=types["geometry_msgs/msg/Twist"](
                        linear=vector(x=1.5 * (1 - np.exp(-k / 100)), y=0.0, z=0.0),
                        angular=vector(x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=np.zeros(36),
                ),
            )
            writer.write(odom, t_ns, store.serialize_cdr(message, "nav_msgs/msg/Odometry"))
            if k % 2 == 0:  # 50 Hz command
                writer.write(
                    cmd,
                    t_ns,
                    store.serialize_cdr(types["std_msgs/msg/Float64"](data=10.0), "std_msgs/msg/Float64"),
                )
    run = analyze_bag(path, AnalysisOptions(reference="1.5", speed_topic="/odom", command_topic="/cmd"))
    assert run.label == "rov" and run.scenario == "bag" and run.dt == pytest.approx(0.01)
    assert run.window == pytest.approx(20.0)
    assert run.metrics["rise_s"] == pytest.approx(np.log(9), rel=0.01)  # 10 % -> 90 % of a 1 s time constant
    assert run.metrics["u2"] == pytest.approx(100.0 * 20.0, rel=1e-6)
    assert run.metrics["du2"] == 0.0
    with pytest.raises(Exception, match="no reference"):
        analyze_bag(path, AnalysisOptions(speed_topic="/odom", command_topic="/cmd"))


def test_a_readme_matched_by_a_glob_is_skipped_but_a_bad_bag_is_not(bags, tmp_path: Path, capsys) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("# example bags\n")
    paths = [str(path) for path, _ in bags.values()]
    assert main(["analyze", *paths, str(readme), "--format", "json"]) == 0
    captured = capsys.readouterr()
    assert f"skipping {readme}: not a bag" in captured.err
    assert sorted(json.loads(captured.out)["noise_wave"]) == sorted(PRESETS)
    fake = tmp_path / "fake.mcap"
    fake.write_text("not really")
    assert main(["analyze", *paths, str(fake)]) == 3
    assert main(["analyze", str(readme)]) == 3


def test_step_time_shifts_the_evaluation_window(tmp_path: Path) -> None:
    result = simulate(load_config(), "nominal", "imc", mode="sampled", seed=0, duration=10.0)
    before = 400  # 2 s at rest before the step
    stamps = np.arange(result.t.size + before, dtype=np.int64) * 5_000_000
    pad = np.zeros(before)
    write_signal_bag(
        tmp_path / "late",
        stamps,
        {
            "/surge/true_speed": np.concatenate((pad, result.y[0])),
            "/surge/thrust_cmd": np.concatenate((pad, result.u[0])),
        },
    )
    run = analyze_bag(tmp_path / "late", AnalysisOptions(reference="2.0", step_time=2.0, window=8.0))
    expected = result.metrics(window=8.0)
    for key in METRIC_KEYS:
        assert run.metrics[key] == pytest.approx(float(expected[key][0]), rel=1e-9, abs=1e-12), key


#: In a fresh interpreter, which runs no other thread (this one may: then nothing would fork).
FIGURES_PROBE = """
import sys
from pathlib import Path
from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag
from surge_sil.analysis.plots import make_figures
runs = [analyze_bag(Path(path), AnalysisOptions()) for path in sys.argv[1:]]
here = make_figures(runs)
print(list(here), make_figures(runs, workers=2) == here)
"""


def test_figures_drawn_on_two_forks_are_the_figures_drawn_here(bags) -> None:
    paths = [str(path) for path, _ in bags.values()]
    done = subprocess.run([sys.executable, "-c", FIGURES_PROBE, *paths], capture_output=True, text=True)
    assert done.stdout.strip() == "['speed', 'error', 'command', 'disturbance'] True", done.stderr


def _labelled_bag(path: Path, level: float) -> Path:
    """A 2 s bag of controller mrc in scenario noise_wave whose speed settles at ``level``."""
    stamps = np.arange(400, dtype=np.int64) * 5_000_000
    speed = level * (1 - np.exp(-np.arange(400) / 40))
    signals = {"/surge/true_speed": speed, "/surge/thrust_cmd": np.full(400, 10.0)}
    custom = {"surge_sil.scenario": "noise_wave", "surge_sil.controller": "mrc", "surge_sil.reference": "1"}
    return write_signal_bag(path, stamps, signals, custom_data=custom)


def test_bags_with_the_same_name_and_label_each_get_a_row_told_apart_by_their_path(
    tmp_path: Path, capsys
) -> None:
    before = str(_labelled_bag(tmp_path / "before" / "run", 1.0))
    after = str(_labelled_bag(tmp_path / "after" / "run", 0.5))
    assert main(["analyze", before, after, "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)["noise_wave"]
    assert sorted(rows) == ["mrc (after/run)", "mrc (before/run)"]
    assert rows["mrc (before/run)"]["mae"] < rows["mrc (after/run)"]["mae"]
    assert main(["analyze", before, after, "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(",")[1] for line in lines[1:]] == ["mrc (before/run)", "mrc (after/run)"]
    report = tmp_path / "report.html"
    assert main(["analyze", before, after, "--report", str(report)]) == 0
    assert "mrc (before/run) " in capsys.readouterr().out
    page = report.read_text()
    assert "<td>mrc (before/run)</td>" in page and "<td>mrc (after/run)</td>" in page


def test_a_bag_given_twice_is_refused_not_shown_once(tmp_path: Path, capsys) -> None:
    bag = _labelled_bag(tmp_path / "run", 1.0)
    assert main(["analyze", str(bag), f"{tmp_path}/./run/"]) == 2
    err = capsys.readouterr().err
    assert f"the same bag as {bag}, given twice; give each bag once" in err and err.count("\n") == 1
    assert main(["analyze", str(bag), str(bag)]) == 2
    assert "given twice" in capsys.readouterr().err
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)  # the check for a bag given twice must not trip over it
    assert main(["analyze", str(loop), str(bag)]) == 3
    assert "Too many levels of symbolic links" in capsys.readouterr().err


def test_a_label_that_the_path_suffix_would_repeat_is_refused_not_dropped(tmp_path: Path, capsys) -> None:
    _labelled_bag(tmp_path / "p" / "a", 1.0)
    _labelled_bag(tmp_path / "p" / "b", 1.0)
    stamps = np.arange(400, dtype=np.int64) * 5_000_000
    signals = {"/surge/true_speed": np.ones(400), "/surge/thrust_cmd": np.ones(400)}
    custom = {
        "surge_sil.scenario": "noise_wave",
        "surge_sil.controller": "mrc (b)",
        "surge_sil.reference": "1",
    }
    write_signal_bag(tmp_path / "q" / "c", stamps, signals, custom_data=custom)
    assert (
        main(["analyze", str(tmp_path / "p" / "a"), str(tmp_path / "p" / "b"), str(tmp_path / "q" / "c")])
        == 2
    )
    err = capsys.readouterr().err
    assert (
        f"{tmp_path / 'q' / 'c'}: its row 'mrc (b)' (noise_wave) is also the label of {tmp_path / 'p' / 'b'}"
        in err
    )
    assert "they cannot be told apart in the table" in err and err.count("\n") == 1

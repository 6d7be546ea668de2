"""Every damaged, foreign and hostile input of issue 13, reproduced, with what `analyze` must do about it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer

from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag
from surge_sil.analysis.synthetic import payloads, write_signal_bag
from surge_sil.bags import mcap_scan
from surge_sil.bags._compat import write_data_section_crc
from surge_sil.bags.errors import MissingTopicError, UnknownMessageTypeError
from surge_sil.bags.reader import open_bag
from surge_sil.bags.schemas import typestore
from surge_sil.bags.writer import BagWriter
from surge_sil.cli import main
from surge_sil.core.metrics import compute_metrics
from surge_sil.errors import ExitCode
from surge_sil.interface import RunMetadata

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "bags" / "mrc"
ODOMETRY, FLOAT64 = "nav_msgs/msg/Odometry", "std_msgs/msg/Float64"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"


def _copy_committed(tmp_path: Path, name: str = "mrc") -> Path:
    target = tmp_path / name
    shutil.copytree(COMMITTED, target)
    return target


def _chunk_offsets(data: bytes) -> list[int]:
    offsets, offset = [], 8
    while offset + 9 <= len(data):
        if data[offset] == 0x06:
            offsets.append(offset)
        offset += 9 + int.from_bytes(data[offset + 1 : offset + 9], "little")
    return offsets


def _step_response(t: np.ndarray) -> np.ndarray:
    """A second-order step response, zeta 0.5 and wn 3 rad/s: about 16 % overshoot, rise about 0.55 s."""
    zeta, wn = 0.5, 3.0
    wd = wn * np.sqrt(1 - zeta**2)
    phase = np.arccos(zeta)
    return np.where(t >= 0, 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phase) / np.sqrt(1 - zeta**2), 0.0)


def vehicle_bag(path: Path, dropout: tuple[float, float] | None, seconds: float = 12.0) -> None:
    """A real-vehicle-like bag: Odometry at ~50 Hz with jitter, a Float64 command, an optional dropout."""
    rng = np.random.default_rng(3)
    nominal = np.arange(0.005, seconds, 0.02)  # stamps stay positive under the jitter
    stamps_s = nominal + rng.uniform(-0.004, 0.004, nominal.size)
    if dropout is not None:
        stamps_s = stamps_s[(stamps_s < dropout[0]) | (stamps_s > dropout[1])]
    stamps = np.round(stamps_s * 1e9).astype(np.int64)
    speed = _step_response(stamps_s)
    command = 20 + 5 * np.exp(-stamps_s)
    odometry = payloads(ODOMETRY, stamps, speed)
    floats = payloads(FLOAT64, stamps, command)
    with BagWriter(path, custom_data={"surge_sil.reference": "1.0"}) as writer:
        odom, cmd = writer.add_topic("/odom", ODOMETRY), writer.add_topic("/cmd", FLOAT64)
        for index, stamp in enumerate(stamps.tolist()):
            writer.write(odom, stamp + 3_000_000, odometry[index].tobytes())  # received 3 ms later
            writer.write(cmd, stamp + 3_000_000, floats[index].tobytes())


VEHICLE = ["--speed-topic", "/odom", "--command-topic", "/cmd"]


def test_the_writer_writes_crcs_that_the_mcap_package_verifies(tmp_path: Path) -> None:
    vehicle_bag(tmp_path / "v", None, seconds=2)
    records = list(StreamReader(str(tmp_path / "v" / "v.mcap"), validate_crcs=True).records)
    assert len(records) > 200
    bag = open_bag(tmp_path / "v")
    bag.series({"y": ("/odom", None)})
    assert bag.integrity.chunks and bag.integrity.chunks_crc_checked == bag.integrity.chunks
    assert bag.integrity.data_crc == "ok"


def test_real_vehicle_gap_in_the_transient_is_refused_and_filled_only_when_asked(
    tmp_path: Path, capsys
) -> None:
    vehicle_bag(tmp_path / "full", None)
    vehicle_bag(tmp_path / "gap", (0.3, 2.3))
    truth_t = np.arange(0, 10.0 + 1e-9, 1e-4)
    truth = compute_metrics(truth_t, _step_response(truth_t), np.zeros(truth_t.size), 1.0, 10.0)
    full = analyze_bag(
        tmp_path / "full", AnalysisOptions(speed_topic="/odom", command_topic="/cmd", window=10)
    )
    assert full.metrics["rise_s"] == pytest.approx(truth["rise_s"], rel=0.03)
    assert full.metrics["overshoot_pct"] == pytest.approx(truth["overshoot_pct"], rel=0.03)
    assert main(["analyze", str(tmp_path / "gap"), *VEHICLE, "--window", "10"]) == ExitCode.TIMING
    err = capsys.readouterr().err
    assert "'/odom' has 1 gap(s) in the evaluation window (2.0" in err and "--gaps interpolate" in err
    assert err.count("\n") == 1
    assert main(["analyze", str(tmp_path / "gap"), *VEHICLE, "--window", "10", "--gaps", "hold"]) == 0
    err = capsys.readouterr().err
    assert "--gaps hold: 2.0" in err and "filled by holding the last value" in err
    assert "grid samples invented" in err
    assert main(["analyze", str(tmp_path / "gap"), *VEHICLE, "--gaps", "split", "--format", "json"]) == 0
    assert "window cut from" in capsys.readouterr().err


def test_a_chunk_with_a_flipped_byte_is_found_and_skipping_it_is_the_users_choice(
    tmp_path: Path, capsys
) -> None:
    stamps = np.arange(6000, dtype=np.int64) * 5_000_000
    write_signal_bag(
        tmp_path / "b",
        stamps,
        {"/surge/true_speed": np.ones(6000), "/surge/thrust_cmd": np.ones(6000)},
        custom_data={"surge_sil.reference": "1.0"},
        compression="none",
    )
    path = tmp_path / "b" / "b.mcap"
    data = bytearray(path.read_bytes())
    data[_chunk_offsets(bytes(data))[3] + 200] ^= 0x10  # inside the records: a value changes, CRC catches it
    path.write_bytes(bytes(data))
    assert main(["analyze", str(tmp_path / "b")]) == ExitCode.CORRUPT_BAG
    err = capsys.readouterr().err
    assert "uncompressed_crc does not match" in err and "offset" in err and "--damaged skip" in err
    assert main(["analyze", str(tmp_path / "b"), "--damaged", "skip"]) == ExitCode.TIMING  # a hole, refused
    assert main(["analyze", str(tmp_path / "b"), "--damaged", "skip", "--gaps", "interpolate"]) == 0
    err = capsys.readouterr().err
    assert "skipped (--damaged skip)" in err and "messages" in err and "missing" in err


def _short_message(tmp_path: Path) -> bytes:
    """An uncompressed CRC-less chunk whose first message record is 10 bytes (shorter than its header)."""
    stamps = np.arange(100, dtype=np.int64) * 5_000_000
    signals = {"/surge/true_speed": np.ones(100), "/surge/thrust_cmd": np.ones(100)}
    write_signal_bag(tmp_path / "plain", stamps, signals, compression="none")
    data = bytearray((tmp_path / "plain" / "plain.mcap").read_bytes())
    chunk = _chunk_offsets(bytes(data))[0]
    data[chunk + 33 : chunk + 37] = bytes(4)  # uncompressed_crc 0: "not computed"
    records = chunk + 9 + 40 + len("")  # chunk header: 8+8+8+4, compression "" (4), records length (8)
    offset = records
    while data[offset] != 0x05:
        offset += 9 + int.from_bytes(data[offset + 1 : offset + 9], "little")
    data[offset + 1 : offset + 9] = (10).to_bytes(8, "little")
    return bytes(data)


def test_damage_that_raised_tracebacks_is_a_one_line_error_naming_the_bag(tmp_path: Path) -> None:
    data = (COMMITTED / "mrc.mcap").read_bytes()
    chunk = _chunk_offsets(data)[1]
    cases = {
        "zstd-bit-flip": data[: chunk + 80] + bytes([data[chunk + 80] ^ 4]) + data[chunk + 81 :],
        "short-message": _short_message(tmp_path),
    }
    for name, mutated in cases.items():
        bag = tmp_path / name
        bag.mkdir()
        (bag / "x.mcap").write_bytes(mutated)
        done = subprocess.run(
            [sys.executable, "-m", "surge_sil.cli", "analyze", str(bag), "--reference", "1"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert done.returncode == ExitCode.CORRUPT_BAG, done.stderr
        assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1 and str(bag) in done.stderr
        if name == "short-message":
            assert "shorter than its header" in done.stderr


def test_message_shorter_than_its_header_and_payload_type_lies(tmp_path: Path, capsys) -> None:
    stamps = np.arange(50, dtype=np.int64) * 20_000_000
    rows = payloads("geometry_msgs/msg/TwistStamped", stamps, np.ones(50))
    for name, payload_of in {
        "huge-string": lambda k: rows[k].tobytes()[:12] + b"\xf0\xff\xff\xff" + rows[k].tobytes()[16:],
        "float-as-twist": lambda k: payloads(FLOAT64, stamps[:1], np.ones(1))[0].tobytes(),
    }.items():
        with BagWriter(tmp_path / name) as writer:
            speed = writer.add_topic("/surge/true_speed", "geometry_msgs/msg/TwistStamped")
            cmd = writer.add_topic("/surge/thrust_cmd", "geometry_msgs/msg/WrenchStamped")
            for k in range(50):
                writer.write(speed, int(stamps[k]), payload_of(k) if k == 7 else rows[k].tobytes())
                writer.write(cmd, int(stamps[k]), rows[k].tobytes())
        assert main(["analyze", str(tmp_path / name), "--reference", "1"]) == ExitCode.CORRUPT_BAG
        err = capsys.readouterr().err
        assert "does not decode as geometry_msgs/msg/TwistStamped" in err and "/surge/true_speed" in err


def test_non_scalar_speed_field_is_named(capsys) -> None:
    assert main(["analyze", str(COMMITTED), "--speed-field", "twist.linear"]) == ExitCode.MISSING_TOPIC
    assert "is a geometry_msgs/msg/Vector3 message, not a number" in capsys.readouterr().err
    assert main(["analyze", str(COMMITTED), "--speed-field", "header.frame_id"]) == ExitCode.MISSING_TOPIC
    assert "is a string, not a number" in capsys.readouterr().err


def test_yaml_alias_bomb_is_refused_fast_with_a_warning_and_the_mcap_metadata_used(
    tmp_path: Path, capsys
) -> None:
    bag = _copy_committed(tmp_path)
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  custom_data:\n    " + "\n    ".join(levels)
    )
    start = time.perf_counter()
    assert main(["analyze", str(bag), "--format", "json"]) == 0
    assert time.perf_counter() - start < 10
    captured = capsys.readouterr()
    assert "alias '*a0' refused" in captured.err and "not used" in captured.err
    assert "noise_wave" in json.loads(captured.out)  # the run metadata came from the .mcap's own record


def test_one_stamp_an_hour_late_is_dropped_and_reported(tmp_path: Path, capsys) -> None:
    stamps = np.arange(4001, dtype=np.int64) * 5_000_000
    speed = stamps.copy()
    speed[2000] += 3600 * 10**9
    rng = np.random.default_rng(1)
    values = 1 + 0.387 * rng.standard_normal(4001)
    bag = tmp_path / "late"
    with BagWriter(bag) as writer:
        y = writer.add_topic("/surge/true_speed", "geometry_msgs/msg/TwistStamped")
        u = writer.add_topic("/surge/thrust_cmd", "geometry_msgs/msg/WrenchStamped")
        ys = payloads("geometry_msgs/msg/TwistStamped", speed, values)
        us = payloads("geometry_msgs/msg/WrenchStamped", stamps, np.ones(4001))
        for k in range(4001):
            writer.write(y, int(stamps[k]), ys[k].tobytes())
            writer.write(u, int(stamps[k]), us[k].tobytes())
    run = analyze_bag(bag, AnalysisOptions(reference="1.0"))
    assert run.window == pytest.approx(20.0)
    assert run.metrics["rms"] == pytest.approx(0.387, rel=0.05)
    assert any("1 isolated stamp(s) far from their neighbours dropped" in note for note in run.warnings)


def test_stamps_quantised_to_20_ms_are_spread_not_refused(tmp_path: Path) -> None:
    true = np.arange(0, 10, 1 / 200)
    stamps = (np.floor(true / 0.02) * 0.02 * 1e9).astype(np.int64)
    write_signal_bag(
        tmp_path / "q",
        stamps,
        {"/surge/true_speed": _step_response(true), "/surge/thrust_cmd": true},
        custom_data={"surge_sil.reference": "1.0"},
    )
    run = analyze_bag(tmp_path / "q", AnalysisOptions())
    assert any("stamps repeat (clock quantised to about 20 ms)" in note for note in run.warnings)
    assert run.metrics["overshoot_pct"] == pytest.approx(16.3, abs=0.3)


def test_window_starts_exactly_at_the_step_time(tmp_path: Path) -> None:
    stamps = np.arange(500, dtype=np.int64) * 20_000_000  # 50 Hz
    write_signal_bag(
        tmp_path / "s",
        stamps,
        {"/surge/true_speed": np.ones(500), "/surge/thrust_cmd": np.ones(500)},
        custom_data={"surge_sil.reference": "1.0"},
    )
    run = analyze_bag(tmp_path / "s", AnalysisOptions(step_time=0.514))
    index = int(np.searchsorted(run.t, run.step_time - 1e-9))
    assert run.t[index] == pytest.approx(0.514, abs=1e-12) and run.resampled


def test_errors_name_the_bag_and_the_recorded_window(tmp_path: Path, capsys) -> None:
    stamps = np.arange(100, dtype=np.int64) * 5_000_000
    values = np.ones(100)
    values[50] = np.nan
    write_signal_bag(
        tmp_path / "nan",
        stamps,
        {"/surge/true_speed": values, "/surge/thrust_cmd": np.ones(100)},
        custom_data={"surge_sil.reference": "1.0"},
    )
    assert main(["analyze", str(tmp_path / "nan")]) == ExitCode.USAGE
    assert f"{tmp_path / 'nan'}: '/surge/true_speed' has 1 NaN/inf value(s)" in capsys.readouterr().err
    write_signal_bag(
        tmp_path / "w",
        stamps,
        {"/surge/true_speed": np.ones(100), "/surge/thrust_cmd": np.ones(100)},
        custom_data={"surge_sil.reference": "1.0", "surge_sil.window": "-5"},
    )
    assert main(["analyze", str(tmp_path / "w")]) == ExitCode.USAGE
    assert "the recorded surge_sil.window '-5' is not a positive number" in capsys.readouterr().err


def test_shortfall_against_declared_counts_is_reported_per_topic(tmp_path: Path, capsys) -> None:
    bag = _copy_committed(tmp_path)
    data = (bag / "mrc.mcap").read_bytes()
    (bag / "mrc.mcap").write_bytes(data[: _chunk_offsets(data)[5]])  # the last chunk and the summary gone
    assert main(["analyze", str(bag), "--format", "json", "--window", "40"]) == 0
    err = capsys.readouterr().err
    assert "'/surge/true_speed': read" in err and "of the 10001 messages the bag declares" in err


def test_output_path_problems_are_one_line_errors_and_symlinks_are_not_written_through(
    tmp_path: Path, capsys
) -> None:
    bag = str(COMMITTED)
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("x")
    cases = [
        (["--report", str(tmp_path / "dir"), "--force"], ExitCode.USAGE, "is a directory"),
        (["--report", str(tmp_path / "file" / "r.html")], ExitCode.USAGE, "is not a directory"),
        (
            ["--plots", str(tmp_path / "same"), "--report", str(tmp_path / "same")],
            ExitCode.USAGE,
            "same path",
        ),
    ]
    for argv, code, message in cases:
        assert main(["analyze", bag, *argv]) == code
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    link = tmp_path / "report.html"
    link.symlink_to(tmp_path / "elsewhere.html")  # dangling
    assert main(["analyze", bag, "--report", str(link)]) == ExitCode.OUTPUT_EXISTS
    assert main(["analyze", bag, "--report", str(link), "--force"]) == 0
    assert not link.is_symlink() and link.read_text().startswith("<!DOCTYPE html>")
    assert not (tmp_path / "elsewhere.html").exists()


def test_mathtext_in_a_bag_name_is_drawn_literally(tmp_path: Path) -> None:
    bag = _copy_committed(tmp_path, "$\\frac{a}{b$")
    text = (bag / "metadata.yaml").read_text().replace("surge_sil.controller: mrc\n", "")
    (bag / "metadata.yaml").write_text(text)
    assert main(["analyze", str(bag), "--plots", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "speed.png").stat().st_size > 10_000


def test_simulate_save_onto_an_existing_file_exits_6_and_a_failed_run_leaves_nothing(tmp_path: Path) -> None:
    existing = tmp_path / "run.npz"
    existing.write_bytes(b"keep")
    base = [sys.executable, "-m", "surge_sil.cli", "simulate", "--scenario", "nominal", "--controller", "mrc"]
    done = subprocess.run([*base, "--save", str(existing)], capture_output=True, text=True, check=False)
    assert done.returncode == ExitCode.OUTPUT_EXISTS and existing.read_bytes() == b"keep"
    failed = tmp_path / "failed.npz"
    done = subprocess.run(
        [*base, "--window", "80", "--save", str(failed)], capture_output=True, text=True, check=False
    )
    assert done.returncode == ExitCode.USAGE and not failed.exists() and os.listdir(tmp_path) == ["run.npz"]


def test_a_log_time_past_the_int64_clock_is_a_corrupt_bag_not_a_traceback(tmp_path: Path, capsys) -> None:
    stamps = np.arange(100, dtype=np.int64) * 5_000_000
    signals = {"/surge/true_speed": np.ones(100), "/surge/thrust_cmd": np.ones(100)}
    write_signal_bag(tmp_path / "b", stamps, signals, compression="none")
    path = tmp_path / "b" / "b.mcap"
    data = bytearray(path.read_bytes())
    chunk = _chunk_offsets(bytes(data))[0]
    records, stop = chunk + 9 + 40, chunk + 9 + int.from_bytes(data[chunk + 1 : chunk + 9], "little")
    offset = records
    while data[offset] != 0x05:
        offset += 9 + int.from_bytes(data[offset + 1 : offset + 9], "little")
    data[offset + 15 : offset + 23] = (2**64 - 1).to_bytes(8, "little")  # after channel id, sequence
    data[chunk + 33 : chunk + 37] = zlib.crc32(data[records:stop]).to_bytes(4, "little")  # CRCs still hold
    path.write_bytes(bytes(data))
    write_data_section_crc(path)
    assert main(["analyze", str(tmp_path / "b"), "--reference", "1"]) == ExitCode.CORRUPT_BAG
    err = capsys.readouterr().err
    assert f"log time {2**64 - 1} ns is past the int64 ns clock" in err and err.count("\n") == 1


@pytest.mark.parametrize("step_time", ["nan", "inf", "-inf"])
def test_a_step_time_that_is_not_a_finite_number_is_a_usage_error(step_time: str, capsys) -> None:
    assert main(["analyze", str(COMMITTED), f"--step-time={step_time}"]) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert f"--step-time must be a finite number of seconds >= 0, got {step_time}" in err
    assert err.count("\n") == 1


def _controller_inputs_bag(path: Path, measured_speed_payload: bytes) -> Path:
    """A bag with the regression's inputs whose every /surge/measured_speed payload is the one given."""
    stamps = np.arange(20, dtype=np.int64) * 5_000_000
    rows = payloads("geometry_msgs/msg/TwistStamped", stamps, np.ones(20))
    commands = payloads("geometry_msgs/msg/WrenchStamped", stamps, np.ones(20))
    with BagWriter(path) as writer:
        reference = writer.add_topic("/surge/reference", "geometry_msgs/msg/TwistStamped")
        measured = writer.add_topic("/surge/measured_speed", "geometry_msgs/msg/TwistStamped")
        command = writer.add_topic("/surge/thrust_cmd", "geometry_msgs/msg/WrenchStamped")
        for k, stamp in enumerate(stamps.tolist()):
            writer.write(reference, stamp, rows[k].tobytes())
            writer.write(measured, stamp, measured_speed_payload)
            writer.write(command, stamp, commands[k].tobytes())
    return path


@pytest.mark.parametrize("payload", [b"", b"\x00\x01\x00\x00\x00\x00\x00\x00"], ids=["empty", "8-bytes"])
def test_replay_regression_of_a_payload_too_short_for_its_stamp_is_a_corrupt_bag(
    tmp_path: Path, payload: bytes, capsys
) -> None:
    bag = _controller_inputs_bag(tmp_path / "short", payload)
    argv = ["replay", str(bag), "--controller", "mrc", "--bag", str(tmp_path / "out")]
    assert main(argv) == ExitCode.CORRUPT_BAG
    err = capsys.readouterr().err
    assert f"topic '/surge/measured_speed': a message of {len(payload)} bytes" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_replay_of_a_damaged_bag_exits_9_with_a_hint_it_can_follow(tmp_path: Path, capsys) -> None:
    bag = _controller_inputs_bag(
        tmp_path / "b", payloads("geometry_msgs/msg/TwistStamped", [0], [1.0])[0].tobytes()
    )
    path = bag / "b.mcap"
    data = bytearray(path.read_bytes())
    chunk = _chunk_offsets(bytes(data))[0]
    data[chunk + 33] ^= 0xFF  # the chunk's uncompressed_crc no longer holds
    path.write_bytes(bytes(data))
    argv = ["replay", str(bag), "--controller", "mrc", "--bag", str(tmp_path / "out")]
    assert main(argv) == ExitCode.CORRUPT_BAG
    err = capsys.readouterr().err
    assert "uncompressed_crc does not match" in err and "`surge-sil analyze --damaged skip`" in err
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    assert "\n  9    a damaged bag" in capsys.readouterr().out  # the exit-code list of --help


@pytest.mark.parametrize(
    "msgtype", ["vendor_msgs/msg/Wave", "/msg/X", "std_msgs/msg/__name__", "std_msgs", "x/msg/" + "y" * 10**5]
)
def test_a_recorded_message_type_that_is_not_installed_is_a_one_line_usage_error(msgtype: str) -> None:
    from surge_sil.nodes.wire import message_class

    with pytest.raises(UnknownMessageTypeError, match="is not installed") as caught:
        message_class(msgtype)
    assert caught.value.exit_code == ExitCode.USAGE and len(str(caught.value)) < 300


def test_a_recorded_message_type_never_imports_a_package_that_is_not_a_ros_interface_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Importing runs a package's code: a bag naming `hostile/msg/X` must not run hostile/__init__.py."""
    import importlib

    from surge_sil.nodes.wire import message_class

    ran = tmp_path / "ran"
    package = tmp_path / "site" / "hostile_pkg"
    (package / "msg").mkdir(parents=True)
    (package / "__init__.py").write_text(f"open({str(ran)!r}, 'w').close()\n")
    (package / "msg" / "__init__.py").write_text("class X:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    importlib.invalidate_caches()
    with pytest.raises(UnknownMessageTypeError, match="is not installed"):
        message_class("hostile_pkg/msg/X")
    assert not ran.exists()
    assert message_class("geometry_msgs/msg/TwistStamped").__name__ == "TwistStamped"


def test_a_label_from_the_bag_is_drawn_cut_short_and_literally() -> None:
    from surge_sil.analysis.plots import MAX_TEXT_CHARS, _text

    assert _text("mrc $x$") == r"mrc \$x\$"
    drawn = _text("$" + "A" * 3_000_000)
    assert drawn.startswith(r"\$AAA") and drawn.endswith("A…") and len(drawn) == MAX_TEXT_CHARS + 1


def test_chunks_inflating_past_the_budget_for_the_file_size_are_refused_before_inflating(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    stamps = np.arange(2000, dtype=np.int64) * 5_000_000
    signals = {"/surge/true_speed": np.ones(2000), "/surge/thrust_cmd": np.ones(2000)}
    write_signal_bag(tmp_path / "b", stamps, signals)  # zstd: inflates to about 3.5 times the file
    monkeypatch.setattr(mcap_scan, "MIN_INFLATION_BUDGET", 0)
    monkeypatch.setattr(mcap_scan, "MAX_INFLATION_RATIO", 1)  # the real 100 takes a 256 MiB bomb to show
    assert main(["analyze", str(tmp_path / "b"), "--reference", "1"]) == ExitCode.CORRUPT_BAG
    assert "(a decompression bomb?)" in capsys.readouterr().err
    monkeypatch.setattr(mcap_scan, "MAX_INFLATION_RATIO", 5)
    assert main(["analyze", str(tmp_path / "b"), "--reference", "1"]) == 0


def _bench_bag(path: Path, reference_messages: int, disturbance_messages: int) -> Path:
    """Speed and command on a 5 ms grid, with the reference and disturbance on their first N samples only."""
    stamps = np.arange(400, dtype=np.int64) * 5_000_000
    twist, wrench = "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/WrenchStamped"
    speed = payloads(twist, stamps, _step_response(stamps / 1e9))
    reference = payloads(twist, stamps, np.ones(400))
    force = payloads(wrench, stamps, np.linspace(0, 1, 400))
    with BagWriter(path) as writer:
        topics = {
            name: writer.add_topic(name, msgtype)
            for name, msgtype in (
                ("/surge/true_speed", twist),
                ("/surge/thrust_cmd", wrench),
                ("/surge/reference", twist),
                ("/surge/disturbance", wrench),
            )
        }
        for k, stamp in enumerate(stamps.tolist()):
            writer.write(topics["/surge/true_speed"], stamp, speed[k].tobytes())
            writer.write(topics["/surge/thrust_cmd"], stamp, force[k].tobytes())
            if k < reference_messages:
                writer.write(topics["/surge/reference"], stamp, reference[k].tobytes())
            if k < disturbance_messages:
                writer.write(topics["/surge/disturbance"], stamp, force[k].tobytes())
    return path


def test_a_latched_reference_is_held_and_a_lone_disturbance_sample_left_out(tmp_path: Path) -> None:
    options = AnalysisOptions(window=1.5)
    full = analyze_bag(_bench_bag(tmp_path / "full", 400, 400), options)
    latched = analyze_bag(_bench_bag(tmp_path / "latched", 1, 400), options)
    assert latched.metrics == full.metrics
    assert any("one message (latched); its value 1 is held throughout" in note for note in latched.warnings)
    lone = analyze_bag(_bench_bag(tmp_path / "lone", 400, 1), options)
    assert lone.metrics == full.metrics and lone.d is None and full.d is not None
    assert any("the disturbance is left out" in note for note in lone.warnings)
    two = analyze_bag(_bench_bag(tmp_path / "two", 2, 2), options)  # two samples: cleaned as before
    assert two.metrics == full.metrics and two.d is not None


def test_a_payload_of_the_wrong_size_for_its_type_is_a_decode_failure_not_data(
    tmp_path: Path, capsys
) -> None:
    stamps = np.arange(100, dtype=np.int64) * 20_000_000
    floats = payloads(FLOAT64, stamps, np.linspace(0, 1, 100))
    twists = payloads("geometry_msgs/msg/TwistStamped", stamps, np.linspace(0, 1, 100))
    bare_twist = b"\x00\x01\x00\x00" + np.linspace(0.5, 1, 6).tobytes()  # a Twist: no header
    cases = {
        "pad4": (FLOAT64, lambda k: floats[k].tobytes()[:4] + b"\x00" * 4 + floats[k].tobytes()[4:]),
        "trail": (FLOAT64, lambda k: floats[k].tobytes() + b"JUNKJUNK"),
        "mislabel": ("geometry_msgs/msg/TwistStamped", lambda k: bare_twist),
        "stamped-trail": ("geometry_msgs/msg/TwistStamped", lambda k: twists[k].tobytes() + b"\x00" * 8),
    }
    for name, (msgtype, payload_of) in cases.items():
        with BagWriter(tmp_path / name) as writer:
            speed, cmd = writer.add_topic("/speed", msgtype), writer.add_topic("/cmd", FLOAT64)
            for k in range(100):
                writer.write(speed, int(stamps[k]), payload_of(k))
                writer.write(cmd, int(stamps[k]), floats[k].tobytes())
        for extra in ([], ["--gaps", "interpolate"]):
            argv = ["analyze", str(tmp_path / name), "--speed-topic", "/speed", "--command-topic", "/cmd"]
            assert main([*argv, "--reference", "1", *extra]) == ExitCode.CORRUPT_BAG, name
            err = capsys.readouterr().err
            assert (
                f"topic '/speed': message 0 of its batch (log time 0 ns) does not decode as {msgtype}" in err
            )
            assert err.count("\n") == 1, name


def test_nan_in_the_reference_topic_is_refused_like_nan_in_the_speed(tmp_path: Path, capsys) -> None:
    stamps = np.arange(100, dtype=np.int64) * 5_000_000
    reference = np.ones(100)
    reference[30] = np.nan
    signals = {
        "/surge/true_speed": np.ones(100),
        "/surge/thrust_cmd": np.ones(100),
        "/surge/reference": reference,
    }
    write_signal_bag(tmp_path / "ref", stamps, signals)
    assert main(["analyze", str(tmp_path / "ref")]) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert f"{tmp_path / 'ref'}: '/surge/reference' has 1 NaN/inf value(s) in the evaluation window" in err
    assert "(first at t = 0.150 s)" in err and err.count("\n") == 1


def _command_bag(
    path: Path, command: slice, header_offset_ns: int = 0, custom_data: dict[str, str] | None = None
) -> Path:
    """20 s of 50 Hz Odometry, header stamps shifted by ``header_offset_ns``; Float64 commands[command]."""
    stamps = 1_700_000_000 * 10**9 + np.arange(1000, dtype=np.int64) * 20_000_000
    speed = payloads(ODOMETRY, stamps + header_offset_ns, 2 * (1 - np.exp(-np.arange(1000) / 50)))
    floats = payloads(FLOAT64, stamps, np.full(1000, 100.0))
    sent = set(range(1000)[command])
    with BagWriter(path, custom_data=custom_data) as writer:
        odom, cmd = writer.add_topic("/odom", ODOMETRY), writer.add_topic("/thrust", FLOAT64)
        for k, stamp in enumerate(stamps.tolist()):
            writer.write(odom, stamp, speed[k].tobytes())
            if k in sent:
                writer.write(cmd, stamp, floats[k].tobytes())
    return path


def test_a_command_that_does_not_cover_the_window_is_a_gap_or_unknown_never_made_up(
    tmp_path: Path, capsys
) -> None:
    options = ["--speed-topic", "/odom", "--command-topic", "/thrust", "--reference", "2", "--format", "json"]
    full = _command_bag(tmp_path / "full", slice(None))
    assert main(["analyze", str(full), *options]) == 0
    assert json.loads(capsys.readouterr().out)["bag"]["full"]["u2"] == pytest.approx(100.0**2 * 19.98)
    half = _command_bag(tmp_path / "half", slice(0, 500))
    for bag, shown in (
        (half, "10.000 s from t = 9.980 s"),
        (_command_bag(tmp_path / "two", slice(0, 2)), "19.960"),
    ):
        assert main(["analyze", str(bag), *options]) == ExitCode.TIMING
        err = capsys.readouterr().err
        assert f"{bag}: '/thrust' has 1 gap(s) in the evaluation window ({shown}" in err
        assert "choose how to fill it with --gaps interpolate|hold|split" in err and err.count("\n") == 1
    assert main(["analyze", str(half), *options, "--gaps", "hold"]) == 0
    assert "--gaps hold: 10.000 s of command (always held) '/thrust'" in capsys.readouterr().err
    assert main(["analyze", str(half), *options, "--gaps", "split"]) == 0
    assert "window cut from 19.98 s to 9.98 s" in capsys.readouterr().err
    # before its first message the command is unknown: u2 and du2 are NaN (null), with the reason; the
    # speed's metrics stand (a controller stamping the wall clock beside a sim-time plant, in real time)
    late = _command_bag(tmp_path / "late", slice(500, None))
    other_clock = _command_bag(tmp_path / "clock", slice(None), header_offset_ns=-(10**18))
    for bag, reason in (
        (late, "'/thrust' starts 10.000 s after the evaluation window (first message at t = 10.000 s"),
        (other_clock, "'/thrust' (t = 1000000000.000 s to t = 1000000019.980 s) does not overlap the"),
    ):
        for gaps in ("refuse", "hold"):
            assert main(["analyze", str(bag), *options, "--gaps", gaps]) == 0
            captured = capsys.readouterr()
            metrics = json.loads(captured.out)["bag"][bag.name]
            assert metrics["u2"] is None and metrics["du2"] is None
            assert metrics["rms"] > 0
            assert f"{bag}: {reason}" in captured.err and "u2, du2" in captured.err


def test_a_late_first_command_in_a_real_time_sil_bag_is_zero_before_it_as_its_plant_applied(
    tmp_path: Path, capsys
) -> None:
    """A real-time plant holds 0 N until the first command: u2 and du2 stand, with a note.

    On a loaded host the first command of a real-time run can come more than 5 periods after t = 0.
    """
    options = ["--speed-topic", "/odom", "--command-topic", "/thrust", "--reference", "2", "--format", "json"]
    realtime = {"surge_sil.mode": "realtime"}
    late = _command_bag(tmp_path / "late", slice(10, None), custom_data=realtime)
    assert main(["analyze", str(late), *options]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["bag"]["late"]["u2"] == pytest.approx(100.0**2 * (19.98 - 0.19))
    assert (
        "'/thrust' starts 0.200 s after the evaluation window: 0 N before its first message" in captured.err
    )


def test_a_bags_run_metadata_is_parsed_once_per_analysis(tmp_path: Path, monkeypatch) -> None:
    custom = {"surge_sil.mode": "realtime", "surge_sil.controller": "mrc", "surge_sil.window": "15"}
    late = _command_bag(tmp_path / "late", slice(10, None), custom_data=custom)
    parse, parsed = RunMetadata.from_custom_data.__func__, []

    def counted(cls: type[RunMetadata], custom_data: dict[str, str]) -> RunMetadata:
        parsed.append(custom_data)
        return parse(cls, custom_data)

    monkeypatch.setattr(RunMetadata, "from_custom_data", classmethod(counted))
    run = analyze_bag(late, AnalysisOptions(speed_topic="/odom", command_topic="/thrust", reference="2"))
    assert run.label == run.metadata.controller == "mrc" and run.window == 15
    assert any("0 N before its first message" in note for note in run.warnings)
    assert len(parsed) == 1  # was 4: for the window, the late command, the label, and run.metadata


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3], ids=["mcap", "sqlite"])
def test_a_topic_that_changes_type_mid_bag_is_refused_not_read_as_one_type(
    tmp_path: Path, storage: StoragePlugin, capsys
) -> None:
    stamps = np.arange(200, dtype=np.int64) * 20_000_000
    speeds = payloads(TWIST_STAMPED, stamps, _step_response(stamps / 1e9))
    accels = payloads(TWIST_STAMPED, stamps, np.full(200, 5.0))  # AccelStamped has TwistStamped's layout
    floats = payloads(FLOAT64, stamps, np.full(200, 20.0))
    with Writer(tmp_path / "b", version=9, storage_plugin=storage) as writer:
        store = typestore()
        first = writer.add_connection("/speed", TWIST_STAMPED, typestore=store)
        then = writer.add_connection("/speed", "geometry_msgs/msg/AccelStamped", typestore=store)
        cmd = writer.add_connection("/cmd", FLOAT64, typestore=store)
        for k, stamp in enumerate(stamps.tolist()):
            writer.write(first if k < 100 else then, stamp, (speeds if k < 100 else accels)[k].tobytes())
            writer.write(cmd, stamp, floats[k].tobytes())
    argv = ["analyze", str(tmp_path / "b"), "--speed-topic", "/speed", "--command-topic", "/cmd"]
    assert main([*argv, "--reference", "1"]) == ExitCode.MISSING_TOPIC  # was: AccelStamped read as speed
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert (
        "topic '/speed' changes message type within the bag (100 geometry_msgs/msg/TwistStamped and 100 "
        "geometry_msgs/msg/AccelStamped messages" in err
    )
    bag = open_bag(tmp_path / "b")
    assert bag.series({"u": ("/cmd", None)})["u"].values.size == 200  # the other topics stay readable
    with pytest.raises(MissingTopicError, match="changes message type"):
        next(bag.raw_messages(["/speed"]))  # nor is it played back under one type
    assert main(["replay", str(tmp_path / "b"), "--delay", "0"]) == ExitCode.MISSING_TOPIC  # before any node
    assert "topic '/speed' changes message type" in capsys.readouterr().err

"""Seeded fuzz of `analyze` on mutated bags: zero tracebacks, zero hangs, only documented exit codes.

Bases: a 0.3 s cut of the committed bags/mrc rewritten by the project's writer (chunk and data-section
CRCs, zstd and uncompressed), its bare .mcap, and the committed bag itself (no CRCs). Mutations: bit
flips, truncations, record length and chunk size fields, type lies, metadata.yaml mutations and odd
file types. Each case runs the CLI's own handler in-process (what `surge-sil analyze` calls); anything
but a ``SurgeSilError`` with a documented code, or a run over ``CASE_SECONDS``, fails the test.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from surge_sil.bags.reader import open_bag
from surge_sil.bags.writer import BagWriter
from surge_sil.cli import build_parser
from surge_sil.core.errors import SurgeSilError
from surge_sil.errors import EXIT_CODE_MEANINGS, ExitCode

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "bags" / "mrc"
MUTATIONS = 2000
BUDGET_SECONDS = 60.0
CASE_SECONDS = 5.0
UNEXPECTED = {int(ExitCode.CHECK_FAILED), int(ExitCode.INTERRUPTED)}
ALLOWED = {int(code) for code in EXIT_CODE_MEANINGS} - UNEXPECTED
METADATA_MUTATIONS = (
    "rosbag2_bagfile_information: {custom_data: &a [*a, *a]}\n",
    "a: &a [x, x]\nb: &b [*a, *a]\nc: [*b, *b]\n",
    "[" * 5000 + "]" * 5000,
    "rosbag2_bagfile_information: {custom_data: [1, 2], topics_with_message_count: 7}\n",
    "rosbag2_bagfile_information:\n  custom_data: {surge_sil.window: '-5', surge_sil.reference: '0'}\n",
    "rosbag2_bagfile_information:\n"
    "  custom_data: {surge_sil.window: nan, surge_sil.scenario: '$\\frac{a}{b$'}\n",
    "rosbag2_bagfile_information:\n  topics_with_message_count:\n"
    "  - {message_count: 99999999, topic_metadata: {name: /surge/true_speed}}\n",
    "!!python/object/apply:os.system ['echo pwned']\n",
    "\x00\xff\xfe binary",
    "",
)


OPTION_SETS = (
    ["--speed-field", "twist.linear.y"],
    ["--speed-field", "header.frame_id"],
    ["--damaged", "skip"],
    ["--damaged", "skip", "--gaps", "interpolate"],
    ["--error", "measured", "--gaps", "split"],
)


class _HangError(Exception):
    pass


def _alarm(signum, frame):
    raise _HangError


def _cut_of_committed(path: Path, seconds: float, compression: str) -> None:
    """The first ``seconds`` of bags/mrc, rewritten with CRCs, small chunks and the committed metadata."""
    bag = open_bag(COMMITTED)
    with BagWriter(path, custom_data=bag.custom_data, compression=compression, chunk_messages=150) as writer:
        handles = {name: writer.add_topic(name, info.msgtype) for name, info in bag.topics.items()}
        for topic, log_time, payload in bag.raw_messages():
            if log_time > seconds * 1e9:
                break
            writer.write(handles[topic], log_time, payload)


def _record_offsets(data: bytes) -> list[int]:
    """Offsets of the top-level MCAP records (to aim length and size mutations at real fields)."""
    offsets, offset = [], 8
    while offset + 9 <= len(data):
        offsets.append(offset)
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        offset += 9 + length
    return offsets


def _mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One random mutation of an .mcap's bytes."""
    buffer = bytearray(data)
    kind = rng.integers(6)
    if kind == 0:  # bit flips
        for _ in range(rng.integers(1, 9)):
            position = int(rng.integers(len(buffer)))
            buffer[position] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # truncation
        return bytes(buffer[: int(rng.integers(len(buffer)))])
    elif kind in (2, 3):  # a record's length, or a chunk's size fields
        offsets = _record_offsets(data)
        offset = offsets[int(rng.integers(len(offsets)))]
        field = (
            offset + 1 if kind == 2 or buffer[offset] != 0x06 else offset + 9 + int(rng.choice([16, 24, 28]))
        )
        width = 8 if field != offset + 9 + 24 else 4
        value = int(rng.choice([0, 1, 21, 2**31, 2**32 - 16, 2**63, 2**64 - 1, int(rng.integers(2**20))]))
        buffer[field : field + width] = (value % 2 ** (8 * width)).to_bytes(width, "little")
    elif kind == 4:  # byte runs overwritten (payload type lies, strings of 0xFFFFFFF0 bytes)
        position = int(rng.integers(len(buffer) - 4))
        buffer[position : position + 4] = rng.choice([b"\xf0\xff\xff\xff", b"\x00\x00\x00\x00", b"\xff" * 4])
    else:  # a block of random bytes
        position = int(rng.integers(len(buffer)))
        buffer[position : position + 64] = rng.bytes(64)
    return bytes(buffer)


def _analyze(argv: list[str]) -> int:
    """The CLI's analyze handler in-process; returns the exit code a SurgeSilError carries (or 0)."""
    args = build_parser("analyze").parse_args(["analyze", *argv])
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
        try:
            return int(args.func(args) or 0)
        except SurgeSilError as error:
            return int(error.exit_code)


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fuzz_bases")
    for compression in ("zstd", "none"):
        _cut_of_committed(root / compression, 0.3, compression)
    return {name: root / name for name in ("zstd", "none")}


def test_two_thousand_mutations_give_no_traceback_no_hang_and_documented_codes(bases, tmp_path: Path) -> None:
    rng = np.random.default_rng(20240613)
    committed = (COMMITTED / "mrc.mcap").read_bytes()
    committed_metadata = (COMMITTED / "metadata.yaml").read_text()
    originals = {
        name: ((p / f"{name}.mcap").read_bytes(), (p / "metadata.yaml").read_text())
        for name, p in bases.items()
    }
    failures: list[str] = []
    codes: dict[int, int] = {}
    previous = signal.signal(signal.SIGALRM, _alarm)
    start = time.perf_counter()
    try:
        for case in range(MUTATIONS):
            bag = tmp_path / f"case{case}"
            bag.mkdir()
            choice = case % 10
            name = "zstd" if choice < 5 else "none"
            data, metadata = originals[name]
            if choice == 9 and case % 200 == 9:  # the committed bag itself, now and then (it is 1.6 MB)
                data, metadata = committed, committed_metadata
            argv = [str(bag)]
            if choice in (0, 1, 2, 5, 6, 7):
                data = _mutate(data, rng)
            elif choice in (3, 8):
                metadata = METADATA_MUTATIONS[int(rng.integers(len(METADATA_MUTATIONS)))]
                if rng.random() < 0.5:
                    data = _mutate(data, rng)
            elif choice == 4:  # options that read other fields, with a damaged file
                data = _mutate(data, rng)
                argv += OPTION_SETS[int(rng.integers(len(OPTION_SETS)))]
            (bag / "bag.mcap").write_bytes(data)
            (bag / "metadata.yaml").write_text(metadata)
            if choice == 9 and case % 200 != 9:  # the bare .mcap alone
                argv = [str(bag / "bag.mcap"), *argv[1:]]
            signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
            try:
                code = _analyze(argv)
            except _HangError:
                failures.append(f"case {case}: no answer within {CASE_SECONDS} s")
                code = -1
            except BaseException as error:  # noqa: BLE001 - exactly what must never happen
                failures.append(f"case {case}: {type(error).__name__}: {error}")
                code = -1
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            if code >= 0 and code not in ALLOWED:
                failures.append(f"case {case}: undocumented exit code {code}")
            codes[code] = codes.get(code, 0) + 1
            shutil.rmtree(bag)
    finally:
        signal.signal(signal.SIGALRM, previous)
    elapsed = time.perf_counter() - start
    print(f"fuzz: {MUTATIONS} mutations in {elapsed:.1f} s; exit codes {dict(sorted(codes.items()))}")
    assert not failures, "\n".join(failures[:20])
    assert elapsed < BUDGET_SECONDS
    assert codes.get(int(ExitCode.CORRUPT_BAG), 0) > 100  # the damage is found, not just survived


def _fifo(path: Path) -> None:
    os.mkfifo(path)


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda bag: _fifo(bag / "x.mcap"), id="fifo-in-bag"),
        pytest.param(lambda bag: (bag / "x.mcap").mkdir(), id="directory-named-mcap"),
        pytest.param(lambda bag: (bag / "x.mcap").symlink_to(bag / "x.mcap"), id="symlink-loop"),
        pytest.param(lambda bag: (bag / "x.mcap").symlink_to("/dev/zero"), id="device"),
        pytest.param(lambda bag: _fifo(bag / "metadata.yaml"), id="fifo-metadata"),
    ],
)
def test_odd_file_types_are_refused_in_one_line_without_hanging(tmp_path: Path, make) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    make(bag)
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
    try:
        code = _analyze([str(bag)])
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert code == ExitCode.NOT_A_BAG


def test_a_fifo_given_directly_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "x.mcap"
    os.mkfifo(fifo)
    assert _analyze([str(fifo)]) == ExitCode.NOT_A_BAG


def _analyze_in_a_subprocess(path: Path) -> subprocess.CompletedProcess:
    """`surge-sil analyze PATH` in a child killed after CASE_SECONDS (sqlite retries opens SIGALRM cuts)."""
    return subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "analyze", str(path)],
        capture_output=True,
        text=True,
        timeout=CASE_SECONDS,
        check=False,
    )


def test_a_fifo_named_db3_given_directly_or_inside_a_bag_is_refused_without_hanging(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    os.mkfifo(bag / "x.db3")
    for path in (bag / "x.db3", bag):
        done = _analyze_in_a_subprocess(path)
        assert done.returncode == ExitCode.NOT_A_BAG, done.stderr
        assert done.stderr.count("\n") == 1 and "x.db3: is a FIFO, not a bag file" in done.stderr


def test_a_fifo_listed_in_metadata_yaml_under_another_name_is_refused_without_hanging(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    text = (COMMITTED / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(text.replace("mrc.mcap", "data.bin"))
    os.mkfifo(bag / "data.bin")
    done = _analyze_in_a_subprocess(bag)
    assert done.returncode == ExitCode.NOT_A_BAG, done.stderr
    assert done.stderr.count("\n") == 1 and "data.bin: is a FIFO, not a bag file" in done.stderr

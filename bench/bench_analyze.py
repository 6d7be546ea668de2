"""Benchmark: `analyze` on a one-hour 200 Hz bag vs merely iterating its raw messages with rosbags.

Writes a bag with every /surge/* topic and /clock (720,001 samples each, 4.3 M messages, zstd chunks)
through the project's writer, then runs, each in a fresh child process so neither warms the other and
peak memory is per task: (1) iterate every raw message with ``rosbags`` (the baseline), (2) the full
analysis (read with every chunk and data-section CRC checked, decode, timing checks, align, metrics),
and with ``--mcap`` (3) the ``mcap`` package's stream reader with CRCs checked. Trials alternate and the
fastest of each counts (the machine may be shared). Prints the times, the ratio (target <= 2), the
share of the analysis spent in the integrity and timing checks, timed inside the same run (target
<= 10 %), and the peak RSS of the analysis (target < 200 MB).

    python bench/bench_analyze.py [--hours 1] [--repeat 2] [--keep DIR] [--mcap]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RATE_HZ = 200
CHILD = r"""
import json, resource, sys, time, types, zlib
mode, path = sys.argv[1], sys.argv[2]
start = time.perf_counter()
detail = {}
if mode == "raw":
    from rosbags.rosbag2 import Reader
    count = 0
    with Reader(path) as reader:
        for _connection, _timestamp, _data in reader.messages():
            count += 1
    detail = {"messages": count}
elif mode == "mcap":  # the mcap package's stream reader, CRCs checked (the alternative we measured)
    from mcap.stream_reader import StreamReader
    count = 0
    for record in StreamReader(path + "/" + path.rsplit("/", 1)[-1] + ".mcap", validate_crcs=True).records:
        count += type(record).__name__ == "Message"
    detail = {"messages": count}
else:
    from surge_sil.analysis import analyzer
    from surge_sil.bags import mcap_scan
    spent = {"crc": 0.0, "timing": 0.0}

    def timed(function, key):
        def wrapper(*args, **kwargs):
            begin = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - begin
        return wrapper

    # the integrity checks (every CRC) and the timing checks, timed inside this very run
    mcap_scan.zlib = types.SimpleNamespace(crc32=timed(zlib.crc32, "crc"))
    analyzer.clean = timed(analyzer.clean, "timing")
    analyzer._integrity_notes = timed(analyzer._integrity_notes, "timing")
    run = analyzer.analyze_bag(path, analyzer.AnalysisOptions())
    detail = {"samples": int(run.t.size), "iae": run.metrics["iae"], "crc_s": spent["crc"],
              "timing_s": spent["timing"], "integrity": run.integrity}
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds, "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  **detail}))
"""


def make_bag(path: Path, hours: float) -> None:
    from surge_sil.analysis.synthetic import write_signal_bag

    samples = int(hours * 3600 * RATE_HZ) + 1
    stamps = np.arange(samples, dtype=np.int64) * (1_000_000_000 // RATE_HZ)
    t = stamps / 1e9
    rng = np.random.default_rng(0)
    speed = 2.0 * (1.0 - np.exp(-t / 0.3))
    signals = {
        "/surge/reference": np.full(samples, 2.0),
        "/surge/true_speed": speed,
        "/surge/measured_speed": speed + 0.12 * rng.standard_normal(samples),
        "/surge/thrust_cmd": 20.0 + rng.standard_normal(samples),
        "/surge/disturbance": 8.0 * np.sin(2 * np.pi * 0.03 * t),
    }
    write_signal_bag(
        path,
        stamps,
        signals,
        custom_data={"surge_sil.scenario": "bench", "surge_sil.controller": "synthetic"},
    )


def child(mode: str, path: Path) -> dict:
    output = subprocess.run(
        [sys.executable, "-c", CHILD, mode, str(path)], check=True, capture_output=True, text=True
    )
    return json.loads(output.stdout)


def main() -> int:
    """Build the bag, time both tasks, print the ratio and memory."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--hours", type=float, default=1.0, help="length of the bag (default 1 h)")
    parser.add_argument(
        "--repeat", type=int, default=2, help="alternating trials; the fastest of each counts"
    )
    parser.add_argument("--mcap", action="store_true", help="also time the mcap package's stream reader")
    parser.add_argument("--write-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--keep", type=Path, help="write the bag here and keep it (reused if it exists)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        path = args.keep or Path(scratch) / "hour"
        if args.write_only:
            make_bag(path, args.hours)
            return 0
        if not path.exists():  # in a child: its memory must not count in the measured children's peak RSS
            start = time.perf_counter()
            command = [
                sys.executable,
                __file__,
                "--write-only",
                "--hours",
                str(args.hours),
                "--keep",
                str(path),
            ]
            subprocess.run(command, check=True)
            print(
                f"wrote {path} in {time.perf_counter() - start:.1f} s "
                f"({sum(f.stat().st_size for f in path.iterdir()) / 1e6:.0f} MB)"
            )
        trials = [(child("raw", path), child("analyze", path)) for _ in range(args.repeat)]
        package = child("mcap", path) if args.mcap else None
    raw = min((t[0] for t in trials), key=lambda r: r["seconds"])  # least disturbed by other load
    analysis = min((t[1] for t in trials), key=lambda r: r["seconds"])
    ratio = analysis["seconds"] / raw["seconds"]
    checks = (analysis["crc_s"] + analysis["timing_s"]) / analysis["seconds"]
    print(
        f"rosbags raw iteration: {raw['seconds']:.2f} s for {raw['messages']} messages "
        f"(peak RSS {raw['max_rss_mb']:.0f} MB)"
    )
    if package is not None:
        print(f"mcap StreamReader, CRCs checked: {package['seconds']:.2f} s for {package['messages']} msgs")
    print(
        f"analyze:               {analysis['seconds']:.2f} s for {analysis['samples']} samples "
        f"(peak RSS {analysis['max_rss_mb']:.0f} MB); {analysis['integrity']}"
    )
    print(
        f"  of which CRCs {analysis['crc_s']:.2f} s and timing checks {analysis['timing_s']:.2f} s: "
        f"{100 * checks:.1f} % of the analysis (target <= 10 %)"
    )
    print(
        f"ratio analyze / raw iteration = {ratio:.2f} (target <= 2); "
        f"analyze peak memory {analysis['max_rss_mb']:.0f} MB (target < 200 MB)"
    )
    return 0 if ratio <= 2.0 and checks <= 0.10 and analysis["max_rss_mb"] < 200 else 1


if __name__ == "__main__":
    sys.exit(main())

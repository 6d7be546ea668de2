"""The bag reader on real MCAP bags: values, stamps, metadata vs independent readers; bad input; cut files."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from surge_sil.analysis.synthetic import write_signal_bag
from surge_sil.bags.errors import CorruptBagError, EmptyBagError, MissingTopicError, NotABagError
from surge_sil.bags.reader import TruncatedBagWarning, open_bag
from surge_sil.bags.writer import BagWriter
from surge_sil.interface import decode_fixed

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
SAMPLES = 3000
DT_NS = 5_000_000
SIGNAL_TOPICS = (
    "/surge/reference",
    "/surge/true_speed",
    "/surge/measured_speed",
    "/surge/thrust_cmd",
    "/surge/disturbance",
)
CUSTOM = {"surge_sil.scenario": "noise_wave", "surge_sil.controller": "mrc", "surge_sil.window": "10.0"}


def signals(samples: int = SAMPLES) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(7)
    stamps = np.arange(samples, dtype=np.int64) * DT_NS
    return stamps, {topic: rng.standard_normal(samples) for topic in SIGNAL_TOPICS}


@pytest.fixture(scope="module")
def sil_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, dict[str, np.ndarray]]:
    stamps, values = signals()
    path = tmp_path_factory.mktemp("bags") / "sil"
    write_signal_bag(path, stamps, values, custom_data=CUSTOM)
    return path, stamps, values


def test_series_match_what_was_written_and_an_independent_mcap_decoder(sil_bag) -> None:
    path, stamps, values = sil_bag
    bag = open_bag(path)
    assert bag.custom_data == CUSTOM
    assert {t: i.count for t, i in bag.topics.items()} == {
        **dict.fromkeys(SIGNAL_TOPICS, SAMPLES),
        "/clock": SAMPLES,
    }
    series = bag.series({"y": ("/surge/true_speed", None), "u": ("/surge/thrust_cmd", None)})
    np.testing.assert_array_equal(series["y"].stamps_ns, stamps)
    np.testing.assert_array_equal(series["y"].values, values["/surge/true_speed"])
    np.testing.assert_array_equal(series["u"].values, values["/surge/thrust_cmd"])
    with (path / "sil.mcap").open("rb") as stream:
        decoded = [
            (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.wrench.force.x)
            for _, channel, _, m in make_reader(
                stream, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages()
            if channel.topic == "/surge/thrust_cmd"
        ]
    np.testing.assert_array_equal(np.array([d[1] for d in decoded]), series["u"].values)
    np.testing.assert_array_equal(np.array([d[0] for d in decoded]), series["u"].stamps_ns)


def test_bare_mcap_reads_the_same_including_custom_data(sil_bag) -> None:
    path, _, values = sil_bag
    bag = open_bag(path / "sil.mcap")
    assert bag.custom_data == CUSTOM
    assert bag.name == "sil"
    series = bag.series({"d": ("/surge/disturbance", None)})
    np.testing.assert_array_equal(series["d"].values, values["/surge/disturbance"])


def write_rosbags(path: Path, msgtype: str, messages: list, topic: str = "/x") -> None:
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(topic, msgtype, typestore=STORE)
        for index, message in enumerate(messages):
            writer.write(connection, 1_000 + index, STORE.serialize_cdr(message, msgtype))


def header(index: int, frame: str):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=index, nanosec=7 * index), frame_id=frame
    )


def odometry(index: int) -> object:
    vector = T["geometry_msgs/msg/Vector3"]
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=-index, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.full(36, 9.0),
    )
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](
            linear=vector(x=0.5 * index, y=1.0, z=2.0), angular=vector(x=3.0, y=4.0, z=index)
        ),
        covariance=np.full(36, 8.0),
    )
    # frame ids of every length 0..9 exercise each CDR alignment of the fields after the strings
    return T["nav_msgs/msg/Odometry"](
        header=header(index, "f" * (index % 10)), child_frame_id="c" * (index % 7), pose=pose, twist=twist
    )


def test_odometry_with_varying_frame_ids_decodes_like_rosbags(tmp_path: Path) -> None:
    messages = [odometry(i) for i in range(70)]
    write_rosbags(tmp_path / "odom", "nav_msgs/msg/Odometry", messages)
    bag = open_bag(tmp_path / "odom")
    got = bag.series(
        {"v": ("/x", None), "wz": ("/x", "twist.twist.angular.z"), "px": ("/x", "pose.pose.position.x")}
    )
    np.testing.assert_array_equal(got["v"].values, [m.twist.twist.linear.x for m in messages])
    np.testing.assert_array_equal(got["wz"].values, [m.twist.twist.angular.z for m in messages])
    np.testing.assert_array_equal(got["px"].values, [m.pose.pose.position.x for m in messages])
    np.testing.assert_array_equal(got["v"].stamps_ns, [i * 10**9 + 7 * i for i in range(70)])


def test_float64_uses_log_time_and_other_types_fall_back_to_rosbags(tmp_path: Path) -> None:
    write_rosbags(
        tmp_path / "f64", "std_msgs/msg/Float64", [T["std_msgs/msg/Float64"](data=i / 3) for i in range(20)]
    )
    series = open_bag(tmp_path / "f64").series({"u": ("/x", None)})["u"]
    np.testing.assert_array_equal(series.values, np.arange(20) / 3)
    np.testing.assert_array_equal(series.stamps_ns, 1_000 + np.arange(20))
    vectors = [
        T["geometry_msgs/msg/Vector3Stamped"](
            header=header(i, "odom"), vector=T["geometry_msgs/msg/Vector3"](x=i, y=-i, z=0.0)
        )
        for i in range(1, 9)
    ]
    write_rosbags(tmp_path / "vec", "geometry_msgs/msg/Vector3Stamped", vectors)
    series = open_bag(tmp_path / "vec").series({"y": ("/x", "vector.y")})["y"]
    np.testing.assert_array_equal(series.values, -np.arange(1, 9))
    np.testing.assert_array_equal(series.stamps_ns, np.arange(1, 9) * (10**9 + 7))


def test_big_endian_cdr_is_not_misread_by_the_vectorised_path() -> None:
    message = T["geometry_msgs/msg/TwistStamped"](
        header=header(3, "base"),
        twist=T["geometry_msgs/msg/Twist"](
            linear=T["geometry_msgs/msg/Vector3"](x=1.25, y=0.0, z=0.0),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        ),
    )
    little = bytes(STORE.serialize_cdr(message, "geometry_msgs/msg/TwistStamped"))
    big = bytes(STORE.serialize_cdr(message, "geometry_msgs/msg/TwistStamped", little_endian=False))
    stamps, values = decode_fixed("geometry_msgs/msg/TwistStamped", "twist.linear.x", [little], np.array([0]))
    assert values[0] == 1.25 and stamps[0] == 3 * 10**9 + 21
    assert (
        decode_fixed("geometry_msgs/msg/TwistStamped", "twist.linear.x", [little, big], np.array([0, 0]))
        is None
    )


def test_not_a_bag_empty_bag_and_missing_topic_name_the_file(tmp_path: Path, sil_bag) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    for path in (text, tmp_path / "missing", tmp_path):
        with pytest.raises(NotABagError, match=str(path)) as caught:
            open_bag(path)
        assert caught.value.exit_code == 3
    with BagWriter(tmp_path / "empty") as writer:
        writer.add_topic("/surge/true_speed", "geometry_msgs/msg/TwistStamped")
    with pytest.raises(EmptyBagError, match="empty") as caught:
        open_bag(tmp_path / "empty")
    assert caught.value.exit_code == 4
    path, _, _ = sil_bag
    with pytest.raises(
        MissingTopicError, match=r"no topic '/odom'.*/surge/true_speed \(geometry_msgs"
    ) as caught:
        open_bag(path).series({"y": ("/odom", None)})
    assert caught.value.exit_code == 5
    with pytest.raises(MissingTopicError, match="no field 'twist.linear.q'"):
        open_bag(path).series({"y": ("/surge/true_speed", "twist.linear.q")})


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, bytes) of each chunk record of an .mcap."""
    chunks, offset = [], 8
    while offset + 9 <= len(data):
        length = 9 + int.from_bytes(data[offset + 1 : offset + 9], "little")
        if data[offset] == 0x06:
            chunks.append((offset, length))
        offset += length
    return chunks


@pytest.mark.parametrize("compression", ["zstd", "none"])
@pytest.mark.parametrize("keep", [0.35, 0.8])
def test_cut_short_mcap_reads_up_to_the_last_complete_message(
    tmp_path: Path, compression: str, keep: float
) -> None:
    stamps, values = signals(6000)
    write_signal_bag(tmp_path / "full", stamps, values, compression=compression)
    data = (tmp_path / "full" / "full.mcap").read_bytes()
    start, length = next(chunk for chunk in _chunks(data) if chunk[0] >= len(data) * keep)
    cut = tmp_path / "cut.mcap"  # no metadata.yaml, no summary, no footer: a recorder killed with SIGKILL
    cut.write_bytes(data[: start + int(length * 0.6)])  # 60 % into a chunk
    with pytest.warns(
        TruncatedBagWarning, match=r"cut short.*read \d+ complete messages.*bytes.*chunk.*messages lost"
    ):
        bag = open_bag(cut)
    assert bag.truncation is not None and 0 < bag.truncation.lost_bytes < len(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        speed = bag.series({"y": ("/surge/true_speed", None)})["y"]
    recovered = speed.values.size
    assert 0.2 * keep * 6000 < recovered < 6000
    np.testing.assert_array_equal(speed.values, values["/surge/true_speed"][:recovered])
    np.testing.assert_array_equal(speed.stamps_ns, stamps[:recovered])
    truncation = bag.truncation
    assert truncation.recovered_messages == sum(info.count for info in bag.topics.values())
    assert truncation.record == 0x06 and truncation.recovered_messages % 1000 == truncation.read_from_it
    lost = 1000 - truncation.read_from_it  # the writer's chunks hold 1000 messages: the truth
    assert abs(truncation.estimated_lost_messages - lost) <= 0.05 * 1000  # was 0 to 0.6 of it
    cut.write_bytes(data[: start + length + 20])  # into the chunk's message indexes: nothing of it lost
    with pytest.warns(TruncatedBagWarning, match="message index record, which holds no messages"):
        assert open_bag(cut).truncation.estimated_lost_messages == 0


def test_sqlite3_bags_open_as_a_directory_and_as_a_bare_db3(tmp_path: Path) -> None:
    with Writer(tmp_path / "sq", version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/x", "std_msgs/msg/Float64", typestore=STORE)
        for index in range(5):
            writer.write(
                connection,
                10 + index,
                STORE.serialize_cdr(T["std_msgs/msg/Float64"](data=index), "std_msgs/msg/Float64"),
            )
    for path in (tmp_path / "sq", tmp_path / "sq" / "sq.db3"):
        series = open_bag(path).series({"u": ("/x", None)})["u"]
        np.testing.assert_array_equal(series.values, np.arange(5.0))


def _renamed_data_file(tmp_path: Path, compression: str = "zstd") -> Path:
    """A bag whose metadata.yaml lists its MCAP file as 'data.bin'; returns that file."""
    stamps = np.arange(200, dtype=np.int64) * 5_000_000
    bag = write_signal_bag(
        tmp_path / "renamed", stamps, {"/surge/true_speed": np.arange(200.0)}, compression=compression
    )
    (bag / "renamed.mcap").rename(bag / "data.bin")
    metadata = bag / "metadata.yaml"
    metadata.write_text(metadata.read_text().replace("renamed.mcap", "data.bin"))
    return bag / "data.bin"


def test_an_mcap_file_listed_under_another_name_is_read_by_the_checking_scanner(tmp_path: Path) -> None:
    data = _renamed_data_file(tmp_path, compression="none")
    series = open_bag(data.parent).series({"y": ("/surge/true_speed", None)})["y"]
    np.testing.assert_array_equal(series.values, np.arange(200.0))
    mutated = bytearray(data.read_bytes())
    chunk = mutated.index(b"\x06", 8)  # the first chunk record (after the header record)
    mutated[chunk + 25 : chunk + 33] = (1000).to_bytes(8, "little")  # uncompressed_size, far too small
    data.write_bytes(bytes(mutated))
    with pytest.raises(CorruptBagError, match="inflates past its declared uncompressed_size of 1000"):
        open_bag(data.parent).series({"y": ("/surge/true_speed", None)})


def test_a_listed_file_that_is_neither_mcap_nor_sqlite_is_not_a_bag(tmp_path: Path) -> None:
    data = _renamed_data_file(tmp_path)
    data.write_bytes(b"not a bag at all")
    with pytest.raises(
        NotABagError, match="data.bin: listed in metadata.yaml, but neither an MCAP nor a SQLite"
    ):
        open_bag(data.parent)


def test_a_file_listed_many_times_in_metadata_yaml_is_read_once(tmp_path: Path) -> None:
    data = _renamed_data_file(tmp_path)
    metadata = data.parent / "metadata.yaml"
    text = metadata.read_text()
    metadata.write_text(
        text.replace(
            "  relative_file_paths:\n  - data.bin\n", "  relative_file_paths:\n" + "  - data.bin\n" * 3
        )
    )
    assert metadata.read_text().count("- data.bin") == 3
    bag = open_bag(data.parent)
    assert bag.topics["/surge/true_speed"].count == 200
    assert bag.series({"y": ("/surge/true_speed", None)})["y"].values.size == 200


def _vendor_bag(path: Path, schema: str, payload: bytes) -> Path:
    """Three /vendor/speed messages of vendor_msgs/msg/Speed, a type that only the bag's schema defines."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(
            "/vendor/speed", "vendor_msgs/msg/Speed", msgdef=schema, rihs01="RIHS01_" + "0" * 64
        )
        for index in range(3):
            writer.write(connection, 1_000 + index, payload)
    return path


def _with_types(schema: str, **types: str) -> str:
    return schema + "".join(f"{'=' * 80}\nMSG: vendor_msgs/{name}\n{text}" for name, text in types.items())


@pytest.mark.parametrize(
    "schema",
    [
        _with_types("Sub[20000] pad\nfloat64 x\n", Sub="uint8 a\n"),
        _with_types("Sub[40] pad\nfloat64 x\n", Sub="Leaf[40] leaves\n", Leaf="uint8 a\n"),
        "string[5000] names\nfloat64 x\n",
        _with_types("Loop pad\nfloat64 x\n", Loop="Loop inner\n"),
    ],
    ids=["20000-structs", "40-by-40", "5000-strings", "a-type-inside-itself"],
)
def test_a_bag_schema_that_unrolls_to_thousands_of_fields_is_refused_before_rosbags_compiles_it(
    tmp_path: Path, schema: str
) -> None:
    bag = open_bag(_vendor_bag(tmp_path / "v", schema, b"\x00\x01\x00\x00" + bytes(16)))
    with pytest.raises(
        CorruptBagError, match="topic '/vendor/speed': its vendor_msgs/msg/Speed schema unrolls"
    ):
        bag.series({"y": ("/vendor/speed", "x")})


def test_a_bag_schema_with_a_large_numeric_array_is_still_decoded(tmp_path: Path) -> None:
    payload = b"\x00\x01\x00\x00" + np.arange(4097, dtype="<f8").tobytes()  # samples 0..4095, then x
    bag = open_bag(_vendor_bag(tmp_path / "v", "float64[4096] samples\nfloat64 x\n", payload))
    np.testing.assert_array_equal(bag.series({"y": ("/vendor/speed", "x")})["y"].values, [4096.0] * 3)


def test_a_payload_whose_size_is_not_its_types_layout_is_left_to_the_generic_decoder() -> None:
    float64 = bytes(STORE.serialize_cdr(T["std_msgs/msg/Float64"](data=2.5), "std_msgs/msg/Float64"))
    vector = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](
        linear=vector(x=1.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
    )
    stamped = T["geometry_msgs/msg/TwistStamped"](header=header(3, "base"), twist=twist)
    odom = bytes(STORE.serialize_cdr(odometry(2), "nav_msgs/msg/Odometry"))
    cases = {
        ("std_msgs/msg/Float64", "data"): float64,
        ("geometry_msgs/msg/TwistStamped", "twist.linear.x"): bytes(
            STORE.serialize_cdr(stamped, "geometry_msgs/msg/TwistStamped")
        ),
        ("nav_msgs/msg/Odometry", "twist.twist.linear.x"): odom,
    }
    for (msgtype, field_path), good in cases.items():
        assert decode_fixed(msgtype, field_path, [good], np.array([0])) is not None, msgtype
        for bad in (good + b"\x00" * 4, good + b"JUNKJUNK", good[:-8]):
            assert decode_fixed(msgtype, field_path, [good, bad], np.array([0, 0])) is None, msgtype
    padded = float64[:4] + b"\x00" * 4 + float64[4:]  # Float64 after 4 stray bytes: 16 B
    assert decode_fixed("std_msgs/msg/Float64", "data", [padded], np.array([0])) is None
    bare = bytes(STORE.serialize_cdr(twist, "geometry_msgs/msg/Twist"))  # a Twist labelled TwistStamped
    assert decode_fixed("geometry_msgs/msg/TwistStamped", "twist.linear.x", [bare], np.array([0])) is None


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("data", "'text'", "topic '/x': a message's data is a str, not bytes"),
        ("timestamp", "1e300", "topic '/x': a message's log time '1e+300' is not an int64 ns stamp"),
        ("timestamp", "'abc'", "topic '/x': a message's log time 'abc' is not an int64 ns stamp"),
    ],
)
def test_a_sqlite_row_of_the_wrong_type_is_a_corrupt_bag_not_a_traceback(
    tmp_path: Path, column: str, value: str, message: str
) -> None:
    import sqlite3

    with Writer(tmp_path / "sq", version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/x", "std_msgs/msg/Float64", typestore=STORE)
        for index in range(5):
            payload = STORE.serialize_cdr(T["std_msgs/msg/Float64"](data=index), "std_msgs/msg/Float64")
            writer.write(connection, 10 + index, payload)
    with sqlite3.connect(tmp_path / "sq" / "sq.db3") as database:  # SQLite stores any type in any column
        database.execute(f"UPDATE messages SET {column} = {value} WHERE id = 3")
    expected = f"{tmp_path / 'sq'}: {message}"
    with pytest.raises(CorruptBagError, match=f"^{re.escape(expected)}$"):
        open_bag(tmp_path / "sq").series({"u": ("/x", None)})


def test_a_database_with_an_unread_write_ahead_log_says_messages_may_be_missing(tmp_path: Path) -> None:
    """A .db3 is opened immutable: rows still in its -wal (rosbag2's resilient preset) went unseen, unsaid."""
    import sqlite3

    with Writer(tmp_path / "sq", version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/x", "std_msgs/msg/Float64", typestore=STORE)
        for index in range(5):
            payload = STORE.serialize_cdr(T["std_msgs/msg/Float64"](data=index), "std_msgs/msg/Float64")
            writer.write(connection, 10 + index, payload)
    database = tmp_path / "sq" / "sq.db3"
    assert open_bag(tmp_path / "sq").notes == []
    recorder = sqlite3.connect(database)  # a recorder still writing, or killed: its WAL not checkpointed
    try:
        recorder.execute("PRAGMA journal_mode=WAL")
        recorder.execute("PRAGMA wal_autocheckpoint=0")
        copy = "SELECT topic_id, timestamp + 100, data FROM messages"
        recorder.execute(f"INSERT INTO messages (topic_id, timestamp, data) {copy}")
        recorder.commit()
        assert (tmp_path / "sq" / "sq.db3-wal").stat().st_size > 0
        bag = open_bag(tmp_path / "sq")
        assert bag.topics["/x"].count == 5  # the five in the WAL are not read
        [note] = bag.notes
        assert note.startswith(f"{database}: its write-ahead log sq.db3-wal (") and "may be missing" in note
    finally:
        recorder.close()


def test_a_whole_file_compressed_bag_says_how_to_read_it_and_is_read_once_decompressed(
    tmp_path: Path,
) -> None:
    """rosbag2's compression_mode FILE: the message said 'neither an MCAP nor a SQLite file'."""
    import zstandard

    stamps = np.arange(200, dtype=np.int64) * 5_000_000
    bag = write_signal_bag(
        tmp_path / "fz", stamps, {"/surge/true_speed": np.arange(200.0)}, compression="none"
    )
    plain = bag / "fz.mcap"
    (bag / "fz.mcap.zstd").write_bytes(zstandard.ZstdCompressor().compress(plain.read_bytes()))
    plain.unlink()
    metadata = bag / "metadata.yaml"
    metadata.write_text(metadata.read_text().replace("- fz.mcap\n", "- fz.mcap.zstd\n"))
    with pytest.raises(NotABagError, match=r"fz.mcap.zstd: listed in metadata.yaml, a whole file compressed"):
        open_bag(bag)
    plain.write_bytes(zstandard.ZstdDecompressor().decompress((bag / "fz.mcap.zstd").read_bytes()))  # zstd -d
    series = open_bag(bag).series({"y": ("/surge/true_speed", None)})["y"]
    np.testing.assert_array_equal(series.values, np.arange(200.0))

"""BagWriter: rosbag2 MCAP bags read back by independent readers (rosbags, mcap + mcap_ros2)."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import pytest
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from surge_sil.bags.errors import BagExistsError, BagWriteError, UnknownMessageTypeError
from surge_sil.bags.schemas import is_stamped
from surge_sil.bags.schemas import typestore as jazzy_typestore
from surge_sil.bags.writer import BagWriter
from surge_sil.interface import CLOCK, TOPIC_TYPES, TWIST_STAMPED, WRENCH_STAMPED, cdr_stamp_ns

DT_NS = 5_000_000
STORE = jazzy_typestore()
Time = STORE.types["builtin_interfaces/msg/Time"]
Header = STORE.types["std_msgs/msg/Header"]
Vector3 = STORE.types["geometry_msgs/msg/Vector3"]
Twist = STORE.types["geometry_msgs/msg/Twist"]
Wrench = STORE.types["geometry_msgs/msg/Wrench"]


def _stamp(k: int) -> object:
    sec, nanosec = divmod(k * DT_NS, 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def _payload(msgtype: str, k: int, little_endian: bool = True) -> bytes:
    """CDR bytes of sample k: value 0.25 k on the bench's field of ``msgtype``, stamped t_k."""
    header = Header(stamp=_stamp(k), frame_id="base_link")
    zero = Vector3(x=0.0, y=0.0, z=0.0)
    if msgtype == TWIST_STAMPED:
        message = STORE.types[msgtype](
            header=header, twist=Twist(linear=Vector3(x=0.25 * k, y=0.0, z=0.0), angular=zero)
        )
    elif msgtype == WRENCH_STAMPED:
        message = STORE.types[msgtype](
            header=header, wrench=Wrench(force=Vector3(x=0.25 * k, y=0.0, z=0.0), torque=zero)
        )
    else:
        message = STORE.types[CLOCK](clock=_stamp(k))
    return bytes(STORE.serialize_cdr(message, msgtype, little_endian=little_endian))


def _write_bench_bag(path: Path, samples: int, **writer_options: object) -> BagWriter:
    """A bag with every bench topic carrying ``samples`` samples, interleaved as the graph publishes them."""
    with BagWriter(
        path, custom_data={"surge_sil.seed": "7", "surge_sil.mode": "lockstep"}, **writer_options
    ) as writer:
        connections = {topic: writer.add_topic(topic, msgtype) for topic, msgtype in TOPIC_TYPES.items()}
        for k in range(samples):
            for topic, msgtype in TOPIC_TYPES.items():
                writer.write(connections[topic], k * DT_NS, _payload(msgtype, k))
    return writer


def _stream_messages(data: bytes) -> list[Message]:
    """Messages a streaming MCAP reader recovers from ``data``, stopping where the file is cut short."""
    messages = []
    try:
        for record in StreamReader(io.BytesIO(data)).records:
            if isinstance(record, Message):
                messages.append(record)
    except EndOfFile:
        pass
    return messages


def test_rosbags_reads_back_every_payload_byte_for_byte_with_its_stamp(tmp_path: Path) -> None:
    _write_bench_bag(tmp_path / "bag", samples=250)
    with Reader(tmp_path / "bag") as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPIC_TYPES
        seen: dict[str, int] = dict.fromkeys(TOPIC_TYPES, 0)
        for connection, timestamp, rawdata in reader.messages():
            k = seen[connection.topic]
            assert timestamp == k * DT_NS
            assert bytes(rawdata) == _payload(connection.msgtype, k)
            seen[connection.topic] += 1
    assert seen == dict.fromkeys(TOPIC_TYPES, 250)


def test_mcap_ros2_decodes_every_message_with_the_written_ros2msg_schemas(tmp_path: Path) -> None:
    writer = _write_bench_bag(tmp_path / "bag", samples=120)
    decoded: dict[str, list[tuple[int, float | None]]] = {topic: [] for topic in TOPIC_TYPES}
    with writer.mcap_path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {schema.encoding for schema in summary.schemas.values()} == {"ros2msg"}
        assert {channel.message_encoding for channel in summary.channels.values()} == {"cdr"}
        assert {schema.name for schema in summary.schemas.values()} == {TWIST_STAMPED, WRENCH_STAMPED, CLOCK}
        for _, channel, message, ros_message in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == "/clock":
                stamp, value = ros_message.clock, None
            else:
                stamp = ros_message.header.stamp
                value = (
                    ros_message.twist.linear.x
                    if hasattr(ros_message, "twist")
                    else ros_message.wrench.force.x
                )
                assert ros_message.header.frame_id == "base_link"
            assert stamp.sec * 1_000_000_000 + stamp.nanosec == message.log_time
            decoded[channel.topic].append((message.log_time, value))
    for topic, samples in decoded.items():
        expected_value = (lambda k: None) if topic == "/clock" else (lambda k: 0.25 * k)
        assert samples == [(k * DT_NS, expected_value(k)) for k in range(120)]


def test_metadata_yaml_has_custom_data_exact_counts_and_mcap_storage(tmp_path: Path) -> None:
    writer = _write_bench_bag(tmp_path / "bag", samples=333)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag.mcap"]
    assert info["custom_data"] == {"surge_sil.seed": "7", "surge_sil.mode": "lockstep"}
    assert info["message_count"] == 333 * len(TOPIC_TYPES)
    counts = {
        entry["topic_metadata"]["name"]: entry["message_count"] for entry in info["topics_with_message_count"]
    }
    assert counts == dict.fromkeys(TOPIC_TYPES, 333) == writer.counts
    assert info["duration"]["nanoseconds"] == 332 * DT_NS
    with writer.mcap_path.open("rb") as stream:  # the .mcap carries the same metadata, as rosbag2's does
        (record,) = make_reader(stream).iter_metadata()
    assert record.name == "rosbag2"
    assert yaml.safe_load(record.metadata["serialized_metadata"])["custom_data"] == info["custom_data"]


def test_chunks_are_zstd_compressed_and_hold_at_most_chunk_messages(tmp_path: Path) -> None:
    writer = _write_bench_bag(tmp_path / "bag", samples=500, chunk_messages=400)
    with writer.mcap_path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert {index.compression for index in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) == math.ceil(500 * len(TOPIC_TYPES) / 400)
    assert summary.statistics.message_count == 500 * len(TOPIC_TYPES)


def test_uncompressed_bag_is_readable_too(tmp_path: Path) -> None:
    writer = _write_bench_bag(tmp_path / "bag", samples=50, compression="none")
    with writer.mcap_path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert {index.compression for index in reader.get_summary().chunk_indexes} == {""}
        assert sum(1 for _ in reader.iter_decoded_messages()) == 50 * len(TOPIC_TYPES)


def test_refuses_to_overwrite_an_existing_directory_and_leaves_it_untouched(tmp_path: Path) -> None:
    existing = tmp_path / "run1"
    existing.mkdir()
    (existing / "keep.txt").write_text("earlier run")
    with pytest.raises(BagExistsError, match="exists already; refusing to overwrite") as caught:
        BagWriter(existing).open()
    assert caught.value.exit_code == 6
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]


def test_a_killed_writer_leaves_an_mcap_readable_up_to_its_last_flushed_chunk(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", chunk_messages=100, chunk_period=3600.0).open()
    connection = writer.add_topic("/surge/true_speed", TWIST_STAMPED)
    for k in range(1234):
        writer.write(connection, k * DT_NS, _payload(TWIST_STAMPED, k))
        if k == 1199:
            on_disk_after_1200 = writer.mcap_path.read_bytes()
    on_disk = writer.mcap_path.read_bytes()  # what SIGKILL would leave now: no summary, no footer
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    recovered = _stream_messages(on_disk)
    assert len(recovered) == 1200 == len(_stream_messages(on_disk_after_1200))  # 34 pending < chunk_messages
    assert [m.log_time for m in recovered] == [k * DT_NS for k in range(1200)]
    assert [m.data for m in recovered[:3]] == [_payload(TWIST_STAMPED, k) for k in range(3)]
    writer.close()
    assert len(_stream_messages(writer.mcap_path.read_bytes())) == 1234


def test_flush_if_due_hands_an_old_chunk_to_the_os(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", chunk_messages=10_000, chunk_period=0.001).open()
    connection = writer.add_topic("/clock", CLOCK)
    for k in range(5):
        writer.write(connection, k * DT_NS, _payload(CLOCK, k))
    assert _stream_messages(writer.mcap_path.read_bytes()) == []
    time.sleep(0.002)
    writer.flush_if_due()
    assert len(_stream_messages(writer.mcap_path.read_bytes())) == 5
    writer.close()


def test_misuse_and_unknown_types_raise_bag_errors(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag")
    with pytest.raises(BagWriteError, match="not open"):
        writer.add_topic("/clock", CLOCK)
    with writer:
        with pytest.raises(UnknownMessageTypeError, match="not_a_pkg/msg/Nothing"):
            writer.add_topic("/x", "not_a_pkg/msg/Nothing")
        writer.add_topic("/clock", CLOCK)
        with pytest.raises(BagWriteError, match="already in bag"):
            writer.add_topic("/clock", CLOCK)
    with pytest.raises(BagWriteError, match="unknown bag compression"):
        BagWriter(tmp_path / "other", compression="lz4")  # type: ignore[arg-type]


@pytest.mark.parametrize("little_endian", [True, False])
def test_cdr_stamp_is_read_without_deserializing_in_either_byte_order(little_endian: bool) -> None:
    for msgtype in (TWIST_STAMPED, WRENCH_STAMPED, CLOCK):
        assert is_stamped(msgtype)
        assert cdr_stamp_ns(_payload(msgtype, 200_123, little_endian)) == 200_123 * DT_NS
    assert not is_stamped("std_msgs/msg/Float64")


def test_rclpy_cdr_decodes_to_the_same_message_with_the_bag_schemas() -> None:
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import serialize_message

    message = TwistStamped()
    message.header.stamp.sec, message.header.stamp.nanosec = 3, 25_000_000
    message.header.frame_id = "base_link"
    message.twist.linear.x = 0.75
    expected = STORE.types[TWIST_STAMPED](
        header=Header(stamp=Time(sec=3, nanosec=25_000_000), frame_id="base_link"),
        twist=Twist(linear=Vector3(x=0.75, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)),
    )
    payload = serialize_message(message)  # CDR padding bytes are not zeroed by rclpy, so compare decoded
    assert STORE.deserialize_cdr(payload, TWIST_STAMPED) == expected
    assert cdr_stamp_ns(payload) == 3_025_000_000

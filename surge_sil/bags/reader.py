"""Fast rosbag2/MCAP reader: topics, run metadata, raw records and vectorised time-series extraction.

Intact bags are read with ``rosbags`` (the fastest raw iteration we measured, ahead of the ``mcap``
package). Fixed-layout CDR fields (TwistStamped, WrenchStamped, Odometry, Float64) are decoded with
numpy in batches instead of one Python object per message; anything else falls back to ``rosbags``
deserialization. A ``.mcap`` cut short (recorder killed, no footer) is salvaged by a record scan up
to its last complete message, with a warning saying how much was lost.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from surge_sil.bags.errors import BagError

MCAP_MAGIC = b"\x89MCAP0\r\n"
FOOTER_LENGTH = 37  # opcode (1) + length (8) + summary_start, summary_offset_start (16) + crc (4) + magic (8)
BATCH_MESSAGES = 65536  # decode in batches so a one-hour bag never holds all payloads at once

# Default field per message type: what "the value" of a topic means when no field is given.
DEFAULT_FIELDS = {
    "geometry_msgs/msg/TwistStamped": "twist.linear.x",
    "geometry_msgs/msg/WrenchStamped": "wrench.force.x",
    "nav_msgs/msg/Odometry": "twist.twist.linear.x",
    "std_msgs/msg/Float64": "data",
}

_AXES = ("x", "y", "z")


def _fixed_layouts() -> dict[tuple[str, str], tuple[int, int]]:
    """(msgtype, field) -> (strings after the stamp, offset of the float64 after the 8-aligned strings)."""
    layouts: dict[tuple[str, str], tuple[int, int]] = {("std_msgs/msg/Float64", "data"): (-1, 0)}
    for index, (part, axis) in enumerate((p, a) for p in ("linear", "angular") for a in _AXES):
        layouts[("geometry_msgs/msg/TwistStamped", f"twist.{part}.{axis}")] = (1, 8 * index)
        # Odometry: child_frame_id, then PoseWithCovariance (7 + 36 float64) before the twist.
        layouts[("nav_msgs/msg/Odometry", f"twist.twist.{part}.{axis}")] = (2, 8 * (43 + index))
    for index, (part, axis) in enumerate((p, a) for p in ("force", "torque") for a in _AXES):
        layouts[("geometry_msgs/msg/WrenchStamped", f"wrench.{part}.{axis}")] = (1, 8 * index)
    for index, name in enumerate(("position.x", "position.y", "position.z")):
        layouts[("nav_msgs/msg/Odometry", f"pose.pose.{name}")] = (2, 8 * index)
    return layouts


FIXED_LAYOUTS = _fixed_layouts()


class NotABagError(BagError):
    """The path is neither a rosbag2 directory nor an MCAP file."""

    exit_code = 3


class EmptyBagError(BagError):
    """The bag holds no messages (or none on the topic asked for)."""

    exit_code = 4


class MissingTopicError(BagError):
    """A topic or field the analysis needs is not in the bag; the message lists what the bag has."""

    exit_code = 5


class TruncatedBagWarning(UserWarning):
    """The bag's .mcap was cut short; it was read up to its last complete message."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, ROS message type, message count."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class Series:
    """A scalar time series extracted from one topic: stamps [ns] and values, sorted by stamp."""

    topic: str
    field: str
    msgtype: str
    stamps_ns: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class Truncation:
    """How much of a cut-short .mcap was lost."""

    file_bytes: int
    lost_bytes: int
    recovered_messages: int
    estimated_lost_messages: int

    def describe(self, path: Path) -> str:
        """One line for the user."""
        head = (
            f"{path}: MCAP file cut short (no footer; recorder killed?): "
            f"read {self.recovered_messages} complete messages"
        )
        if self.lost_bytes == 0:
            return f"{head}; it ends on a record boundary, so only messages never flushed to disk are lost"
        return (
            f"{head}; the last {self.lost_bytes} of {self.file_bytes} bytes were an incomplete record "
            f"(about {self.estimated_lost_messages} messages lost)"
        )


@dataclass
class _Channel:
    topic: str
    msgtype: str
    schema_text: str = ""
    count: int = 0


@dataclass
class _Salvage:
    """Everything a record scan of a footer-less MCAP file found."""

    channels: dict[int, _Channel] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)
    truncation: Truncation | None = None


def _mcap_file_of(path: Path) -> Path | None:
    """The single .mcap file of a bag directory (None when there is none)."""
    files = sorted(path.glob("*.mcap"))
    return files[0] if len(files) == 1 else None


def _read_metadata_yaml(path: Path) -> dict[str, Any] | None:
    try:
        document = yaml.safe_load((path / "metadata.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return None
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    return info if isinstance(info, dict) else None


def _custom_from_serialized_metadata(text: str) -> dict[str, str]:
    """custom_data from the metadata YAML that rosbag2 (and rosbags) embed in the MCAP 'rosbag2' record."""
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    info = document.get("rosbag2_bagfile_information", document) if isinstance(document, dict) else {}
    custom = info.get("custom_data") if isinstance(info, dict) else None
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _metadata_record_custom_data(body: bytes | memoryview) -> dict[str, str]:
    """custom_data of an MCAP Metadata record body if it is rosbag2's (name, then a string->string map)."""
    name, offset = _string_at(body, 0)
    if name != "rosbag2":
        return {}
    offset += 4  # byte length of the map
    while offset < len(body):
        key, offset = _string_at(body, offset)
        value, offset = _string_at(body, offset)
        if key == "serialized_metadata":
            return _custom_from_serialized_metadata(value)
    return {}


def _has_footer(mcap_path: Path) -> bool:
    size = mcap_path.stat().st_size
    if size < len(MCAP_MAGIC) * 2 + FOOTER_LENGTH:
        return False
    with mcap_path.open("rb") as stream:
        stream.seek(size - FOOTER_LENGTH)
        tail = stream.read(FOOTER_LENGTH)
    return tail[0] == 0x02 and tail[-8:] == MCAP_MAGIC


def _string_at(data: bytes | memoryview, offset: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", data, offset)
    start = offset + 4
    return bytes(data[start : start + length]).decode(), start + length


def _decompress(compression: str, data: bytes, uncompressed_size: int, *, partial: bool) -> bytes:
    """Decompress a chunk; with ``partial`` a cut-short zstd frame yields what it can."""
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        try:  # the zstd module rosbags itself uses (Python 3.14's, else its backport)
            from compression import zstd
        except ImportError:
            from backports import zstd

        if partial:
            return zstd.ZstdDecompressor().decompress(bytes(data))
        return zstd.decompress(bytes(data))
    if compression == "lz4":
        import lz4.frame

        if partial:
            try:
                return lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
            except RuntimeError:
                return b""
        return lz4.frame.decompress(bytes(data))
    raise BagError(f"unsupported MCAP chunk compression '{compression}'")


class _McapScanner:
    """Sequential record scan of an MCAP file; used for files without a footer (cut short)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = path.read_bytes()
        self.salvage = _Salvage()

    def _record(
        self, opcode: int, body: bytes | memoryview, wanted: set[int] | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """Handle one record; yield (channel id, log time, payload) for message records."""
        channels = self.salvage.channels
        if opcode == 0x03:  # Schema
            (schema_id,) = struct.unpack_from("<H", body, 0)
            name, offset = _string_at(body, 2)
            _, offset = _string_at(body, offset)  # schema encoding (ros2msg)
            text, _ = _string_at(body, offset)
            self._schemas[schema_id] = (name, text)
        elif opcode == 0x04:  # Channel
            channel_id, schema_id = struct.unpack_from("<HH", body, 0)
            topic, _ = _string_at(body, 4)
            name, text = self._schemas.get(schema_id, ("", ""))
            channels.setdefault(channel_id, _Channel(topic, name, text))
        elif opcode == 0x05:  # Message
            channel_id, _, log_time = struct.unpack_from("<HIQ", body, 0)
            self._messages += 1
            if self._in_tail:
                self._tail_messages += 1
            if channel_id in channels:
                channels[channel_id].count += 1
            if wanted is None or channel_id in wanted:
                yield channel_id, log_time, bytes(body[22:])
        elif opcode == 0x0C:  # Metadata
            self.salvage.custom_data.update(_metadata_record_custom_data(body))

    def _walk(
        self, data: bytes | memoryview, start: int, wanted: set[int] | None, top_level: bool
    ) -> Iterator[tuple[int, int, bytes]]:
        """Walk records from ``start``; ``self._end`` ends at the last complete one."""
        offset = start
        size = len(data)
        while offset + 9 <= size:
            opcode = data[offset]
            (length,) = struct.unpack_from("<Q", data, offset + 1)
            body_start = offset + 9
            if body_start + length > size:
                if top_level:
                    self._tail_holds_messages = opcode in (0x05, 0x06)
                if top_level and opcode == 0x06:
                    yield from self._partial_chunk(data[body_start:], wanted)
                break
            body = data[body_start : body_start + length]
            if opcode == 0x06 and top_level:
                yield from self._chunk(body, wanted)
            elif opcode in (0x02, 0x0F):  # Footer / DataEnd: the data section is over
                offset = body_start + length
                if top_level:
                    self._end = offset
                break
            else:
                yield from self._record(opcode, body, wanted)
            offset = body_start + length
            if top_level:
                self._end = offset
                self._complete_messages = self._messages
                if opcode in (0x05, 0x06):
                    self._message_bytes += 9 + length

    def _chunk_header(self, body: bytes | memoryview) -> tuple[int, str, int]:
        (uncompressed_size,) = struct.unpack_from("<Q", body, 16)
        compression, offset = _string_at(body, 28)
        return uncompressed_size, compression, offset + 8

    def _chunk(self, body: bytes | memoryview, wanted: set[int] | None) -> Iterator[tuple[int, int, bytes]]:
        uncompressed_size, compression, records_start = self._chunk_header(body)
        records = _decompress(compression, body[records_start:], uncompressed_size, partial=False)
        yield from self._walk(records, 0, wanted, top_level=False)

    def _partial_chunk(
        self, body: bytes | memoryview, wanted: set[int] | None
    ) -> Iterator[tuple[int, int, bytes]]:
        if len(body) < 40:
            return
        try:
            uncompressed_size, compression, records_start = self._chunk_header(body)
            records = _decompress(compression, body[records_start:], uncompressed_size, partial=True)
        except Exception:  # noqa: BLE001 - a mangled tail is exactly what we are salvaging around
            return
        self._in_tail = True
        yield from self._walk(records, 0, wanted, top_level=False)

    def messages(self, wanted: set[int] | None = None) -> Iterator[tuple[int, int, bytes]]:
        """Yield (channel id, log time, payload) of every complete message, in file order."""
        self._schemas: dict[int, tuple[str, str]] = {}
        self._messages = self._complete_messages = self._tail_messages = 0
        self._in_tail = self._tail_holds_messages = False
        self._message_bytes = 0
        self._end = len(MCAP_MAGIC)
        self.salvage.channels.clear()
        if self.data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
            raise NotABagError(f"{self.path}: not an MCAP file")
        yield from self._walk(self.data, len(MCAP_MAGIC), wanted, top_level=True)
        lost = len(self.data) - self._end
        # messages per byte of the complete chunk/message records (indexes hold none)
        per_byte = self._complete_messages / max(1, self._message_bytes) if self._tail_holds_messages else 0.0
        self.salvage.truncation = Truncation(
            file_bytes=len(self.data),
            lost_bytes=lost,
            recovered_messages=self._messages,
            estimated_lost_messages=max(0, round(lost * per_byte) - self._tail_messages),
        )


def _gather(buffer: np.ndarray, offsets: np.ndarray, dtype: str) -> np.ndarray:
    """Read one little-endian scalar of ``dtype`` at each byte offset of ``buffer`` (vectorised)."""
    width = np.dtype(dtype).itemsize
    return buffer[offsets[:, None] + np.arange(width)].copy().view(dtype).ravel()


def decode_fixed(
    msgtype: str, field_path: str, payloads: Sequence[bytes], log_times: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised (stamp ns, value) decode of little-endian CDR payloads; None if the layout is not fixed."""
    layout = FIXED_LAYOUTS.get((msgtype, field_path))
    if layout is None or not payloads:
        return None
    strings, value_offset = layout
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    buffer = np.frombuffer(b"".join(payloads), dtype=np.uint8)
    if lengths.min() < 4 or np.any(buffer[starts] != 0) or np.any(buffer[starts + 1] != 1):
        return None  # not plain little-endian CDR: let the generic deserializer handle it
    if strings < 0:  # no header: value right after the encapsulation, stamp = log time
        if lengths.min() < 12:
            return None
        return log_times, _gather(buffer, starts + 4, "<f8")
    if lengths.min() < 16:
        return None
    body = starts + 4  # CDR alignment counts from the end of the 4-byte encapsulation header
    seconds = _gather(buffer, body, "<i4").astype(np.int64)
    nanoseconds = _gather(buffer, body + 4, "<u4").astype(np.int64)
    position = np.full(len(payloads), 8, dtype=np.int64)
    for _ in range(strings):
        position = (position + 3) & ~3
        if np.any(position + 4 > lengths - 4):
            return None
        position = position + 4 + _gather(buffer, body + position, "<u4").astype(np.int64)
    position = ((position + 7) & ~7) + value_offset
    if np.any(position + 8 > lengths - 4):
        return None
    stamps = seconds * 1_000_000_000 + nanoseconds
    return stamps, _gather(buffer, body + position, "<f8")


class _GenericDecoder:
    """Deserialize one message at a time with ``rosbags`` (for layouts the vectorised path does not know)."""

    def __init__(self, msgtype: str, schema_text: str) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        if msgtype not in self.typestore.fielddefs and schema_text:
            self.typestore.register(get_types_from_msg(schema_text, msgtype))
        self.msgtype = msgtype

    def decode(
        self, field_path: str, payloads: Sequence[bytes], log_times: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        stamps = np.empty(len(payloads), dtype=np.int64)
        values = np.empty(len(payloads), dtype=np.float64)
        parts = field_path.split(".")
        for index, payload in enumerate(payloads):
            message = self.typestore.deserialize_cdr(payload, self.msgtype)
            header = getattr(message, "header", None)
            stamp = getattr(header, "stamp", None)
            stamps[index] = (
                stamp.sec * 1_000_000_000 + stamp.nanosec if stamp is not None else log_times[index]
            )
            value: Any = message
            for part in parts:
                value = getattr(value, part)
            values[index] = float(value)
        return stamps, values

    def check_field(self, field_path: str) -> bool:
        """Whether ``field_path`` names a field of the message type (checked before reading the data)."""
        msgtype = self.msgtype
        for part in field_path.split("."):
            fields = dict(self.typestore.fielddefs[msgtype][1])
            if part not in fields:
                return False
            kind, detail = fields[part]
            msgtype = detail if kind == 2 else ""  # 2 = nested message (rosbags Nodetype.NAME)
        return True


class Bag:
    """An opened bag: topics, run metadata, raw messages and scalar time series."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.custom_data: dict[str, str] = {}
        self.truncation: Truncation | None = None
        self._scanner: _McapScanner | None = None
        self._rosbags_path: Path | None = None
        self._schemas: dict[str, str] = {}
        self.topics: dict[str, TopicInfo] = {}
        self._open()

    # --- opening ---------------------------------------------------------------------------------
    def _open(self) -> None:
        path = self.path
        if not path.exists():
            raise NotABagError(f"{path}: no such file or directory")
        metadata = _read_metadata_yaml(path) if path.is_dir() else None
        if path.is_dir():
            mcap_path = _mcap_file_of(path)
            if metadata is None and mcap_path is None:
                raise NotABagError(f"{path}: not a rosbag2 bag (no metadata.yaml and no single .mcap file)")
        elif path.suffix == ".db3":  # a bare rosbag2 SQLite file: rosbags reads it
            self._open_rosbags(path)
            if not self.message_count:
                raise EmptyBagError(f"{path}: the bag holds no messages")
            return
        else:
            mcap_path = path
        if metadata is not None:
            custom = metadata.get("custom_data") or {}
            self.custom_data = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
        if mcap_path is not None:
            with mcap_path.open("rb") as stream:
                magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC:
                what = "empty file" if not magic else "no MCAP magic"
                raise NotABagError(f"{mcap_path}: not a rosbag2 bag or MCAP file ({what})")
        if mcap_path is not None and not _has_footer(mcap_path):
            self._open_salvage(mcap_path)
        else:
            self._open_rosbags(path if metadata is not None else mcap_path)
        if not any(info.count for info in self.topics.values()):
            raise EmptyBagError(f"{path}: the bag holds no messages")

    def _open_rosbags(self, path: Path) -> None:
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2.errors import ReaderError

        try:
            with Reader(path) as reader:
                counts: dict[str, int] = {}
                for connection in reader.connections:
                    counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
                    self._schemas[connection.msgtype] = connection.msgdef.data
                self.topics = {
                    c.topic: TopicInfo(c.topic, c.msgtype, counts[c.topic]) for c in reader.connections
                }
                custom = getattr(reader.storage, "metadata", None)
                if not self.custom_data and custom is not None and getattr(custom, "custom", None):
                    self.custom_data = dict(custom.custom)
        except (ReaderError, OSError, ValueError, KeyError) as error:
            raise NotABagError(f"{path}: cannot read bag: {error}") from None
        if not self.custom_data and path.suffix == ".mcap":
            self.custom_data = self._mcap_custom_data(path)
        self._rosbags_path = path

    @staticmethod
    def _mcap_custom_data(path: Path) -> dict[str, str]:
        """custom_data of a bare .mcap: rosbag2 stores its metadata YAML in a 'rosbag2' metadata record.

        The summary's MetadataIndex records point at the Metadata records, so nothing else is read.
        """
        with path.open("rb") as stream:
            stream.seek(-FOOTER_LENGTH, 2)
            (summary_start,) = struct.unpack_from("<Q", stream.read(FOOTER_LENGTH), 9)
            if not summary_start:
                return {}
            stream.seek(summary_start)
            summary = stream.read()
            offset = 0
            while offset + 9 <= len(summary):
                opcode = summary[offset]
                (length,) = struct.unpack_from("<Q", summary, offset + 1)
                if opcode == 0x0D:  # MetadataIndex: offset, length, name
                    record_offset, record_length = struct.unpack_from("<QQ", summary, offset + 9)
                    name, _ = _string_at(summary, offset + 25)
                    if name == "rosbag2":
                        stream.seek(record_offset + 9)
                        body = stream.read(record_length - 9)
                        return _metadata_record_custom_data(body)
                offset += 9 + length
        return {}

    def _open_salvage(self, mcap_path: Path) -> None:
        scanner = _McapScanner(mcap_path)
        for _ in scanner.messages(wanted=set()):
            pass
        salvage = scanner.salvage
        self._scanner = scanner
        self.truncation = salvage.truncation
        if not self.custom_data:
            self.custom_data = dict(salvage.custom_data)
        counts: dict[str, int] = {}
        for channel in salvage.channels.values():
            counts[channel.topic] = counts.get(channel.topic, 0) + channel.count
            self._schemas[channel.msgtype] = channel.schema_text
        self.topics = {
            c.topic: TopicInfo(c.topic, c.msgtype, counts[c.topic]) for c in salvage.channels.values()
        }
        if self.truncation is not None:
            warnings.warn(self.truncation.describe(mcap_path), TruncatedBagWarning, stacklevel=3)

    # --- properties ------------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages in the bag (complete ones, for a salvaged bag)."""
        return sum(info.count for info in self.topics.values())

    @property
    def name(self) -> str:
        """Bag name for labels: directory name, or file stem for a bare .mcap."""
        return self.path.stem if self.path.is_file() else self.path.name

    def describe_topics(self) -> str:
        """'topic (type, N msgs), ...' for error messages."""
        return ", ".join(f"{t.name} ({t.msgtype}, {t.count})" for t in self.topics.values()) or "none"

    # --- raw messages ----------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """Yield (topic, log time ns, serialized CDR payload) in log-time order (file order when salvaged)."""
        wanted_topics = set(self.topics) if topics is None else set(topics)
        if self._scanner is not None:
            channels = self._scanner.salvage.channels
            wanted = {cid for cid, c in channels.items() if c.topic in wanted_topics}
            names = {cid: c.topic for cid, c in channels.items()}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TruncatedBagWarning)
                for channel_id, log_time, payload in self._scanner.messages(wanted):
                    yield names[channel_id], log_time, payload
            return
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2.errors import ReaderError

        try:
            with Reader(self._rosbags_path) as reader:
                connections = [c for c in reader.connections if c.topic in wanted_topics]
                for connection, log_time, payload in reader.messages(connections=connections):
                    yield connection.topic, log_time, payload
        except (ReaderError, OSError) as error:  # e.g. removed or rewritten since it was opened
            raise NotABagError(f"{self.path}: cannot read bag: {error}") from None

    # --- series ----------------------------------------------------------------------------------
    def require_topic(self, topic: str) -> TopicInfo:
        """The topic's info, or a MissingTopicError naming the topics the bag has."""
        info = self.topics.get(topic)
        if info is None:
            raise MissingTopicError(f"{self.path}: no topic '{topic}'; the bag has: {self.describe_topics()}")
        if info.count == 0:
            raise EmptyBagError(f"{self.path}: topic '{topic}' has no messages")
        return info

    def _resolve_field(self, info: TopicInfo, field_path: str | None) -> str:
        if field_path is None:
            default = DEFAULT_FIELDS.get(info.msgtype)
            if default is None:
                raise MissingTopicError(
                    f"{self.path}: topic '{info.name}' has type {info.msgtype}; give the field to read "
                    f"(supported without a field: {', '.join(sorted(DEFAULT_FIELDS))})"
                )
            return default
        if (info.msgtype, field_path) not in FIXED_LAYOUTS:
            try:
                ok = _GenericDecoder(info.msgtype, self._schemas.get(info.msgtype, "")).check_field(
                    field_path
                )
            except Exception:  # noqa: BLE001 - unknown or unparsable type definition
                ok = False
            if not ok:
                raise MissingTopicError(
                    f"{self.path}: topic '{info.name}' ({info.msgtype}) has no field '{field_path}'"
                )
        return field_path

    def series(self, requests: dict[str, tuple[str, str | None]]) -> dict[str, Series]:
        """Extract several series in one pass: ``{key: (topic, field or None)}`` -> ``{key: Series}``."""
        resolved: dict[str, tuple[TopicInfo, str]] = {}
        for key, (topic, field_path) in requests.items():
            info = self.require_topic(topic)
            resolved[key] = (info, self._resolve_field(info, field_path))
        by_topic: dict[str, list[str]] = {}
        for key, (info, _) in resolved.items():
            by_topic.setdefault(info.name, []).append(key)
        pending: dict[str, tuple[list[bytes], list[int]]] = {topic: ([], []) for topic in by_topic}
        parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {key: [] for key in resolved}
        decoders: dict[str, _GenericDecoder] = {}

        def flush(topic: str) -> None:
            payloads, log_times = pending[topic]
            if not payloads:
                return
            times = np.asarray(log_times, dtype=np.int64)
            for key in by_topic[topic]:
                info, field_path = resolved[key]
                decoded = decode_fixed(info.msgtype, field_path, payloads, times)
                if decoded is None:
                    if topic not in decoders:
                        decoders[topic] = _GenericDecoder(info.msgtype, self._schemas.get(info.msgtype, ""))
                    decoded = decoders[topic].decode(field_path, payloads, times)
                parts[key].append((*decoded, times))
            payloads.clear()
            log_times.clear()

        for topic, log_time, payload in self.raw_messages(by_topic):
            payloads, log_times = pending[topic]
            payloads.append(payload)
            log_times.append(log_time)
            if len(payloads) >= BATCH_MESSAGES:
                flush(topic)
        for topic in by_topic:
            flush(topic)

        result: dict[str, Series] = {}
        for key, (info, field_path) in resolved.items():
            if not parts[key]:
                raise EmptyBagError(f"{self.path}: topic '{info.name}' has no complete messages")
            stamps = np.concatenate([p[0] for p in parts[key]])
            values = np.concatenate([p[1] for p in parts[key]])
            if not np.any(stamps):  # headers left unstamped (all zero): fall back to the log time
                stamps = np.concatenate([p[2] for p in parts[key]])
            if stamps.size > 1 and np.any(np.diff(stamps) < 0):
                order = np.argsort(stamps, kind="stable")
                stamps, values = stamps[order], values[order]
            result[key] = Series(info.name, field_path, info.msgtype, stamps, values)
        return result


def open_bag(path: Path | str) -> Bag:
    """Open a rosbag2 directory or a bare .mcap file (salvaging a cut-short one, with a warning)."""
    return Bag(path)

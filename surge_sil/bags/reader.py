"""Bag reader: topics, run metadata, raw records and vectorised time-series extraction, trusting no file.

MCAP (intact, cut short or damaged) is read by ``mcap_scan.McapFile``: bounded, CRC-checked, one
sequential pass (see there for why neither ``rosbags`` nor the ``mcap`` package). SQLite ``.db3`` bags
are read with ``rosbags``. Fixed-layout CDR fields (TwistStamped, WrenchStamped, Odometry, Float64) are
decoded with numpy in batches; anything else falls back to ``rosbags`` deserialization, one message at a
time. Whatever a file holds, failures are ``BagError``s naming the file (and offset or topic).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from surge_sil.bags.errors import (
    BagError,
    CorruptBagError,
    EmptyBagError,
    MissingTopicError,
    NotABagError,
)
from surge_sil.bags.integrity import (
    MAX_YAML_BYTES,
    DamagePolicy,
    Integrity,
    load_yaml,
    open_regular,
    read_regular,
)
from surge_sil.bags.mcap_scan import MAX_LOG_TIME, MCAP_MAGIC, McapFile, Truncation
from surge_sil.interface.codecs import FIXED_LAYOUTS, decode_fixed
from surge_sil.interface.topics import DEFAULT_FIELDS

__all__ = [
    "DEFAULT_FIELDS",
    "FIXED_LAYOUTS",
    "MCAP_MAGIC",
    "Bag",
    "CorruptBagError",
    "EmptyBagError",
    "MissingTopicError",
    "NotABagError",
    "Series",
    "TopicInfo",
    "TruncatedBagWarning",
    "Truncation",
    "decode_fixed",
    "open_bag",
    "open_bag_with_notes",
]

SQLITE_MAGIC = b"SQLite format 3\x00"
#: The first bytes of a zstd frame (a rosbag2 file compressed whole, compression_mode FILE).
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
BATCH_MESSAGES = 65536  # decode in batches so a one-hour bag never holds all payloads at once
#: A bag's own ros2msg schema reaches rosbags, which generates decoder code per element of a fixed array of
#: strings or messages (20,000 one-byte structs: 4.6 s, 262 MB; 5e7: 10 GB). Real types are far below these.
MAX_SCHEMA_CHARS = 2**20
MAX_SCHEMA_FIELDS = 1000  # fields of one message once fixed arrays are unrolled (numeric arrays count once)
MAX_SCHEMA_DEPTH = 32
_NUMERIC = {
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    "float32", "float64",
}  # fmt: skip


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
    """A scalar time series of one topic, in file order: header stamps [ns], log times [ns], values."""

    topic: str
    field: str
    msgtype: str
    stamps_ns: np.ndarray
    values: np.ndarray
    log_times_ns: np.ndarray


class _GenericDecoder:
    """Deserialize one message at a time with ``rosbags`` (for layouts the vectorised path does not know)."""

    def __init__(self, msgtype: str, schema_text: str) -> None:
        from rosbags.typesys import get_types_from_msg

        from surge_sil.bags.schemas import typestore

        store = typestore()
        if msgtype not in store.fielddefs:
            from rosbags.typesys import Stores, get_typestore

            store = get_typestore(Stores.ROS2_JAZZY)  # a private store: a foreign schema never leaks out
            if schema_text:
                if len(schema_text) > MAX_SCHEMA_CHARS:
                    raise CorruptBagError(f"its {msgtype} schema of {len(schema_text)} characters is refused")
                types = get_types_from_msg(schema_text, msgtype)
                fields = _unrolled_fields(msgtype, {**store.fielddefs, **types}, {}, 0)
                if fields > MAX_SCHEMA_FIELDS:
                    raise CorruptBagError(
                        f"its {msgtype} schema unrolls to more than {MAX_SCHEMA_FIELDS} fields: refused"
                    )
                store.register(types)
        self.typestore = store
        self.msgtype = msgtype

    def decode(
        self, field_path: str, payloads: Sequence[bytes], log_times: np.ndarray, where: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(stamps, values, kept mask); an undecodable payload: CorruptBagError naming ``where``."""
        stamps = np.empty(len(payloads), dtype=np.int64)
        values = np.empty(len(payloads), dtype=np.float64)
        parts = field_path.split(".")
        for index, payload in enumerate(payloads):
            try:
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
            except Exception as error:  # noqa: BLE001 - SerdeError, struct.error, OverflowError, ...: a bad payload
                raise CorruptBagError(
                    f"{where}: message {index} of its batch (log time {int(log_times[index])} ns) does not "
                    f"decode as {self.msgtype}: {type(error).__name__}: {str(error)[:120]}"
                ) from None
        return stamps, values, np.ones(len(payloads), dtype=bool)

    def field_problem(self, field_path: str) -> str | None:
        """Why ``field_path`` is not a numeric scalar field of the type (None when it is)."""
        from rosbags.interfaces import Nodetype

        msgtype = self.msgtype
        parts = field_path.split(".")
        for position, part in enumerate(parts):
            fields = dict(self.typestore.fielddefs[msgtype][1])
            if part not in fields:
                return f"has no field '{field_path}'"
            kind, detail = fields[part]
            last = position == len(parts) - 1
            if kind == Nodetype.NAME:  # a nested message
                if last:
                    return f"field '{field_path}' is a {detail} message, not a number"
                msgtype = detail
            elif not last:
                return f"has no field '{field_path}'"
            elif kind != Nodetype.BASE:  # array or sequence
                return f"field '{field_path}' is an array, not a number; name one element's scalar field"
            elif detail[0] not in _NUMERIC:
                return f"field '{field_path}' is a {detail[0]}, not a number"
        return None


def _unrolled_fields(msgtype: str, fielddefs: dict[str, Any], known: dict[str, int], depth: int) -> int:
    """Fields of ``msgtype``, fixed arrays of strings and messages unrolled (rosbags generates code for each).

    Capped just past ``MAX_SCHEMA_FIELDS``; a type nested deeper than ``MAX_SCHEMA_DEPTH`` (or in itself)
    counts as too many. ``known`` memoises the types counted so far.
    """
    if msgtype in known:
        return known[msgtype]
    if depth > MAX_SCHEMA_DEPTH:
        return MAX_SCHEMA_FIELDS + 1
    total = 0
    for _, node in fielddefs.get(msgtype, ((), ()))[1]:
        total += _unrolled_node(node, fielddefs, known, depth)
        if total > MAX_SCHEMA_FIELDS:
            break
    known[msgtype] = total = min(total, MAX_SCHEMA_FIELDS + 1)
    return total


def _unrolled_node(node: tuple, fielddefs: dict[str, Any], known: dict[str, int], depth: int) -> int:
    from rosbags.interfaces import Nodetype  # a rosbags type store is what built ``fielddefs``

    kind, detail = node
    if kind == Nodetype.NAME:  # a nested message
        return _unrolled_fields(detail, fielddefs, known, depth + 1)
    if kind == Nodetype.ARRAY:  # numbers are read at once, anything else element by element
        element, count = detail
        if element[0] == Nodetype.BASE and element[1][0] in _NUMERIC:
            return 1
        return count * _unrolled_node(element, fielddefs, known, depth)
    if kind == Nodetype.SEQUENCE:  # its length is the payload's, so bounded by the bytes read
        return _unrolled_node(detail[0], fielddefs, known, depth)
    return 1


def _metadata_info(path: Path, notes: list[str]) -> dict[str, Any] | None:
    """rosbag2_bagfile_information of ``path/metadata.yaml``; None (with a note why) if unreadable."""
    target = path / "metadata.yaml"
    if not os.path.lexists(target):
        return None
    try:
        document = load_yaml(read_regular(target, MAX_YAML_BYTES), str(target))
    except (NotABagError, ValueError) as error:
        notes.append(f"{error}; its run metadata and declared message counts are not used")
        return None
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        notes.append(f"{target}: no rosbag2_bagfile_information; its run metadata is not used")
        return None
    return info


def _storage_of(path: Path) -> str:
    """'mcap' or 'sqlite3', from the first bytes of a regular file (FIFOs and devices are refused unread)."""
    stream, _ = open_regular(path)
    with stream:
        head = stream.read(len(SQLITE_MAGIC))
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head == SQLITE_MAGIC:
        return "sqlite3"
    if head.startswith(ZSTD_MAGIC):  # rosbag2's compression_mode FILE: each file compressed whole
        raise NotABagError(
            f"{path}: listed in metadata.yaml, a whole file compressed with zstd (rosbag2's compression "
            f"mode FILE), which is not read: decompress it beside itself (zstd -d {path.name}), and the "
            "decompressed file is read in its place"
        )
    raise NotABagError(f"{path}: listed in metadata.yaml, but neither an MCAP nor a SQLite file")


def _listed_mcaps(path: Path, names: list[str], mcaps: set[Path]) -> list[Path]:
    """The MCAP files of ``names`` (listed in metadata.yaml), whatever they are called, in listed order.

    Each listed file not named *.mcap is checked here, so that only SQLite files ever reach rosbags'
    reader (which trusts MCAP chunks and opens FIFOs); anything else is a ``NotABagError``.
    """
    ordered = []
    for name in names:
        listed = path / name
        if name.endswith(".zstd") and path / name[: -len(".zstd")] in mcaps:
            continue  # a whole-file-compressed MCAP already decompressed beside itself: that one is read
        if listed in mcaps or (
            not name.endswith(".mcap") and os.path.lexists(listed) and _storage_of(listed) == "mcap"
        ):
            ordered.append(listed)
    return ordered


def _string_dict(value: object) -> dict[str, str]:
    return {str(k): str(v) for k, v in value.items()} if isinstance(value, dict) else {}


def _declared_counts(info: dict[str, Any]) -> dict[str, int]:
    """Topic -> message_count from metadata.yaml's topics_with_message_count (malformed entries ignored)."""
    counts: dict[str, int] = {}
    entries = info.get("topics_with_message_count")
    for entry in entries if isinstance(entries, list) else []:
        topic = entry.get("topic_metadata") if isinstance(entry, dict) else None
        name = topic.get("name") if isinstance(topic, dict) else None
        count = entry.get("message_count") if isinstance(entry, dict) else None
        if isinstance(name, str) and isinstance(count, int) and not isinstance(count, bool):
            counts[name] = counts.get(name, 0) + count
    return counts


def _custom_from_serialized_metadata(text: str, source: str) -> dict[str, str]:
    """custom_data from the metadata YAML that rosbag2 (and rosbags) embed in the MCAP 'rosbag2' record."""
    if not text:
        return {}
    try:
        document = load_yaml(text, source)
    except ValueError:
        return {}
    info = document.get("rosbag2_bagfile_information", document) if isinstance(document, dict) else {}
    return _string_dict(info.get("custom_data") if isinstance(info, dict) else None)


class Bag:
    """An opened bag: topics, run metadata, raw messages and scalar time series.

    ``damaged``: ``refuse`` (default) makes any damaged chunk or record an error (exit 9); ``skip``
    leaves it out and records it in ``integrity``, where the analyzer reports it.
    """

    def __init__(self, path: Path | str, damaged: DamagePolicy = "refuse") -> None:
        self.path = Path(path)
        self.damaged: DamagePolicy = damaged
        self.custom_data: dict[str, str] = {}
        self.truncation: Truncation | None = None
        self.notes: list[str] = []  # what a reader of the results must know (unreadable metadata, ...)
        self.integrity = Integrity()
        self._files: list[McapFile] = []
        self._rosbags_path: Path | None = None
        self._schemas: dict[str, str] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.mixed_types: dict[str, dict[str, int]] = {}  # topic -> messages per type, if it has several
        try:
            self._open()
        except BagError:
            raise
        except (OSError, RecursionError, MemoryError) as error:
            raise NotABagError(f"{self.path}: cannot read: {error}") from None

    # --- opening ---------------------------------------------------------------------------------
    def _open(self) -> None:
        path = self.path
        try:
            is_dir = path.is_dir()
            exists = is_dir or os.path.lexists(path)
        except OSError as error:  # a symlink loop, a name too long, ...
            raise NotABagError(f"{path}: {error.strerror or error}") from None
        if not exists:
            raise NotABagError(f"{path}: no such file or directory")
        info = _metadata_info(path, self.notes) if is_dir else None
        if is_dir:
            mcaps = sorted(path.glob("*.mcap"))
            db3s = sorted(path.glob("*.db3"))
            if info is None and not mcaps and not db3s:
                raise NotABagError(f"{path}: not a rosbag2 bag (no metadata.yaml and no .mcap file)")
            if info is not None:
                self.custom_data = _string_dict(info.get("custom_data"))
                self.integrity.declared = _declared_counts(info)
                listed = info.get("relative_file_paths")
                if isinstance(listed, list) and all(isinstance(n, str) and "/" not in n for n in listed):
                    names = list(dict.fromkeys(listed))  # a file listed many times is read once
                    ordered = _listed_mcaps(path, names, set(mcaps))
                    missing = [n for n in names if n.endswith(".mcap") and path / n not in mcaps]
                    if missing:
                        self.notes.append(f"{path}: metadata.yaml lists {', '.join(missing)[:200]}: absent")
                    mcaps = ordered + [m for m in mcaps if m not in ordered]
                elif not mcaps:  # rosbags would open whatever the listing names, unchecked
                    raise NotABagError(
                        f"{path}: metadata.yaml's relative_file_paths is not a list of file names in the bag"
                    )
            if not mcaps:
                self._open_rosbags(path if info is not None else db3s[0])
                return
        elif path.suffix == ".db3":  # a bare rosbag2 SQLite file: rosbags reads it
            self._open_rosbags(path)
            return
        else:
            mcaps = [path]
        self._open_mcap(mcaps)

    def _open_mcap(self, paths: list[Path]) -> None:
        per_type: dict[str, dict[str, int]] = {}
        statistics: dict[str, int] = {}
        for mcap_path in paths:
            mcap = McapFile(mcap_path, self.damaged)
            self._files.append(mcap)
            for channel in mcap.channels.values():
                per_type.setdefault(channel.topic, {}).setdefault(channel.msgtype, 0)
                self._schemas.setdefault(channel.msgtype, channel.schema_text)
            for channel_id, count in mcap.channel_counts().items():
                channel = mcap.channels.get(channel_id)
                if channel is not None:
                    per_type[channel.topic][channel.msgtype] += count
                    if mcap.has_summary:
                        statistics[channel.topic] = statistics.get(channel.topic, 0) + count
            if not self.custom_data:
                self.custom_data = _custom_from_serialized_metadata(mcap.serialized_metadata, str(mcap_path))
            if mcap.truncation is not None:
                self.truncation = mcap.truncation
                warnings.warn(mcap.truncation.describe(mcap_path), TruncatedBagWarning, stacklevel=4)
            self.integrity.damage.extend(mcap.integrity.damage)
        if not self.integrity.declared and statistics:
            self.integrity.declared = statistics
        self._set_topics(per_type)
        self._raise_if_refused()
        if not any(info.count for info in self.topics.values()):
            raise EmptyBagError(f"{self.path}: the bag holds no messages")

    def _set_topics(self, per_type: dict[str, dict[str, int]]) -> None:
        """``topics`` and ``mixed_types`` from each topic's messages per type (a type without any aside)."""
        self.topics, self.mixed_types = {}, {}
        for topic, counts in per_type.items():
            held = {msgtype: count for msgtype, count in counts.items() if count}
            self.topics[topic] = TopicInfo(topic, next(iter(held or counts)), sum(counts.values()))
            if len(held) > 1:
                self.mixed_types[topic] = held

    def _raise_if_refused(self) -> None:
        for mcap in self._files:
            mcap.raise_if_refused()

    def _open_rosbags(self, path: Path) -> None:
        from rosbags.rosbag2 import Reader

        if not path.is_dir():  # a directory's listed files were checked by _listed_mcaps
            open_regular(path)[0].close()  # FIFO, device: refused before sqlite can block on it
        try:
            with Reader(path) as reader:
                per_type: dict[str, dict[str, int]] = {}
                for connection in reader.connections:
                    counts = per_type.setdefault(connection.topic, {})
                    counts[connection.msgtype] = counts.get(connection.msgtype, 0) + connection.msgcount
                    self._schemas[connection.msgtype] = connection.msgdef.data
                self._set_topics(per_type)
        except Exception as error:  # noqa: BLE001 - ReaderError, sqlite3.DatabaseError, ...: not readable
            raise NotABagError(f"{path}: cannot read bag: {type(error).__name__}: {error}") from None
        self._rosbags_path = path
        self._note_unread_write_ahead_logs(path)
        if not self.message_count:
            raise EmptyBagError(f"{self.path}: the bag holds no messages")

    def _note_unread_write_ahead_logs(self, path: Path) -> None:
        """Say so when a database has a write-ahead log: rosbags opens it immutable and never reads it."""
        for database in sorted(path.glob("*.db3")) if path.is_dir() else [path]:
            wal = database.with_name(database.name + "-wal")
            size = wal.stat().st_size if wal.is_file() else 0
            if size:
                self.notes.append(
                    f"{database}: its write-ahead log {wal.name} ({size} bytes) is not read, so the messages "
                    f"written last may be missing; on a copy, sqlite3 {database.name} 'PRAGMA "
                    "wal_checkpoint(TRUNCATE)' folds them into the database"
                )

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
        """'topic (type, N msgs), ...' for error messages; a topic of several types lists each."""
        described = []
        for info in self.topics.values():
            counts = self.mixed_types.get(info.name, {info.msgtype: info.count})
            described.append(f"{info.name} ({'; '.join(f'{m}, {n}' for m, n in counts.items())})")
        return ", ".join(described) or "none"

    def refuse_mixed_types(self, topics: Iterable[str]) -> None:
        """Refuse a topic recorded under several message types: read as one of them, the rest is misread."""
        for topic in topics:
            if topic in self.mixed_types:
                counts = " and ".join(f"{n} {msgtype}" for msgtype, n in self.mixed_types[topic].items())
                raise MissingTopicError(
                    f"{self.path}: topic '{topic}' changes message type within the bag ({counts} "
                    "messages, on separate connections); read as one type the others would be misread, "
                    "so it is not read"
                )

    # --- raw messages ----------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """Yield (topic, log time ns, serialized CDR payload) in file order (the order the recorder wrote).

        Damaged chunks are refused (``CorruptBagError`` once the pass is over) or skipped per ``damaged``.
        """
        wanted_topics = set(self.topics) if topics is None else set(topics)
        self.refuse_mixed_types(sorted(wanted_topics))
        if self._rosbags_path is not None:
            yield from self._rosbags_messages(wanted_topics)
            return
        self.integrity.damage.clear()
        self.integrity.chunks = self.integrity.chunks_crc_checked = 0
        data_crc = set()
        for mcap in self._files:
            names = {cid: c.topic for cid, c in mcap.channels.items()}
            wanted = {cid for cid, topic in names.items() if topic in wanted_topics}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TruncatedBagWarning)
                for channel_id, log_time, payload in mcap.messages(wanted):
                    yield names[channel_id], log_time, payload
            self.integrity.damage.extend(mcap.integrity.damage)
            self.integrity.chunks += mcap.integrity.chunks
            self.integrity.chunks_crc_checked += mcap.integrity.chunks_crc_checked
            data_crc.add(mcap.integrity.data_crc)
        for state in ("failed", "not reached", "absent", "ok"):
            if state in data_crc:
                self.integrity.data_crc = state  # the worst of the files
                break
        self._raise_if_refused()

    def _rosbags_messages(self, wanted_topics: set[str]) -> Iterator[tuple[str, int, bytes]]:
        from rosbags.rosbag2 import Reader

        try:
            with Reader(self._rosbags_path) as reader:
                connections = [c for c in reader.connections if c.topic in wanted_topics]
                for connection, log_time, payload in reader.messages(connections=connections):
                    if problem := _row_problem(log_time, payload):
                        raise CorruptBagError(f"{self.path}: topic '{connection.topic}': {problem}")
                    yield connection.topic, log_time, payload
        except CorruptBagError:
            raise
        except Exception as error:  # noqa: BLE001 - removed/rewritten since opened, a damaged database
            raise CorruptBagError(f"{self.path}: cannot read bag: {type(error).__name__}: {error}") from None

    # --- series ----------------------------------------------------------------------------------
    def require_topic(self, topic: str) -> TopicInfo:
        """The topic's info, or a MissingTopicError naming the topics the bag has."""
        info = self.topics.get(topic)
        if info is None:
            raise MissingTopicError(f"{self.path}: no topic '{topic}'; the bag has: {self.describe_topics()}")
        if info.count == 0:
            raise EmptyBagError(f"{self.path}: topic '{topic}' has no messages")
        self.refuse_mixed_types([topic])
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
                problem = self._generic_decoder(info).field_problem(field_path)
            except CorruptBagError:
                raise
            except Exception:  # noqa: BLE001 - unknown or unparsable type definition
                problem = f"has no field '{field_path}' (its type definition cannot be read)"
            if problem:
                raise MissingTopicError(f"{self.path}: topic '{info.name}' ({info.msgtype}) {problem}")
        return field_path

    def _generic_decoder(self, info: TopicInfo) -> _GenericDecoder:
        """The rosbags decoder of a topic's type; a schema refused as hostile: CorruptBagError naming it."""
        try:
            return _GenericDecoder(info.msgtype, self._schemas.get(info.msgtype, ""))
        except CorruptBagError as error:
            raise CorruptBagError(f"{self.path}: topic '{info.name}': {error}") from None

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
        read = dict.fromkeys(by_topic, 0)

        def flush(topic: str) -> None:
            payloads, log_times = pending[topic]
            if not payloads:
                return
            read[topic] += len(payloads)
            times = np.asarray(log_times, dtype=np.int64)
            for key in by_topic[topic]:
                info, field_path = resolved[key]
                decoded = decode_fixed(info.msgtype, field_path, payloads, times)
                if decoded is None:
                    if topic not in decoders:
                        try:
                            decoders[topic] = self._generic_decoder(info)
                        except CorruptBagError:
                            raise
                        except Exception as error:  # noqa: BLE001 - a schema that does not parse
                            raise CorruptBagError(
                                f"{self.path}: topic '{topic}': its {info.msgtype} schema does not parse: "
                                f"{error}"
                            ) from None
                    stamps, values, _ = decoders[topic].decode(
                        field_path, payloads, times, f"{self.path}: topic '{topic}'"
                    )
                    decoded = (stamps, values)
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
        self.integrity.read.update(read)

        result: dict[str, Series] = {}
        for key, (info, field_path) in resolved.items():
            if not parts[key]:
                raise EmptyBagError(f"{self.path}: topic '{info.name}' has no complete messages")
            stamps = np.concatenate([p[0] for p in parts[key]])
            values = np.concatenate([p[1] for p in parts[key]])
            log_times = np.concatenate([p[2] for p in parts[key]])
            if not np.any(stamps):  # headers left unstamped (all zero): fall back to the log time
                stamps = log_times
            result[key] = Series(info.name, field_path, info.msgtype, stamps, values, log_times)
        return result


def _row_problem(log_time: object, payload: object) -> str | None:
    """What is wrong with a SQLite message row (SQLite stores any type in any column), or None."""
    if type(log_time) is not int or not -MAX_LOG_TIME - 1 <= log_time <= MAX_LOG_TIME:
        return f"a message's log time {str(log_time)[:40]!r} is not an int64 ns stamp"
    if not isinstance(payload, bytes | bytearray | memoryview):
        return f"a message's data is a {type(payload).__name__}, not bytes"
    return None


def open_bag(path: Path | str, damaged: DamagePolicy = "refuse") -> Bag:
    """Open a rosbag2 directory or a bare .mcap file (salvaging a cut-short one, with a warning)."""
    return Bag(path, damaged)


def open_bag_with_notes(path: Path | str, damaged: DamagePolicy = "refuse") -> tuple[Bag, list[str]]:
    """``open_bag``, and what its reader has to say as lines: its notes, then a truncation's warning."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        bag = open_bag(path, damaged)
    said = [str(w.message) for w in caught if issubclass(w.category, TruncatedBagWarning)]
    return bag, [*bag.notes, *said]

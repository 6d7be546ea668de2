"""A bounded, checking MCAP reader: summary, then one sequential pass over the data section.

Why not the ``mcap`` package or ``rosbags``' reader: both trust the file. A declared length is read
(allocated) as given, a zstd frame inflates to whatever it says, chunk CRCs are not checked (rosbags)
or only on request (``mcap``, which also never bounds decompression), and damage surfaces as
``struct.error``, ``OverflowError`` or ``ZstdError`` mid-iteration. Here every length is checked against
the bytes that remain before anything is read, a chunk may not inflate past its declared
``uncompressed_size`` (itself capped at ``MAX_CHUNK_BYTES``), nor all of them past
``MAX_INFLATION_RATIO`` times the file's size, chunk and data-section CRCs are verified
when written (0 means "not computed" in MCAP), and every failure becomes a ``Damage`` with its file
offset. It is also the fastest pure-Python path we measured (one ``struct.unpack_from`` per message;
see bench/bench_analyze.py), so intact, cut-short and damaged files all take this one path.

Memory: the largest single record, plus its declared uncompressed size (<= ``MAX_CHUNK_BYTES``), plus
the payloads of the messages the caller keeps. Time: linear in the file size.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from surge_sil.bags.errors import CorruptBagError, NotABagError
from surge_sil.bags.integrity import Damage, DamagePolicy, Integrity, open_regular

__all__ = ["MAX_CHUNK_BYTES", "MCAP_MAGIC", "Channel", "McapFile", "Truncation"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
FOOTER_LENGTH = 37  # opcode (1) + length (8) + summary_start, summary_offset_start (16) + crc (4) + magic (8)
MAX_CHUNK_BYTES = 256 * 2**20  # rosbag2 writes 4 MiB chunks, this project 1 MiB; larger ones are refused
MAX_SUMMARY_BYTES = 64 * 2**20
#: All the chunks of one pass may inflate to at most this many bytes per byte of the file (and at least
#: ``MIN_INFLATION_BUDGET``). Our bags inflate to 3.5 times their size, a bag of constant signals to 4.3 (the
#: message indexes are not compressed); 100 leaves room for far more compressible payloads, while a file of
#: a few KB whose chunks each declare 256 MiB is refused before anything is inflated.
MAX_INFLATION_RATIO = 100
MIN_INFLATION_BUDGET = 64 * 2**20  # a small file may still hold an ordinary chunk (rosbag2 writes 4 MiB)
MAX_LOG_TIME = 2**63 - 1  # MCAP's log time is a uint64; ROS time (and every array of stamps) is an int64
_BLOCK = 2**20

_HEADER = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<BQHIQ")  # opcode, length, channel id, sequence, log time
_CHUNK_HEAD = struct.Struct("<QQQI")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")

SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX = 0x03, 0x04, 0x05, 0x06, 0x07
FOOTER, STATISTICS, METADATA, METADATA_INDEX, DATA_END = 0x02, 0x0B, 0x0C, 0x0D, 0x0F


class _MalformedError(Exception):
    """A record that does not parse; ``what`` says how (offset added by the caller)."""


@dataclass
class Channel:
    """One MCAP channel: topic, ROS message type and its ros2msg schema text."""

    topic: str
    msgtype: str
    schema_text: str = ""


#: What the records that can end a cut-short data section are called in a warning.
_RECORD_NAMES = {0x01: "header", CHUNK: "chunk", MESSAGE: "message", MESSAGE_INDEX: "message index",
                 SCHEMA: "schema", CHANNEL: "channel", METADATA: "metadata"}  # fmt: skip


@dataclass(frozen=True)
class Truncation:
    """How much of a cut-short .mcap was lost: the record it ends in, and the messages that record held."""

    file_bytes: int
    lost_bytes: int  # the bytes of the incomplete last record
    recovered_messages: int
    record: int | None = None  # the incomplete record's opcode (None: not even its header is complete)
    record_bytes: int = 0  # its length as its header declares it
    held_messages: int | None = None  # messages it held (for a chunk an estimate; None: not known)
    read_from_it: int = 0  # of those, read from its readable part (a chunk's)

    @property
    def estimated_lost_messages(self) -> int | None:
        """Messages of the incomplete record that were not read (None: not known)."""
        return None if self.held_messages is None else max(0, self.held_messages - self.read_from_it)

    def describe(self, path: Path) -> str:
        """One line for the user."""
        head = (
            f"{path}: MCAP file cut short (no footer; recorder killed?): "
            f"read {self.recovered_messages} complete messages"
        )
        if self.lost_bytes == 0:
            return f"{head}; it ends on a record boundary, so only messages never flushed to disk are lost"
        cut = f"{head}; the last {self.lost_bytes} of {self.file_bytes} bytes are the start of a "
        after = "what the file held after it is not known"
        if self.record is None:
            return f"{cut}record's header, so what that record held is not known; {after}"
        name = _RECORD_NAMES.get(self.record, f"0x{self.record:02x}")
        if self.record == CHUNK and self.held_messages is None:
            held = "whose messages are lost (how many is not known)"
        elif self.record == CHUNK:
            held = (
                f"of about {self.held_messages} messages, {self.read_from_it} of them read: "
                f"about {self.estimated_lost_messages} messages lost"
            )
        elif self.record == MESSAGE:
            held = "1 message lost"
        else:
            held = "which holds no messages (0 messages lost)"
        size = f"{9 + self.record_bytes}-byte " if self.record == CHUNK else ""
        return f"{cut}{size}{name} record, {held}; {after}"


def _string(data: bytes, offset: int, end: int) -> tuple[str, int]:
    if offset + 4 > end:
        raise _MalformedError("string length past the end of its record")
    (length,) = _U32.unpack_from(data, offset)
    start = offset + 4
    if start + length > end:
        raise _MalformedError(f"string of {length} bytes past the end of its record")
    return data[start : start + length].decode("utf-8", errors="replace"), start + length


def _string_map(data: bytes, offset: int, end: int) -> tuple[dict[str, str], int]:
    if offset + 4 > end:
        raise _MalformedError("map length past the end of its record")
    (length,) = _U32.unpack_from(data, offset)
    stop = offset + 4 + length
    if stop > end:
        raise _MalformedError(f"map of {length} bytes past the end of its record")
    entries, offset = {}, offset + 4
    while offset < stop:
        key, offset = _string(data, offset, stop)
        entries[key], offset = _string(data, offset, stop)
    return entries, stop


def _decompress(compression: str, data: bytes, size: int, *, partial: bool) -> bytes:
    """Inflate a chunk to exactly its declared ``size`` (never past it); ``partial``: a cut-short chunk."""
    if size > MAX_CHUNK_BYTES:
        raise _MalformedError(f"chunk declares {size} uncompressed bytes (limit {MAX_CHUNK_BYTES})")
    try:
        if compression == "":
            out = data
        elif compression == "zstd":
            try:  # the zstd module rosbags itself uses (Python 3.14's, else its backport)
                from compression import zstd
            except ImportError:
                from backports import zstd
            decompressor = zstd.ZstdDecompressor()
            out = decompressor.decompress(data, max_length=size + 1)
            if not partial and len(out) <= size and not decompressor.eof:
                raise _MalformedError("zstd frame incomplete")
        elif compression == "lz4":
            import lz4.frame

            lz4_decompressor = lz4.frame.LZ4FrameDecompressor()
            out = lz4_decompressor.decompress(data, max_length=size + 1)
            if not partial and len(out) <= size and not lz4_decompressor.eof:
                raise _MalformedError("lz4 frame incomplete")
        else:
            raise _MalformedError(f"unsupported chunk compression {compression[:40]!r}")
    except _MalformedError:
        raise
    except Exception as error:  # noqa: BLE001 - ZstdError, LZ4 RuntimeError, ...: all mean a bad frame
        raise _MalformedError(
            f"{compression} data does not decompress ({type(error).__name__}: {error})"
        ) from None
    if len(out) > size:
        raise _MalformedError(f"chunk inflates past its declared uncompressed_size of {size} bytes")
    if not partial and len(out) != size:
        raise _MalformedError(f"chunk inflates to {len(out)} bytes, not its declared {size}")
    return out


@dataclass
class _Pass:
    """State of one sequential pass."""

    wanted: set[int] | None
    count_all: bool
    inflation_budget: int
    inflated: int = 0
    messages: int = 0
    complete_messages: int = 0
    tail_messages: int = 0
    tail_held: int | None = None  # the messages a cut-short last chunk held, estimated from its readable part
    message_bytes: int = 0
    end: int = len(MCAP_MAGIC)
    tail_record: tuple[int, int] | None = None  # (opcode, declared length) of a cut-short last record
    counts: dict[int, int] = field(default_factory=dict)
    last_damage: Damage | None = None


class McapFile:
    """An MCAP file: channels, declared counts and run metadata from its summary (or a scan); messages."""

    def __init__(self, path: Path, policy: DamagePolicy = "refuse") -> None:
        self.path = path
        self.policy: DamagePolicy = policy
        self.channels: dict[int, Channel] = {}
        self.declared_counts: dict[int, int] | None = None
        self.custom_data: dict[str, str] = {}
        self.serialized_metadata = ""
        self.truncation: Truncation | None = None
        self.integrity = Integrity()
        self._schemas: dict[int, tuple[str, str]] = {}
        stream, self.size = open_regular(path)
        with stream:
            magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC:
                what = "empty file" if not magic else "no MCAP magic"
                raise NotABagError(f"{path}: not a rosbag2 bag or MCAP file ({what})")
            self.has_summary = self._read_summary(stream)
        if not self.has_summary:  # cut short, or its summary is damaged: learn channels and counts by a scan
            for _ in self.messages(set(), count_all=True):
                pass

    # --- summary -----------------------------------------------------------------------------------
    def _read_summary(self, stream) -> bool:
        """Read channels, statistics and the rosbag2 metadata record from the summary; False if none."""
        if self.size < len(MCAP_MAGIC) * 2 + FOOTER_LENGTH:
            return False
        stream.seek(self.size - FOOTER_LENGTH)
        footer = stream.read(FOOTER_LENGTH)
        opcode, length = _HEADER.unpack_from(footer, 0)
        if opcode != FOOTER or length != 20 or footer[-8:] != MCAP_MAGIC:
            return False
        (summary_start,) = _U64.unpack_from(footer, 9)
        summary_end = self.size - FOOTER_LENGTH
        if summary_start == 0:
            return False
        if (
            not len(MCAP_MAGIC) <= summary_start <= summary_end
            or summary_end - summary_start > MAX_SUMMARY_BYTES
        ):
            self._damage(
                summary_end, f"footer points its summary at offset {summary_start}: outside the file"
            )
            return False
        stream.seek(summary_start)
        summary = stream.read(summary_end - summary_start)
        try:
            metadata_at = self._parse_records(summary, 0, len(summary), in_summary=True)
            if metadata_at is not None:
                offset, length = metadata_at
                if len(MCAP_MAGIC) <= offset and offset + length <= summary_start and length <= 2**24:
                    stream.seek(offset)
                    record = stream.read(length)
                    self._parse_records(record, 0, len(record), in_summary=False)
        except _MalformedError as error:
            self._damage(summary_start, f"summary section unreadable: {error}")
            self.channels.clear()
            self.declared_counts = None
            return False
        return bool(self.channels)

    def _parse_records(
        self, data: bytes, start: int, end: int, *, in_summary: bool
    ) -> tuple[int, int] | None:
        """Parse schema/channel/statistics/metadata records of ``data``; returns the rosbag2 MetadataIndex."""
        metadata_at = None
        offset = start
        while offset + 9 <= end:
            opcode, length = _HEADER.unpack_from(data, offset)
            body, stop = offset + 9, offset + 9 + length
            if stop > end:
                raise _MalformedError(f"record 0x{opcode:02x} of {length} bytes runs past the end")
            if opcode in (SCHEMA, CHANNEL, METADATA):
                self._record(opcode, data, body, stop)
            elif opcode == STATISTICS and in_summary:
                if body + 46 > stop:
                    raise _MalformedError("statistics record too short")
                (map_length,) = _U32.unpack_from(data, body + 42)
                if body + 46 + map_length > stop or map_length % 10:
                    raise _MalformedError("statistics channel counts run past the record")
                self.declared_counts = {
                    channel: count
                    for channel, count in struct.iter_unpack("<HQ", data[body + 46 : body + 46 + map_length])
                }
            elif opcode == METADATA_INDEX and in_summary:
                if body + 16 > stop:
                    raise _MalformedError("metadata index record too short")
                record_offset, record_length = struct.unpack_from("<QQ", data, body)
                name, _ = _string(data, body + 16, stop)
                if name == "rosbag2":
                    metadata_at = (record_offset, record_length)
            offset = stop
        return metadata_at

    def _record(self, opcode: int, data: bytes, body: int, stop: int) -> None:
        """A schema, channel or metadata record (in a chunk, between chunks or in the summary)."""
        if opcode == SCHEMA:
            if body + 2 > stop:
                raise _MalformedError("schema record too short")
            (schema_id,) = _U16.unpack_from(data, body)
            name, offset = _string(data, body + 2, stop)
            _, offset = _string(data, offset, stop)  # schema encoding (ros2msg)
            text, _ = _string(data, offset, stop)
            self._schemas[schema_id] = (name, text)
        elif opcode == CHANNEL:
            if body + 4 > stop:
                raise _MalformedError("channel record too short")
            channel_id, schema_id = struct.unpack_from("<HH", data, body)
            topic, _ = _string(data, body + 4, stop)
            name, text = self._schemas.get(schema_id, ("", ""))
            self.channels.setdefault(channel_id, Channel(topic, name, text))
        elif opcode == METADATA:
            name, offset = _string(data, body, stop)
            if name == "rosbag2":
                entries, _ = _string_map(data, offset, stop)
                self.serialized_metadata = entries.get("serialized_metadata", "")

    # --- damage ------------------------------------------------------------------------------------
    def _damage(self, offset: int, what: str) -> Damage:
        damage = Damage(offset, what)
        self.integrity.damage.append(damage)
        return damage

    def raise_if_refused(self) -> None:
        """Under the ``refuse`` policy, any damage found so far is an error naming the first finding."""
        damage = self.integrity.damage
        if self.policy == "refuse" and damage:
            more = f" (and {len(damage) - 1} more damaged region(s))" if len(damage) > 1 else ""
            raise CorruptBagError(
                f"{damage[0].describe(self.path)}{more}; "
                "`surge-sil analyze --damaged skip` reads the rest of the bag"
            )

    # --- the data section --------------------------------------------------------------------------
    def messages(
        self, wanted: set[int] | None, *, count_all: bool = False
    ) -> Iterator[tuple[int, int, bytes]]:
        """Yield (channel id, log time, payload) of each intact message of ``wanted`` channels, in file order.

        Damaged chunks are recorded in ``integrity`` and their messages left out; a cut-short tail sets
        ``truncation``. ``wanted=None`` keeps every channel.
        """
        state = _Pass(wanted, count_all, max(MIN_INFLATION_BUDGET, MAX_INFLATION_RATIO * self.size))
        integrity = self.integrity
        integrity.chunks = integrity.chunks_crc_checked = 0
        integrity.damage[:] = [d for d in integrity.damage if d.what.startswith(("summary", "footer"))]
        stream, size = open_regular(self.path)
        with stream:
            stream.seek(len(MCAP_MAGIC))
            crc = zlib.crc32(MCAP_MAGIC)
            position = len(MCAP_MAGIC)
            data_end_seen = False
            while True:
                head = stream.read(9)
                if len(head) < 9:
                    break  # end of file (cut short when no footer/DataEnd came first)
                opcode, length = _HEADER.unpack_from(head, 0)
                body_start = position + 9
                if length > size - body_start:
                    state.tail_record = (opcode, length)
                    if opcode == CHUNK and not self.has_summary:
                        yield from self._partial_chunk(stream.read(), state, position)
                    elif self.has_summary:
                        self._damage(
                            position, f"record 0x{opcode:02x} declares {length} bytes, beyond the file"
                        )
                    break
                if opcode == DATA_END:
                    body = stream.read(length)
                    if length >= 4:
                        (declared,) = _U32.unpack_from(body, 0)
                        integrity.data_crc = (
                            "absent" if declared == 0 else "ok" if declared == crc else "failed"
                        )
                        if integrity.data_crc == "failed":
                            self._damage(
                                position,
                                "data-section CRC does not match (damage outside the chunks "
                                "if all chunk CRCs hold)",
                            )
                    state.end = body_start + length
                    data_end_seen = True
                    break
                if opcode == FOOTER:
                    state.end = body_start + length
                    break
                body = stream.read(length) if length <= _BLOCK or opcode in (CHUNK, MESSAGE) else None
                if body is None:  # a large record we do not use (attachment): checksum it block by block
                    left = length
                    while left:
                        block = stream.read(min(left, _BLOCK))
                        crc = zlib.crc32(block, zlib.crc32(head, crc))
                        head, left = b"", left - len(block)
                else:
                    crc = zlib.crc32(body, zlib.crc32(head, crc))
                    if opcode == CHUNK:
                        yield from self._chunk(body, state, position)
                    elif opcode == MESSAGE:
                        yield from self._messages_of(head + body, state, position)
                    elif opcode == MESSAGE_INDEX and state.last_damage is not None:
                        self._attribute(body, state.last_damage)
                    elif opcode in (SCHEMA, CHANNEL, METADATA):
                        try:
                            self._record(opcode, body, 0, len(body))
                        except _MalformedError as error:
                            self._damage(position, f"record 0x{opcode:02x}: {error}")
                    if opcode not in (CHUNK, MESSAGE_INDEX):
                        state.last_damage = None
                position = body_start + length
                state.end = position
                state.complete_messages = state.messages
                if opcode in (MESSAGE, CHUNK):
                    state.message_bytes += 9 + length
        if count_all:
            self._counts = state.counts
        if not data_end_seen and not self.has_summary:
            self.truncation = self._truncation(state, size)

    @staticmethod
    def _truncation(state: _Pass, size: int) -> Truncation:
        """What a pass that found no DataEnd record says was cut off, and what the cut record held."""
        if state.tail_record is None:
            return Truncation(size, size - state.end, state.messages)
        opcode, length = state.tail_record
        held = {MESSAGE: 1, CHUNK: state.tail_held}.get(opcode, 0)
        if opcode == CHUNK and held is None and state.message_bytes:  # as dense as the complete chunks
            held = round((9 + length) * state.complete_messages / state.message_bytes)
        return Truncation(size, size - state.end, state.messages, opcode, length, held, state.tail_messages)

    def channel_counts(self) -> dict[int, int]:
        """Messages per channel: the summary's statistics, else what the opening scan counted."""
        if self.declared_counts is not None and self.has_summary:
            return dict(self.declared_counts)
        return dict(getattr(self, "_counts", {}))

    def _attribute(self, body: bytes, damage: Damage) -> None:
        """Name the topic and count of a damaged chunk's messages from the MessageIndex that follows it."""
        if len(body) < 6:
            return
        channel_id, length = struct.unpack_from("<HI", body, 0)
        channel = self.channels.get(channel_id)
        topic = channel.topic if channel else f"channel {channel_id}"
        damage.lost[topic] = damage.lost.get(topic, 0) + min(length, len(body) - 6) // 16

    def _chunk(self, body: bytes, state: _Pass, position: int) -> Iterator[tuple[int, int, bytes]]:
        self.integrity.chunks += 1
        state.last_damage = None
        try:
            records = self._inflate(body, state, partial=False)
        except _MalformedError as error:
            state.last_damage = self._damage(position, f"chunk: {error}")
            return
        found: list[tuple[int, int, bytes]] = []
        try:
            self._walk(records, state, found, partial=False)
        except _MalformedError as error:
            state.last_damage = self._damage(position, f"chunk: {error}")
            return
        yield from found

    def _partial_chunk(self, body: bytes, state: _Pass, position: int) -> Iterator[tuple[int, int, bytes]]:
        """The cut-short last chunk of a file: the complete messages that its readable part holds."""
        try:
            records = self._inflate(body, state, partial=True)
        except _MalformedError:
            return
        before = state.messages
        found: list[tuple[int, int, bytes]] = []
        walked = 0
        try:
            walked = self._walk(records, state, found, partial=True)
        except _MalformedError:
            pass
        state.tail_messages += state.messages - before
        if state.tail_messages and walked:  # its messages as dense in the rest as in what was read
            state.tail_held = round(state.tail_messages * _CHUNK_HEAD.unpack_from(body, 0)[2] / walked)
        yield from found

    def _inflate(self, body: bytes, state: _Pass, *, partial: bool) -> bytes:
        if len(body) < 32:
            raise _MalformedError("chunk header too short")
        _, _, size, declared_crc = _CHUNK_HEAD.unpack_from(body, 0)
        if state.inflated + size > state.inflation_budget:
            raise _MalformedError(
                f"chunk declares {size} uncompressed bytes, past the {state.inflation_budget} bytes that the "
                f"chunks of a {self.size}-byte file may inflate to (a decompression bomb?)"
            )
        state.inflated += size
        compression, offset = _string(body, 28, len(body))
        if offset + 8 > len(body):
            raise _MalformedError("chunk header too short")
        (records_length,) = _U64.unpack_from(body, offset)
        start = offset + 8
        if not partial and start + records_length != len(body):
            raise _MalformedError(f"chunk records length {records_length} does not fit its record")
        records = _decompress(compression, body[start : start + records_length], size, partial=partial)
        if declared_crc and not partial:
            if zlib.crc32(records) != declared_crc:
                raise _MalformedError("uncompressed_crc does not match (the chunk's bytes changed)")
            self.integrity.chunks_crc_checked += 1
        return records

    def _messages_of(self, record: bytes, state: _Pass, position: int) -> Iterator[tuple[int, int, bytes]]:
        found: list[tuple[int, int, bytes]] = []
        try:
            self._walk(record, state, found, partial=False)
        except _MalformedError as error:
            self._damage(position, f"message record: {error}")
            return
        yield from found

    def _walk(self, data: bytes, state: _Pass, found: list, *, partial: bool) -> int:
        """Parse the records of a chunk (or one top-level message) into ``found``; the bytes parsed.

        The hot loop.
        """
        wanted, count_all = state.wanted, state.count_all
        counts: dict[int, int] = {}
        channels = self.channels
        unpack_message, unpack_header = _MESSAGE_HEAD.unpack_from, _HEADER.unpack_from
        offset, size, messages = 0, len(data), 0
        while offset < size:
            if offset + 31 <= size:
                opcode, length, channel_id, _, log_time = unpack_message(data, offset)
            elif offset + 9 <= size:
                opcode, length = unpack_header(data, offset)
            else:
                if partial:
                    break
                raise _MalformedError(f"record header cut at byte {offset} of {size}")
            stop = offset + 9 + length
            if stop > size:
                if partial:
                    break
                raise _MalformedError(f"record 0x{opcode:02x} of {length} bytes runs past its chunk")
            if opcode == MESSAGE:
                if length < 22:
                    raise _MalformedError(f"message record of {length} bytes is shorter than its header")
                if channel_id not in channels:
                    raise _MalformedError(f"message on channel {channel_id}, which no channel record defines")
                if log_time > MAX_LOG_TIME:
                    raise _MalformedError(f"message log time {log_time} ns is past the int64 ns clock")
                messages += 1
                if count_all:
                    counts[channel_id] = counts.get(channel_id, 0) + 1
                if wanted is None or channel_id in wanted:
                    found.append((channel_id, log_time, data[offset + 31 : stop]))
            elif opcode in (SCHEMA, CHANNEL):
                self._record(opcode, data, offset + 9, stop)
            offset = stop
        state.messages += messages
        for channel_id, count in counts.items():
            state.counts[channel_id] = state.counts.get(channel_id, 0) + count
        return offset

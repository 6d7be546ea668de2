"""rosbag2 directory writer: metadata.yaml plus one unsplit MCAP file, ros2msg schemas, CDR payloads.

Built on rosbags' rosbag2 ``Writer`` with MCAP storage, so ``ros2 bag play``, Foxglove, PlotJuggler,
``rosbags`` and the ``mcap`` readers open the result. Payloads are written through unchanged (already CDR).

Compression is MCAP chunk compression (rosbags' ``CompressionMode.STORAGE``): each chunk is zstd-compressed
inside the .mcap, so the file stays a plain MCAP every MCAP reader opens, and metadata.yaml reports no
file/message compression (as ``ros2 bag record --storage-preset-profile zstd_fast`` does).

Integrity: every chunk carries its ``uncompressed_crc`` and the DataEnd record its ``data_section_crc``
(rosbags leaves both 0; ``bags/_compat.py`` fills them in), so the reader can tell a damaged chunk from
a good one.

Crash safety: a chunk is closed and handed to the OS (no fsync: a killed process, not a power cut) when
it holds ``chunk_messages`` messages, or by ``flush_if_due`` once it is ``chunk_period`` seconds old. A
killed process therefore leaves an .mcap of complete records without summary or footer (and no
metadata.yaml) that a streaming MCAP reader reads up to its last chunk: at most ``chunk_messages - 1``
written messages are lost, and with ``flush_if_due`` called regularly none older than ``chunk_period``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Literal, Self

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

from surge_sil.bags import _compat
from surge_sil.bags.errors import BagExistsError, BagWriteError
from surge_sil.bags.schemas import message_definition

Compression = Literal["zstd", "none"]

ROSBAG2_VERSION = 9  # metadata.yaml version of Jazzy's rosbag2
DEFAULT_CHUNK_MESSAGES = 1000
DEFAULT_CHUNK_PERIOD_S = 0.5


class BagWriter:
    """Writes one rosbag2 MCAP bag; use as a context manager or call ``open``/``close``."""

    def __init__(
        self,
        path: str | Path,
        *,
        custom_data: Mapping[str, str] | None = None,
        compression: Compression = "zstd",
        chunk_messages: int = DEFAULT_CHUNK_MESSAGES,
        chunk_period: float = DEFAULT_CHUNK_PERIOD_S,
    ) -> None:
        if compression not in ("zstd", "none"):
            raise BagWriteError(f"unknown bag compression '{compression}'; valid: none, zstd")
        if chunk_messages < 1 or not chunk_period > 0:
            raise BagWriteError(
                f"chunk_messages must be >= 1 and chunk_period > 0 (got {chunk_messages}, {chunk_period})"
            )
        self.path = Path(path)
        self.compression: Compression = compression
        self.chunk_messages = chunk_messages
        self.chunk_period = chunk_period
        self._custom_data = dict(custom_data or {})
        self._rosbag: Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._pending = 0  # messages in the chunk not yet handed to the OS
        self._chunk_started = 0.0
        self._final_counts: dict[str, int] = {}

    def open(self) -> Self:
        """Create the bag directory and the .mcap; refuses an existing path."""
        if self.path.exists():
            raise BagExistsError(str(self.path))
        rosbag = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        if self.compression == "zstd":
            rosbag.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in self._custom_data.items():
            self._set_custom_data(rosbag, key, value)
        try:
            rosbag.open()
        except WriterError as error:
            raise BagExistsError(str(self.path)) from error
        except OSError as error:
            raise BagWriteError(f"cannot create bag '{self.path}': {error.strerror or error}") from error
        if not _compat.has_chunk_control(rosbag.storage):
            rosbag.abort()
            raise BagWriteError("the installed rosbags has no MCAP chunk control; rosbags 0.11.x is required")
        _compat.install_chunk_crc(rosbag.storage)
        self._rosbag = rosbag
        return self

    @staticmethod
    def _set_custom_data(rosbag: Writer, key: str, value: str) -> None:
        try:
            rosbag.set_custom_data(key, value)
        except WriterError as error:
            raise BagWriteError(f"custom data '{key}' must be a string, got {value!r}") from error

    def _require_open(self) -> Writer:
        if self._rosbag is None:
            raise BagWriteError(f"bag '{self.path}' is not open")
        return self._rosbag

    def add_topic(self, topic: str, msgtype: str) -> Connection:
        """Register ``topic`` with its ros2msg schema and CDR encoding; returns the handle for ``write``."""
        rosbag = self._require_open()
        if topic in self._connections:
            raise BagWriteError(f"topic '{topic}' is already in bag '{self.path}'")
        msgdef, rihs01 = message_definition(msgtype)
        connection = rosbag.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01)
        self._connections[topic] = connection
        return connection

    def write(self, connection: Connection, timestamp_ns: int, payload: bytes) -> None:
        """Append one serialized (CDR) message with log time ``timestamp_ns``."""
        rosbag = self._require_open()
        if self._pending == 0:
            self._chunk_started = time.monotonic()
        rosbag.write(connection, timestamp_ns, payload)
        self._pending += 1
        if self._pending >= self.chunk_messages:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written so far to the OS."""
        rosbag = self._require_open()
        if self._pending == 0:
            return
        _compat.flush_chunk(rosbag.storage)
        self._pending = 0

    def flush_if_due(self) -> None:
        """``flush`` if the chunk in progress is older than ``chunk_period``; call it periodically."""
        if self._pending and time.monotonic() - self._chunk_started >= self.chunk_period:
            self.flush()

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing (``open`` called, ``close`` not yet)."""
        return self._rosbag is not None

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        if self._rosbag is None:
            return dict(self._final_counts)
        return {topic: self._rosbag.counts[conn.id] for topic, conn in self._connections.items()}

    def close(self) -> None:
        """Write the last chunk, the MCAP summary, footer and metadata.yaml, then the data-section CRC."""
        rosbag = self._require_open()
        self._final_counts = self.counts
        self._rosbag = None
        try:
            rosbag.close()
            _compat.write_data_section_crc(self.mcap_path)
        except OSError as error:
            raise BagWriteError(f"cannot finish bag '{self.path}': {error}") from error

    @property
    def mcap_path(self) -> Path:
        """Path of the bag's single .mcap file."""
        return self.path / f"{self.path.name}.mcap"

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._rosbag is not None:
            self.close()  # keep what was written even when the body failed

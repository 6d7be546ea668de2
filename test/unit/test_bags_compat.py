"""What bags/_compat.py relies on in rosbags' private MCAP writer, pinned against the installed rosbags."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from surge_sil.bags import _compat
from surge_sil.bags.schemas import message_definition


def test_the_private_mcap_writer_has_what_compat_uses_and_crcs_land_where_mcap_checks_them(
    tmp_path: Path,
) -> None:
    rosbag = Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.MCAP)
    rosbag.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    rosbag.open()
    storage = rosbag.storage
    assert _compat.has_chunk_control(storage)
    assert hasattr(storage.chunk.bio, "getbuffer") and isinstance(storage.chunk.msgs, dict)
    msgdef, rihs01 = message_definition("std_msgs/msg/Float64")
    connection = rosbag.add_connection("/x", "std_msgs/msg/Float64", msgdef=msgdef, rihs01=rihs01)
    _compat.install_chunk_crc(storage)
    expected = []
    for index in range(30):
        rosbag.write(connection, index, b"\x00\x01\x00\x00" + struct.pack("<d", index))
        if index % 10 == 9:
            expected.append(zlib.crc32(storage.chunk.bio.getbuffer()))
            _compat.flush_chunk(storage)
    rosbag.close()
    mcap = tmp_path / "b" / "b.mcap"
    _compat.write_data_section_crc(mcap)
    records = list(StreamReader(str(mcap), validate_crcs=True, emit_chunks=True).records)
    chunks = [r for r in records if type(r).__name__ == "Chunk"]
    assert [c.uncompressed_crc for c in chunks] == expected  # at byte 9 + 24 of each chunk record
    (data_end,) = [r for r in records if type(r).__name__ == "DataEnd"]
    data = mcap.read_bytes()
    assert data_end.data_section_crc == zlib.crc32(data[: data.index(b"\x0f\x04" + bytes(7))])
    assert data_end.data_section_crc != 0

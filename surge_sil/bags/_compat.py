"""Every reach into rosbags' private MCAP writer, in one place (test/unit/test_bags_compat.py pins it).

The project relies on rosbags 0.11's ``McapWriter`` (``Writer.storage``) having:

- ``chunk.bio`` (the pending chunk's uncompressed records, a ``BytesIO``) and ``chunk.msgs`` (messages in it);
- ``close_chunk()``, which writes the pending chunk as one Chunk record at ``bio.tell()`` with its
  ``uncompressed_crc`` left 0, at byte 9 + 24 of the record;
- ``bio``, the open .mcap file, and a DataEnd record whose ``data_section_crc`` is left 0.

With those, ``install_chunk_crc`` makes every chunk carry its CRC (also the ones rosbags closes by
itself at 1 MiB) and ``write_data_section_crc`` fills the DataEnd CRC after the file is complete.
Nothing else of rosbags' internals is used anywhere.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

__all__ = ["flush_chunk", "has_chunk_control", "install_chunk_crc", "write_data_section_crc"]

_CHUNK_CRC_OFFSET = 9 + 24  # record header, then message_start_time, message_end_time, uncompressed_size
_FOOTER_LENGTH = 37
_DATA_END_LENGTH = 13  # opcode, length, data_section_crc


def has_chunk_control(storage: Any) -> bool:
    """Whether the installed rosbags' MCAP storage has what ``install_chunk_crc`` and ``flush_chunk`` use."""
    chunk = getattr(storage, "chunk", None)
    return all(hasattr(storage, name) for name in ("bio", "close_chunk")) and all(
        hasattr(chunk, name) for name in ("bio", "msgs")
    )


def install_chunk_crc(storage: Any) -> None:
    """Wrap ``storage.close_chunk`` so that each chunk written gets its ``uncompressed_crc``."""
    close_chunk = storage.close_chunk

    def close_chunk_with_crc() -> None:
        crc = zlib.crc32(storage.chunk.bio.getbuffer())
        start = storage.bio.tell()
        close_chunk()
        end = storage.bio.tell()
        storage.bio.seek(start + _CHUNK_CRC_OFFSET)
        storage.bio.write(struct.pack("<I", crc))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc


def flush_chunk(storage: Any) -> None:
    """Close the chunk in progress (if it holds messages) and hand the file's bytes to the OS."""
    if storage.chunk.msgs:  # rosbags also closes chunks by itself at 1 MiB
        storage.close_chunk()
    storage.bio.flush()


def write_data_section_crc(mcap_path: Path) -> None:
    """Fill the DataEnd record's ``data_section_crc`` of a finished .mcap (CRC of every byte before it)."""
    with mcap_path.open("r+b") as stream:
        stream.seek(-_FOOTER_LENGTH, 2)
        (summary_start,) = struct.unpack_from("<Q", stream.read(_FOOTER_LENGTH), 9)
        data_end = (summary_start or stream.seek(0, 2) - _FOOTER_LENGTH) - _DATA_END_LENGTH
        stream.seek(data_end)
        if stream.read(9) != b"\x0f" + struct.pack("<Q", 4):
            return  # not the layout rosbags writes: leave the CRC 0 ("not computed")
        stream.seek(0)
        crc, left = 0, data_end
        while left:
            block = stream.read(min(left, 2**20))
            crc, left = zlib.crc32(block, crc), left - len(block)
        stream.seek(data_end + 9)
        stream.write(struct.pack("<I", crc))

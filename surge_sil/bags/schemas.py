"""The ros2msg schemas of message types, and whether a type carries a stamp the CDR codecs can read.

Schemas come from rosbags' Jazzy typestore, so a bag's schema text and RIHS01 hash are exactly what
``ros2 bag`` writes. Building that store costs ~0.2 s of CPU (every distribution's module since Dashing),
on the recorder's start path, for the same few types run after run: a type's schema is therefore kept in
the package's disk cache (core.disk_cache) under the type's name and the installed rosbags' typesys
files (name, size, modification time), and a hit never builds the store. Stamps are read from the
serialized payload without deserializing it: in every stamped type the bench records, the first field
is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``, so ``sec`` (int32) and ``nanosec`` (uint32)
sit right after the 4-byte CDR encapsulation header.
"""

from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path

import rosbags.typesys
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from surge_sil.bags.errors import UnknownMessageTypeError
from surge_sil.core.disk_cache import cache_dir, read_entry, write_entry
from surge_sil.interface.topics import HEADER, TIME, TWIST_STAMPED

__all__ = ["SCHEMA_FORMAT", "is_stamped", "message_definition", "typestore"]

#: Sub-directory of the stored schemas in the package's disk cache (a new format gets a new one).
SCHEMA_FORMAT = "schemas-v1"


@cache
def typestore() -> Typestore:
    """Jazzy typestore (all standard message packages), built once per process."""
    return get_typestore(Stores.ROS2_JAZZY)


def _require_known(msgtype: str) -> None:
    if msgtype not in typestore().fielddefs:
        raise UnknownMessageTypeError(
            f"message type '{msgtype}' is not in the ROS 2 Jazzy typestore; "
            f"use a standard type such as {TWIST_STAMPED}"
        )


def message_definition(msgtype: str) -> tuple[str, str]:
    """Concatenated ros2msg definition (the MCAP schema text) and RIHS01 type hash of ``msgtype``."""
    text, rihs01, _ = _schema(msgtype)
    return text, rihs01


def is_stamped(msgtype: str) -> bool:
    """Whether ``msgtype`` starts with a Header or Time, so ``cdr_stamp_ns`` can read its stamp."""
    return _schema(msgtype)[2]


@cache
def _schema(msgtype: str) -> tuple[str, str, bool]:
    """(schema text, RIHS01 hash, stamped) of ``msgtype``: as stored by an earlier process, else computed."""
    directory = cache_dir(SCHEMA_FORMAT)
    key = hashlib.sha256(f"{SCHEMA_FORMAT}\n{_typesys_identity()}\n{msgtype}".encode()).hexdigest()
    path = directory / f"{key}.json" if directory is not None else None
    entry = read_entry(path, key) if path is not None else None
    if entry is not None:
        try:
            stored = json.loads(entry[1])
            if isinstance(stored, list) and [type(v) for v in stored] == [str, str, bool]:
                return stored[0], stored[1], stored[2]
        except ValueError:
            pass
    _require_known(msgtype)
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    _, fields = typestore().fielddefs[msgtype]
    stamped = bool(fields) and fields[0][1][1] in (HEADER, TIME)
    schema = (text, typestore().hash_rihs01(msgtype), stamped)
    if path is not None:
        write_entry(path, key, json.dumps(schema).encode(), {"msgtype": msgtype})
    return schema


@cache
def _typesys_identity() -> str:
    """The installed rosbags typesys the schemas come from: its files' names, sizes and modification times."""
    package = Path(rosbags.typesys.__file__).parent
    parts = []
    for path in sorted([*package.glob("*.py"), *package.glob("stores/*.py")]):
        try:
            status = path.stat()
        except OSError:
            continue
        parts.append(f"{path.relative_to(package)} {status.st_size} {status.st_mtime_ns}")
    return "\n".join(parts)

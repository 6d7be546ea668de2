"""Write real rosbag2 MCAP bags of surge signals from arrays (offline results, tests, benchmarks).

Payloads are CDR made by the ``rosbags`` serializer once per type (a template) and then stamped and
filled in with numpy, so a one-hour 200 Hz bag is built in seconds; messages go through the project's
``BagWriter`` interleaved in time order, as the recorder writes them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from surge_sil.bags.schemas import typestore
from surge_sil.bags.writer import BagWriter
from surge_sil.interface import (
    CLOCK,
    DEFAULT_FIELDS,
    FIXED_LAYOUTS,
    FRAME_ID,
    NS_PER_S,
    TOPIC_CLOCK,
    TOPIC_TYPES,
)

__all__ = ["payloads", "write_signal_bag"]


def _template(msgtype: str, frame_id: str) -> bytes:
    store = typestore()
    types = store.types

    def build(name: str):
        cls = types[name]
        kwargs = {}
        for field_name, (kind, detail) in store.fielddefs[name][1]:
            if kind == 2:  # nested message
                kwargs[field_name] = build(detail)
            elif kind == 1 and detail[0] == "string":
                kwargs[field_name] = frame_id if field_name == "frame_id" else ""
            elif kind == 1:
                kwargs[field_name] = 0 if detail[0] not in ("float32", "float64") else 0.0
            else:
                kwargs[field_name] = np.zeros(detail[1], dtype=np.float64) if kind == 3 else []
        return cls(**kwargs)

    return store.serialize_cdr(build(msgtype), msgtype)


def _value_offset(msgtype: str, frame_id: str) -> int | None:
    layout = FIXED_LAYOUTS.get((msgtype, DEFAULT_FIELDS.get(msgtype, "")))
    if layout is None:
        return None
    strings, offset = layout
    if strings < 0:
        return 4
    position = 8
    for index in range(strings):
        position = (position + 3) & ~3
        position += 4 + (len(frame_id) + 1 if index == 0 else 1)
    return 4 + ((position + 7) & ~7) + offset


def payloads(
    msgtype: str, stamps_ns: np.ndarray, values: np.ndarray | None, frame_id: str = FRAME_ID
) -> np.ndarray:
    """(N, size) uint8 array: row k is the CDR of ``msgtype`` at ``stamps_ns[k]`` holding ``values[k]``."""
    template = np.frombuffer(_template(msgtype, frame_id), dtype=np.uint8)
    rows = np.tile(template, (len(stamps_ns), 1))
    seconds, nanoseconds = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS_PER_S)
    rows[:, 4:8] = seconds.astype("<i4").view(np.uint8).reshape(-1, 4)
    rows[:, 8:12] = nanoseconds.astype("<u4").view(np.uint8).reshape(-1, 4)
    offset = _value_offset(msgtype, frame_id)
    if values is not None and offset is not None:
        rows[:, offset : offset + 8] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(-1, 8)
    return rows


def write_signal_bag(
    path: Path | str,
    stamps_ns: np.ndarray,
    signals: Mapping[str, np.ndarray],
    *,
    custom_data: Mapping[str, str] | None = None,
    clock: bool = True,
    compression: str = "zstd",
) -> Path:
    """Write ``signals`` (topic -> values on the shared grid ``stamps_ns``) as a bag; /clock too if asked."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    topics = {topic: TOPIC_TYPES[topic] for topic in signals}
    rows = {topic: payloads(msgtype, stamps_ns, signals[topic]) for topic, msgtype in topics.items()}
    if clock:
        topics[TOPIC_CLOCK] = CLOCK
        rows[TOPIC_CLOCK] = payloads(CLOCK, stamps_ns, None)
    with BagWriter(path, custom_data=custom_data, compression=compression, chunk_messages=1000) as writer:
        connections = [(writer.add_topic(topic, msgtype), rows[topic]) for topic, msgtype in topics.items()]
        for index, stamp in enumerate(stamps_ns.tolist()):
            for connection, table in connections:
                writer.write(connection, stamp, table[index].tobytes())
    return Path(path)

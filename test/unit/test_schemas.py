"""Bag schemas from the disk cache: exactly the Jazzy typestore's, and no typestore built on a hit.

A damaged or foreign entry never changes a schema; an unknown type is refused as before.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from surge_sil.bags import schemas
from surge_sil.bags.errors import UnknownMessageTypeError
from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE
from surge_sil.interface import TOPIC_TYPES

BENCH_TYPES = sorted(set(TOPIC_TYPES.values()))
JAZZY_STORE = "rosbags.typesys.stores.ros2_jazzy"
PROBE = (
    "import json, sys\n"
    "from surge_sil.bags.schemas import is_stamped, message_definition\n"
    "types = json.loads(sys.argv[1])\n"
    "schemas = {t: [*message_definition(t), is_stamped(t)] for t in types}\n"
    f"print(json.dumps([schemas, {JAZZY_STORE!r} in sys.modules]))\n"
)


def expected() -> dict[str, list]:
    """What the Jazzy typestore says of each bench type (built here, in this process)."""
    store = schemas.typestore()
    table = {}
    for msgtype in BENCH_TYPES:
        _, fields = store.fielddefs[msgtype]
        stamped = fields[0][1][1] in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")
        table[msgtype] = [
            store.generate_msgdef(msgtype, ros_version=2)[0],
            store.hash_rihs01(msgtype),
            stamped,
        ]
    return table


def probe(cache: Path | str) -> tuple[dict[str, list], bool]:
    """The schemas a fresh process finds, and whether it built the Jazzy typestore to find them."""
    env = {**os.environ, CACHE_DIR_VARIABLE: str(cache)}
    result = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(BENCH_TYPES)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    found, built = json.loads(result.stdout)
    return found, built


def test_a_process_with_a_warm_cache_gets_the_typestores_schemas_without_building_it(tmp_path: Path) -> None:
    cold, built_cold = probe(tmp_path)
    warm, built_warm = probe(tmp_path)
    assert cold == warm == expected()
    assert built_cold and not built_warm
    assert len(list((tmp_path / schemas.SCHEMA_FORMAT).glob("*.json"))) == len(BENCH_TYPES)
    off, built_off = probe("")  # switched off: computed every time
    assert off == expected() and built_off


@pytest.mark.parametrize("damage", ["checksum", "other key", "not a schema", "fifo"])
def test_a_damaged_or_foreign_entry_is_a_miss(tmp_path: Path, damage: str) -> None:
    probe(tmp_path)
    for path in (tmp_path / schemas.SCHEMA_FORMAT).glob("*.json"):
        header, _, body = path.read_bytes().partition(b"\n")
        if damage == "checksum":
            path.write_bytes(header + b"\n" + body.replace(b"std_msgs", b"std_msgz"))
        elif damage == "other key":
            path.write_bytes(header.replace(path.stem.encode(), b"0" * 64) + b"\n" + body)
        elif damage == "not a schema":
            fields = json.loads(header)
            forged = json.dumps(["text", "RIHS01_00", "yes"]).encode()
            fields["sha256"] = hashlib.sha256(forged).hexdigest()
            path.write_bytes(json.dumps(fields).encode() + b"\n" + forged)
        else:
            path.unlink()
            os.mkfifo(path)  # would block a plain read forever
    found, built = probe(tmp_path)
    assert found == expected() and built


def test_an_unknown_type_is_refused_with_the_cache_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(CACHE_DIR_VARIABLE, str(tmp_path))
    with pytest.raises(UnknownMessageTypeError, match="not in the ROS 2 Jazzy typestore"):
        schemas.message_definition("my_msgs/msg/Unknown")
    assert not (tmp_path / schemas.SCHEMA_FORMAT).exists() or not any(
        (tmp_path / schemas.SCHEMA_FORMAT).iterdir()
    )

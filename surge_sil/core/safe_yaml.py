"""Untrusted YAML in bounded time and memory: regular files only, a size cap, no aliases, a depth limit.

The one home of these bounds for every YAML the package reads: parameter and campaign files
(``core.config``, through ``load_parameter_yaml``, which types values as rcl does for a node) and bag
metadata (``bags.integrity``). ``open_regular`` refuses FIFOs, devices and
directories before a read can block; ``load_yaml`` refuses aliases (a 1 KB alias bomb expands to
gigabytes once built; rcl's parameter-file parser refuses aliases too) and deep nesting from the libyaml
event stream, before anything is constructed. Without aliases a document's tree is never larger than its
text, so the size cap bounds everything after it.
"""

from __future__ import annotations

import math
import os
import re
import stat
import sys
from decimal import Decimal
from pathlib import Path
from typing import Any, BinaryIO

import yaml

__all__ = [
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "FileTooLargeError",
    "NotRegularFileError",
    "decode_text",
    "dump_parameter_yaml",
    "load_parameter_yaml",
    "load_yaml",
    "open_regular",
    "read_regular",
]

#: The package's parameter files and bag metadata are a few KB; anything this large is not one of them.
MAX_YAML_BYTES = 4 * 2**20
MAX_YAML_DEPTH = 32  # parameter files nest 6 levels (/**.ros__parameters.scenarios.X.wave.K), metadata.yaml 5

_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present: 10-30x faster
_OPEN = (yaml.SequenceStartEvent, yaml.MappingStartEvent)
_CLOSE = (yaml.SequenceEndEvent, yaml.MappingEndEvent)


class _ParameterLoader(_SAFE_LOADER):  # type: ignore[misc, valid-type]
    """YAML whose plain scalars are typed as rcl types a parameter file's, so a node and we read one value.

    PyYAML follows YAML 1.1: ``1e9`` is a string there, ``1_000``, ``1:30`` and ``0b101`` integers and
    ``~`` null; rcl reads 1e9 as a double and the other four as strings. rcl's rules
    (rcl_yaml_param_parser ``get_value``): the bool words, then what ``strtol(value, 0)`` reads whole
    (decimal, 0x hex, 0 octal; outside int64 it tries a float), then what ``strtod`` reads whole without
    overflow (also ``nan``, ``inf``, hex floats) and the ``.nan``/``.inf`` forms, else a string. A key is
    a name, never typed (``on:`` is the key "on").
    """

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        """The mapping with its keys as written: rcl reads every key as a name."""
        if not isinstance(node, yaml.MappingNode):
            raise yaml.constructor.ConstructorError(None, None, "expected a mapping", node.start_mark)
        mapping: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(
                    None, None, "a mapping key must be a name", key_node.start_mark
                )
            mapping[key_node.value] = self.construct_object(value_node, deep=deep)
        return mapping


_TRUE = frozenset("y Y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("n N no No NO false False FALSE off Off OFF".split())
_BOOL_TAG, _INT_TAG, _FLOAT_TAG = (f"tag:yaml.org,2002:{kind}" for kind in ("bool", "int", "float"))
_INT = re.compile(r"[-+]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z")
_SPECIAL_FLOAT = re.compile(r"(?:[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))\Z")
_FLOAT = re.compile(
    r"[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
    r"|0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][-+]?[0-9]+)?"
    r"|(?i:inf(?:inity)?|nan(?:\([0-9a-z_]*\))?))\Z"
)


def _strtod(text: str) -> float | str:
    """The double ``strtod`` reads from ``text`` (matched by ``_FLOAT``), or ``text`` where it overflows."""
    body = text.lstrip("+-")
    if body[:2] in ("0x", "0X"):
        value = float.fromhex(text)
    elif body.lower().startswith("nan"):
        value = math.nan
    else:
        value = float(text)
    if math.isinf(value) and "inf" not in body.lower():
        return text  # out of range: strtod sets ERANGE, so rcl keeps the string
    if abs(value) < sys.float_info.min and _underflows(text, value):
        return text  # an inexact result below the normal doubles: ERANGE as well
    return value


def _underflows(text: str, value: float) -> bool:
    """Whether ``value`` (zero or a subnormal double, read from ``text``) differs from what ``text`` says."""
    if text.lstrip("+-")[:2] in ("0x", "0X"):
        return value == 0 and any(digit not in "0xX.+-" for digit in text.lower().split("p")[0])
    return Decimal(text) != Decimal(value)  # exact both, and cheap for any exponent (1e-99999999)


def _construct_bool(loader: yaml.BaseLoader, node: yaml.ScalarNode) -> bool:
    return node.value in _TRUE


def _construct_int(loader: yaml.BaseLoader, node: yaml.ScalarNode) -> int | float | str:
    text = node.value
    sign, body = (-1, text[1:]) if text[0] == "-" else (1, text.lstrip("+"))
    hexadecimal = body[:2] in ("0x", "0X")
    if len((body[2:] if hexadecimal else body).lstrip("0")) > 22:  # past int64 in any base: strtol
        return _strtod(text)  # overflows, then strtod decides (and int() never sees a huge string)
    base = 16 if hexadecimal else 8 if body[:1] == "0" and len(body) > 1 else 10
    value = sign * int(body, base)
    return value if -(2**63) <= value < 2**63 else _strtod(text)


def _construct_float(loader: yaml.BaseLoader, node: yaml.ScalarNode) -> float | str:
    text = node.value
    if not _SPECIAL_FLOAT.match(text):
        return _strtod(text)
    if text.lower().endswith("nan"):
        return math.nan
    return -math.inf if text.startswith("-") else math.inf


_ParameterLoader.yaml_implicit_resolvers = {}
_ParameterLoader.add_implicit_resolver("tag:yaml.org,2002:null", re.compile(r"\Z"), [""])
_ParameterLoader.add_implicit_resolver(_BOOL_TAG, re.compile(f"(?:{'|'.join(_TRUE | _FALSE)})\\Z"), None)
_ParameterLoader.add_implicit_resolver(_INT_TAG, _INT, None)
_ParameterLoader.add_implicit_resolver(
    _FLOAT_TAG, re.compile(f"{_SPECIAL_FLOAT.pattern}|{_FLOAT.pattern}"), None
)
_ParameterLoader.add_constructor(_BOOL_TAG, _construct_bool)
_ParameterLoader.add_constructor(_INT_TAG, _construct_int)
_ParameterLoader.add_constructor(_FLOAT_TAG, _construct_float)


class _ParameterDumper(yaml.SafeDumper):
    """Writes parameter files that rcl reads back as written: strings rcl would type are quoted.

    The emitter quotes a string its resolvers would read as something else; with rcl's resolvers that is
    ``y``, ``1e5``, ``nan`` or ``08`` too, which PyYAML's own would have left plain.
    """


_ParameterDumper.yaml_implicit_resolvers = _ParameterLoader.yaml_implicit_resolvers


class NotRegularFileError(ValueError):
    """A FIFO, device, directory or socket: reading it could block or never end."""

    def __init__(self, kind: str) -> None:
        super().__init__(f"is {kind}, not a regular file")
        self.kind = kind


class FileTooLargeError(ValueError):
    """A file larger than the caller's limit (refused from its size, before it is read)."""

    def __init__(self, size: int, limit: int) -> None:
        super().__init__(f"{size} bytes is too large (limit {limit})")
        self.size = size
        self.limit = limit


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: Path | str) -> tuple[BinaryIO, int]:
    """Open ``path`` for reading if it is a regular file (never blocks on a FIFO); returns (file, size).

    Raises OSError when it cannot be opened, NotRegularFileError when it is not a regular file.
    """
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            raise NotRegularFileError(_kind(status.st_mode))
        os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "rb"), status.st_size
    except BaseException:
        os.close(descriptor)
        raise


def read_regular(path: Path | str, limit: int = MAX_YAML_BYTES) -> bytes:
    """The whole of a regular file of at most ``limit`` bytes.

    Raises OSError, NotRegularFileError (a FIFO, a device) or FileTooLargeError, all before reading a byte.
    """
    stream, size = open_regular(path)
    with stream:
        if size > limit:
            raise FileTooLargeError(size, limit)
        return stream.read(limit + 1)[:limit]  # a file that grew since fstat is cut at the limit


def _check_events(text: str) -> None:
    """Refuse aliases and deep nesting from the event stream, before anything is constructed."""
    depth = 0
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            raise yaml.YAMLError(f"alias '*{event.anchor}' refused: YAML aliases are not supported")
        if isinstance(event, _OPEN):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise yaml.YAMLError(f"nested deeper than {MAX_YAML_DEPTH} levels: refused")
        elif isinstance(event, _CLOSE):
            depth -= 1


def decode_text(data: bytes) -> str:
    """``data`` as UTF-8 text (what YAML and ROS 2 parameter files are); a YAMLError saying where not."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise yaml.YAMLError(f"not UTF-8 text: {error.reason} at byte {error.start}") from None


def load_yaml(text: str | bytes) -> Any:
    """``yaml.safe_load`` in bounded time and memory (UTF-8 bytes or text); every refusal is a YAMLError."""
    return _load(text, _SAFE_LOADER)


def load_parameter_yaml(text: str | bytes) -> Any:
    """``load_yaml`` of a ROS 2 parameter file, its plain scalars typed as rcl types them for a node."""
    return _load(text, _ParameterLoader)


def dump_parameter_yaml(document: Any, *, sort_keys: bool = True) -> str:
    """``yaml.safe_dump`` of a parameter file that a node (rcl) and ``load_parameter_yaml`` read as given."""
    return yaml.dump(document, Dumper=_ParameterDumper, sort_keys=sort_keys)


def _load(text: str | bytes, loader: type) -> Any:
    if len(text) > MAX_YAML_BYTES:
        raise yaml.YAMLError(f"{len(text)} bytes of YAML is too large (limit {MAX_YAML_BYTES})")
    text = decode_text(text) if isinstance(text, bytes) else text
    try:
        _check_events(text)
        return yaml.load(text, Loader=loader)  # noqa: S506 - safe loaders only
    except ValueError as error:  # an integer of more than sys.get_int_max_str_digits() digits
        raise yaml.YAMLError(str(error).splitlines()[0]) from None

"""Errors of writing and reading rosbag2 bags; all are ``SurgeSilError``, printed by the CLI in one line."""

from __future__ import annotations

from surge_sil.errors import ExitCode, OutputExistsError, SurgeSilError

__all__ = [
    "BagError",
    "BagExistsError",
    "BagWriteError",
    "CorruptBagError",
    "EmptyBagError",
    "MissingTopicError",
    "NotABagError",
    "UnknownMessageTypeError",
]


class BagError(SurgeSilError):
    """A bag cannot be written or read as asked."""


class BagExistsError(BagError, OutputExistsError):
    """The bag directory exists already; bags are never overwritten, so earlier runs are not lost."""

    exit_code = ExitCode.OUTPUT_EXISTS

    def __init__(self, path: str, message: str | None = None) -> None:
        super().__init__(
            message or f"bag '{path}' exists already; refusing to overwrite it (choose another --bag path)"
        )
        self.path = path


class UnknownMessageTypeError(BagError):
    """A topic's message type is not known: no ros2msg schema to write, or no message class installed."""


class BagWriteError(BagError):
    """The bag writer was used out of order (not open, unknown topic) or its storage failed."""


class NotABagError(BagError):
    """The path is neither a rosbag2 directory nor an MCAP file (or not a regular file at all)."""

    exit_code = ExitCode.NOT_A_BAG


class EmptyBagError(BagError):
    """The bag holds no messages (or none on the topic asked for)."""

    exit_code = ExitCode.EMPTY


class MissingTopicError(BagError):
    """A topic or field the analysis needs is not in the bag; the message lists what the bag has."""

    exit_code = ExitCode.MISSING_TOPIC


class CorruptBagError(BagError):
    """A checksum, size or record of the bag does not hold; the message names the file and the offset."""

    exit_code = ExitCode.CORRUPT_BAG

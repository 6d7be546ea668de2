"""Errors of writing and reading rosbag2 bags; all are ``SurgeSilError``, printed by the CLI in one line."""

from __future__ import annotations

from surge_sil.core.errors import SurgeSilError


class BagError(SurgeSilError):
    """A bag cannot be written or read as asked."""


class BagExistsError(BagError):
    """The bag directory exists already; bags are never overwritten, so earlier runs are not lost."""

    def __init__(self, path: str) -> None:
        super().__init__(f"bag '{path}' exists already; refusing to overwrite it (choose another --bag path)")
        self.path = path


class UnknownMessageTypeError(BagError):
    """A topic's message type is not known, so its ros2msg schema cannot be written."""


class BagWriteError(BagError):
    """The bag writer was used out of order (not open, unknown topic) or its storage failed."""

"""Reading a campaign's input files: regular files only, of bounded size, so a FIFO or /dev/zero never hangs.

Campaign files, parameter files and a --baseline's campaign.json all come through ``read_text``; every
refusal is a CampaignError naming the file and why, raised before any run starts.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from surge_sil.bags.integrity import file_kind
from surge_sil.campaign.model import CampaignError

__all__ = ["MAX_INPUT_BYTES", "read_text"]

#: Campaign and parameter files are a few KB; anything this large is not one.
MAX_INPUT_BYTES = 4 * 2**20


def read_text(path: Path, what: str, limit: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path`` of at most ``limit`` bytes (``what``: the file's role)."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO's open never blocks
    except OSError as error:
        raise CampaignError(f"{path}: cannot read the {what} ({error.strerror or error})") from None
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise CampaignError(f"{path}: the {what} is {file_kind(mode)}, not a regular file")
        with open(descriptor, "rb", closefd=False) as stream:
            data = stream.read(limit + 1)
    except OSError as error:
        raise CampaignError(f"{path}: cannot read the {what} ({error.strerror or error})") from None
    finally:
        os.close(descriptor)
    if len(data) > limit:
        raise CampaignError(f"{path}: the {what} is larger than {limit} bytes: refused")
    try:
        return data.decode()
    except UnicodeDecodeError as error:
        raise CampaignError(f"{path}: the {what} is not UTF-8 text (byte {error.start})") from None

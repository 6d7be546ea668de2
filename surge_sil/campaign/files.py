"""Reading a --baseline's campaign.json: a regular file of bounded size, so a FIFO or /dev/zero never hangs.

The checks are core.safe_yaml's (the one home of them); a refusal here is a CampaignError naming the file
and why, raised before any run starts. Campaign and parameter files come through core.config's readers.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from surge_sil.campaign.model import CampaignError
from surge_sil.core.safe_yaml import FileTooLargeError, NotRegularFileError, decode_text, read_regular

__all__ = ["read_text"]


def read_text(path: Path, what: str, limit: int) -> str:
    """The UTF-8 text of the regular file ``path`` of at most ``limit`` bytes (``what``: the file's role)."""
    try:
        return decode_text(read_regular(path, limit))
    except OSError as error:
        raise CampaignError(f"{path}: cannot read the {what} ({error.strerror or error})") from None
    except (NotRegularFileError, FileTooLargeError, yaml.YAMLError) as error:
        raise CampaignError(f"{path}: the {what} {error}") from None

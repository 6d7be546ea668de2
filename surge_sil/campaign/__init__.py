"""SIL campaigns: a matrix of scenarios × controllers × seeds through the real node graph, gated for CI.

The logic only (no printing): ``surge-sil campaign`` (surge_sil/cli/campaign.py) and
``surge_sil.testing`` are its two faces.
"""

from surge_sil.campaign.driver import CampaignOutcome, run_campaign
from surge_sil.campaign.gates import Failure
from surge_sil.campaign.matrix import load_campaign_file, parse_entries, parse_seeds, parse_tolerances
from surge_sil.campaign.model import CampaignError, Entry, Plan, RunKey, RunResult

__all__ = [
    "CampaignError",
    "CampaignOutcome",
    "Entry",
    "Failure",
    "Plan",
    "RunKey",
    "RunResult",
    "load_campaign_file",
    "parse_entries",
    "parse_seeds",
    "parse_tolerances",
    "run_campaign",
]

"""What a campaign is made of: the controllers under test, the run matrix, one run's job and its result."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from surge_sil.core.errors import SurgeSilError
from surge_sil.errors import ExitCode
from surge_sil.graph.launcher import CONNECT_TIMEOUT_S, STEP_TIMEOUT_S

__all__ = ["CampaignError", "Entry", "ForeignOutError", "Plan", "RunJob", "RunKey", "RunResult"]

#: Run statuses: ``ok``; ``failed`` (every attempt failed); ``interrupted`` (Ctrl-C); ``skipped`` (never ran).
STATUSES = ("ok", "failed", "interrupted", "skipped")
#: Job fields that do not change the bag (a composed or paced run writes the same bag; timeouts only fail it).
_NOT_DECISIVE = (
    "retries",
    "run_timeout",
    "compose",
    "cpu_affinity",
    "real_time_factor",
    "step_timeout",
    "connect_timeout",
)


class CampaignError(SurgeSilError):
    """Bad campaign input: an unknown name, a malformed gate or file, an --out of another campaign."""

    exit_code = ExitCode.USAGE


class ForeignOutError(CampaignError):
    """An existing, non-empty --out that is not a campaign's output: refused, nothing in it touched."""

    exit_code = ExitCode.OUTPUT_EXISTS


@dataclass(frozen=True)
class Entry:
    """One controller under test: its label in the matrix, the preset its node runs, its own overrides.

    ``command``: an external controller executable started in place of ``controller_node`` with the same
    ``--ros-args`` (a user's own node); ``preset`` is then the preset it is handed and the bag records.
    ``determinism`` None: checked against ``simulate --mode sampled`` for lockstep runs of our own node.
    """

    label: str
    preset: str
    params_files: tuple[Path, ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    command: tuple[str, ...] = ()
    determinism: bool | None = None


@dataclass(frozen=True, order=True)
class RunKey:
    """One cell of the matrix; its name ``scenario/controller/seed<k>`` is the junit test case's."""

    scenario: str
    label: str
    seed: int

    @property
    def name(self) -> str:
        """``scenario/controller/seed<k>``."""
        return f"{self.scenario}/{self.label}/seed{self.seed}"

    def bag(self, out: Path) -> Path:
        """The run's bag directory under ``out``."""
        return out / self.scenario / self.label / f"seed{self.seed}"


@dataclass(frozen=True)
class Plan:
    """A whole campaign: the matrix, how each run goes, the gates, and how to schedule it."""

    entries: tuple[Entry, ...]
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    out: Path
    mode: str = "lockstep"
    compose: bool = False
    duration: float | None = None
    discretization: str = "tustin"
    real_time_factor: float = 0.0
    step_timeout: float = STEP_TIMEOUT_S
    connect_timeout: float = CONNECT_TIMEOUT_S
    cpu_affinity: str = "auto"
    config_dir: Path | None = None
    params_files: tuple[Path, ...] = ()
    require: tuple[str, ...] = ()
    baseline: Path | None = None
    tolerances: tuple[tuple[str, float], ...] = ()
    default_tolerance: float = 0.02
    retries: int = 1
    run_timeout: float | None = None
    jobs: int = 1
    scheduler: str | None = None
    domains: str | None = None

    def keys(self) -> list[RunKey]:
        """Every run, in matrix order (scenario, controller, seed)."""
        return [RunKey(s, e.label, seed) for s in self.scenarios for e in self.entries for seed in self.seeds]


@dataclass(frozen=True)
class RunJob:
    """Everything a process needs to run one cell, with no file of this machine assumed (Dask-safe).

    ``files`` are (name, text) of every parameter file in load order, the first ``base_files`` of them the
    plant/scenarios/controllers files; a worker writes them out and loads them as ``surge-sil run`` would.
    """

    key: RunKey
    preset: str
    files: tuple[tuple[str, str], ...]
    base_files: int
    samples: int
    mode: str = "lockstep"
    compose: bool = False
    duration: float | None = None
    discretization: str = "tustin"
    real_time_factor: float = 0.0
    step_timeout: float = STEP_TIMEOUT_S
    connect_timeout: float = CONNECT_TIMEOUT_S
    cpu_affinity: str = "auto"
    command: tuple[str, ...] = ()
    determinism: bool = True
    retries: int = 1
    run_timeout: float = 600.0

    @property
    def fingerprint(self) -> str:
        """Hash of what determines the run's bag (resuming refuses an --out whose runs differ)."""
        decisive = {k: v for k, v in asdict(self).items() if k not in _NOT_DECISIVE}
        return hashlib.sha256(json.dumps(decisive, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (for the run subprocess)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunJob:
        """Inverse of ``to_json``."""
        data = dict(data)
        data["key"] = RunKey(**data["key"])
        data["files"] = tuple(tuple(pair) for pair in data["files"])
        data["command"] = tuple(data["command"])
        return cls(**data)


@dataclass
class RunResult:
    """How one run ended: its status, metrics (from the bag), determinism check and every attempt's story."""

    key: RunKey
    status: str
    metrics: dict[str, float] = field(default_factory=dict)
    determinism: dict[str, Any] = field(default_factory=dict)
    attempts: list[str] = field(default_factory=list)  # one line per failed attempt
    wall_s: float = 0.0
    domain: int | None = None
    placement: str = ""
    fingerprint: str = ""
    resumed: bool = False

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (the run's record beside its bag)."""
        data = asdict(self)
        data["key"] = asdict(self.key)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunResult:
        """Inverse of ``to_json``."""
        data = dict(data)
        data["key"] = RunKey(**data["key"])
        return cls(**data)

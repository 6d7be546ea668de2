"""The plant's run report: the one schema the plant writes and the launcher reads (JSON, no rclpy).

The plant replaces ``report_file`` whole (write to ``<name>.partial``, then rename), first with status
"running" at t = 0, then with its summary when the run is over; a reader sees either, never a mix.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = ["LATENCY_UNMEASURED", "REPORT_STATUSES", "PlantReport"]

#: "running" from t = 0; "ok" or "failed" once the plant is done.
REPORT_STATUSES = ("running", "ok", "failed")
#: Why a real-time run has no sensor-to-command latency (``latency_us`` None): it is measured only on
#: commands stamped with the sample time they answer.
LATENCY_UNMEASURED = "no command carried the stamp of a sample it answers"


@dataclass(frozen=True)
class PlantReport:
    """Status and summary of the plant's run; the real-time statistics only in real time."""

    status: str
    mode: str
    samples: int
    reason: str = ""
    published: int = 0
    wall_s: float = 0.0
    steps_per_s: float = 0.0
    stale_messages: int = 0
    cpus: list[int] = field(default_factory=list)
    period_us: dict[str, float] | None = None
    jitter_us: dict[str, float] | None = None
    latency_us: dict[str, float] | None = None
    late_steps: int | None = None
    off_grid_commands: int | None = None  # real time: commands whose stamp is no sample of the run
    #: CLOCK_MONOTONIC [s] at t = 0 (system-wide on Linux: other processes measure start-up against it).
    t0_monotonic_s: float | None = None
    #: What the plant ran with: in real time its process's scheduling (SCHED_FIFO or the OS's, a phrase), in
    #: lockstep its main thread's policy at the end (SCHED_BATCH from t = 0 under ``surge-sil run``).
    scheduling: str | None = None

    @classmethod
    def running(cls, mode: str, samples: int, t0_monotonic_s: float | None = None) -> PlantReport:
        """The report of a run that has just started (t = 0)."""
        return cls(status="running", mode=mode, samples=samples, t0_monotonic_s=t0_monotonic_s)

    def to_json(self) -> str:
        """JSON text with the fields that are set (real-time statistics left out when absent)."""
        if self.status == "running":
            data: dict[str, Any] = {"status": self.status, "mode": self.mode, "samples": self.samples}
            if self.t0_monotonic_s is not None:
                data["t0_monotonic_s"] = self.t0_monotonic_s
        else:
            data = {k: v for k, v in asdict(self).items() if v is not None}
        return json.dumps(data, indent=2)

    @classmethod
    def from_json(cls, text: str) -> PlantReport:
        """Parse a report; ValueError when it is not one."""
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("status") not in REPORT_STATUSES:
            raise ValueError("not a plant report")
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def as_dict(self) -> dict[str, Any]:
        """The report as a plain dict (what ``surge-sil run --format json`` prints)."""
        return json.loads(self.to_json())

    def write(self, path: Path | str) -> None:
        """Replace ``path`` whole or not at all: a reader may read it while the plant runs."""
        path = Path(path)
        partial = path.with_name(path.name + ".partial")
        partial.write_text(self.to_json())
        partial.replace(path)

    @classmethod
    def read(cls, path: Path | str) -> PlantReport | None:
        """The report in ``path``; None when there is none (yet) or it is unreadable."""
        try:
            return cls.from_json(Path(path).read_text())
        except (OSError, ValueError, TypeError):
            return None

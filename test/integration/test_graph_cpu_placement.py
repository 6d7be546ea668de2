"""CPU placement of a multi-process lockstep run: from t = 0 the loop's nodes share one CPU.

The other nodes get the remaining CPUs. The plant reports the CPUs its main thread may run on at the end
of the run, so the placement is seen from inside a real node process; with ``off``, and in real time,
the nodes keep every CPU the launcher has.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from surge_sil.core.config import default_config_files, load_config
from surge_sil.graph.launcher import RunSpec, run

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="placement needs two or more CPUs"),
]


def _short_run(tmp_path: Path, cpu_affinity: str, mode: str = "lockstep"):
    files = default_config_files()
    spec = RunSpec(
        config=load_config(files, validate_controllers=False),
        config_files=files,
        scenario="noise_wave",
        controller="pid_woa",
        bag=tmp_path / "bag",
        duration=1.0,
        cpu_affinity=cpu_affinity,
        mode=mode,
    )
    return run(spec)


@pytest.mark.timeout(90)
def test_auto_puts_the_plant_alone_on_the_highest_cpu_once_the_run_starts(tmp_path: Path) -> None:
    allowed = os.sched_getaffinity(0)
    outcome = _short_run(tmp_path, "auto")
    assert outcome.plant_report["status"] == "ok" and outcome.plant_report["published"] == 201
    assert outcome.plant_report["cpus"] == [max(allowed)]
    others = ",".join(str(cpu) for cpu in sorted(allowed - {max(allowed)}))
    assert outcome.placement == f"loop on CPU {max(allowed)}, other nodes on CPU {others}"


@pytest.mark.timeout(90)
@pytest.mark.parametrize(
    ("cpu_affinity", "mode", "placement"),
    [("off", "lockstep", "CPU placement off"), ("auto", "realtime", "real time: CPUs left to the OS")],
)
def test_off_and_real_time_leave_every_cpu_to_the_nodes(
    tmp_path: Path, cpu_affinity: str, mode: str, placement: str
) -> None:
    outcome = _short_run(tmp_path, cpu_affinity, mode)
    assert outcome.plant_report["status"] == "ok"
    assert outcome.plant_report["cpus"] == sorted(os.sched_getaffinity(0))
    assert outcome.placement == placement

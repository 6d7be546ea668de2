r"""Campaigns from a user's own tests: a small API and a pytest fixture for a ROS 2 package's ``test/``.

In the package's ``test/conftest.py``: ``pytest_plugins = ["surge_sil.testing"]``; then a test asks for
the ``surge_sil_campaign`` fixture and calls it::

    def test_my_controller_holds_the_line(surge_sil_campaign):
        mine = external_controller("my_pi", ros_executable("my_pkg", "pi_controller"))
        outcome = surge_sil_campaign(controllers=[mine, "pid_woa"], seeds=range(3), duration=10.0,
                                     require=["overshoot_pct<=10"])
        assert outcome.passed, "\\n".join(f.line() for f in outcome.failures)

``colcon test`` runs it with the workspace sourced and collects pytest's junit as usual; the campaign's
own junit.xml and report.html are in ``outcome.plan.out``. Runs claim ROS domains as ``surge-sil campaign``
does (default 40-99, or $SURGE_SIL_CAMPAIGN_DOMAINS), so tests side by side never share one.

An external controller is started in place of ``controller_node`` with the run's ``--ros-args`` (the
package's parameter files and a run.yaml whose ``/controller_node`` section holds ``expected_subscribers``
and the preset name); it must name its node ``controller_node`` (or remap it) and keep the bench's
lockstep contract: publish ``/surge/thrust_cmd`` (geometry_msgs/WrenchStamped) stamped like the
``/surge/measured_speed`` and ``/surge/reference`` samples it answers, subscribe to its inputs only once
its output has ``expected_subscribers`` readers (waiting on the wall clock: with use_sim_time a timer does
not fire before /clock starts), and use reliable, keep-all, volatile QoS.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from surge_sil.campaign import CampaignError, CampaignOutcome, Entry, Plan, run_campaign

__all__ = ["campaign", "external_controller", "ros_executable"]

try:
    import pytest
except ImportError:  # the API works without pytest; only the fixture needs it
    pytest = None  # type: ignore[assignment]


def external_controller(
    name: str, command: Sequence[str], *, preset: str = "mrc", determinism: bool = False
) -> Entry:
    """A controller under test that is the user's own executable (``preset``: what its node is handed)."""
    return Entry(
        label=name, preset=preset, command=tuple(str(word) for word in command), determinism=determinism
    )


def ros_executable(package: str, executable: str) -> list[str]:
    """The command ``ros2 run PACKAGE EXECUTABLE`` starts: ``<prefix>/lib/<package>/<executable>``."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    raise CampaignError(
        f"no executable '{executable}' of package '{package}' on AMENT_PREFIX_PATH; "
        "build the package and source install/setup.bash"
    )


def _entries(controllers: Iterable[str | Entry]) -> tuple[Entry, ...]:
    return tuple(c if isinstance(c, Entry) else Entry(label=c, preset=c) for c in controllers)


def campaign(
    out: Path,
    *,
    controllers: Iterable[str | Entry] = ("mrc",),
    scenarios: Iterable[str] = ("nominal",),
    seeds: Iterable[int] = (0,),
    duration: float | None = None,
    params_files: Iterable[Path] = (),
    require: Iterable[str] = (),
    baseline: Path | None = None,
    tolerances: dict[str, float] | None = None,
    default_tolerance: float = 0.02,
    jobs: int = 1,
    **options: Any,
) -> CampaignOutcome:
    """Run a campaign into ``out`` and return its outcome (``options``: any other Plan field)."""
    plan = Plan(
        entries=_entries(controllers),
        scenarios=tuple(scenarios),
        seeds=tuple(int(seed) for seed in seeds),
        out=Path(out),
        duration=duration,
        params_files=tuple(Path(p) for p in params_files),
        require=tuple(require),
        baseline=baseline,
        tolerances=tuple(sorted((tolerances or {}).items())),
        default_tolerance=default_tolerance,
        jobs=jobs,
        **options,
    )
    return run_campaign(plan)


if pytest is not None:
    __all__ += ["surge_sil_campaign"]

    @pytest.fixture
    def surge_sil_campaign(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., CampaignOutcome]:
        """``campaign`` into this test's tmp_path (``out=`` to keep it elsewhere), DDS kept on this host."""
        if not os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
            monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

        def run(out: Path | None = None, **kwargs: Any) -> CampaignOutcome:
            return campaign(out if out is not None else tmp_path / "campaign", **kwargs)

        return run

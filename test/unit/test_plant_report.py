"""The real-time plant's summary: what it says about the sensor-to-command latency it could not measure."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from surge_sil.nodes.plant_node import PlantNode  # noqa: E402


@pytest.fixture()
def plant(request: pytest.FixtureRequest) -> Iterator[PlantNode]:
    """A real-time plant of 11 samples, not spun: the test plays its publishes and commands."""
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    overrides = [Parameter("mode", value="realtime"), Parameter("duration", value=0.05)]
    node = PlantNode(context=context, parameter_overrides=overrides)
    yield node
    node.destroy_node()
    context.try_shutdown()


def test_commands_stamped_off_the_grid_leave_the_latency_unmeasured_and_say_why(
    plant: PlantNode, capfd: pytest.CaptureFixture[str]
) -> None:
    """An external controller stamping the wall clock: the plant logged ``latency p50 nan us``.

    `surge-sil run` printed it too, and the report file held NaN, which is no JSON.
    """
    for k in range(5):
        plant.k = k
        plant.publish_ns[k] = 1_000_000_000 + k * plant.grid.dt_ns
        plant.stepper.on_command(1_797_000_000_123_456_789 + k, 1.0)  # wall-clock stamps: no sample's
    plant.start_ns = int(plant.publish_ns[0])
    summary = plant.report()
    assert summary.jitter_us is not None and summary.latency_us is None
    assert "NaN" not in summary.to_json()
    plant.end_run()
    log = capfd.readouterr().err
    assert "nan us" not in log
    assert (
        "sensor-to-command latency not measured (no command carried the stamp of a sample it answers); "
        "0 steps held an older command; 5 commands stamped off the sample grid (applied by arrival)"
    ) in log


def test_surge_sil_runs_timing_line_says_the_latency_was_not_measured() -> None:
    """`surge-sil run`'s stderr line dropped jitter and latency both when only the latency was missing."""
    from types import SimpleNamespace

    from surge_sil.cli.run import _timing_line
    from surge_sil.interface.report import LATENCY_UNMEASURED, PlantReport

    report = PlantReport(
        status="ok",
        mode="realtime",
        samples=201,
        published=201,
        steps_per_s=200.0,
        jitter_us={"p50": 16.0, "p99": 120.0},
        latency_us=None,
    )
    spec = SimpleNamespace(controller="external", nodes=("plant_node",), bag=None)
    outcome = SimpleNamespace(plant_report=report, startup_s=0.5, spec=spec, wall_s=1.5, placement="")
    line = _timing_line(outcome)  # type: ignore[arg-type]
    assert "step-period jitter p50 16 us p99 120 us" in line
    assert f"sensor-to-command latency not measured ({LATENCY_UNMEASURED})" in line

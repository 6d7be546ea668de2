"""A node stuck after its run (or a stop request) ends with its threads' stacks instead of hanging."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest


def test_a_process_stuck_past_the_watchdog_dumps_its_stacks_and_exits_1() -> None:
    code = (
        "import time\n"
        "from surge_sil.nodes.spinning import arm_stop_watchdog\n"
        "def stuck_in_shutdown():\n"
        "    time.sleep(60)\n"
        "arm_stop_watchdog(0.5)\n"
        "stuck_in_shutdown()\n"
    )
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=False
    )
    assert result.returncode == 1
    assert time.monotonic() - started < 10
    assert "Timeout (0:00:00.500000)!" in result.stderr
    assert "in stuck_in_shutdown" in result.stderr


class _Node:
    """What ``tear_down`` uses of a node: its logger and a ``destroy_node`` that hangs or fails."""

    def __init__(self, destroy: object) -> None:
        self.destroy_node = destroy
        self.warnings: list[str] = []

    def get_logger(self) -> _Node:
        return self

    def warning(self, text: str) -> None:
        self.warnings.append(text)


def test_a_node_whose_dds_teardown_hangs_is_let_go_with_a_warning() -> None:
    """A complete run's sensor once hung in its participant's deletion until the watchdog ended it with 1."""
    from surge_sil.nodes.spinning import tear_down

    node = _Node(lambda: time.sleep(60))
    started = time.monotonic()
    assert tear_down(node, timeout_s=0.3) is False  # type: ignore[arg-type]
    assert time.monotonic() - started < 2
    assert "did not finish in 0.3 s; exiting without it" in node.warnings[0]


def test_a_teardown_that_fails_raises_and_one_that_ends_says_so() -> None:
    from surge_sil.nodes.spinning import tear_down

    def refuse() -> None:
        raise RuntimeError("rcl refused")

    with pytest.raises(RuntimeError, match="rcl refused"):
        tear_down(_Node(refuse))  # type: ignore[arg-type]
    node = _Node(lambda: None)
    assert tear_down(node) is True and not node.warnings  # type: ignore[arg-type]

"""A node stuck after its run (or a stop request) ends with its threads' stacks instead of hanging."""

from __future__ import annotations

import subprocess
import sys
import time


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

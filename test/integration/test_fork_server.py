"""Nodes forked by the fork server are what their executables would be, from the outside.

One fork server, two real nodes: each is this process's own child (waited for, signalled), in the process
group the server led (not this one's), named and shown as its executable (``/proc/<pid>/comm`` and
``cmdline``), with its own log file and exit code: a clean 0 after SIGINT, and a bad start-up parameter's
one line and code. The whole graph forked this way is covered by every ``surge-sil run`` test.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from surge_sil.core.config import default_config_files
from surge_sil.graph.launcher import fastdds_profile, node_environment, start_fork_server
from surge_sil.graph.processes import node_command, proc_stat
from surge_sil.nodes.registry import node_entry

pytestmark = pytest.mark.integration


def _parent(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rfind(")") + 2 :].split()[1])


@pytest.mark.timeout(60)
def test_forked_nodes_are_children_with_their_executables_names_logs_and_exit_codes(node_processes) -> None:
    files = [item for path in default_config_files() for item in ("--params-file", str(path))]
    sensor = [*node_command("sensor_node"), "--ros-args", *files]
    bad_wave = [*node_command("wave_node"), "--ros-args", *files, "-p", "lookahead:=-1"]
    modules = [node_entry(name).module for name in ("sensor_node", "wave_node")]
    server = start_fork_server(["sensor_node", "wave_node"])
    assert server is not None and server.env == node_environment(os.environ, fastdds_profile())
    with server:
        running = node_processes.fork("sensor_node", modules[0], sensor, server)
        failing = node_processes.fork("wave_node", modules[1], bad_wave, server)
    assert not Path(f"/proc/{server.process.pid}").exists()  # closed: gone, the nodes run on

    pid = running.process.pid
    assert _parent(pid) == os.getpid()
    assert proc_stat(pid)[1] == proc_stat(failing.process.pid)[1] == node_processes.pgid == pid
    assert node_processes.pgid not in (os.getpgid(0), server.process.pid)
    deadline = time.monotonic() + 30
    while "noise" not in running.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)  # built: it has logged
    assert Path(f"/proc/{pid}/comm").read_text().strip() == "sensor_node"
    shown = Path(f"/proc/{pid}/cmdline").read_bytes().rstrip(b"\0").split(b"\0")
    assert shown == [arg.encode() for arg in sensor]
    assert os.environ["ROS_DOMAIN_ID"].encode() in Path(f"/proc/{pid}/environ").read_bytes()

    assert failing.process.wait(timeout=30) == 7
    last = failing.log_path.read_text().strip().splitlines()[-1]
    assert last.startswith("wave_node: error:") and "lookahead" in last
    running.process.send_signal(signal.SIGINT)
    assert running.process.wait(timeout=10) == 0
    assert "Traceback" not in running.log_path.read_text()

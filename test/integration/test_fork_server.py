"""Nodes forked by the fork server are what their executables would be, from the outside.

One fork server, two real nodes (one forked by the server, one by its twin): each is this process's own
child (waited for, signalled), in the process group the server led (not this one's), named and shown as
its executable (``/proc/<pid>/comm`` and ``cmdline``), with its own log file and exit code: a clean 0 after
SIGINT, and a bad start-up parameter's one line and code. The whole graph forked this way is covered by
every ``surge-sil run`` test.
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import run_surge_sil

from surge_sil.core.config import default_config_files, load_config
from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE
from surge_sil.core.sampled_cache import FORMAT
from surge_sil.errors import ExitCode
from surge_sil.graph.launcher import FORK_SERVER_WARM, fastdds_profile, node_environment, start_fork_server
from surge_sil.graph.processes import ForkServer, alive, node_command, proc_stat
from surge_sil.nodes.registry import node_entry

pytestmark = pytest.mark.integration


def _parent(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rfind(")") + 2 :].split()[1])


@pytest.mark.timeout(60)
def test_forked_nodes_are_children_with_their_executables_names_logs_and_exit_codes(
    node_processes, tmp_path: Path
) -> None:
    files = [item for path in default_config_files() for item in ("--params-file", str(path))]
    sensor = [*node_command("sensor_node"), "--ros-args", *files]
    bad_recorder = [*node_command("recorder_node"), "--ros-args", *files, "-p", f"bag_path:={tmp_path}"]
    modules = [node_entry(name).module for name in ("sensor_node", "recorder_node")]
    server = start_fork_server(["sensor_node", "recorder_node"])
    assert server is not None and server.env == node_environment(os.environ, fastdds_profile())
    with server:
        running = node_processes.fork("sensor_node", modules[0], sensor, server)
        failing = node_processes.fork("recorder_node", modules[1], bad_recorder, server)  # the twin forks it
        twins = _children(server.process.pid)
    assert len(twins) == 1  # the twin that imported recorder_node while the server imported sensor_node
    assert not Path(f"/proc/{server.process.pid}").exists()  # closed: gone, the nodes run on
    assert not alive(twins[0])  # and its twin with it

    pid = running.process.pid
    assert _parent(pid) == _parent(failing.process.pid) == os.getpid()
    assert proc_stat(pid)[1] == proc_stat(failing.process.pid)[1] == node_processes.pgid == pid
    assert node_processes.pgid not in (os.getpgid(0), server.process.pid)
    deadline = time.monotonic() + 30
    while "noise" not in running.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)  # built: it has logged
    assert Path(f"/proc/{pid}/comm").read_text().strip() == "sensor_node"
    shown = Path(f"/proc/{pid}/cmdline").read_bytes().rstrip(b"\0").split(b"\0")
    assert shown == [arg.encode() for arg in sensor]
    assert os.environ["ROS_DOMAIN_ID"].encode() in Path(f"/proc/{pid}/environ").read_bytes()

    assert failing.process.wait(timeout=30) == ExitCode.OUTPUT_EXISTS
    last = failing.log_path.read_text().strip().splitlines()[-1]
    assert last.startswith("recorder_node: error:") and "exists already" in last
    running.process.send_signal(signal.SIGINT)
    assert running.process.wait(timeout=10) == 0
    assert "Traceback" not in running.log_path.read_text()


def _children(pid: int) -> list[int]:
    """Live children of ``pid``, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := proc_stat(int(entry.name))) is not None and stat[0] != "Z":
            try:
                if _parent(int(entry.name)) == pid:
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


PROBE = textwrap.dedent("""
    import os
    FILLED = []
    def fill():
        FILLED.append(os.getpid())
    def broken():
        raise RuntimeError("a cache that cannot be filled here")
    def main():
        print(f"filled {FILLED} in {os.getpid()}")
        return 0
""")


def test_the_server_fills_a_warm_cache_once_and_every_node_it_forks_inherits_it(
    node_processes, tmp_path: Path
) -> None:
    """Warm functions run once, in the server before it forks; one that raises is left to its nodes."""
    (tmp_path / "warm_probe.py").write_text(PROBE)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    server = ForkServer.start(["warm_probe"], env, warm=["warm_probe:broken", "warm_probe:fill"])
    assert server is not None
    with server:
        nodes = [node_processes.fork(name, "warm_probe", [name], server) for name in ("first", "second")]
        for node in nodes:
            assert node.process.wait(timeout=30) == 0
        lines = [node.log_path.read_text().strip() for node in nodes]
        assert lines == [f"filled [{server.process.pid}] in {node.process.pid}" for node in nodes]
    for name in FORK_SERVER_WARM:  # the launcher's own: each names a function
        module, _, function = name.partition(":")
        assert callable(getattr(importlib.import_module(module), function)), name


@pytest.mark.timeout(90)
def test_a_sigkilled_surge_sil_run_takes_its_nodes_with_it_and_the_bag_is_closed(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """SIGKILL of the launcher: its forked nodes get SIGINT (their death signal), stop, close the bag."""
    bag = tmp_path / "bag"
    command = [sys.executable, "-m", "surge_sil.cli", "run", "--scenario", "nominal", "--controller", "mrc",
               "--real-time-factor", "1", "--bag", str(bag)]  # fmt: skip
    launcher = subprocess.Popen(command, env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not any(path.stat().st_size for path in bag.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.05)  # the recorder has written: every node runs
        nodes = _children(launcher.pid)
        assert len(nodes) >= 6, nodes  # six nodes (and the fork server, until it is closed)
    finally:
        launcher.kill()
        launcher.wait(timeout=10)
    deadline = time.monotonic() + 15
    while [pid for pid in nodes if alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in nodes if alive(pid)], "nodes outlived their SIGKILLed launcher"
    assert (bag / "metadata.yaml").is_file()  # the recorder stopped cleanly and closed the bag


def test_a_first_run_with_a_cold_cache_fills_it_for_every_preset_and_the_next_imports_no_scipy(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """A machine's first run samples the plant and every preset (the controller, once scipy is in).

    So `--controller all` and a campaign are warm after their first run: no node imports scipy again.
    """
    cache = tmp_path / "cache"
    env = {**ros_env, CACHE_DIR_VARIABLE: str(cache)}
    args = ("run", "--scenario", "nominal", "--duration", "0.5", "--controller")
    first = run_surge_sil(*args, "mrc", "--bag", str(tmp_path / "first"), env=env)
    assert first.returncode == 0, first.stderr
    stored = {path: path.stat().st_mtime_ns for path in (cache / FORMAT).glob("*.bin")}
    assert len(stored) == 1 + len(load_config().controllers)  # the plant and every preset (Tustin)
    later = run_surge_sil(*args, "pid_woa", "--bag", str(tmp_path / "later"), env=env, timeout=120)
    assert later.returncode == 0, later.stderr
    again = {path: path.stat().st_mtime_ns for path in (cache / FORMAT).glob("*.bin")}
    assert again == stored  # every system served from its file: none computed (and rewritten) again


@pytest.mark.timeout(90)
@pytest.mark.parametrize(("lookahead", "scipy_expected"), [(0, True), (400, False)])
def test_a_wall_clock_controller_has_scipy_before_its_run_a_lockstep_one_only_on_a_miss(
    node_processes, tmp_path: Path, ros_env: dict[str, str], lookahead: int, scipy_expected: bool
) -> None:
    """On wall-clock pacing scipy is in before the run; in lockstep a warm cache keeps it out.

    A live change of law must not wait for scipy's import: that stalled the loop and tripped the watchdog.
    """
    cache = tmp_path / "cache"
    env = {**ros_env, CACHE_DIR_VARIABLE: str(cache)}
    warm = run_surge_sil(
        "run", "--scenario", "nominal", "--duration", "0.2", "--bag", str(tmp_path / "b"), env=env
    )
    assert warm.returncode == 0, warm.stderr  # every preset is in the cache now
    files = [item for path in default_config_files() for item in ("--params-file", str(path))]
    argv = [*node_command("controller_node"), "--ros-args", *files, "-p", f"reference_lookahead:={lookahead}"]
    node = node_processes.start("controller_node", argv, env=env)
    deadline = time.monotonic() + 30
    while "controller mrc" not in node.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)  # configured: its law is built
    assert "controller mrc" in node.log_path.read_text(), node.log_path.read_text()
    mapped = Path(f"/proc/{node.process.pid}/maps").read_text()
    assert ("scipy/linalg" in mapped) is scipy_expected

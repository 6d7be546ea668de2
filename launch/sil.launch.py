"""Start the surge_sil graph: `ros2 launch surge_sil sil.launch.py controller:=mrc scenario:=noise_wave`.

The arguments are checked before any node starts (surge_sil.graph.launch_arguments: names from the
config, seed, duration, mode, a bag that must not exist; every bad one named, exit 1). Every node gets the
package's parameter files (share/surge_sil/config) plus the run's parameters from the same table
``surge-sil run`` uses (graph.launcher.node_parameters: expected readers, lookahead, run metadata), and
the environment it gives (its Fast DDS profile unless you set your own), so a launch bag scores like a
``surge-sil run`` bag. ``controller:=external`` starts no controller_node: run
your own (README "Your own controller"). In lockstep every node ends by itself after the run's last
sample, once its readers have it (a slow one of yours too), and the launch ends with them; in real time
the plant's end shuts the launch down. A node that exits non-zero ends it at once with a line naming the
node and its last error line (or the signal that killed it), and exit 1.
"""

import os
from pathlib import Path

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch.events.process import ProcessExited, ProcessIO
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from surge_sil.core.config import CONFIG_FILES, PACKAGE_NAME
from surge_sil.graph.launch_arguments import (
    LAUNCH_ARGUMENTS,
    error_lines,
    exit_reason,
    launch_environment,
    launch_parameters,
    run_spec_from_arguments,
)
from surge_sil.graph.launcher import check_new_bag

#: After a failure: seconds from the shutdown's SIGINT to SIGTERM (launch's default 5 s is kept otherwise).
FAILURE_SIGTERM_S = "1.0"


class NodeExitedError(RuntimeError):
    """A node ended with a non-zero code while the run was going on: the launch fails with its reason."""


def _graph(context: LaunchContext) -> list:
    """Check the arguments, then the graph's nodes with the parameters ``surge-sil run`` gives them."""
    values = {arg.name: LaunchConfiguration(arg.name).perform(context) for arg in LAUNCH_ARGUMENTS}
    config_dir = Path(FindPackageShare(PACKAGE_NAME).perform(context)) / "config"
    config_files = tuple(config_dir / name for name in CONFIG_FILES)
    spec = run_spec_from_arguments(values, config_files)  # raises before any process starts
    check_new_bag(spec.bag)  # creates its parent
    parameters = launch_parameters(spec)
    environment = launch_environment(os.environ, config_dir)
    nodes = {
        name: Node(
            package=PACKAGE_NAME,
            executable=name,
            output="screen",
            emulate_tty=True,
            parameters=[*(str(path) for path in config_files), parameters[name]],
            additional_env=environment,
        )
        for name in spec.nodes
    }
    node_of = {id(action): name for name, action in nodes.items()}
    last_error: dict[str, str] = {}  # node -> the last error line it wrote on stderr (its reason)

    def remember_error(event: ProcessIO) -> None:
        errors = error_lines(event.text.decode(errors="replace"))
        if errors:
            last_error[node_of.get(id(event.action), event.action.name)] = errors[-1]

    def on_exit(event: ProcessExited, exit_context: LaunchContext) -> list | None:
        """In real time the plant's clean end shuts the launch down; any non-zero exit fails it."""
        name = node_of.get(id(event.action), event.action.name)
        if exit_context.is_shutdown:  # exits caused by the shutdown's SIGINT are not news
            return None
        if event.returncode != 0:
            # The run is lost: a node still draining after SIGINT gets SIGTERM (which ends its drain) soon.
            exit_context.launch_configurations["sigterm_timeout"] = FAILURE_SIGTERM_S
            reason = exit_reason(event.returncode, last_error.get(name))
            raise NodeExitedError(f"{name} exited with code {event.returncode}: {reason}")
        if name == "plant_node" and spec.mode != "lockstep":
            return [EmitEvent(event=Shutdown(reason="the plant finished the run"))]
        return None  # in lockstep each node ends by itself after the final sample: the launch ends then

    return [
        RegisterEventHandler(OnProcessIO(on_stderr=remember_error)),
        RegisterEventHandler(OnProcessExit(on_exit=on_exit)),
        *nodes.values(),
    ]


def generate_launch_description() -> LaunchDescription:
    """Declare the run's arguments; check them and start the graph's nodes (one OpaqueFunction)."""
    arguments = [
        DeclareLaunchArgument(
            argument.name,
            default_value=argument.default,
            description=argument.description,
            **({"choices": list(argument.choices)} if argument.choices else {}),
        )
        for argument in LAUNCH_ARGUMENTS
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=_graph)])

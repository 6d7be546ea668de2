"""Start the surge_sil graph: `ros2 launch surge_sil sil.launch.py controller:=mrc scenario:=noise_wave`.

Every node gets the package's parameter files (share/surge_sil/config) plus the run's parameters, from
the same table ``surge-sil run`` uses (surge_sil.graph.launcher.node_parameters: expected readers, clock
readers, lookahead, run metadata); the recorder writes the run to a rosbag2 MCAP bag, and the launch ends
when the plant finishes the scenario.
"""

import time
from pathlib import Path

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from surge_sil.core.config import CONFIG_FILES, PACKAGE_NAME, load_config
from surge_sil.graph.launcher import RunSpec, check_new_bag, node_parameters
from surge_sil.interface import TOPIC_CLOCK

PACKAGE = PACKAGE_NAME
# (name, default, description, extra DeclareLaunchArgument options)
LAUNCH_ARGUMENTS = (
    ("controller", "mrc", "controller preset: a name in config/controllers.yaml", {}),
    ("scenario", "noise_wave", "scenario: a name in config/scenarios.yaml", {}),
    ("seed", "0", "seed of the sensor noise (and of an irregular sea)", {}),
    (
        "mode",
        "lockstep",
        f"lockstep: simulated time on {TOPIC_CLOCK}, deterministic; "
        "realtime: the plant steps on the wall clock",
        {"choices": ["lockstep", "realtime"]},
    ),
    ("bag", time.strftime("surge_sil_%Y%m%d_%H%M%S"), "bag directory to create (must not exist yet)", {}),
)


def _graph(context: LaunchContext) -> list[Node]:
    """The graph's nodes with the parameters ``surge-sil run`` gives them (graph.launcher.node_parameters)."""
    argument = {name: LaunchConfiguration(name).perform(context) for name, *_ in LAUNCH_ARGUMENTS}
    config_dir = Path(FindPackageShare(PACKAGE).perform(context)) / "config"
    config_files = tuple(config_dir / name for name in CONFIG_FILES)
    spec = RunSpec(
        config=load_config(config_files),  # the controller node designs its law
        config_files=config_files,
        scenario=argument["scenario"],
        controller=argument["controller"],
        bag=Path(argument["bag"]),
        seed=int(argument["seed"]),
        mode=argument["mode"],
    )
    check_new_bag(spec.bag)
    sections = node_parameters(spec, report_file=None)
    nodes = [
        Node(
            package=PACKAGE,
            executable=name,
            output="screen",
            emulate_tty=True,
            parameters=[*(str(path) for path in config_files), {**sections["**"], **sections[name]}],
        )
        for name in spec.nodes
    ]
    # The plant ends the run (last sample, or an error naming the missing topic); the rest then get SIGINT.
    plant = next(node for node, name in zip(nodes, spec.nodes, strict=True) if name == "plant_node")
    shutdown = EmitEvent(event=Shutdown(reason="the plant finished the run"))
    return [*nodes, RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=shutdown))]


def generate_launch_description() -> LaunchDescription:
    """Declare the run's arguments and start every node of the graph with the package's parameter files."""
    arguments = [
        DeclareLaunchArgument(name, default_value=default, description=description, **choices)
        for name, default, description, choices in LAUNCH_ARGUMENTS
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=_graph)])

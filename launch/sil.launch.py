"""Start the surge_sil graph: `ros2 launch surge_sil sil.launch.py controller:=mrc scenario:=noise_wave`.

Every node gets the package's parameter files (share/surge_sil/config) plus the run's parameters; the
recorder writes the run to a rosbag2 MCAP bag, and the launch ends when the plant finishes the scenario.
"""

import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

import surge_sil

PACKAGE = "surge_sil"
CONFIG_FILES = ("plant.yaml", "scenarios.yaml", "controllers.yaml")
# (name, default, description, extra DeclareLaunchArgument options)
LAUNCH_ARGUMENTS = (
    ("controller", "mrc", "controller preset: a name in config/controllers.yaml", {}),
    ("scenario", "noise_wave", "scenario: a name in config/scenarios.yaml", {}),
    ("seed", "0", "seed of the sensor noise (and of an irregular sea)", {}),
    (
        "mode",
        "lockstep",
        "lockstep: simulated time on /clock, deterministic; realtime: the plant steps on the wall clock",
        {"choices": ["lockstep", "realtime"]},
    ),
    ("bag", time.strftime("surge_sil_%Y%m%d_%H%M%S"), "bag directory to create (must not exist yet)", {}),
)
# Every output is read by its consumer and by the recorder; the plant's /clock by wave, reference and
# recorder. The nodes wait for these readers before the first sample, so the bag misses nothing.
READERS_PER_OUTPUT = 2
PLANT_CLOCK_READERS = 3
GRAPH_NODES = ("plant_node", "wave_node", "sensor_node", "reference_node", "controller_node", "recorder_node")


def generate_launch_description() -> LaunchDescription:
    """Declare the run's arguments and start every node of the graph with the package's parameter files."""
    arguments = [
        DeclareLaunchArgument(name, default_value=default, description=description, **choices)
        for name, default, description, choices in LAUNCH_ARGUMENTS
    ]
    scenario = LaunchConfiguration("scenario")
    controller = LaunchConfiguration("controller")
    seed = ParameterValue(LaunchConfiguration("seed"), value_type=int)
    mode = LaunchConfiguration("mode")
    # /clock comes from the plant in both modes, so ROS time is the sample time (as in `surge-sil run`).
    common = {"use_sim_time": True}
    node_parameters = {
        "plant_node": {
            "scenario": scenario,
            "mode": mode,
            "expected_subscribers": READERS_PER_OUTPUT,
            "expected_clock_subscribers": PLANT_CLOCK_READERS,
        },
        "wave_node": {"scenario": scenario, "seed": seed, "expected_subscribers": READERS_PER_OUTPUT},
        "sensor_node": {"scenario": scenario, "seed": seed, "expected_subscribers": READERS_PER_OUTPUT},
        "reference_node": {"scenario": scenario, "expected_subscribers": READERS_PER_OUTPUT},
        "controller_node": {"controller": controller, "expected_subscribers": READERS_PER_OUTPUT},
        "recorder_node": {
            "bag_path": LaunchConfiguration("bag"),
            "scenario": scenario,
            "controller": controller,
            "seed": LaunchConfiguration("seed"),
            "mode": mode,
            "version": surge_sil.__version__,
        },
    }
    config_dir = PathJoinSubstitution([FindPackageShare(PACKAGE), "config"])
    parameter_files = [PathJoinSubstitution([config_dir, name]) for name in CONFIG_FILES]
    nodes = {
        executable: Node(
            package=PACKAGE,
            executable=executable,
            output="screen",
            emulate_tty=True,
            parameters=[*parameter_files, {**common, **node_parameters[executable]}],
        )
        for executable in GRAPH_NODES
    }
    # The plant ends the run (last sample, or an error naming the missing topic); the rest then get SIGINT.
    shutdown = EmitEvent(event=Shutdown(reason="the plant finished the run"))
    end_with_plant = RegisterEventHandler(OnProcessExit(target_action=nodes["plant_node"], on_exit=shutdown))
    return LaunchDescription([*arguments, *nodes.values(), end_with_plant])

"""Launch the intarder_ros node graph on a real ROS 2 Jazzy install.

    ros2 launch intarder_ros intarder_hil.launch.py scenario:=mountain_sine use_sim_time:=true

Each node gets its own parameter file from the package's config/. With a
real ECU on the CAN bus, leave the controller out (controller:=false) and
start the gateway (can_interface:=socketcan can_channel:=can0).
compose:=true runs the model nodes (COMPOSED, the controller if enabled) in
one intarder_container process on one executor (the measured better mode,
README "Real time"); each keeps its name, parameter file and topics.
Kept declarative on purpose: test/graph/test_launch_file.py checks that
its node list and parameter files match the package's executables and config.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = "intarder_ros"
NODES = (
    ("retarder_plant", None),
    ("vehicle_dynamics", None),
    ("bremsomatic_controller", "controller"),
    ("cooling_system", None),
    ("can_gateway", "gateway"),
    ("test_harness", None),
)
# with compose:=true these run in one container process (intarder_container --nodes ...)
COMPOSED = ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller", "cooling_system")


def _when(*terms):
    """A condition: every (launch argument, wanted 'true'/'false') pair holds."""
    expr = []
    for i, (name, wanted) in enumerate(terms):
        expr += [" and " if i else "", "'", LaunchConfiguration(name), f"'.lower() == '{wanted}'"]
    return IfCondition(PythonExpression(expr))


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    args = [
        DeclareLaunchArgument("scenario", default_value="mountain_sine"),
        DeclareLaunchArgument("use_sim_time", default_value="true"),
        DeclareLaunchArgument("output_dir", default_value="out/launch"),
        DeclareLaunchArgument("controller", default_value="true"),
        DeclareLaunchArgument("gateway", default_value="false"),
        DeclareLaunchArgument("can_interface", default_value=""),
        DeclareLaunchArgument("can_channel", default_value="can0"),
        DeclareLaunchArgument("compose", default_value="false"),
    ]
    common = {
        "scenario": LaunchConfiguration("scenario"),
        "use_sim_time": LaunchConfiguration("use_sim_time"),
    }
    extra = {
        "test_harness": {"output_dir": LaunchConfiguration("output_dir")},
        "can_gateway": {"interface": LaunchConfiguration("can_interface"),
                        "channel": LaunchConfiguration("can_channel")},
    }
    nodes = []
    for name, switch in NODES:
        terms = ([(switch, "true")] if switch else []) + ([("compose", "false")] if name in COMPOSED else [])
        nodes.append(Node(
            package=PACKAGE,
            executable=name,
            name=name,
            output="screen",
            parameters=[os.path.join(config, f"{name}.param.yaml"), common, extra.get(name, {})],
            condition=_when(*terms) if terms else None,
        ))
    # composed: the parameter files are keyed by node name, so each node takes its own
    for controller in ("true", "false"):
        hosted = [n for n in COMPOSED if controller == "true" or n != "bremsomatic_controller"]
        nodes.append(Node(
            package=PACKAGE,
            executable="intarder_container",
            output="screen",
            arguments=["--nodes", *hosted],
            parameters=[os.path.join(config, f"{n}.param.yaml") for n in hosted] + [common],
            condition=_when(("compose", "true"), ("controller", controller)),
        ))
    return LaunchDescription(args + nodes)

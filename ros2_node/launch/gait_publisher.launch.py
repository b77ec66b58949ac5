"""Launch gait_publisher: the parameter file, then the arguments given on the command line.

ros2 launch compass_dmoc_ros gait_publisher.launch.py gait:=passive rate:=100.0
ros2 launch compass_dmoc_ros gait_publisher.launch.py gait_file:=/path/to/gait.npz
ros2 launch compass_dmoc_ros gait_publisher.launch.py params_file:=/path/to/mine.yaml

Every parameter of the node is a launch argument (``--show-args`` lists them with their
descriptions), generated from the node's own table so that the two cannot differ. An
argument left at its default does not override the parameter file (default: the
package's ``config/gait_publisher.yaml``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from compass_dmoc_ros.node import NODE_NAME, PARAMETERS, launch_overrides, launch_text
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _node(context: LaunchContext) -> list[Node]:
    arguments = {name: LaunchConfiguration(name).perform(context) for name in PARAMETERS}
    params_file = LaunchConfiguration("params_file").perform(context)
    return [
        Node(
            package="compass_dmoc_ros",
            executable="gait_publisher",
            name=NODE_NAME,
            output="screen",
            parameters=[params_file, launch_overrides(arguments)],
        )
    ]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("compass_dmoc_ros")
    declared = [
        DeclareLaunchArgument(
            "params_file",
            default_value=os.path.join(share, "config", "gait_publisher.yaml"),
            description="parameter file of the node (ROS 2 YAML)",
        )
    ]
    declared += [
        DeclareLaunchArgument(name, default_value=launch_text(default), description=text)
        for name, (default, text) in PARAMETERS.items()
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=_node)])

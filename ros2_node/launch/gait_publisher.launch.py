"""Launch gait_publisher with config/gait_publisher.yaml; arguments override the file.

ros2 launch compass_dmoc_ros gait_publisher.launch.py gait:=passive rate:=100.0
ros2 launch compass_dmoc_ros gait_publisher.launch.py gait_file:=/path/to/gait.npz
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("compass_dmoc_ros")
    params_file = os.path.join(share, "config", "gait_publisher.yaml")
    arguments = {
        "gait_file": ("", "gait file (.npz) written by compass_dmoc", str),
        "gait": ("", "named gait computed at startup (controlled-symmetries, passive, ...)", str),
        "rate": ("200.0", "JointState / torque rate [Hz]", float),
        "loop": ("true", "walk forever (true) or `steps` steps (false)", bool),
        "steps": ("1", "steps in the trajectory (and walked when loop is false)", int),
    }
    declared = [
        DeclareLaunchArgument(name, default_value=default, description=description)
        for name, (default, description, _) in arguments.items()
    ]
    overrides = {
        name: ParameterValue(LaunchConfiguration(name), value_type=kind)
        for name, (_, _, kind) in arguments.items()
    }
    node = Node(
        package="compass_dmoc_ros",
        executable="gait_publisher",
        name="gait_publisher",
        output="screen",
        parameters=[params_file, overrides],
    )
    return LaunchDescription([*declared, node])

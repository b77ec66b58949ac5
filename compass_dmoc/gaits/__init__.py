"""Gaits by name and walking them: the registry of named gaits (:mod:`.registry`), the
walk of a gait over many steps with the robot's joints and the world positions
(:mod:`.walking`) and its rosbag2 export (:mod:`.bag`, not imported here: it needs the
optional ``rosbags``/``mcap`` packages when it writes).
"""

from __future__ import annotations

from .registry import (
    DATA_DIR,
    DEFAULT_INTERVALS,
    PASSIVE_SLOPE,
    GaitFactory,
    GaitFileError,
    UnknownGaitError,
    gait_descriptions,
    gait_names,
    load_gait,
    named_gait,
    register_gait,
)
from .walking import (
    ACTUATOR_TORQUE_NAMES,
    BASE_JOINT_NAMES,
    DEFAULT_TOPICS,
    JOINT_NAMES,
    LEFT,
    LEG_JOINT_NAMES,
    LEGS,
    RIGHT,
    RobotJoints,
    TrajectoryPoints,
    Walk,
    WalkingError,
    WalkingSample,
    WalkingSamples,
    periodicity_gap,
    sample_count,
    sample_times,
)

__all__ = [
    "ACTUATOR_TORQUE_NAMES",
    "BASE_JOINT_NAMES",
    "DATA_DIR",
    "DEFAULT_INTERVALS",
    "DEFAULT_TOPICS",
    "GaitFactory",
    "GaitFileError",
    "JOINT_NAMES",
    "LEFT",
    "LEGS",
    "LEG_JOINT_NAMES",
    "PASSIVE_SLOPE",
    "RIGHT",
    "RobotJoints",
    "TrajectoryPoints",
    "UnknownGaitError",
    "Walk",
    "WalkingError",
    "WalkingSample",
    "WalkingSamples",
    "gait_descriptions",
    "gait_names",
    "load_gait",
    "named_gait",
    "periodicity_gap",
    "register_gait",
    "sample_count",
    "sample_times",
]

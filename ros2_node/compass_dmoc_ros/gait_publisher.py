"""ROS 2 node ``gait_publisher``: stream a compass_dmoc gait as a walking biped.

The walk itself (steps, leg swap, left/right signals, sampling, trajectory nodes) is
:mod:`compass_dmoc.walking`; this module only declares parameters, converts arrays to
messages and keeps time. Run it as ``ros2 run compass_dmoc_ros gait_publisher`` (colcon
workspace) or ``compass-dmoc-node`` (pip install), with ``--ros-args -p name:=value``.

Published (topic names are parameters; defaults shown):

* ``joint_states`` (sensor_msgs/JointState, at ``rate``): joints ``base_x, base_z,
  left_hip, right_hip`` of ``urdf/compass_gait_walking.urdf``, positions, velocities,
  efforts (generalized forces), stamped with the node clock;
* ``joint_torques`` (std_msgs/Float64MultiArray, at ``rate``, right after each JointState):
  actuator torques ``(left_ankle, right_ankle, hip)`` [N m], layout filled;
* ``gait_trajectory`` (trajectory_msgs/JointTrajectory, once, transient local): the nodes of
  ``steps`` steps for the leg joints, positions, velocities, efforts, time_from_start;
* ``gait_step`` (std_msgs/UInt32) and ``stance_leg`` (std_msgs/String, ``left``/``right``),
  transient local, at the start of every step.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import NameValidationException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.timer import Timer
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout, String, UInt32
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from compass_dmoc.gait_file import Gait
from compass_dmoc.gaits import DEFAULT_INTERVALS, gait_names, named_gait
from compass_dmoc.walking import (
    ACTUATOR_TORQUE_NAMES,
    DEFAULT_TOPICS,
    JOINT_NAMES,
    LEG_JOINT_NAMES,
    LEGS,
    TrajectoryPoints,
    Walk,
    periodicity_gap,
    sample_count,
)

NODE_NAME = "gait_publisher"
#: Gait computed when neither ``gait_file`` nor ``gait`` is set.
DEFAULT_GAIT = "controlled-symmetries"
#: A finite walk keeps the node up this long after its last sample, so that reliable
#: subscribers receive everything before the node exits [s].
LINGER = 0.5
#: Leg angles of a periodic gait repeat to this tolerance [rad]; above it the node warns.
PERIODICITY_TOLERANCE = 1e-6


class ConfigError(ValueError):
    """Invalid node parameters or an unusable gait (one message, the node does not start)."""


@dataclass(frozen=True)
class Config:
    """Validated parameters of the node."""

    gait_file: str
    gait: str
    n_intervals: int
    rate: float
    loop: bool
    steps: int
    first_stance_leg: str
    frame_id: str
    topics: dict[str, str]


#: name -> (default, description). Every parameter is declared with its description.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "gait_file": ("", "path of a compass_dmoc gait file (.npz); set this or 'gait'"),
    "gait": (
        "",
        "name of a gait computed at startup ("
        + ", ".join(gait_names())
        + f"); with neither gait_file nor gait: {DEFAULT_GAIT}",
    ),
    "n_intervals": (DEFAULT_INTERVALS, "intervals per step of a named gait (int >= 1)"),
    "rate": (200.0, "JointState / torque publishing rate [Hz] (> 0)"),
    "loop": (True, "walk forever (true) or walk 'steps' steps and exit (false)"),
    "steps": (1, "steps in the JointTrajectory, and steps walked when loop is false (int >= 1)"),
    "first_stance_leg": ("left", "stance leg of the first step: left or right"),
    "frame_id": ("world", "header.frame_id of JointState and JointTrajectory"),
    "joint_states_topic": (DEFAULT_TOPICS["joint_states"], "sensor_msgs/JointState topic"),
    "torques_topic": (
        DEFAULT_TOPICS["torques"],
        "std_msgs/Float64MultiArray topic of the actuator torques (left_ankle, right_ankle, hip)",
    ),
    "trajectory_topic": (
        DEFAULT_TOPICS["trajectory"],
        "trajectory_msgs/JointTrajectory topic (transient local, published once)",
    ),
    "step_topic": (DEFAULT_TOPICS["step"], "std_msgs/UInt32 step counter topic"),
    "stance_leg_topic": (DEFAULT_TOPICS["stance_leg"], "std_msgs/String stance leg topic"),
}


def _typed(name: str, value: Any, kind: type) -> Any:
    # Parameters are declared with dynamic typing so that `rate:=100` (an int) is accepted;
    # the type is checked here, with one clear message.
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(
            f"parameter {name!r} must be of type {kind.__name__}, got {value!r} "
            f"({type(value).__name__})"
        )
    return value


def declare_parameters(node: Node) -> Config:
    """Declare every parameter (with its description) on ``node`` and validate them."""
    values: dict[str, Any] = {}
    for name, (default, description) in PARAMETERS.items():
        descriptor = ParameterDescriptor(description=description, dynamic_typing=True)
        values[name] = node.declare_parameter(name, default, descriptor).value
    gait_file = _typed("gait_file", values["gait_file"], str)
    gait = _typed("gait", values["gait"], str)
    if gait_file and gait:
        raise ConfigError(
            f"set either 'gait_file' or 'gait', not both (got gait_file={gait_file!r}, "
            f"gait={gait!r})"
        )
    if gait and gait not in gait_names():
        raise ConfigError(f"unknown gait {gait!r}; valid gait names: {', '.join(gait_names())}")
    n_intervals = _typed("n_intervals", values["n_intervals"], int)
    if n_intervals < 1:
        raise ConfigError(f"parameter 'n_intervals' must be >= 1, got {n_intervals}")
    rate = _typed("rate", values["rate"], float)
    if not (math.isfinite(rate) and rate > 0):
        raise ConfigError(f"parameter 'rate' must be a positive number of Hz, got {rate!r}")
    steps = _typed("steps", values["steps"], int)
    if steps < 1:
        raise ConfigError(f"parameter 'steps' must be >= 1, got {steps}")
    leg = _typed("first_stance_leg", values["first_stance_leg"], str)
    if leg not in LEGS:
        raise ConfigError(f"parameter 'first_stance_leg' must be one of {list(LEGS)}, got {leg!r}")
    topics = {}
    for key in DEFAULT_TOPICS:
        topic = _typed(f"{key}_topic", values[f"{key}_topic"], str)
        try:
            validate_topic_name(topic)
        except NameValidationException as exc:
            reason = str(exc).splitlines()[0]
            raise ConfigError(
                f"parameter '{key}_topic' = {topic!r} is not a topic name: {reason}"
            ) from exc
        topics[key] = topic
    if len(set(topics.values())) != len(topics):
        raise ConfigError(f"topic names must be distinct, got {topics}")
    return Config(
        gait_file=gait_file,
        gait=gait,
        n_intervals=n_intervals,
        rate=rate,
        loop=_typed("loop", values["loop"], bool),
        steps=steps,
        first_stance_leg=leg,
        frame_id=_typed("frame_id", values["frame_id"], str),
        topics=topics,
    )


def _duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def trajectory_message(points: TrajectoryPoints, frame_id: str) -> JointTrajectory:
    """``JointTrajectory`` of the leg joints; ``header.stamp = 0`` means "start on receipt"."""
    msg = JointTrajectory()
    msg.header.frame_id = frame_id
    msg.joint_names = list(LEG_JOINT_NAMES)
    for i in range(points.time_from_start.shape[0]):
        msg.points.append(
            JointTrajectoryPoint(
                positions=points.position[i].tolist(),
                velocities=points.velocity[i].tolist(),
                effort=points.effort[i].tolist(),
                time_from_start=_duration(float(points.time_from_start[i])),
            )
        )
    return msg


def torque_layout() -> MultiArrayLayout:
    """1-D layout whose label names the entries: ``left_ankle,right_ankle,hip``."""
    n = len(ACTUATOR_TORQUE_NAMES)
    return MultiArrayLayout(
        dim=[MultiArrayDimension(label=",".join(ACTUATOR_TORQUE_NAMES), size=n, stride=n)],
        data_offset=0,
    )


class GaitPublisher(Node):
    """The node; raises :class:`ConfigError` from the constructor on bad parameters."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.config = declare_parameters(self)
        self.gait = self._load_gait()
        self.walk = Walk(self.gait, self.config.first_stance_leg)
        gap = periodicity_gap(self.gait)
        if gap > PERIODICITY_TOLERANCE:
            self.get_logger().warning(
                f"gait {self.gait.name!r} is not periodic (|S q_N - q_0| = {gap:.3g} rad): "
                "leg angles jump at each heel strike"
            )
        #: Done when a finite walk has ended (never for loop = true).
        self.finished: Future = Future()
        # Nothing is published before every parameter and the gait are known to be valid.
        cfg = self.config
        stream = QoSProfile(
            depth=50, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
        )
        latched = QoSProfile(
            depth=1,
            history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._joint_pub = self.create_publisher(JointState, cfg.topics["joint_states"], stream)
        self._torque_pub = self.create_publisher(Float64MultiArray, cfg.topics["torques"], stream)
        self._traj_pub = self.create_publisher(JointTrajectory, cfg.topics["trajectory"], latched)
        self._step_pub = self.create_publisher(UInt32, cfg.topics["step"], latched)
        self._stance_pub = self.create_publisher(String, cfg.topics["stance_leg"], latched)
        self._layout = torque_layout()
        self._linger: Timer | None = None
        self._index = 0
        self._step = -1
        self._steps_limit = None if cfg.loop else cfg.steps
        # Last sample index of a finite walk: i / rate <= steps T.
        self._end_index = (
            None if cfg.loop else sample_count(cfg.rate, cfg.steps, self.walk.step_time) - 1
        )
        self._traj_pub.publish(trajectory_message(self.walk.trajectory(cfg.steps), cfg.frame_id))
        self._timer = self.create_timer(1.0 / cfg.rate, self._tick)
        self.get_logger().info(
            f"gait {self.gait.name!r}: {self.gait.intervals} intervals, step time "
            f"{self.walk.step_time:.6g} s, actuation {self.gait.actuation}; publishing "
            f"{cfg.topics['joint_states']} and {cfg.topics['torques']} at {cfg.rate:g} Hz, "
            f"{cfg.steps} step(s) on {cfg.topics['trajectory']}, "
            + ("walking until shut down" if cfg.loop else f"walking {cfg.steps} step(s)")
        )

    def _load_gait(self) -> Gait:
        cfg = self.config
        try:
            if cfg.gait_file:
                return Gait.load(cfg.gait_file)
            return named_gait(cfg.gait or DEFAULT_GAIT, cfg.n_intervals)
        except Exception as exc:  # one clear message whatever failed (file, name, solver)
            source = f"gait file {cfg.gait_file!r}" if cfg.gait_file else f"gait {cfg.gait!r}"
            raise ConfigError(f"cannot load {source}: {exc}") from exc

    def _tick(self) -> None:
        if not self.context.ok():
            return
        i = self._index
        if self._end_index is not None and i > self._end_index:
            self._timer.cancel()
            self.get_logger().info(f"walked {self.config.steps} step(s); exiting")
            self._linger = self.create_timer(LINGER, self._finish)
            return
        s = self.walk.sample(i / self.config.rate, self._steps_limit)
        stamp = self.get_clock().now().to_msg()
        joint = JointState()
        joint.header.stamp = stamp
        joint.header.frame_id = self.config.frame_id
        joint.name = list(JOINT_NAMES)
        joint.position = s.position[0].tolist()
        joint.velocity = s.velocity[0].tolist()
        joint.effort = s.effort[0].tolist()
        self._joint_pub.publish(joint)
        self._torque_pub.publish(
            Float64MultiArray(layout=self._layout, data=s.actuator_torques[0].tolist())
        )
        step = int(s.step[0])
        if step != self._step:
            self._step = step
            self._step_pub.publish(UInt32(data=step))
            self._stance_pub.publish(String(data=s.stance_leg(0)))
        self._index = i + 1

    def _finish(self) -> None:
        if self._linger is not None:
            self._linger.cancel()
        if not self.finished.done():
            self.finished.set_result(True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gait_publisher`` / ``compass-dmoc-node``; returns the exit code.

    0 after a finished walk or a shutdown (SIGINT/SIGTERM), 2 on bad parameters or an
    unusable gait (the reason is logged as one error line), 1 on an unexpected failure.
    """
    rclpy.init(args=list(argv) if argv is not None else sys.argv)
    node: GaitPublisher | None = None
    try:
        node = GaitPublisher()
        rclpy.spin_until_future_complete(node, node.finished)
        return 0
    except ConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(str(exc))
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception:
        # A signal shuts the context down from under a running callback (its publish then
        # fails): that is a shutdown, not a failure.
        if node is not None and not node.context.ok():
            return 0
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The ROS 2 node ``gait_publisher``: stream a compass_dmoc gait as a walking biped.

The walk itself (steps, leg swap, left/right signals, sampling, trajectory nodes) is
:mod:`compass_dmoc.gaits.walking`; this module only declares parameters, converts arrays to
messages and keeps time. Run it as ``ros2 run compass_dmoc_ros gait_publisher`` (colcon
workspace) or ``compass-dmoc-node`` (pip install), with ``--ros-args -p name:=value``; the
entry point is :func:`compass_dmoc_ros.gait_publisher.main`.

Published (topic names are parameters; defaults shown):

* ``joint_states`` (sensor_msgs/JointState, at ``rate`` while walking): joints ``base_x,
  base_z, left_hip, right_hip`` of ``urdf/compass_gait_walking.urdf``, positions,
  velocities, efforts (generalized forces), stamped with the clock time of the sample.
  For a gait whose file records your URDF (``compass-dmoc gait --urdf``): that URDF's
  ankle and hip joints, by their names, in its joint coordinates
  (:class:`compass_dmoc.gaits.walking.RobotJoints`; its root, the stance foot, stays put);
* ``joint_torques`` (std_msgs/Float64MultiArray, right after each JointState): actuator
  torques ``(left_ankle, right_ankle, hip)`` [N m], layout filled;
* ``gait_trajectory`` (trajectory_msgs/JointTrajectory, once, transient local): the nodes of
  the first ``steps`` steps for the leg joints, positions, velocities, efforts,
  time_from_start, whatever ``loop`` (with ``loop`` false, exactly the walk streamed);
  the joints those of ``joint_states`` without the base joints;
* ``gait_step`` (std_msgs/UInt32) and ``stance_leg`` (std_msgs/String, ``left``/``right``),
  transient local, at the start of every step and at a reset;
* ``robot_description`` (std_msgs/String, once, transient local), for
  robot_state_publisher: the URDF text a gait file records (your robot, its names), else
  the walking URDF of the gait's parameters (:func:`compass_dmoc.model.urdf.walking_urdf`);
* ``walker_markers`` (visualization_msgs/MarkerArray, with ``markers`` true, at most
  :data:`MARKER_RATE`): legs, hip, feet and ground line, see :func:`walker_markers`.

Services (std_srvs/Trigger): ``~/start``, ``~/stop``, ``~/reset`` (step 0, stance leg
``first_stance_leg``). Parameters :data:`RUNTIME_PARAMETERS` (``rate``, ``loop``) may
change at runtime, validated by an on-set callback; every other one is read-only.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Duration
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Point
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import NameValidationException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.timer import Timer
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout, String, UInt32
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from compass_dmoc.gait_file import Gait
from compass_dmoc.gaits.registry import DEFAULT_INTERVALS, gait_names, named_gait
from compass_dmoc.gaits.walking import (
    ACTUATOR_TORQUE_NAMES,
    DEFAULT_TOPICS,
    JOINT_NAMES,
    LEG_JOINT_NAMES,
    LEGS,
    RobotJoints,
    TrajectoryPoints,
    Walk,
    WalkingSample,
    periodicity_gap,
)
from compass_dmoc.model.urdf import walking_urdf
from compass_dmoc_ros.shutdown import ShutdownSignals

NODE_NAME = "gait_publisher"
#: Gait computed when neither ``gait_file`` nor ``gait`` is set.
DEFAULT_GAIT = "controlled-symmetries"
#: A finite walk keeps the node up this long after its last sample, so that reliable
#: subscribers receive everything before the node exits [s].
LINGER = 0.5
#: Leg angles of a periodic gait repeat to this tolerance [rad]; above it the node warns.
PERIODICITY_TOLERANCE = 1e-6
#: Ceiling of ``rate`` [Hz]: what joint controllers run at. A tick (sample, two messages,
#: publish) costs ~0.05 ms of CPU before DDS delivery (``bench/node_sampling.py``), so
#: 1 kHz takes ~5 % of a core plus the subscribers' traffic.
MAX_RATE = 1000.0
#: Markers are published with the JointState of a tick, at most this often [Hz] (RViz
#: draws at 30-60 Hz; more would only load the network).
MARKER_RATE = 30.0
#: Parameters that may change while the node runs; every other one is read-only.
RUNTIME_PARAMETERS: tuple[str, ...] = ("rate", "loop")
#: The node warns when, over this window [s], it published fewer than
#: ``LAG_FRACTION * rate`` samples per second ...
LAG_WINDOW = 1.0
LAG_FRACTION = 0.9
#: ... at most once per this many seconds.
LAG_WARNING_PERIOD = 10.0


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
    start_paused: bool
    markers: bool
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
    "rate": (
        200.0,
        f"JointState / torque publishing rate [Hz] (0 < rate <= {MAX_RATE:g}); the walk plays "
        "at its true speed whatever the rate; may change at runtime",
    ),
    "loop": (
        True,
        "walk forever (true) or walk 'steps' steps and exit (false); may change at runtime "
        "(set to false, the walk ends after step 'steps' or the current step, if later)",
    ),
    "steps": (1, "steps in the JointTrajectory, and steps walked when loop is false (int >= 1)"),
    "first_stance_leg": ("left", "stance leg of the first step: left or right"),
    "frame_id": ("world", "header.frame_id of JointState, JointTrajectory and the markers"),
    "start_paused": (
        False,
        "start with the walk stopped at step 0 and publish no JointState until the "
        "~/start service (std_srvs/Trigger) is called",
    ),
    "markers": (
        False,
        f"also publish the walker (legs, hip, feet, ground line) as a "
        f"visualization_msgs/MarkerArray, at most {MARKER_RATE:g} Hz",
    ),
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
    "robot_description_topic": (
        "robot_description",
        "std_msgs/String topic of the robot's URDF: the gait file's own, else the walking URDF "
        "(transient local, published once)",
    ),
    "markers_topic": ("walker_markers", "visualization_msgs/MarkerArray topic of the walker"),
}
#: Topic parameters: the ``*_topic`` entries of :data:`PARAMETERS`, by short name.
TOPIC_KEYS: tuple[str, ...] = (*DEFAULT_TOPICS, "robot_description", "markers")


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


def launch_text(value: Any) -> str:
    """A parameter value as a launch argument string (``true``/``false`` for booleans)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def launch_overrides(arguments: dict[str, str]) -> dict[str, Any]:
    """Parameters to pass after the parameter file: the launch ``arguments`` (name -> text)
    that differ from their defaults, converted to the parameter's type.

    Arguments left at their default are not passed, so the parameter file decides them.
    Raises :class:`ConfigError` for an unknown name or a value of the wrong type.
    """
    overrides: dict[str, Any] = {}
    for name, text in arguments.items():
        if name not in PARAMETERS:
            raise ConfigError(f"unknown parameter {name!r}; parameters: {', '.join(PARAMETERS)}")
        default = PARAMETERS[name][0]
        if text == launch_text(default):
            continue
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false"):
                    raise ValueError(text)
                overrides[name] = text.lower() == "true"
            else:
                overrides[name] = type(default)(text)
        except ValueError:
            raise ConfigError(
                f"launch argument {name}:={text!r} is not a {type(default).__name__}"
            ) from None
    return overrides


def check_rate(value: Any) -> float:
    """``rate`` as a float in ``(0, MAX_RATE]`` Hz, or :class:`ConfigError` saying why not."""
    rate = _typed("rate", value, float)
    if not (math.isfinite(rate) and rate > 0):
        raise ConfigError(f"parameter 'rate' must be a positive number of Hz, got {rate!r}")
    if rate > MAX_RATE:
        raise ConfigError(
            f"parameter 'rate' must be <= {MAX_RATE:g} Hz (the node's ceiling), got {rate:g}"
        )
    return rate


def declare_parameters(node: Node) -> Config:
    """Declare every parameter (with its description) on ``node`` and validate them.

    All but :data:`RUNTIME_PARAMETERS` are declared read-only, so ``ros2 param set`` on
    them fails instead of silently changing nothing.
    """
    values: dict[str, Any] = {}
    for name, (default, description) in PARAMETERS.items():
        descriptor = ParameterDescriptor(
            description=description,
            dynamic_typing=True,
            read_only=name not in RUNTIME_PARAMETERS,
        )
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
    rate = check_rate(values["rate"])
    steps = _typed("steps", values["steps"], int)
    if steps < 1:
        raise ConfigError(f"parameter 'steps' must be >= 1, got {steps}")
    leg = _typed("first_stance_leg", values["first_stance_leg"], str)
    if leg not in LEGS:
        raise ConfigError(f"parameter 'first_stance_leg' must be one of {list(LEGS)}, got {leg!r}")
    topics = {}
    for key in TOPIC_KEYS:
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
        start_paused=_typed("start_paused", values["start_paused"], bool),
        markers=_typed("markers", values["markers"], bool),
        topics=topics,
    )


def robot_description(gait: Gait) -> str:
    """The URDF a gait's JointStates name: the one its file records (your robot), else the
    walking URDF of its parameters."""
    if gait.robot is not None:
        return str(gait.robot["urdf"])
    return walking_urdf(gait.params)


def _duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def trajectory_message(
    points: TrajectoryPoints, frame_id: str, joint_names: Sequence[str] = LEG_JOINT_NAMES
) -> JointTrajectory:
    """``JointTrajectory`` of the leg joints; ``header.stamp = 0`` means "start on receipt"."""
    msg = JointTrajectory()
    msg.header.frame_id = frame_id
    msg.joint_names = list(joint_names)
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


class LagMonitor:
    """Tells when the samples published over a window fall short of the rate.

    ``tick(now)`` is called once per published sample with the clock time [s]; at the end of
    each window of :data:`LAG_WINDOW` s it returns the achieved rate [Hz] if it was below
    ``LAG_FRACTION * rate``, else ``None``.
    """

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self._start: float | None = None
        self._count = 0

    def restart(self, rate: float | None = None) -> None:
        """Start a new window (after a pause or a change of rate)."""
        if rate is not None:
            self.rate = rate
        self._start = None
        self._count = 0

    def tick(self, now: float) -> float | None:
        if self._start is None:
            self._start, self._count = now, 0
            return None
        self._count += 1
        elapsed = now - self._start
        if elapsed < LAG_WINDOW:
            return None
        achieved = self._count / elapsed
        self._start, self._count = now, 0
        return achieved if achieved < LAG_FRACTION * self.rate else None


def _stamp(ns: int) -> TimeMsg:
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _point(x: float, z: float) -> Point:
    return Point(x=x, y=0.0, z=z)


def walker_markers(
    s: WalkingSample, leg_length: float, slope: float, frame_id: str, stamp: TimeMsg
) -> MarkerArray:
    """The walker at sample ``s`` for RViz, in the x-z plane of ``frame_id`` [m].

    Markers (namespace ``compass_gait``): 0 and 1 the left and right legs (hip to foot,
    ``foot = hip + l (sin theta, -cos theta)`` for a leg at absolute angle ``theta``), 2 the
    hip, 3 the feet, 4 the ground line ``z = -x tan(slope)`` (slope positive downhill
    toward +x) under the walker, 2 l either side of the hip.
    """
    hip_x, hip_z, left, right = s.position
    hip = (hip_x, hip_z)
    feet = [
        (hip_x + leg_length * math.sin(a), hip_z - leg_length * math.cos(a)) for a in (left, right)
    ]
    ground = [
        (hip_x + dx, -(hip_x + dx) * math.tan(slope)) for dx in (-2 * leg_length, 2 * leg_length)
    ]

    def marker(
        ident: int,
        kind: int,
        points: list[tuple[float, float]],
        size: float,
        rgb: tuple[float, float, float],
    ) -> Marker:
        m = Marker(ns="compass_gait", id=ident, type=kind, action=Marker.ADD)
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = size
        m.color.r, m.color.g, m.color.b = rgb
        m.color.a = 1.0
        if kind == Marker.SPHERE:
            m.pose.position = _point(*points[0])
        else:
            m.points = [_point(x, z) for x, z in points]
        return m

    return MarkerArray(
        markers=[
            marker(
                0, Marker.LINE_STRIP, [(hip_x, hip_z), feet[0]], 0.03 * leg_length, (0.1, 0.4, 0.9)
            ),
            marker(
                1, Marker.LINE_STRIP, [(hip_x, hip_z), feet[1]], 0.03 * leg_length, (0.9, 0.3, 0.1)
            ),
            marker(2, Marker.SPHERE, [hip], 0.1 * leg_length, (0.2, 0.2, 0.2)),
            marker(3, Marker.SPHERE_LIST, feet, 0.05 * leg_length, (0.2, 0.2, 0.2)),
            marker(4, Marker.LINE_STRIP, ground, 0.01 * leg_length, (0.4, 0.6, 0.3)),
        ]
    )


class GaitPublisher(Node):
    """The node; raises :class:`ConfigError` from the constructor on bad parameters.

    Walking time runs with the node clock: each tick samples the walk at
    ``t = t_resume + (now - clock_resume)`` and stamps the message with ``now``, so a
    message's stamp minus its walking time is the same for the whole walk whatever the
    rate, and a late tick only makes the stream coarser, never slower.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.config = declare_parameters(self)
        self.gait = self._load_gait()
        self.walk = Walk(self.gait, self.config.first_stance_leg)
        #: The joints of the gait's own URDF, when its file records one (else the walking
        #: URDF's :data:`JOINT_NAMES`).
        self.robot_joints = (
            RobotJoints.of(self.gait.model()) if self.gait.robot is not None else None
        )
        gap = periodicity_gap(self.gait)
        if gap > PERIODICITY_TOLERANCE:
            self.get_logger().warning(
                f"gait {self.gait.name!r} is not periodic (|S q_N - q_0| = {gap:.3g} rad): "
                "leg angles jump at each heel strike"
            )
        #: True once a finite walk has ended and lingered (never for loop = true).
        self.finished = False
        # Nothing is published before every parameter and the gait are known to be valid.
        cfg = self.config
        self.rate = cfg.rate
        self.loop = cfg.loop
        #: Steps of a finite walk: ``steps``, or more when ``loop`` was set false late.
        self.walk_steps = cfg.steps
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
        robot_pub = self.create_publisher(String, cfg.topics["robot_description"], latched)
        self._marker_pub = (
            self.create_publisher(MarkerArray, cfg.topics["markers"], stream)
            if cfg.markers
            else None
        )
        self._last_markers_ns: int | None = None
        self._layout = torque_layout()
        self._linger: Timer | None = None
        self._step = -1
        self._ended = False
        self._lag = LagMonitor(self.rate)
        # Walking time [s] at the last start, and the clock time [ns] of that start.
        self._walk_time_at_start = 0.0
        self._clock_at_start = self.get_clock().now().nanoseconds
        #: False while stopped (``start_paused``, ``~/stop``): nothing is streamed.
        self.running = not cfg.start_paused
        # The robot whose joints the JointStates name, for robot_state_publisher and RViz.
        robot_pub.publish(String(data=robot_description(self.gait)))
        points = self.walk.trajectory(cfg.steps)
        if self.robot_joints is None:
            self._traj_pub.publish(trajectory_message(points, cfg.frame_id))
        else:
            self._traj_pub.publish(
                trajectory_message(
                    self.robot_joints.trajectory(points, self.walk),
                    cfg.frame_id,
                    self.robot_joints.names,
                )
            )
        if not self.running:
            self._announce_step(0)
        self._timer = self.create_timer(1.0 / self.rate, self._tick)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.get_logger().info(
            f"gait {self.gait.name!r}: {self.gait.intervals} intervals, step time "
            f"{self.walk.step_time:.6g} s, actuation {self.gait.actuation}; publishing "
            f"{cfg.topics['joint_states']} and {cfg.topics['torques']} at {self.rate:g} Hz, "
            f"{cfg.steps} step(s) on {cfg.topics['trajectory']}, "
            + ("walking until shut down" if self.loop else f"walking {cfg.steps} step(s)")
            + ("; paused until ~/start is called" if not self.running else "")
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

    # -- walking time ------------------------------------------------------------------------
    def walking_time(self, now_ns: int) -> float:
        """Walking time [s] at clock time ``now_ns`` (it stands still while stopped)."""
        if not self.running:
            return self._walk_time_at_start
        return self._walk_time_at_start + (now_ns - self._clock_at_start) * 1e-9

    def _clock_of(self, walking_time: float) -> int:
        return self._clock_at_start + round((walking_time - self._walk_time_at_start) * 1e9)

    def end_time(self) -> float | None:
        """Walking time [s] at which a finite walk ends (``None`` while looping)."""
        if self.loop:
            return None
        return self.walk_steps * self.walk.step_time

    # -- parameters at runtime ---------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # Read-only parameters never reach this callback (rclpy rejects them first).
        changes: dict[str, Any] = {}
        try:
            for p in params:
                if p.name == "rate":
                    changes["rate"] = check_rate(p.value)
                elif p.name == "loop":
                    changes["loop"] = _typed("loop", p.value, bool)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self._ended and changes:
            return SetParametersResult(
                successful=False, reason="the walk has ended; the node is shutting down"
            )
        if "loop" in changes and changes["loop"] != self.loop:
            self._set_loop(changes["loop"])
        if "rate" in changes and changes["rate"] != self.rate:
            self.rate = changes["rate"]
            self._timer.timer_period_ns = round(1e9 / self.rate)
            self._lag.restart(self.rate)
            self.get_logger().info(f"publishing at {self.rate:g} Hz")
        return SetParametersResult(successful=True)

    def _set_loop(self, loop: bool) -> None:
        self.loop = loop
        if loop:
            self.get_logger().info("walking until shut down")
            return
        # A walk ends at a heel strike: after step `steps`, or after the current step if
        # that one is later.
        now = self.walking_time(self.get_clock().now().nanoseconds)
        current = math.floor(now / self.walk.step_time) + 1
        self.walk_steps = max(self.config.steps, current)
        self.get_logger().info(f"walking {self.walk_steps} step(s)")

    # -- services ----------------------------------------------------------------------------
    def _where(self) -> str:
        t = self._walk_time_at_start
        return f"t = {t:.6g} s (step {math.floor(t / self.walk.step_time)})"

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        if self._ended:
            response.success, response.message = False, "the walk has ended"
        elif self.running:
            response.success, response.message = False, "already walking"
        else:
            self._clock_at_start = self.get_clock().now().nanoseconds
            self.running = True
            self._lag.restart()
            self._timer.reset()
            t = self._walk_time_at_start
            response.success = True
            response.message = (
                f"walking from t = {t:.6g} s (step {math.floor(t / self.walk.step_time)})"
            )
            self.get_logger().info(response.message)
            self._tick()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        if self._ended:
            response.success, response.message = False, "the walk has ended"
        elif not self.running:
            response.success, response.message = False, "already stopped"
        else:
            now_ns = self.get_clock().now().nanoseconds
            self._walk_time_at_start = self.walking_time(now_ns)
            self._clock_at_start = now_ns
            self.running = False
            t = self._walk_time_at_start
            response.success = True
            response.message = (
                f"stopped at t = {t:.6g} s (step {math.floor(t / self.walk.step_time)})"
            )
            self.get_logger().info(response.message)
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        if self._ended:
            response.success, response.message = False, "the walk has ended"
            return response
        self._walk_time_at_start = 0.0
        self._clock_at_start = self.get_clock().now().nanoseconds
        self._lag.restart()
        self._announce_step(0)
        response.success = True
        response.message = f"reset to step 0, stance leg {self.config.first_stance_leg}" + (
            "" if self.running else " (stopped)"
        )
        self.get_logger().info(response.message)
        return response

    # -- publishing --------------------------------------------------------------------------
    def _announce_step(self, step: int) -> None:
        self._step = step
        self._step_pub.publish(UInt32(data=step))
        self._stance_pub.publish(String(data=self.walk.stance_leg(step)))

    def _tick(self) -> None:
        if not self.running:
            return
        now_ns = self.get_clock().now().nanoseconds
        t = self.walking_time(now_ns)
        end = self.end_time()
        if end is not None and t >= end:
            # The last sample is the pre-impact state of the last step, stamped with the
            # clock time of that instant.
            self._publish(self.walk.sample_at(end, self.walk_steps), self._clock_of(end))
            self._timer.cancel()
            self._ended = True
            self.get_logger().info(f"walked {self.walk_steps} step(s); exiting")
            self._linger = self.create_timer(LINGER, self._finish)
            return
        self._publish(self.walk.sample_at(t), now_ns)
        achieved = self._lag.tick(now_ns * 1e-9)
        if achieved is not None:
            self.get_logger().warning(
                f"published {achieved:.0f} samples/s over the last {LAG_WINDOW:g} s for a "
                f"rate of {self.rate:g} Hz: this machine cannot keep up (the walk keeps its "
                "speed; the stream is coarser)",
                throttle_duration_sec=LAG_WARNING_PERIOD,
            )

    def _publish(self, s: WalkingSample, stamp_ns: int) -> None:
        joint = JointState()
        joint.header.stamp = _stamp(stamp_ns)
        joint.header.frame_id = self.config.frame_id
        if self.robot_joints is None:
            joint.name = list(JOINT_NAMES)
            joint.position = list(s.position)
            joint.velocity = list(s.velocity)
            joint.effort = list(s.effort)
        else:
            joint.name = list(self.robot_joints.names)
            position, velocity, effort = self.robot_joints.joint_state(s)
            joint.position, joint.velocity, joint.effort = (
                list(position),
                list(velocity),
                list(effort),
            )
        self._joint_pub.publish(joint)
        self._torque_pub.publish(
            Float64MultiArray(layout=self._layout, data=list(s.actuator_torques))
        )
        if s.step != self._step:
            self._announce_step(s.step)
        if self._marker_pub is not None and (
            self._last_markers_ns is None or stamp_ns - self._last_markers_ns >= 1e9 / MARKER_RATE
        ):
            self._last_markers_ns = stamp_ns
            params = self.gait.params
            self._marker_pub.publish(
                walker_markers(
                    s, params.leg_length, params.slope, self.config.frame_id, joint.header.stamp
                )
            )

    def _finish(self) -> None:
        if self._linger is not None:
            self._linger.cancel()
        self.finished = True


#: The longest the spin loop waits before looking at the shutdown flag [s].
SIGNAL_POLL = 0.1


def _ros_arguments_error(exc: Exception) -> str:
    # rcl's message: "failed to initialize rcl: <reason>, at <file>:<line>, at ..."
    text = str(exc).replace("failed to initialize rcl: ", "")
    return re.sub(r", at [^,]*:\d+", "", text).strip()


def run(argv: Sequence[str], signals: ShutdownSignals) -> int:
    """Run the node with command line ``argv``; returns the exit code (see
    :func:`compass_dmoc_ros.gait_publisher.main`). ``signals`` are installed already."""
    logger = rclpy.logging.get_logger(NODE_NAME)
    node: GaitPublisher | None = None
    try:
        # rcl logs its own "Failed to parse global arguments" before raising; the node says
        # what was wrong in one line instead.
        rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.FATAL)
        try:
            rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
        except rclpy_implementation.RCLError as exc:
            logger.error(f"invalid ROS arguments: {_ros_arguments_error(exc)}")
            return 2
        finally:
            rclpy.logging.set_logger_level("rcl", rclpy.logging.LoggingSeverity.UNSET)
        node = GaitPublisher()
        # From here a signal only sets the flag the loop polls: raised inside the executor's
        # constructor it would leave a half-built executor whose finalizer fails.
        signals.interrupt = False
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not signals.requested and not node.finished:
            executor.spin_once(timeout_sec=SIGNAL_POLL)
        return 0
    except ConfigError as exc:
        logger.error(str(exc))
        return 2
    finally:
        signals.interrupt = False
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()

"""Export a walk as a ROS 2 bag (``ros2 bag play`` it), written with ``rosbags`` (no ROS needed).

The bag holds the messages the ``gait_publisher`` node publishes, sampled the same way
(:class:`compass_dmoc.gaits.walking.Walk` at ``t_i = i / rate``, walking ``steps`` steps):

* ``/joint_states`` sensor_msgs/msg/JointState at ``rate`` (the walking URDF's joints, or
  for a gait file recording the user's URDF its ankle and hip joints, as the node);
* ``/joint_torques`` std_msgs/msg/Float64MultiArray at ``rate`` (actuator torques
  ``left_ankle, right_ankle, hip``, layout filled);
* ``/gait_trajectory`` trajectory_msgs/msg/JointTrajectory once, at the start (offered
  transient local, like the node);
* ``/gait_step`` std_msgs/msg/UInt32 and ``/stance_leg`` std_msgs/msg/String at the start
  of every step (transient local).

Message stamps and bag timestamps are ``start_time + t_i``. Output: ``FILE.mcap`` (one
MCAP file, the rosbag2 metadata inside), ``FILE.db3`` (one sqlite3 file) or, for any
other name, a rosbag2 directory (``metadata.yaml`` + storage file). Files are written in
a temporary directory beside the target and moved into place, never half-written.

Every topic carries the RIHS01 hash of its message type (REP 2011), read from the type
description the ROS 2 message packages install (``share/<package>/msg/<Type>.json``), or
computed by ``rosbags`` from its Jazzy type store when those packages are absent (the
two agree, a test checks it). rosbag2 Jazzy reads a single MCAP file's topics from its
channels, so each MCAP channel records the hash under ``topic_type_hash`` beside
``offered_qos_profiles``, as rosbag2's own MCAP writer does.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..gait_file import Gait
from .walking import (
    ACTUATOR_TORQUE_NAMES,
    DEFAULT_TOPICS,
    JOINT_NAMES,
    LEG_JOINT_NAMES,
    RobotJoints,
    Walk,
    WalkingError,
    sample_times,
)

#: Storage plugins by single-file suffix.
STORAGE_BY_SUFFIX: dict[str, str] = {".mcap": "mcap", ".db3": "sqlite3"}
#: Type store of the messages (ROS 2 Jazzy definitions).
TYPESTORE_NAME = "ROS2_JAZZY"
#: MCAP channel metadata key of the type hash, as rosbag2 Jazzy writes and reads it.
TYPE_HASH_KEY = "topic_type_hash"


class BagError(ValueError):
    """The bag cannot be written where or how it was asked for."""


@dataclass(frozen=True)
class BagSummary:
    """What was written.

    Attributes
    ----------
    path : the bag (file or directory)
    storage : "mcap" or "sqlite3"
    counts : messages per topic
    start_time_ns, end_time_ns : bag time of the first and last message [ns]
    steps, rate : steps walked, sampling rate [Hz]
    """

    path: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)
    start_time_ns: int = 0
    end_time_ns: int = 0
    steps: int = 1
    rate: float = 200.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "storage": self.storage,
            "counts": dict(self.counts),
            "start_time_ns": self.start_time_ns,
            "end_time_ns": self.end_time_ns,
            "duration_s": (self.end_time_ns - self.start_time_ns) * 1e-9,
            "steps": self.steps,
            "rate_hz": self.rate,
        }


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def installed_type_hash(msgtype: str) -> str | None:
    """RIHS01 hash of ``msgtype`` (``package/msg/Type``) from the installed type description.

    rosidl installs ``share/<package>/msg/<Type>.json`` with the type's ``type_hashes``;
    they are looked up under each ``AMENT_PREFIX_PATH`` entry (a sourced ROS install),
    then under this interpreter's prefix (the ROS 2 wheels). ``None`` if none is found.
    """
    package, kind, name = msgtype.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        description = Path(prefix) / "share" / package / kind / f"{name}.json"
        if description.is_file():
            hashes = json.loads(description.read_text())["type_hashes"]
            for entry in hashes:
                if entry["type_name"] == msgtype:
                    return str(entry["hash_string"])
    return None


def _add_channel_type_hashes(mcap_file: Path, hashes: dict[str, str]) -> None:
    """Copy ``mcap_file`` with ``topic_type_hash`` added to each channel's metadata.

    rosbags records only ``offered_qos_profiles`` per channel; the records are copied
    unchanged otherwise (header profile, schemas, messages, the rosbag2 metadata record).
    """
    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    copy = mcap_file.with_name(mcap_file.name + ".copy")
    with mcap_file.open("rb") as src, copy.open("wb") as dst:
        reader = make_reader(src)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            raise BagError(f"{mcap_file} has no MCAP summary section")
        out = McapWriter(dst, compression=CompressionType.NONE)
        out.start(profile=header.profile, library=header.library)
        schema_ids = {
            sid: out.register_schema(schema.name, schema.encoding, schema.data)
            for sid, schema in sorted(summary.schemas.items())
        }
        channel_ids = {
            cid: out.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids[channel.schema_id],
                {**channel.metadata, TYPE_HASH_KEY: hashes[channel.topic]},
            )
            for cid, channel in sorted(summary.channels.items())
        }
        for _, channel, message in reader.iter_messages(log_time_order=False):
            out.add_message(
                channel_ids[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        for record in reader.iter_metadata():
            out.add_metadata(record.name, record.metadata)
        out.finish()
    os.replace(copy, mcap_file)


def write_bag(
    gait: Gait,
    path: str | os.PathLike[str],
    *,
    steps: int = 1,
    rate: float = 200.0,
    start_time_ns: int | None = None,
    first_stance: str = "left",
    frame_id: str = "world",
    storage: str | None = None,
    topics: dict[str, str] | None = None,
) -> BagSummary:
    """Write the walk of ``steps`` steps of ``gait`` sampled at ``rate`` [Hz] to ``path``.

    ``start_time_ns`` (default: now) is the stamp of the first sample; ``storage``
    ("mcap" or "sqlite3") is taken from the suffix for ``.mcap`` / ``.db3`` files and
    defaults to "mcap" for a bag directory.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    if steps < 1:
        raise BagError(f"steps must be >= 1, got {steps}")
    walk = Walk(gait, first_stance)
    try:
        times = sample_times(rate, steps * walk.step_time)
    except WalkingError as exc:
        raise BagError(str(exc)) from exc
    target, single, kind = _bag_target(path, storage)
    names = {**DEFAULT_TOPICS, **(topics or {})}
    t0 = time.time_ns() if start_time_ns is None else int(start_time_ns)
    ts = get_typestore(getattr(Stores, TYPESTORE_NAME))
    s = walk.sample(times, steps)
    stamps = t0 + np.round(times * 1e9).astype(np.int64)
    traj = walk.trajectory(steps)
    # a gait of the user's URDF: its ankle and hip joints, as the node publishes them
    joint_names, leg_names = list(JOINT_NAMES), list(LEG_JOINT_NAMES)
    position, velocity, effort = s.position, s.velocity, s.effort
    if gait.robot is not None:
        joints = RobotJoints.of(gait.model())
        joint_names = leg_names = list(joints.names)
        position, velocity, effort = joints.joint_states(s)
        traj = joints.trajectory(traj, walk)

    parent = target.parent if str(target.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=parent))
    bag_dir = tmp / (target.stem if single else target.name)
    counts: dict[str, int] = {}
    try:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        with Writer(bag_dir, version=9, storage_plugin=plugin) as writer:
            conns = _connections(writer, ts, names)
            hashes = {conn.topic: conn.digest for conn in conns.values()}

            def put(key: str, ns: int, msg: Any) -> None:
                writer.write(conns[key], ns, ts.serialize_cdr(msg, msg.__msgtype__))
                counts[_absolute(names[key])] = counts.get(_absolute(names[key]), 0) + 1

            _write_trajectory(put, ts.types, traj, int(stamps[0]), leg_names, frame_id)
            _write_samples(
                put, ts.types, s, stamps, joint_names, position, velocity, effort, frame_id
            )
        if kind == "mcap":
            _add_channel_type_hashes(bag_dir / f"{bag_dir.name}.mcap", hashes)
        if single:
            os.replace(bag_dir / f"{bag_dir.name}{target.suffix}", target)
        else:
            os.rename(bag_dir, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return BagSummary(
        path=target,
        storage=kind,
        counts=counts,
        start_time_ns=int(stamps[0]),
        end_time_ns=int(stamps[-1]),
        steps=steps,
        rate=float(rate),
    )


def _bag_target(path: str | os.PathLike[str], storage: str | None) -> tuple[Path, str | None, str]:
    """``(target, single-file storage from the suffix or None, storage)`` of
    :func:`write_bag`'s ``path`` and ``storage``; :class:`BagError` for a conflict."""
    target = Path(path)
    single = STORAGE_BY_SUFFIX.get(target.suffix)
    if single is not None and storage is not None and storage != single:
        raise BagError(
            f"{target.name!r} has suffix {target.suffix!r} (storage {single}) but storage "
            f"{storage!r} was asked for"
        )
    kind = single or storage or "mcap"
    if kind not in STORAGE_BY_SUFFIX.values():
        raise BagError(f"storage must be 'mcap' or 'sqlite3', got {kind!r}")
    if single is None and target.exists():
        raise BagError(f"bag directory {str(target)!r} exists already; not overwriting it")
    if target.is_dir():
        raise BagError(f"{str(target)!r} is a directory; expected a bag file name")
    return target, single, kind


def _qos(durability: Any) -> Any:
    """The QoS profile of a topic of the bag: reliable, keep last (1 for transient local,
    50 for volatile), no deadline or lifespan."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
    from rosbags.interfaces import QosTime as QT

    never = QT(sec=0, nsec=0)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if durability is QosDurability.TRANSIENT_LOCAL else 50,
        reliability=QosReliability.RELIABLE,
        durability=durability,
        deadline=never,
        lifespan=never,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never,
        avoid_ros_namespace_conventions=False,
    )


def _connections(writer: Any, ts: Any, names: dict[str, str]) -> dict[str, Any]:
    """The bag's connections by topic key, the streamed topics volatile, the others
    transient local, each with its message definition and RIHS01 type hash."""
    from rosbags.interfaces import QosDurability

    types = ts.types
    latched, stream = _qos(QosDurability.TRANSIENT_LOCAL), _qos(QosDurability.VOLATILE)
    streamed = ("joint_states", "torques")  # the others are transient local
    return {
        key: writer.add_connection(
            _absolute(names[key]),
            msgtype.__msgtype__,
            msgdef=ts.generate_msgdef(msgtype.__msgtype__, ros_version=2)[0],
            rihs01=installed_type_hash(msgtype.__msgtype__) or ts.hash_rihs01(msgtype.__msgtype__),
            offered_qos_profiles=[stream if key in streamed else latched],
        )
        for key, msgtype in (
            ("trajectory", types["trajectory_msgs/msg/JointTrajectory"]),
            ("step", types["std_msgs/msg/UInt32"]),
            ("stance_leg", types["std_msgs/msg/String"]),
            ("joint_states", types["sensor_msgs/msg/JointState"]),
            ("torques", types["std_msgs/msg/Float64MultiArray"]),
        )
    }


def _write_trajectory(
    put: Any, types: Any, traj: Any, stamp_ns: int, leg_names: list[str], frame_id: str
) -> None:
    """The whole step's JointTrajectory, once, at the first sample's stamp."""
    header_t = types["std_msgs/msg/Header"]
    time_t = types["builtin_interfaces/msg/Time"]
    duration_t = types["builtin_interfaces/msg/Duration"]
    traj_t = types["trajectory_msgs/msg/JointTrajectory"]
    point_t = types["trajectory_msgs/msg/JointTrajectoryPoint"]
    empty = np.zeros(0, dtype=np.float64)
    points = []
    for j in range(traj.time_from_start.shape[0]):
        ns = int(round(float(traj.time_from_start[j]) * 1e9))
        points.append(
            point_t(
                positions=traj.position[j].copy(),
                velocities=traj.velocity[j].copy(),
                accelerations=empty,
                effort=traj.effort[j].copy(),
                time_from_start=duration_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
            )
        )
    put(
        "trajectory",
        stamp_ns,
        traj_t(
            header=header_t(stamp=time_t(sec=0, nanosec=0), frame_id=frame_id),
            joint_names=leg_names,
            points=points,
        ),
    )


def _write_samples(
    put: Any,
    types: Any,
    s: Any,
    stamps: Any,
    joint_names: list[str],
    position: Any,
    velocity: Any,
    effort: Any,
    frame_id: str,
) -> None:
    """Per sample: the joint states and actuator torques; the step number and stance leg
    whenever a step begins."""
    header_t = types["std_msgs/msg/Header"]
    time_t = types["builtin_interfaces/msg/Time"]
    joint_state_t = types["sensor_msgs/msg/JointState"]
    array_t = types["std_msgs/msg/Float64MultiArray"]
    layout_t = types["std_msgs/msg/MultiArrayLayout"]
    dim_t = types["std_msgs/msg/MultiArrayDimension"]
    uint32_t = types["std_msgs/msg/UInt32"]
    string_t = types["std_msgs/msg/String"]

    def stamp(ns: int) -> Any:
        return time_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    layout = layout_t(
        dim=[
            dim_t(
                label=",".join(ACTUATOR_TORQUE_NAMES),
                size=len(ACTUATOR_TORQUE_NAMES),
                stride=len(ACTUATOR_TORQUE_NAMES),
            )
        ],
        data_offset=0,
    )
    current = -1
    for i in range(len(s)):
        ns = int(stamps[i])
        if int(s.step[i]) != current:
            current = int(s.step[i])
            put("step", ns, uint32_t(data=current))
            put("stance_leg", ns, string_t(data=s.stance_leg(i)))
        put(
            "joint_states",
            ns,
            joint_state_t(
                header=header_t(stamp=stamp(ns), frame_id=frame_id),
                name=joint_names,
                position=position[i].copy(),
                velocity=velocity[i].copy(),
                effort=effort[i].copy(),
            ),
        )
        put("torques", ns, array_t(layout=layout, data=s.actuator_torques[i].copy()))

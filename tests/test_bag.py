"""``compass-dmoc export-bag``: the bag, read back with rosbags and with the ``mcap``
readers, holds the walk's samples and the type hashes rosbag2 reads."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest_ros import expected_walk, sine_gait

pytest.importorskip("rosbags")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.interfaces import QosDurability  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from compass_dmoc.cli import main  # noqa: E402
from compass_dmoc.gaits.bag import installed_type_hash  # noqa: E402
from compass_dmoc.gaits.registry import named_gait  # noqa: E402
from compass_dmoc.gaits.walking import ACTUATOR_TORQUE_NAMES, JOINT_NAMES, LEG_JOINT_NAMES  # noqa: E402

START = "1700000000.123456789"  # s since the epoch, to the ns


def read_bag(path):
    """``{topic: [(bag timestamp, message)]}`` and ``{topic: (msgtype, durability)}``."""
    out: dict[str, list] = {}
    info = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn in reader.connections:
            qos = conn.ext.offered_qos_profiles
            info[conn.topic] = (conn.msgtype, qos[0].durability if qos else None)
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out, info


TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/joint_torques": "std_msgs/msg/Float64MultiArray",
    "/gait_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/gait_step": "std_msgs/msg/UInt32",
    "/stance_leg": "std_msgs/msg/String",
}


def wheel_type_hash(msgtype: str) -> str:
    """The RIHS01 hash the ROS 2 message wheel installed for ``msgtype``."""
    package, kind, name = msgtype.split("/")
    description = Path(sys.prefix) / "share" / package / kind / f"{name}.json"
    if not description.is_file():
        pytest.skip(f"no installed type description {description}")
    hashes = json.loads(description.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == msgtype)


def read_mcap(path):
    """``{topic: [(log time, message)]}`` decoded by ``mcap_ros2``, after checking that the
    file follows the MCAP ``ros2`` profile and carries the hashes rosbag2 reads."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {c.topic for c in summary.channels.values()} == set(TYPES)
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert (schema.name, schema.encoding) == (TYPES[channel.topic], "ros2msg")
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"] == wheel_type_hash(schema.name)
            assert "durability:" in channel.metadata["offered_qos_profiles"]
        (record,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        info = yaml.safe_load(record.metadata["serialized_metadata"])
        topics = info["topics_with_message_count"]  # the bagfile information, unwrapped
        assert {
            t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
            for t in topics
        } == {topic: wheel_type_hash(msgtype) for topic, msgtype in TYPES.items()}
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def check_bag(path, gait, steps: int, rate: float, first_left: bool = True) -> None:
    msgs, info = read_bag(path)
    check_messages(msgs, gait, steps, rate, first_left)
    assert info == {
        "/joint_states": ("sensor_msgs/msg/JointState", QosDurability.VOLATILE),
        "/joint_torques": ("std_msgs/msg/Float64MultiArray", QosDurability.VOLATILE),
        "/gait_trajectory": ("trajectory_msgs/msg/JointTrajectory", QosDurability.TRANSIENT_LOCAL),
        "/gait_step": ("std_msgs/msg/UInt32", QosDurability.TRANSIENT_LOCAL),
        "/stance_leg": ("std_msgs/msg/String", QosDurability.TRANSIENT_LOCAL),
    }
    if Path(path).suffix == ".mcap":
        check_messages(read_mcap(path), gait, steps, rate, first_left)


def check_messages(msgs, gait, steps: int, rate: float, first_left: bool) -> None:
    """The messages ``{topic: [(timestamp, message)]}`` are the expected walk."""
    count = int(np.floor(steps * gait.step_time * rate * (1 + 1e-12))) + 1
    times = np.arange(count) / rate
    exp = expected_walk(gait, times, first_left=first_left, steps=steps)
    start_ns = 1_700_000_000_123_456_789
    stamps = start_ns + np.round(times * 1e9).astype(np.int64)
    js = msgs["/joint_states"]
    assert len(js) == count
    bag_t = np.array([t for t, _ in js])
    head_t = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in js])
    np.testing.assert_array_equal(bag_t, stamps)
    np.testing.assert_array_equal(head_t, stamps)
    assert all(list(m.name) == list(JOINT_NAMES) and m.header.frame_id == "world" for _, m in js)
    for key in ("position", "velocity", "effort"):
        got = np.array([getattr(m, key) for _, m in js])
        np.testing.assert_allclose(got, exp[key], rtol=0, atol=1e-12)
    tq = msgs["/joint_torques"]
    assert len(tq) == count
    np.testing.assert_allclose(
        np.array([m.data for _, m in tq]), exp["torques"], rtol=0, atol=1e-12
    )
    dim = tq[0][1].layout.dim
    assert [(d.label, d.size, d.stride) for d in dim] == [(",".join(ACTUATOR_TORQUE_NAMES), 3, 3)]
    # Steps and stance legs at the first sample of every step.
    steps_msgs = msgs["/gait_step"]
    assert [m.data for _, m in steps_msgs] == list(range(steps))
    first_of_step = [int(np.flatnonzero(exp["step"] == k)[0]) for k in range(steps)]
    assert [t for t, _ in steps_msgs] == [int(stamps[i]) for i in first_of_step]
    legs = ["left" if (k % 2 == 0) == first_left else "right" for k in range(steps)]
    assert [m.data for _, m in msgs["/stance_leg"]] == legs
    # The trajectory: once, first, the nodes of all steps.
    ((t_traj, traj),) = msgs["/gait_trajectory"]
    assert t_traj == start_ns
    assert list(traj.joint_names) == list(LEG_JOINT_NAMES)
    n = gait.intervals
    assert len(traj.points) == steps * n + 1
    tfs = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points])
    np.testing.assert_allclose(tfs[: n + 1], gait.time, atol=1e-9)
    pos = np.array([p.positions for p in traj.points])
    # Node n is step 1's post-impact node, S q_0 = q_N up to the gait's periodicity.
    np.testing.assert_allclose(pos[: n + 1], gait.q if first_left else gait.q[:, ::-1], atol=1e-12)


def test_export_mcap_file_from_gait_file(tmp_path):
    gait = sine_gait("generalized")
    gait_file = gait.save(tmp_path / "sine.npz")
    out = tmp_path / "walk.mcap"
    args = ["export-bag", str(gait_file), "--out", str(out), "--steps", "3", "--rate", "150"]
    assert main([*args, "--start-time", str(START)]) == 0
    assert out.is_file()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no leftovers
    check_bag(out, gait, steps=3, rate=150.0)


def test_export_named_gait_sqlite_and_directory(tmp_path):
    gait = named_gait("controlled-symmetries", 50)
    for out in (tmp_path / "cs.db3", tmp_path / "cs_bag"):
        args = ["export-bag", "controlled-symmetries", "--out", str(out), "--n-intervals", "50"]
        args += ["--steps", "2", "--rate", "100", "--start-time", str(START)]
        assert main([*args, "--first-stance", "right"]) == 0
        check_bag(out, gait, steps=2, rate=100.0, first_left=False)
    metadata = yaml.safe_load((tmp_path / "cs_bag" / "metadata.yaml").read_text())
    topics = metadata["rosbag2_bagfile_information"]["topics_with_message_count"]
    assert {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"] for t in topics
    } == {topic: wheel_type_hash(msgtype) for topic, msgtype in TYPES.items()}
    (storage,) = (tmp_path / "cs_bag").glob("*.mcap")
    read_mcap(storage)  # the directory's storage file carries the channel hashes too


def test_type_hashes_agree_with_rosbags_typestore():
    """The wheels' RIHS01 hashes and those rosbags computes from its Jazzy type store
    (the fallback when no ROS message package is installed) are the same."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    for msgtype in TYPES.values():
        assert installed_type_hash(msgtype) == wheel_type_hash(msgtype) == ts.hash_rihs01(msgtype)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["moonwalk"], "valid gait names: controlled-symmetries"),
        (["{tmp}/missing.npz"], "does not exist"),
        (["passive", "--rate", "0"], "--rate must be a positive number"),
        (["passive", "--steps", "0"], "--steps must be >= 1"),
        (
            ["passive", "--storage", "sqlite3", "--out", "{tmp}/x.mcap"],
            "(storage mcap) but storage 'sqlite3'",
        ),
    ],
)
def test_export_errors_are_one_line(extra, message, tmp_path, capsys):
    args = ["export-bag", *[a.format(tmp=tmp_path) for a in extra]]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "x.mcap")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("compass-dmoc export-bag: error:") and message in err, err
    assert not (tmp_path / "x.mcap").exists()


def test_existing_bag_directory_is_not_overwritten(tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    assert (
        main(
            [
                "export-bag",
                str(sine_gait().save(tmp_path / "g.npz")),
                "--out",
                str(tmp_path / "bag"),
            ]
        )
        == 2
    )
    assert "exists already" in capsys.readouterr().err
    assert list((tmp_path / "bag").iterdir()) == []

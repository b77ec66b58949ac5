"""The ROS 2 node, on real rclpy and DDS: subscribers in other processes, colcon layout.

Every process runs a few seconds, on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
and in this run's ROS_DOMAIN_ID, and is killed whatever happens.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from conftest_ros import (
    PYTHON,
    Process,
    expected_walk,
    fit_walking_time,
    read_json,
    ros_env,
    run_client,
    start_subscriber,
)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))

pytest.importorskip("rclpy")

from compass_dmoc_ros.node import (  # noqa: E402
    PARAMETERS,
    ConfigError,
    LagMonitor,
    launch_overrides,
    launch_text,
)

from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle  # noqa: E402
from compass_dmoc.gait_file import robot_record  # noqa: E402
from compass_dmoc.gaits.registry import named_gait  # noqa: E402
from compass_dmoc.gaits.walking import ACTUATOR_TORQUE_NAMES, JOINT_NAMES, LEG_JOINT_NAMES  # noqa: E402
from compass_dmoc.model import load_compass_urdf  # noqa: E402
from compass_dmoc.model.urdf import walking_urdf  # noqa: E402

NODE = str(Path(sys.executable).parent / "compass-dmoc-node")
#: Client asking the running node to describe the parameters named in argv.
DESCRIBE = r"""
import json, sys
import rclpy
from rcl_interfaces.srv import DescribeParameters
rclpy.init()
node = rclpy.create_node("describe_client")
client = node.create_client(DescribeParameters, "/gait_publisher/describe_parameters")
if not client.wait_for_service(timeout_sec=15.0):
    sys.exit("no /gait_publisher/describe_parameters service")
future = client.call_async(DescribeParameters.Request(names=sys.argv[1:]))
rclpy.spin_until_future_complete(node, future, timeout_sec=15.0)
if future.result() is None:
    sys.exit("describe_parameters did not answer")
print(json.dumps([[d.name, d.description] for d in future.result().descriptors]))
node.destroy_node()
rclpy.try_shutdown()
"""
#: Client of the running node's set_parameters / get_parameters services (what
#: `ros2 param set/get` call) that also records the JointStates: after 1 s of stream it
#: tries bad values, sets rate := RATE2, streams 1.5 s more, sets loop := false and records
#: until the node stops publishing. Writes JSON to argv[1].
PARAM_CLIENT = r"""
import json, sys, time
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

out, rate2 = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("param_client")
stamps, recv = [], []
positions = []
def on_js(m):
    stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
    positions.append(list(m.position))
    recv.append(time.monotonic())
node.create_subscription(JointState, "joint_states", on_js,
                         QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
setter = node.create_client(SetParameters, "/gait_publisher/set_parameters")
getter = node.create_client(GetParameters, "/gait_publisher/get_parameters")
print("ready", flush=True)
assert setter.wait_for_service(timeout_sec=20.0) and getter.wait_for_service(timeout_sec=20.0)

def spin_for(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)

def call(client, request):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result()

def value(kind, v):
    field = {ParameterType.PARAMETER_DOUBLE: "double_value",
             ParameterType.PARAMETER_STRING: "string_value",
             ParameterType.PARAMETER_BOOL: "bool_value",
             ParameterType.PARAMETER_INTEGER: "integer_value"}[kind]
    return ParameterValue(type=kind, **{field: v})

def set_one(name, kind, v):
    r = call(setter, SetParameters.Request(parameters=[Parameter(name=name, value=value(kind, v))]))
    return [r.results[0].successful, r.results[0].reason]

def get_rate():
    v = call(getter, GetParameters.Request(names=["rate"])).values[0]
    return [v.type, v.double_value]

start = time.monotonic()
while not stamps and time.monotonic() - start < 20:
    spin_for(0.05)
spin_for(1.0)
D, S, B, I = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING,
              ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER)
data = {"bad": {
    "rate_string": set_one("rate", S, "fast"),
    "rate_zero": set_one("rate", D, 0.0),
    "rate_too_high": set_one("rate", D, 5000.0),
    "loop_string": set_one("loop", S, "yes"),
    "gait": set_one("gait", S, "passive"),
    "steps": set_one("steps", I, 3),
}}
data["rate_after_bad"] = get_rate()
data["set_rate"] = set_one("rate", D, rate2)
data["changed_at"] = time.monotonic()
data["rate_after_set"] = get_rate()
spin_for(1.5)
data["set_loop"] = set_one("loop", B, False)
data["loop_set_at"] = time.monotonic()
last = time.monotonic()
while time.monotonic() - recv[-1] < 1.5 and time.monotonic() - last < 15:
    spin_for(0.05)
data.update(stamps=stamps, recv=recv, positions=positions)
with open(out, "w") as fh:
    json.dump(data, fh)
node.destroy_node()
rclpy.try_shutdown()
"""
REPO = Path(__file__).resolve().parent.parent
RATE = 200.0


@pytest.fixture(scope="module")
def cs_gait():
    return named_gait("controlled-symmetries", 100)


@pytest.fixture()
def env(tmp_path):
    return ros_env(tmp_path)


def node_args(*params: str) -> list[str]:
    args = [NODE, "--ros-args"]
    for p in params:
        args += ["-p", p]
    return args


def check_stream(data: dict, gait, rate: float, collect: float, first_left: bool = True) -> None:
    """Values equal the gait's samples, stamps increase, rate holds, legs are continuous."""
    js = data["joint_states"]
    # The machine is shared: a tick may come late (the walk keeps its speed, see above), so
    # the rates are checked to within 30 %, enough to tell any two rates of these tests.
    assert len(js) > 0.6 * collect * rate, f"only {len(js)} JointStates"
    assert all(m["name"] == list(JOINT_NAMES) for m in js)
    assert all(m["frame_id"] == "world" for m in js)
    # Every message holds the walk at its stamp's clock time (the gait plays at its true
    # speed), values equal to the gait file's samples.
    pos = np.array([m["position"] for m in js])
    stamps = np.array([m["stamp"] for m in js], dtype=np.int64)
    first_time, err = fit_walking_time(gait, stamps, pos, first_left=first_left)
    assert err <= 1e-7, f"positions differ from the walk at the stamps' times by {err:.3g}"
    times = (stamps - stamps[0]) * 1e-9 + first_time
    exp = expected_walk(gait, times, first_left=first_left)
    for key, tol in (("position", 1e-7), ("velocity", 1e-6), ("effort", 1e-12)):
        got = np.array([m[key] for m in js])
        # Efforts are constant on an interval: exact except within stamp rounding of a node.
        mismatch = np.abs(got - exp[key]).max(axis=1) > tol
        assert mismatch.mean() <= (0.02 if key == "effort" else 0.0), (
            f"{key} differs from the gait file's samples at {mismatch.sum()} stamps"
        )
    # Torques (no stamp): one per JointState, in order; the two topics' first messages may
    # be lost differently during discovery, so align them by the best shift.
    tq = np.array(data["torques"])
    assert tq.shape[1] == 3 and len(tq) > 0.6 * collect * rate
    fractions = []
    for shift in range(-int(rate), int(rate) + 1):
        lo, hi = max(0, -shift), min(len(tq), len(js) - shift)
        if hi - lo > len(tq) // 2:
            bad = np.abs(tq[lo:hi] - exp["torques"][lo + shift : hi + shift]).max(axis=1) > 1e-9
            fractions.append(bad.mean())
    assert min(fractions) <= 0.02, "torques differ from the gait file's samples"
    assert data["layout"] == [[",".join(ACTUATOR_TORQUE_NAMES), 3, 3], 0]
    # Stamps strictly increase; the rate of the stamps and of the arrivals is the parameter's.
    assert np.all(np.diff(stamps) > 0)
    measured = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    assert abs(measured - rate) <= 0.3 * rate, f"stamp rate {measured:.1f} Hz"
    recv = np.array([m["recv"] for m in js])
    arrivals = (len(recv) - 1) / (recv[-1] - recv[0])
    assert abs(arrivals - rate) <= 0.3 * rate, f"arrival rate {arrivals:.1f} Hz"
    # Across every leg swap in the stream each leg's angle is continuous.
    steps_seen, left_seen = exp["step"], exp["left"]
    swaps = np.flatnonzero(np.diff(steps_seen))
    assert len(swaps) >= 2, "the stream must cover two heel strikes"
    # Between two messages a leg turns at most by the steepest interval's slope times the
    # time between their stamps.
    slope = np.max(np.abs(np.diff(gait.q, axis=0)) / np.diff(gait.time)[:, None])
    legs = pos[:, 2:]
    moved = np.max(np.abs(np.diff(legs, axis=0)), axis=1)
    assert np.all(moved <= slope * np.diff(stamps) * 1e-9 * (1 + 1e-6) + 1e-12)
    stance = np.where(left_seen, legs[:, 0], legs[:, 1])
    assert np.min(np.abs(np.diff(stance)[swaps])) > 0.5  # stance/swing would jump
    # Step counter and stance leg: one message per step (the current one transient local),
    # the legs alternating.
    got_steps = data["step"]
    np.testing.assert_array_equal(np.diff(got_steps), 1)
    assert set(steps_seen[:-1].tolist()) <= set(got_steps)
    legs_expected = ["left" if (k % 2 == 0) == first_left else "right" for k in got_steps]
    assert data["stance"] == legs_expected


def run_stream(tmp_path: Path, env: dict, args: list[str], collect: float = 2.5):
    """Subscriber first, then the walking node; collect, then SIGTERM the node (exit 0)."""
    with ExitStack() as stack:
        sub, out = start_subscriber(tmp_path, env, "stream", 30.0, "stream", collect)
        stack.enter_context(sub)
        node = stack.enter_context(Process(args, env))
        assert sub.wait(40.0) == 0, sub.err
        assert node.proc.poll() is None, f"node stopped early: {node.communicate(5)}"
        node.proc.send_signal(signal.SIGTERM)
        assert node.wait(10.0) == 0, node.err
    return read_json(out)


def test_stream_equals_gait_file_samples(cs_gait, tmp_path, env):
    gait_file = cs_gait.save(tmp_path / "cs.npz")
    data = run_stream(tmp_path, env, node_args(f"gait_file:={gait_file}", f"rate:={RATE}"))
    check_stream(data, cs_gait, RATE, 2.5)


def test_rate_and_loop_change_at_runtime_bad_values_rejected(tmp_path, env):
    """What `ros2 param set` does, through the node's set_parameters service: bad values
    and read-only parameters are rejected with a reason; a new rate changes the stream's
    rate, not the walk's speed; loop := false ends the walk at the next heel strike."""
    gait = named_gait("passive", 40)
    gait_file = gait.save(tmp_path / "passive.npz")
    rate2 = 50.0
    out = tmp_path / "params.json"
    with ExitStack() as stack:
        client = stack.enter_context(Process([PYTHON, "-c", PARAM_CLIENT, str(out), "50"], env))
        client.wait_for_line("ready", 30.0)
        node = stack.enter_context(Process(node_args(f"gait_file:={gait_file}"), env))
        assert client.wait(60.0) == 0, client.err
        assert node.wait(15.0) == 0, node.err  # the walk ended by itself
    data = read_json(out)
    bad = data["bad"]
    assert bad["rate_string"] == [False, "parameter 'rate' must be of type float, got 'fast' (str)"]
    assert bad["rate_zero"] == [False, "parameter 'rate' must be a positive number of Hz, got 0.0"]
    assert bad["rate_too_high"][0] is False and "<= 1000 Hz" in bad["rate_too_high"][1]
    assert bad["loop_string"] == [False, "parameter 'loop' must be of type bool, got 'yes' (str)"]
    assert bad["gait"] == [False, "Trying to set a read-only parameter: gait."]
    assert bad["steps"] == [False, "Trying to set a read-only parameter: steps."]
    assert data["rate_after_bad"] == [3, 200.0]  # PARAMETER_DOUBLE, unchanged
    assert data["set_rate"] == [True, ""] and data["rate_after_set"] == [3, rate2]
    stamps = np.array(data["stamps"], dtype=np.int64)
    recv = np.array(data["recv"])
    before = recv < data["changed_at"]
    after = (recv > data["changed_at"] + 0.1) & (recv < data["loop_set_at"])

    def stamp_rate(sel: np.ndarray) -> float:
        s = stamps[sel]
        return (len(s) - 1) / ((s[-1] - s[0]) * 1e-9)

    # Within 30 % (a shared machine may delay ticks): enough to tell 200 Hz from 50 Hz.
    assert stamp_rate(before) == pytest.approx(RATE, rel=0.3)
    assert stamp_rate(after) == pytest.approx(rate2, rel=0.3)
    # One walk at the gait's own speed throughout: every message is the walk at its stamp.
    positions = np.array(data["positions"])
    first_time, err = fit_walking_time(gait, stamps, positions, steps=None)
    assert err <= 1e-7, f"the walk changed speed with the rate (mismatch {err:.3g})"
    # loop := false: the last message is the pre-impact state of the step that was running.
    times = (stamps - stamps[0]) * 1e-9 + first_time
    last_step_end = np.ceil(times[-2] / gait.step_time) * gait.step_time
    assert times[-1] == pytest.approx(last_step_end, abs=1e-6)
    assert f"walked {round(last_step_end / gait.step_time)} step(s); exiting" in node.err


def test_finite_walk_exits_after_its_steps(tmp_path, env):
    gait_file = named_gait("passive", 20).save(tmp_path / "passive.npz")
    with Process(node_args(f"gait_file:={gait_file}", "loop:=false", "rate:=100"), env) as node:
        assert node.wait(30.0) == 0, node.err
    assert "walked 1 step(s); exiting" in node.err


def test_late_subscriber_gets_trajectory_then_sigterm(cs_gait, tmp_path, env):
    steps = 2
    with ExitStack() as stack:
        node = stack.enter_context(
            Process(
                node_args("gait:=controlled-symmetries", "n_intervals:=100", f"steps:={steps}"),
                env,
            )
        )
        node.wait_for_line("publishing", 30.0, stream="stderr")
        # Joins after the trajectory was published (once, at startup).
        sub, out = start_subscriber(tmp_path, env, "trajectory", 15.0, "late")
        stack.enter_context(sub)
        describe = stack.enter_context(Process([PYTHON, "-c", DESCRIBE, *PARAMETERS], env))
        assert sub.wait(30.0) == 0, sub.err
        assert describe.wait(30.0) == 0, describe.err
        assert node.proc.poll() is None, "node stopped early"
        node.proc.send_signal(signal.SIGTERM)
        assert node.wait(10.0) == 0, node.err
    # Every parameter is declared with its description (what `ros2 param describe` shows).
    described = json.loads(describe.out.strip().splitlines()[-1])
    assert [d[0] for d in described] == list(PARAMETERS)
    assert [d[1] for d in described] == [PARAMETERS[name][1] for name in PARAMETERS]
    assert all(len(d[1]) > 10 for d in described)
    traj = read_json(out)["trajectory"]
    assert traj is not None, "late subscriber received no JointTrajectory"
    assert traj["joint_names"] == list(LEG_JOINT_NAMES)
    assert traj["stamp"] == [0, 0]  # start on receipt (joint_trajectory_controller)
    pts = traj["points"]
    n = cs_gait.intervals
    assert len(pts) == steps * n + 1
    t = np.array([p["t"][0] + 1e-9 * p["t"][1] for p in pts])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(steps * cs_gait.step_time, abs=1e-9)
    pos = np.array([p["positions"] for p in pts])
    vel = np.array([p["velocities"] for p in pts])
    eff = np.array([p["effort"] for p in pts])
    gen = cs_gait.interval_inputs() @ cs_gait.input_map.T
    # Step 0 (left stance): the nodes in (theta_s, theta_ns) order; step 1 swapped.
    np.testing.assert_allclose(pos[:n], cs_gait.q[:n], atol=1e-12)
    np.testing.assert_allclose(vel[:n], cs_gait.dq[:n], atol=1e-12)
    np.testing.assert_allclose(eff[:n], gen, atol=1e-12)
    np.testing.assert_allclose(pos[n:], cs_gait.q[:, ::-1], atol=1e-12)
    np.testing.assert_allclose(vel[n:], cs_gait.dq[:, ::-1], atol=1e-12)
    np.testing.assert_allclose(t[: n + 1], cs_gait.time, atol=1e-9)
    assert np.max(np.abs(np.diff(pos, axis=0))) < 0.05  # continuous legs through the impact


#: (ROS arguments after --ros-args, what the one error line says); {tmp} is the test's
#: temporary folder.
BAD_INPUTS = [
    (["-p", "gait_file:={tmp}/missing.npz"], "does not exist"),
    (["-p", "gait_file:={tmp}/corrupt.npz"], "is not a valid gait file: not a readable NPZ"),
    (["-p", "gait:=moonwalk"], "unknown gait 'moonwalk'; valid gait names: controlled-symmetries"),
    (["-p", "rate:=0.0"], "'rate' must be a positive number"),
    (["-p", "rate:=-5"], "'rate' must be a positive number"),
    (["-p", "rate:=fast"], "'rate' must be of type float"),
    (["-p", "rate:=1000.5"], "'rate' must be <= 1000 Hz (the node's ceiling), got 1000.5"),
    (["-p", "steps:=0"], "'steps' must be >= 1"),
    (
        ["-p", "gait_file:=controlled-symmetries"],
        "gait file 'controlled-symmetries' does not exist",
    ),
    (["-p", "joint_states_topic:=bad topic"], "'joint_states_topic' = 'bad topic' is not a topic"),
    (["-p", "first_stance_leg:=middle"], "'first_stance_leg' must be one of ['left', 'right']"),
    (["-p", "gait:=passive", "-p", "gait_file:={tmp}/corrupt.npz"], "set either 'gait_file' or"),
    (["-p", "start_paused:=3"], "'start_paused' must be of type bool, got 3 (int)"),
    (["-p", "markers_topic:=joint_states", "-p", "markers:=true"], "topic names must be distinct"),
    (["--params-file", "/nonexistent.yaml"], "invalid ROS arguments: Couldn't parse params file"),
    (["-p", "rate"], "invalid ROS arguments: Couldn't parse parameter override rule: '-p rate'"),
]


def test_bad_input_one_error_line_exit_2(tmp_path, env):
    """Bad parameters, an unusable gait and bad ROS arguments: exit 2 and one error line,
    no traceback, nothing published (the processes run side by side to save time)."""
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 this is not a gait")
    with ExitStack() as stack:
        nodes = [
            stack.enter_context(
                Process([NODE, "--ros-args", *[a.format(tmp=tmp_path) for a in ros_args]], env)
            )
            for ros_args, _ in BAD_INPUTS
        ]
        codes = [node.wait(60.0) for node in nodes]
    for (ros_args, reason), node, code in zip(BAD_INPUTS, nodes, codes, strict=True):
        lines = (node.err + node.out).strip().splitlines()
        assert code == 2, (ros_args, code, lines)
        assert len(lines) == 1, (ros_args, lines)
        assert "[ERROR]" in lines[0] and reason in lines[0], (ros_args, lines)


def test_repeated_signals_shut_down_cleanly(tmp_path, env):
    """SIGINT, then more signals shortly after (during shutdown, or while the gait is still
    being computed): exit 0 and no traceback, every time."""
    gait_file = named_gait("passive", 20).save(tmp_path / "passive.npz")
    # (seconds after "publishing" of the first signal or None = during startup, gaps)
    schedules = [(0.0, [0.0]), (0.0, [0.001, 0.001]), (0.1, [0.005]), (0.0, [0.02, 0.0, 0.05])]
    schedules += [(None, [0.01]), (None, [0.0, 0.1])]
    with ExitStack() as stack:
        nodes = [
            stack.enter_context(Process(node_args(f"gait_file:={gait_file}"), env))
            for _ in schedules
        ]
        # Side by side to save time: each node gets its signals on its own schedule.
        for node, (first, gaps) in zip(nodes, schedules, strict=True):
            if first is None:
                time.sleep(0.3)  # rclpy is loading, or the node is starting
            else:
                node.wait_for_line("publishing", 30.0, stream="stderr")
                time.sleep(first)
            node.proc.send_signal(signal.SIGINT)
            for gap in gaps:
                time.sleep(gap)
                node.proc.send_signal(signal.SIGINT)
        codes = [node.wait(15.0) for node in nodes]
    for node, code, schedule in zip(nodes, codes, schedules, strict=True):
        assert code == 0, (schedule, node.err)
        assert "Traceback" not in node.err + node.out, (schedule, node.err)


def test_lag_monitor_reports_a_short_window():
    monitor = LagMonitor(1000.0)
    # 1000 samples in 1 s: keeping up; 500 in the next second: not.
    reports = [monitor.tick(i * 1e-3) for i in range(1001)]
    assert reports[-1] is None and all(r is None for r in reports)
    reports = [monitor.tick(1.0 + i * 2e-3) for i in range(1, 501)]
    assert reports[-1] == pytest.approx(500.0) and all(r is None for r in reports[:-1])
    monitor.restart(400.0)
    assert all(monitor.tick(3.0 + i * 2e-3) is None for i in range(600))


def test_finite_walk_at_high_rate_lasts_its_steps(tmp_path, env):
    """At 1 kHz too the walk plays at the gait's speed: started paused (so that the whole
    walk is received), every message is the walk at its stamp, the first at walking time
    0, the last the pre-impact state at steps T."""
    gait = named_gait("passive", 40)
    gait_file = gait.save(tmp_path / "passive.npz")
    steps, rate = 2, 1000.0
    args = node_args(
        f"gait_file:={gait_file}",
        "loop:=false",
        f"steps:={steps}",
        "rate:=1000",
        "start_paused:=true",
    )
    script = [["wait_services"], ["spin", 0.3], ["call", "start"], ["until_quiet", 1.0]]
    data, node = run_client(tmp_path, env, args, script, "fast")
    js = data["joint_states"]
    assert data["calls"][0][:2] == ["start", True]
    stamps = np.array([m["stamp"] for m in js], dtype=np.int64)
    positions = np.array([m["position"] for m in js])
    first_time, err = fit_walking_time(gait, stamps, positions, steps=steps)
    assert err <= 1e-7, f"the walk does not play at the gait's speed (mismatch {err:.3g})"
    assert first_time == pytest.approx(0.0, abs=0.01)  # published by the ~/start call
    times = (stamps - stamps[0]) * 1e-9 + first_time
    assert times[-1] == pytest.approx(steps * gait.step_time, abs=1e-8)
    end = expected_walk(gait, np.array([steps * gait.step_time]), steps=steps)
    np.testing.assert_allclose(js[-1]["velocity"], end["velocity"][0], atol=1e-12)
    # However many samples the machine managed, the whole walk spans steps T of the clock.
    assert len(js) > 0.2 * rate * steps * gait.step_time
    assert f"walked {steps} step(s); exiting" in node.err
    # loop false: the latched trajectory is exactly the walk streamed, to its last sample.
    check_trajectory(data["trajectory"], gait, steps)
    assert data["trajectory"]["points"][-1]["positions"] == js[-1]["position"][2:]


def check_trajectory(traj: dict, gait, steps: int, first_left: bool = True) -> None:
    """The latched trajectory is the first ``steps`` steps of the walk: its points are the
    walk at the nodes (the legs of conftest_ros.expected_walk), whatever ``loop``."""
    assert traj is not None, "no gait_trajectory received"
    assert traj["joint_names"] == list(LEG_JOINT_NAMES)
    pts = traj["points"]
    assert len(pts) == steps * gait.intervals + 1
    t = np.array([p["t"] for p in pts])
    n, big_t = gait.intervals, gait.step_time
    nominal = np.concatenate([k * big_t + gait.time[:n] for k in range(steps)] + [[steps * big_t]])
    np.testing.assert_allclose(t, nominal, atol=1e-9)  # time_from_start is in whole ns
    # At an impact time k T (k >= 1) the point is the post-impact start of step k.
    at_impact = (
        (np.arange(len(t)) % n == 0) & (np.arange(len(t)) > 0) & (np.arange(len(t)) < len(t) - 1)
    )
    exp = expected_walk(gait, nominal + 1e-12 * at_impact, first_left=first_left, steps=steps)
    for key, field in (("position", "positions"), ("velocity", "velocities"), ("effort", "effort")):
        got = np.array([p[field] for p in pts])
        np.testing.assert_allclose(got, exp[key][:, 2:], atol=1e-8, err_msg=key)


def test_services_robot_description_and_markers(tmp_path, env):
    """start_paused, then ~/start, ~/stop, ~/reset (std_srvs/Trigger); the robot the
    JointStates name (robot_description, parsed by Pinocchio); the walker's markers
    against Pinocchio's kinematics of that robot; the trajectory with loop true."""
    gait = named_gait("passive", 40)
    gait_file = gait.save(tmp_path / "passive.npz")
    steps = 3
    args = node_args(
        f"gait_file:={gait_file}", "start_paused:=true", "markers:=true", f"steps:={steps}"
    )
    script = [
        ["wait_services"], ["spin", 0.5], ["call", "start"], ["spin", 1.2],
        ["call", "stop"], ["spin", 0.6], ["call", "stop"], ["call", "reset"], ["spin", 0.3],
        ["call", "start"], ["spin", 0.6], ["call", "reset"], ["spin", 0.6],
    ]  # fmt: skip
    data, node = run_client(tmp_path, env, args, script, "services")
    calls = {i: c for i, c in enumerate(data["calls"])}
    assert [c[:2] for c in calls.values()] == [
        ["start", True], ["stop", True], ["stop", False], ["reset", True], ["start", True],
        ["reset", True],
    ]  # fmt: skip
    assert calls[0][2] == "walking from t = 0 s (step 0)"
    # The walk stopped at the time it had walked: between the calls' sending and answers.
    stopped_at = float(calls[1][2].split()[4])
    step_at_stop = int(stopped_at // gait.step_time)
    assert calls[1][2] == f"stopped at t = {stopped_at:.6g} s (step {step_at_stop})"
    assert calls[1][3] - calls[0][4] - 0.01 <= stopped_at <= calls[1][4] - calls[0][3] + 0.01
    assert calls[2][2] == "already stopped"
    assert calls[3][2] == "reset to step 0, stance leg left (stopped)"
    assert calls[5][2] == "reset to step 0, stance leg left"
    js = data["joint_states"]
    recv = np.array([m["recv"] for m in js])
    stamps = np.array([m["stamp"] for m in js], dtype=np.int64)
    positions = np.array([m["position"] for m in js])
    sent = {i: c[3] for i, c in calls.items()}
    answered = {i: c[4] for i, c in calls.items()}
    # Paused: nothing before ~/start, nothing between ~/stop and the next ~/start.
    assert not np.any(recv < sent[0])
    assert not np.any((recv > answered[1] + 0.1) & (recv < sent[4]))
    # Each run starts at walking time 0 (a start after a reset, a reset while walking);
    # messages that may cross a call in flight are left out.
    segments = [(sent[0], sent[1]), (sent[4], sent[5]), (answered[5] + 0.05, np.inf)]
    for k, (lo, hi) in enumerate(segments):
        sel = (recv > lo) & (recv < hi)
        assert sel.sum() > 30, f"segment {k}: {sel.sum()} JointStates"
        first_time, err = fit_walking_time(gait, stamps[sel], positions[sel], steps=None)
        assert err <= 1e-7, f"segment {k} is not the walk at its stamps ({err:.3g})"
        if k < 2:
            assert first_time == pytest.approx(0.0, abs=0.02), k
        else:  # the first message after the reset may be missed by the window
            assert first_time < 0.2
    # The step counter restarts at 0 on each reset, the stance leg back to the first leg.
    steps_seen = [m[0] for m in data["step"]]
    assert steps_seen[0] == 0 and steps_seen.count(0) >= 3 and 1 in steps_seen
    assert all(
        leg == ("left" if k % 2 == 0 else "right")
        for (k, _), (leg, _) in zip(data["step"], data["stance"], strict=True)
    )
    # robot_description: a URDF Pinocchio parses, whose joints are the JointState's.
    model = pin.buildModelFromXML(data["robot_description"])
    assert list(model.names)[1:] == list(JOINT_NAMES) == js[0]["name"]
    assert model.nq == len(JOINT_NAMES)
    # Markers: legs, hip, feet at Pinocchio's frames of that robot at the JointState of
    # the same stamp, the ground line under the stance foot; at most 30 Hz.
    pin_data = model.createData()
    by_stamp = {m["stamp"]: np.array(m["position"]) for m in js}
    feet = [model.getFrameId(f"{leg}_foot") for leg in ("left", "right")]
    hip_frame = model.getFrameId("hip")
    matched = 0
    for array in data["markers"]:
        by_id = {m["id"]: m for m in array}
        assert sorted(by_id) == [0, 1, 2, 3, 4]
        assert all(m["ns"] == "compass_gait" and m["frame_id"] == "world" for m in array)
        stamp = by_id[0]["stamp"]
        if stamp not in by_stamp:
            continue
        matched += 1
        q = by_stamp[stamp]
        pin.framesForwardKinematics(model, pin_data, q)
        hip = pin_data.oMf[hip_frame].translation
        foot_points = [pin_data.oMf[f].translation for f in feet]
        np.testing.assert_allclose(by_id[2]["points"][0], hip, atol=1e-9)
        np.testing.assert_allclose(by_id[3]["points"], foot_points, atol=1e-9)
        for leg in (0, 1):
            np.testing.assert_allclose(by_id[leg]["points"], [hip, foot_points[leg]], atol=1e-9)
        ground = np.array(by_id[4]["points"])
        slope = gait.params.slope
        np.testing.assert_allclose(ground[:, 2], -ground[:, 0] * np.tan(slope), atol=1e-12)
        # The stance foot is on the ground (the swing foot of a compass gait scuffs through
        # it at mid-swing, so the foot nearer to the ground is the stance foot).
        height = [abs(p[2] + p[0] * np.tan(slope)) for p in foot_points]
        assert min(height) <= 1e-9
    assert matched > 10
    marker_stamps = np.array([a[0]["stamp"] for a in data["markers"]], dtype=np.int64)
    assert np.min(np.diff(marker_stamps)) >= 1e9 / 30 * 0.999
    # loop true, steps 3: the trajectory still holds the first 3 steps.
    check_trajectory(data["trajectory"], gait, steps)


#: Stands in for ros2cli (no wheel) in the README's workspace lines: ``ros2 run PKG EXE
#: ARGS`` finds the executable as ros2cli does (ament index prefix, lib/PKG/EXE), runs it
#: until it publishes, then sends SIGINT and requires exit 0; ``ros2 launch PKG FILE
#: ARGS`` (``launch`` has no wheel either) checks that the package installed FILE and that
#: every argument is a node parameter of the right type.
ROS2_SHIM = r"""
ros2() {
  case "$1" in
    run)
      local prefix pid
      prefix=$(python -c 'import sys, ament_index_python.packages as index
print(index.get_package_prefix(sys.argv[1]))' "$2")
      local exe="$prefix/lib/$2/$3"
      shift 3
      "$exe" "$@" > "$ROS2_RUN_LOG" 2>&1 &
      pid=$!
      for _ in $(seq 900); do
        grep -q publishing "$ROS2_RUN_LOG" && break
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
      done
      grep -q publishing "$ROS2_RUN_LOG" || { kill -9 "$pid"; return 1; }
      kill -INT "$pid"
      wait "$pid" ;;
    launch)
      python - "${@:2}" <<'PY'
import os, sys
from ament_index_python.packages import get_package_share_directory
from compass_dmoc_ros.node import launch_overrides
package, name, *arguments = sys.argv[1:]
path = os.path.join(get_package_share_directory(package), "launch", name)
assert os.path.isfile(path), f"{path} is not installed"
print("launch overrides:", launch_overrides(dict(a.split(":=", 1) for a in arguments)))
PY
      ;;
    *) echo "ros2 $1: not emulated" >&2; return 1 ;;
  esac
}
"""


def readme_workspace_lines() -> list[str]:
    """The README's workspace commands (the bash block after "From a ROS 2 Jazzy
    workspace"), line by line."""
    text = (REPO / "README.md").read_text()
    start = text.index("From a ROS 2 Jazzy workspace")
    block = re.search(r"```bash\n(.*?)```", text[start:], flags=re.S)
    assert block, "README has no workspace block"
    return [line for line in block.group(1).splitlines() if line.strip()]


@pytest.fixture(scope="module")
def readme_workspace(tmp_path_factory):
    """A scratch HOME in which the README's workspace lines ran as printed; returns
    (home, the bash run, the node's log from `ros2 run`)."""
    if not (Path(sys.executable).parent / "colcon").exists():
        pytest.skip("colcon is not installed (extra 'colcon')")
    home = tmp_path_factory.mktemp("readme_home")
    env = ros_env(home)
    env["HOME"] = str(home)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["ROS2_RUN_LOG"] = str(home / "ros2_run.log")
    lines = [line.replace("/path/to/compass_dmoc", str(REPO)) for line in readme_workspace_lines()]
    script = "set -eo pipefail\n" + ROS2_SHIM + "\n".join(lines) + "\n"
    run = subprocess.run(
        ["bash", "-c", script], env=env, capture_output=True, text=True, timeout=300, cwd=home
    )
    log = (home / "ros2_run.log").read_text() if (home / "ros2_run.log").exists() else ""
    return home, run, log


def test_readme_workspace_commands_run_as_printed(readme_workspace):
    home, run, log = readme_workspace
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:] + log
    lines = readme_workspace_lines()
    assert any("colcon build --packages-select compass_dmoc_ros" in line for line in lines)
    assert any("source install/setup.bash" in line for line in lines)
    # ros2 run: the node computed the gait, published, and shut down on SIGINT (exit 0).
    assert "gait 'controlled-symmetries'" in log and "publishing" in log, log
    assert "Traceback" not in log + run.stderr
    # ros2 launch: the launch file is installed and its arguments are node parameters.
    assert "launch overrides: {'gait_file': '/path/gait.npz'}" in run.stdout
    share = home / "ws" / "install" / "compass_dmoc_ros" / "share" / "compass_dmoc_ros"
    for f in (
        "package.xml",
        "launch/gait_publisher.launch.py",
        "config/gait_publisher.yaml",
        "urdf/compass_gait_walking.urdf",
    ):
        assert (share / f).is_file(), f
    assert (share / "urdf/compass_gait_walking.urdf").read_text() == walking_urdf()


def test_parameter_file_and_launch_arguments_cover_every_parameter():
    """The YAML is keyed /** and holds every parameter at its default; the launch file
    declares an argument per parameter from the node's table; arguments convert to the
    parameter's type and only those that differ from the default override the file."""
    config = yaml.safe_load((REPO / "ros2_node/config/gait_publisher.yaml").read_text())
    assert list(config) == ["/**"]
    values = config["/**"]["ros__parameters"]
    assert values == {name: default for name, (default, _) in PARAMETERS.items()}
    launch = ast.parse((REPO / "ros2_node/launch/gait_publisher.launch.py").read_text())
    imported = {
        alias.name
        for node in ast.walk(launch)
        if isinstance(node, ast.ImportFrom) and node.module == "compass_dmoc_ros.node"
        for alias in node.names
    }
    assert {"PARAMETERS", "launch_overrides", "launch_text"} <= imported
    assert launch_overrides({name: launch_text(d) for name, (d, _) in PARAMETERS.items()}) == {}
    got = launch_overrides({"rate": "100", "loop": "False", "steps": "3", "gait": "passive"})
    assert got == {"rate": 100.0, "loop": False, "steps": 3, "gait": "passive"}
    assert type(got["rate"]) is float
    with pytest.raises(ConfigError, match="launch argument rate:='fast' is not a float"):
        launch_overrides({"rate": "fast"})
    with pytest.raises(ConfigError, match="launch argument loop:='yes' is not a bool"):
        launch_overrides({"loop": "yes"})
    with pytest.raises(ConfigError, match="unknown parameter 'speed'"):
        launch_overrides({"speed": "1"})


def test_workspace_package_streams_with_its_parameter_file(readme_workspace, tmp_path, cs_gait):
    """The package the README's lines built, run as `ros2 run` does with its installed
    parameter file (keyed /**) and overrides, as `ros2 launch` passes them: its messages
    are the gait file's walk."""
    home, run, _ = readme_workspace
    assert run.returncode == 0, run.stderr[-3000:]
    prefix = home / "ws" / "install" / "compass_dmoc_ros"
    site = prefix / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
    # What sourcing install/setup.bash sets: the package prefix on AMENT_PREFIX_PATH and
    # its site-packages first on PYTHONPATH.
    env = ros_env(tmp_path)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    exe = prefix / "lib" / "compass_dmoc_ros" / "gait_publisher"
    gait_file = cs_gait.save(tmp_path / "cs.npz")
    params_file = prefix / "share" / "compass_dmoc_ros" / "config" / "gait_publisher.yaml"
    args = [str(exe), "--ros-args", "--params-file", str(params_file)]
    args += ["-p", f"gait_file:={gait_file}", "-p", "first_stance_leg:=right"]
    check_stream(run_stream(tmp_path, env, args), cs_gait, RATE, 2.5, first_left=False)


def _distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 2) to the polyline ``path`` (m, 2)."""
    a, b = path[:-1], path[1:]
    d = b - a
    rel = points[:, None, :] - a[None]
    s = np.clip(np.sum(rel * d, axis=2) / np.sum(d * d, axis=1), 0.0, 1.0)
    return np.min(np.linalg.norm(rel - s[..., None] * d, axis=2), axis=1)


def test_a_urdf_gait_publishes_its_urdf_and_joints(tmp_path, env):
    """A gait file recording the user's URDF: robot_description is that text and the
    JointStates and trajectory name its ankle and hip joints; Pinocchio's kinematics of the
    text at each JointState puts the legs at a state of the gait. A record that does not
    match its URDF text: exit 2, one line."""
    rod = load_compass_urdf(REPO / "tests" / "data" / "compass_rod_legs_continuous.urdf")
    cycle = controlled_symmetries_limit_cycle(model=rod.twin).to_gait(30)
    gait = dataclasses.replace(cycle, robot=robot_record(rod))
    gait_file = gait.save(tmp_path / "rod.npz")
    data, _ = run_client(
        tmp_path,
        env,
        node_args(f"gait_file:={gait_file}"),
        [["wait_services"], ["spin", 1.5]],
        "rod",
    )
    text = rod.urdf
    assert data["robot_description"] == text
    js = data["joint_states"]
    assert len(js) > 50 and all(m["name"] == ["j_ankle", "j_hip"] for m in js)
    assert data["trajectory"]["joint_names"] == ["j_ankle", "j_hip"]
    model = pin.buildModelFromXML(text)
    pin_data = model.createData()
    ankle, hip = model.getJointId("j_ankle"), model.getJointId("j_hip")
    foot = model.getFrameId("foot_r")
    states = []
    for m in js:
        q = pin.neutral(model)
        for j, angle in ((ankle, m["position"][0]), (hip, m["position"][1])):
            iq = model.joints[j].idx_q
            q[iq : iq + 2] = (np.cos(angle), np.sin(angle))  # continuous joints
        pin.framesForwardKinematics(model, pin_data, q)
        base = pin_data.oMi[ankle].translation
        h = pin_data.oMi[hip].translation - base
        f = pin_data.oMf[foot].translation - base
        states.append([np.arctan2(-h[0], h[2]), np.arctan2(f[0] - h[0], h[2] - f[2])])
    assert np.max(_distance_to_path(np.array(states), gait.q)) < 1e-7
    # the same file with an edited URDF text beside its record
    record = dict(gait.robot)
    record["urdf"] = text.replace('izz="0.001"', 'izz="0.002"', 1)
    bad = dataclasses.replace(gait, robot=record).save(tmp_path / "tampered.npz")
    with Process(node_args(f"gait_file:={bad}"), env) as node:
        assert node.wait(60.0) == 2
    lines = (node.err + node.out).strip().splitlines()
    assert len(lines) == 1 and "does not match its record" in lines[0], lines

"""The ROS 2 node, on real rclpy and DDS: subscribers in other processes, colcon layout.

Every process runs a few seconds, on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
and in this run's ROS_DOMAIN_ID, and is killed whatever happens.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
from conftest_ros import (
    PYTHON,
    Process,
    expected_walk,
    read_json,
    ros_env,
    start_subscriber,
)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))

pytest.importorskip("rclpy")

from compass_dmoc_ros.gait_publisher import PARAMETERS  # noqa: E402

from compass_dmoc.gaits import named_gait  # noqa: E402
from compass_dmoc.walking import ACTUATOR_TORQUE_NAMES, JOINT_NAMES, LEG_JOINT_NAMES  # noqa: E402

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


def match_indices(positions: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Index of the expected row nearest to each received position."""
    d = np.linalg.norm(positions[:, None, :] - table[None, :, :], axis=2)
    return np.argmin(d, axis=1)


def check_stream(data: dict, gait, rate: float, collect: float, first_left: bool = True) -> None:
    """Values equal the gait's samples, stamps increase, rate holds, legs are continuous."""
    js = data["joint_states"]
    assert len(js) > 0.8 * collect * rate, f"only {len(js)} JointStates"
    assert all(m["name"] == list(JOINT_NAMES) for m in js)
    assert all(m["frame_id"] == "world" for m in js)
    # Every sample the node can have sent in its lifetime (a minute at most).
    count = int(60 * rate)
    exp = expected_walk(gait, np.arange(count) / rate, first_left=first_left)
    pos = np.array([m["position"] for m in js])
    idx = match_indices(pos, exp["position"])
    # Each message is one sample, in order, none lost once discovery is done.
    np.testing.assert_array_equal(np.diff(idx), 1)
    for key in ("position", "velocity", "effort"):
        got = np.array([m[key] for m in js])
        err = np.max(np.abs(got - exp[key][idx]))
        assert err <= 1e-12, f"{key} differs from the gait file's samples by {err:.3g}"
    # Torques (no stamp): consecutive samples too, aligned to the JointStates within 0.5 s.
    tq = np.array(data["torques"])
    assert tq.shape[1] == 3 and len(tq) > 0.8 * collect * rate
    offsets = range(max(0, idx[0] - int(rate / 2)), idx[0] + int(rate / 2))
    err = min(np.max(np.abs(tq - exp["torques"][o : o + len(tq)])) for o in offsets)
    assert err <= 1e-12, f"torques differ from the gait file's samples by {err:.3g}"
    assert data["layout"] == [[",".join(ACTUATOR_TORQUE_NAMES), 3, 3], 0]
    # Stamps strictly increase; the rate of the stamps and of the arrivals is the parameter's.
    stamps = np.array([m["stamp"] for m in js], dtype=np.int64)
    assert np.all(np.diff(stamps) > 0)
    measured = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    assert abs(measured - rate) <= 0.1 * rate, f"stamp rate {measured:.1f} Hz"
    recv = np.array([m["recv"] for m in js])
    arrivals = (len(recv) - 1) / (recv[-1] - recv[0])
    assert abs(arrivals - rate) <= 0.1 * rate, f"arrival rate {arrivals:.1f} Hz"
    # Across every leg swap in the stream each leg's angle is continuous.
    steps_seen = exp["step"][idx]
    swaps = np.flatnonzero(np.diff(steps_seen))
    assert len(swaps) >= 2, "the stream must cover two heel strikes"
    bound = np.max(np.abs(gait.dq)) / rate * 1.01
    legs = pos[:, 2:]
    assert np.max(np.abs(np.diff(legs, axis=0))) <= bound
    stance = np.where(exp["left"][idx], legs[:, 0], legs[:, 1])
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


@pytest.mark.parametrize(
    ("params", "reason"),
    [
        (["gait_file:={tmp}/missing.npz"], "does not exist"),
        (["gait_file:={tmp}/corrupt.npz"], "not a readable NPZ file"),
        (["gait:=moonwalk"], "unknown gait 'moonwalk'; valid gait names: controlled-symmetries"),
        (["rate:=0.0"], "'rate' must be a positive number"),
        (["rate:=-5"], "'rate' must be a positive number"),
        (["rate:=fast"], "'rate' must be of type float"),
        (["steps:=0"], "'steps' must be >= 1"),
        (["gait_file:=controlled-symmetries"], "gait file 'controlled-symmetries' does not exist"),
        (["joint_states_topic:=bad topic"], "'joint_states_topic' = 'bad topic' is not a topic"),
        (["first_stance_leg:=middle"], "'first_stance_leg' must be one of ['left', 'right']"),
        (["gait:=passive", "gait_file:={tmp}/corrupt.npz"], "set either 'gait_file' or 'gait'"),
    ],
)
def test_bad_parameters_exit_nonzero_with_reason(params, reason, tmp_path, env):
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 this is not a gait")
    args = node_args(*[p.format(tmp=tmp_path) for p in params])
    with Process(args, env) as node:
        code = node.wait(30.0)
    log = node.err + node.out
    assert code != 0
    assert reason in log, log
    assert "[ERROR]" in log and "publishing" not in log
    assert "Traceback" not in log


def test_colcon_package_runs_as_ros2_run_does(tmp_path, env, cs_gait):
    """colcon build of ros2_node/, the executable found through ament_index_python (what
    `ros2 run compass_dmoc_ros gait_publisher` does), started, its messages received."""
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.skip("colcon is not installed (extra 'colcon')")
    build = subprocess.run(
        [
            str(colcon),
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(REPO / "ros2_node"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = tmp_path / "install" / "compass_dmoc_ros"
    site = prefix / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
    # What sourcing install/setup.sh sets: the package prefix on AMENT_PREFIX_PATH (before
    # the venv's, which holds the ROS wheels' index) and its site-packages on PYTHONPATH.
    run_env = dict(env)
    run_env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(prefix), sys.prefix, *filter(None, [env.get("AMENT_PREFIX_PATH")])]
    )
    run_env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    lookup = subprocess.run(
        [
            PYTHON,
            "-c",
            "import os, compass_dmoc_ros\n"
            "from ament_index_python.packages import get_package_prefix, "
            "get_package_share_directory\n"
            "prefix = get_package_prefix('compass_dmoc_ros')\n"
            "exe = os.path.join(prefix, 'lib', 'compass_dmoc_ros', 'gait_publisher')\n"
            "share = get_package_share_directory('compass_dmoc_ros')\n"
            "assert os.access(exe, os.X_OK), exe\n"
            "for f in ('package.xml', 'launch/gait_publisher.launch.py', "
            "'config/gait_publisher.yaml'):\n"
            "    assert os.path.isfile(os.path.join(share, f)), f\n"
            "print(exe)\nprint(compass_dmoc_ros.__file__)\n",
        ],
        env=run_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert lookup.returncode == 0, lookup.stderr
    exe, module = lookup.stdout.split()
    assert Path(exe).parent == prefix / "lib" / "compass_dmoc_ros"
    assert Path(module).is_relative_to(site), module  # the built package, not the pip one
    gait_file = cs_gait.save(tmp_path / "cs.npz")
    # The package's parameter file, then overrides (as `ros2 launch` passes them).
    args = [exe, "--ros-args", "--params-file", str(REPO / "ros2_node/config/gait_publisher.yaml")]
    args += ["-p", f"gait_file:={gait_file}", "-p", "first_stance_leg:=right"]
    check_stream(run_stream(tmp_path, run_env, args), cs_gait, RATE, 2.5, first_left=False)

"""Helpers of the walking / ROS 2 / bag tests (imported by them; not a pytest conftest).

* :func:`sine_gait`: a smooth periodic-looking step (``q_N = S q_0``) to test against
  without a solver;
* :func:`expected_walk`: what a walking stream must contain, computed here from
  ``Gait.sample`` and the documented maps (not through :mod:`compass_dmoc.gaits.walking`);
* :func:`ros_env`, :class:`Process`, :data:`SUBSCRIBER`: real processes on a local DDS
  domain, always killed.
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from compass_dmoc.gait_file import Gait
from compass_dmoc.parameters import CompassParameters

PYTHON = sys.executable


def sine_gait(actuation: str = "full", n: int = 40, step_time: float = 0.74) -> Gait:
    """A step from ``(a, -a)`` to ``(-a, a)`` on a non-uniform grid with smooth inputs."""
    s = np.linspace(0.0, 1.0, n + 1)
    t = step_time * (s + 0.05 * np.sin(2 * np.pi * s) / (2 * np.pi))  # non-uniform, monotone
    a, b = 0.29, 0.1
    w = np.pi / step_time
    ph = np.pi * t / step_time
    q = np.stack([a * np.cos(ph), -a * np.cos(ph) + b * np.sin(ph)], axis=1)
    dq = np.stack([-a * w * np.sin(ph), a * w * np.sin(ph) + b * w * np.cos(ph)], axis=1)
    nu = {"full": 2, "generalized": 2, "under": 1}[actuation]
    u = np.stack([3.0 * np.sin(2 * ph) + 1.0, 2.0 * np.cos(ph) - 0.5][:nu], axis=1)
    return Gait("sine", t, q, dq, u, actuation, CompassParameters(leg_length=0.9))


def expected_walk(gait: Gait, times: np.ndarray, first_left: bool = True, steps: int | None = None):
    """Joint positions/velocities/efforts (base_x, base_z, left, right) and actuator torques
    (left_ankle, right_ankle, hip) of the walk at ``times``, straight from ``Gait.sample``."""
    big_t = gait.step_time
    length = gait.params.leg_length
    k = np.floor(times / big_t).astype(int)
    if steps is not None:
        k = np.minimum(k, steps - 1)
    tau = np.clip(times - k * big_t, 0.0, big_t)
    q, dq, u = gait.sample(tau)
    gen = u @ gait.input_map.T  # generalized forces of (theta_s, theta_ns)
    left = (k % 2 == 0) == first_left
    # Stance foot of step k: k times the heel-strike swing-foot offset.
    ts, tn = gait.q[-1]
    d = length * np.array([np.sin(tn) - np.sin(ts), np.cos(ts) - np.cos(tn)])
    foot = k[:, None] * d
    hip = foot + length * np.stack([-np.sin(q[:, 0]), np.cos(q[:, 0])], axis=1)
    dhip = length * np.stack([-np.cos(q[:, 0]), -np.sin(q[:, 0])], axis=1) * dq[:, :1]
    lr = lambda x: np.where(left[:, None], x, x[:, ::-1])  # noqa: E731
    pos = np.hstack([hip, lr(q)])
    vel = np.hstack([dhip, lr(dq)])
    eff = np.hstack([np.zeros_like(hip), lr(gen)])
    # Actuators: ankle = tau_s + tau_ns (on the stance ankle), hip on swing = tau_ns.
    ankle, hip_on_swing = gen[:, 0] + gen[:, 1], gen[:, 1]
    torques = np.stack(
        [
            np.where(left, ankle, 0.0),
            np.where(left, 0.0, ankle),
            np.where(left, hip_on_swing, -hip_on_swing),
        ],
        axis=1,
    )
    return {
        "step": k,
        "left": left,
        "position": pos,
        "velocity": vel,
        "effort": eff,
        "torques": torques,
    }


def fit_walking_time(
    gait: Gait,
    stamps_ns: np.ndarray,
    positions: np.ndarray,
    first_left: bool = True,
    steps: int | None = None,
    horizon: float = 120.0,
) -> tuple[float, float]:
    """Walking time of the first message that explains a stream, and the worst mismatch.

    If the node samples at its clock's time, every message ``i`` holds the walk at
    ``t_1 + (stamp_i - stamp_1)``: ``t_1`` is found by a grid search over the first
    message's position (``horizon`` s, 0.2 ms grid), refined with all messages. Returns
    ``t_1`` [s] and ``max |position_i - expected(t_1 + stamp_i - stamp_1)|`` (rad or m).
    """
    end = horizon if steps is None else steps * gait.step_time
    grid = np.arange(0.0, end, 2e-4)
    table = expected_walk(gait, grid, first_left=first_left, steps=steps)["position"]
    first = grid[np.argmin(np.linalg.norm(table - positions[0], axis=1))]
    # Differences in integer ns first: a stamp in float64 seconds has a 0.2 us resolution.
    rel = (stamps_ns - stamps_ns[0]).astype(np.float64) * 1e-9
    subset = np.unique(np.linspace(0, len(rel) - 1, 60).astype(int))

    def mismatch(first_time: float, rows: np.ndarray) -> float:
        t = np.clip(rel[rows] + first_time, 0.0, end)
        got = expected_walk(gait, t, first_left=first_left, steps=steps)["position"]
        return float(np.max(np.abs(got - positions[rows])))

    result = minimize_scalar(
        lambda x: mismatch(x, subset),
        bounds=(max(0.0, first - 5e-4), first + 5e-4),
        method="bounded",
        options={"xatol": 1e-11},
    )
    first_time = float(result.x)
    # Gauss-Newton on the one unknown, with the positions' time derivative by central
    # differences (the search above only brackets the V-shaped max-norm minimum).
    for _ in range(3):
        t = np.clip(rel + first_time, 0.0, end)
        h = 1e-6
        ahead = expected_walk(gait, np.minimum(t + h, end), first_left, steps)["position"]
        behind = expected_walk(gait, np.maximum(t - h, 0.0), first_left, steps)["position"]
        slope = ((ahead - behind) / (2 * h)).ravel()
        residual = (positions - expected_walk(gait, t, first_left, steps)["position"]).ravel()
        first_time += float(slope @ residual / (slope @ slope))
    return first_time, mismatch(first_time, np.arange(len(rel)))


def ros_env(tmp: Path) -> dict[str, str]:
    """Environment of child processes: loopback DDS, this run's domain, logs in ``tmp``."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
    env["ROS_LOG_DIR"] = str(tmp / "ros_log")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    return env


class Process:
    """A child process that is always killed on exit of the ``with`` block."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: Path | None = None) -> None:
        self.args = args
        self.proc = subprocess.Popen(
            args,
            env=env,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.out = ""
        self.err = ""
        self._collected = False

    def __enter__(self) -> Process:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.kill()

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.communicate(5.0)

    def wait_for_line(self, text: str, timeout: float, stream: str = "stdout") -> str:
        """Read ``stream`` until a line containing ``text``; return what was read."""
        pipe = self.proc.stdout if stream == "stdout" else self.proc.stderr
        assert pipe is not None
        sel = selectors.DefaultSelector()
        sel.register(pipe, selectors.EVENT_READ)
        seen = ""
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    continue
                line = pipe.readline()
                if not line:
                    break
                seen += line
                if text in line:
                    break
        finally:
            sel.close()
        if stream == "stdout":
            self.out += seen
        else:
            self.err += seen
        assert text in seen, f"{self.args[:3]}: no line with {text!r} in {timeout} s; got {seen!r}"
        return seen

    def communicate(self, timeout: float) -> tuple[str, str]:
        """Everything the process wrote (read once; later calls return the same)."""
        if self._collected:
            return self.out, self.err
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            out, err = self.proc.communicate()
        except ValueError:  # pipes already closed
            out, err = "", ""
        self.out += out or ""
        self.err += err or ""
        self._collected = True
        return self.out, self.err

    def wait(self, timeout: float) -> int:
        """Exit code; kills the process (and fails) if it does not exit in ``timeout`` s."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(
                f"{self.args[:3]} did not exit in {timeout} s: {self.err}"
            ) from None
        self.communicate(5.0)
        return int(self.proc.returncode)


#: Subscriber script run in its own process: ``python -c SUBSCRIBER OUT MODE TIMEOUT COLLECT``.
#: MODE "stream": JointState, torques, step and stance messages for COLLECT s after the
#: first JointState (or until 1 s without any, or TIMEOUT); MODE "trajectory": the first
#: JointTrajectory (transient local) or TIMEOUT. Prints "ready" once subscribed; writes
#: JSON to OUT. (DDS discovery between two fresh processes takes from milliseconds to one
#: participant-announcement period, 3 s for Fast DDS, so the tests never assume that the
#: first samples arrive.)
SUBSCRIBER = r"""
import json, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt32
from trajectory_msgs.msg import JointTrajectory

out, mode, timeout, collect = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
prefix = ""
rclpy.init()
node = rclpy.create_node("test_subscriber")
data = {"joint_states": [], "torques": [], "layout": None, "step": [], "stance": [],
        "trajectory": None}
last = [None]
first = [None]
reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

def on_js(m):
    data["joint_states"].append({"stamp": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
        "frame_id": m.header.frame_id, "name": list(m.name), "position": list(m.position),
        "velocity": list(m.velocity), "effort": list(m.effort), "recv": time.monotonic()})
    last[0] = time.monotonic()
    if first[0] is None:
        first[0] = last[0]

def on_tq(m):
    data["torques"].append(list(m.data))
    data["layout"] = [[d.label, d.size, d.stride] for d in m.layout.dim] + [m.layout.data_offset]
    last[0] = time.monotonic()

def on_traj(m):
    data["trajectory"] = {"joint_names": list(m.joint_names), "frame_id": m.header.frame_id,
        "stamp": [m.header.stamp.sec, m.header.stamp.nanosec],
        "points": [{"positions": list(p.positions), "velocities": list(p.velocities),
                    "effort": list(p.effort), "accelerations": list(p.accelerations),
                    "t": [p.time_from_start.sec, p.time_from_start.nanosec]} for p in m.points]}

if mode == "stream":
    node.create_subscription(JointState, prefix + "joint_states", on_js, reliable)
    node.create_subscription(Float64MultiArray, prefix + "joint_torques", on_tq, reliable)
    node.create_subscription(UInt32, prefix + "gait_step",
                             lambda m: data["step"].append(m.data), latched)
    node.create_subscription(String, prefix + "stance_leg",
                             lambda m: data["stance"].append(m.data), latched)
else:
    node.create_subscription(JointTrajectory, prefix + "gait_trajectory", on_traj, latched)
print("ready", flush=True)
start = time.monotonic()
while time.monotonic() - start < timeout:
    rclpy.spin_once(node, timeout_sec=0.05)
    now = time.monotonic()
    if mode == "stream" and first[0] is not None:
        if now - last[0] > 1.0 or now - first[0] > collect:
            break
    if mode == "trajectory" and data["trajectory"] is not None:
        break
with open(out, "w") as fh:
    json.dump(data, fh)
node.destroy_node()
rclpy.try_shutdown()
"""


def start_subscriber(
    tmp: Path, env: dict[str, str], mode: str, timeout: float, name: str, collect: float = 0.0
) -> tuple[Process, Path]:
    """Start the subscriber process and wait until it is subscribed."""
    out = tmp / f"{name}.json"
    proc = Process([PYTHON, "-c", SUBSCRIBER, str(out), mode, str(timeout), str(collect)], env)
    proc.wait_for_line("ready", 30.0)
    return proc, out


def read_json(path: Path) -> dict[str, Any]:
    assert path.is_file(), f"subscriber wrote no result {path}"
    return json.loads(path.read_text())


#: Scripted client in its own process: ``python -c CLIENT OUT SCRIPT_JSON``. It records
#: joint_states (stamp, position, velocity, arrival), walker_markers, gait_step,
#: stance_leg, robot_description and gait_trajectory, then runs SCRIPT, a list of steps:
#: ``["wait_services"]`` (the node's ~/start, ~/stop, ~/reset, then 0.5 s for the topics
#: to match), ``["spin", seconds]``, ``["call", "start" | "stop" | "reset"]`` (recorded as
#: ``[name, success, message, time sent, time answered]``), ``["until_quiet", seconds]``
#: (spin until no JointState came for that long, 20 s at most). Prints "ready" once
#: subscribed; writes JSON to OUT.
CLIENT = r"""
import json, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt32
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

out, script = sys.argv[1], json.loads(sys.argv[2])
rclpy.init()
node = rclpy.create_node("test_client")
data = {"joint_states": [], "markers": [], "step": [], "stance": [], "robot_description": None,
        "calls": [], "trajectory": None}
reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
stamp = lambda h: h.stamp.sec * 10**9 + h.stamp.nanosec
node.create_subscription(JointState, "joint_states", lambda m: data["joint_states"].append(
    {"stamp": stamp(m.header), "position": list(m.position), "velocity": list(m.velocity),
     "name": list(m.name), "recv": time.monotonic()}), reliable)
node.create_subscription(MarkerArray, "walker_markers", lambda m: data["markers"].append(
    [{"id": k.id, "type": k.type, "ns": k.ns, "frame_id": k.header.frame_id,
      "stamp": stamp(k.header),
      "points": [[p.x, p.y, p.z] for p in k.points] or
                [[k.pose.position.x, k.pose.position.y, k.pose.position.z]]}
     for k in m.markers]), reliable)
node.create_subscription(UInt32, "gait_step",
                         lambda m: data["step"].append([m.data, time.monotonic()]), latched)
node.create_subscription(String, "stance_leg",
                         lambda m: data["stance"].append([m.data, time.monotonic()]), latched)
node.create_subscription(String, "robot_description",
                         lambda m: data.update(robot_description=m.data), latched)
node.create_subscription(JointTrajectory, "gait_trajectory", lambda m: data.update(trajectory={
    "joint_names": list(m.joint_names),
    "points": [{"positions": list(p.positions), "velocities": list(p.velocities),
                "effort": list(p.effort),
                "t": p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec}
               for p in m.points]}), latched)
clients = {name: node.create_client(Trigger, f"/gait_publisher/{name}")
           for name in ("start", "stop", "reset")}
print("ready", flush=True)

def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.005)

for step in script:
    if step[0] == "wait_services":
        for c in clients.values():
            assert c.wait_for_service(timeout_sec=20.0), "no service"
        spin(0.5)
    elif step[0] == "spin":
        spin(step[1])
    elif step[0] == "call":
        sent = time.monotonic()
        future = clients[step[1]].call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        r = future.result()
        data["calls"].append([step[1], r.success, r.message, sent, time.monotonic()])
    elif step[0] == "until_quiet":
        start = time.monotonic()
        while time.monotonic() - start < 20.0:
            spin(0.05)
            last = data["joint_states"][-1]["recv"] if data["joint_states"] else start
            if time.monotonic() - last > step[1]:
                break
with open(out, "w") as fh:
    json.dump(data, fh)
node.destroy_node()
rclpy.try_shutdown()
"""


def run_client(
    tmp: Path, env: dict[str, str], node_args: list[str], script: list[list[Any]], name: str
) -> tuple[dict[str, Any], Process]:
    """Start :data:`CLIENT`, then the node; run the script; stop the node; return the data
    and the (finished) node process."""
    out = tmp / f"{name}.json"
    client = Process([PYTHON, "-c", CLIENT, str(out), json.dumps(script)], env)
    with client:
        client.wait_for_line("ready", 30.0)
        with Process(node_args, env) as node:
            assert client.wait(90.0) == 0, client.err
            if node.proc.poll() is None:
                node.proc.send_signal(signal.SIGTERM)
            assert node.wait(15.0) == 0, node.err
    return read_json(out), node

"""Streaming a gait to a robot: the controlled-symmetries gait over ROS 2.

The gait is written as the library's gait file; the node ``gait_publisher`` (the same
one ``ros2 run compass_dmoc_ros gait_publisher`` starts) walks it step after step, and
a subscriber in this process receives its ``sensor_msgs/JointState`` stream and the
``trajectory_msgs/JointTrajectory`` of the step.

Run: python examples/04_publish_gait_over_ros2.py [--quick] [--out DIR]
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="listen for 2 s instead of 5 s")
parser.add_argument("--out", type=Path, default=Path("results/examples/04"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

# 1. Keep DDS traffic on this machine, in a domain of its own.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))

import rclpy  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle  # noqa: E402

# 2. The gait: the controlled-symmetries limit cycle on 100 intervals, as a gait file.
gait_file = args.out / "controlled_symmetries.npz"
controlled_symmetries_limit_cycle().to_gait(100, "controlled-symmetries").save(gait_file)

# 3. Subscribe first (the trajectory is transient-local, so it would arrive late too).
rclpy.init()
listener = rclpy.create_node("gait_listener")
states: list[JointState] = []
trajectories: list[JointTrajectory] = []
listener.create_subscription(JointState, "joint_states", states.append, 100)
latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
listener.create_subscription(JointTrajectory, "gait_trajectory", trajectories.append, latched)

# 4. Start the node on the gait file, at 100 Hz, walking until we stop it.
node = subprocess.Popen(
    [sys.executable, "-m", "compass_dmoc_ros.gait_publisher", "--ros-args",
     "-p", f"gait_file:={gait_file}", "-p", "rate:=100.0"],
)  # fmt: skip
listen = 2.0 if args.quick else 5.0
deadline, first = time.monotonic() + 30.0, None
try:
    while time.monotonic() < deadline:
        rclpy.spin_once(listener, timeout_sec=0.05)
        if states and first is None:
            first = time.monotonic()
        if first is not None and time.monotonic() - first > listen and trajectories:
            break
finally:
    node.terminate()
    node.wait(timeout=10)
    listener.destroy_node()
    rclpy.try_shutdown()

# 5. What arrived: joint names, the measured rate, the trajectory of the step.
if not states or not trajectories:
    sys.exit("no messages received from gait_publisher")
stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states]
rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
summary = {
    "joint_names": list(states[0].name),
    "joint_states_received": len(states),
    "measured_rate_hz": rate,
    "trajectory_points": len(trajectories[0].points),
    "trajectory_joints": list(trajectories[0].joint_names),
}
print(json.dumps(summary, indent=2))
(args.out / "ros2_stream_summary.json").write_text(json.dumps(summary, indent=2) + "\n")

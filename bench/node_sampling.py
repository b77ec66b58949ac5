"""Benchmark: the ROS 2 node's cost per published sample, old path against new.

* ``walk_sample``: :meth:`compass_dmoc.gaits.walking.Walk.sample` on one time (the node's
  per-tick call until it got :meth:`~compass_dmoc.gaits.walking.Walk.sample_at`; vectorized over
  times, it pays ~40 small NumPy calls for a single sample);
* ``walk_sample_at``: :meth:`~compass_dmoc.gaits.walking.Walk.sample_at`, the per-sample path
  the node uses now (a bisection and a few float operations on precomputed tables);
* ``tick_old`` / ``tick_new``: what one tick of the node costs without DDS traffic:
  the sample, the JointState and Float64MultiArray messages filled and published on
  publishers nobody subscribes to (``rclpy`` in this process).

CPU time (``time.process_time``) per sample, the variants taking turns in each round
(round 1 of each, then round 2 of each, ...) so that load on a shared machine hits them
alike; the median over rounds is reported, with the fraction of one core that 1 kHz
(the node's rate ceiling) costs. Gaits: ``controlled-symmetries`` at the node's default
200 intervals and the shipped ``optimal-under`` (N = 60).

Run: ``make bench`` (or ``python bench/node_sampling.py --out bench/results``).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from compass_dmoc.gaits.registry import DEFAULT_INTERVALS, named_gait
from compass_dmoc.gaits.walking import JOINT_NAMES, Walk
from compass_dmoc.io import atomic_write_json

#: The node's rate ceiling [Hz] (compass_dmoc_ros.node.MAX_RATE).
RATE = 1000.0


def _cpu_per_call(fn: Callable[[float], Any], times: np.ndarray) -> float:
    start = time.process_time()
    for t in times:
        fn(float(t))
    return (time.process_time() - start) / len(times)


def _tick_functions(walk: Walk) -> dict[str, Callable[[float], Any]]:
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node("bench_node_sampling")
    joints = node.create_publisher(JointState, "bench_joint_states", 50)
    torques = node.create_publisher(Float64MultiArray, "bench_joint_torques", 50)
    clock = node.get_clock()

    def publish(
        position: list[float], velocity: list[float], effort: list[float], actuators: list[float]
    ) -> None:
        msg = JointState()
        msg.header.stamp = clock.now().to_msg()
        msg.header.frame_id = "world"
        msg.name = list(JOINT_NAMES)
        msg.position, msg.velocity, msg.effort = position, velocity, effort
        joints.publish(msg)
        torques.publish(Float64MultiArray(data=actuators))

    def tick_old(t: float) -> None:
        s = walk.sample(t)
        publish(
            s.position[0].tolist(),
            s.velocity[0].tolist(),
            s.effort[0].tolist(),
            s.actuator_torques[0].tolist(),
        )

    def tick_new(t: float) -> None:
        s = walk.sample_at(t)
        publish(list(s.position), list(s.velocity), list(s.effort), list(s.actuator_torques))

    return {"tick_old": tick_old, "tick_new": tick_new}


def bench_gait(name: str, samples: int, rounds: int, ticks: bool) -> dict[str, Any]:
    gait = named_gait(name, DEFAULT_INTERVALS)
    walk = Walk(gait)
    # Clock times of a 1 kHz stream over many steps, jittered as a real timer's are.
    rng = np.random.default_rng(0)
    times = np.arange(samples) / RATE + rng.uniform(0, 1e-4, samples)
    variants: dict[str, Callable[[float], Any]] = {
        "walk_sample": walk.sample,
        "walk_sample_at": walk.sample_at,
    }
    if ticks:
        variants.update(_tick_functions(walk))
    per_round: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for key, fn in variants.items():
            per_round[key].append(_cpu_per_call(fn, times))
    rows = {}
    for key, values in per_round.items():
        median = statistics.median(values)
        rows[key] = {
            "cpu_per_sample_us": median * 1e6,
            "cpu_per_sample_us_rounds": [v * 1e6 for v in values],
            "core_fraction_at_1kHz": median * RATE,
        }
    result: dict[str, Any] = {"gait": name, "intervals": gait.intervals, "variants": rows}
    result["speedup_sample"] = (
        rows["walk_sample"]["cpu_per_sample_us"] / rows["walk_sample_at"]["cpu_per_sample_us"]
    )
    if ticks:
        result["speedup_tick"] = (
            rows["tick_old"]["cpu_per_sample_us"] / rows["tick_new"]["cpu_per_sample_us"]
        )
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench/results"))
    parser.add_argument("--samples", type=int, default=3000, help="samples per round")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--no-ticks", action="store_true", help="skip the rclpy tick variants")
    args = parser.parse_args(argv)
    gaits = ("controlled-symmetries", "optimal-under")
    results = [bench_gait(g, args.samples, args.rounds, not args.no_ticks) for g in gaits]
    report = {
        "benchmark": "node_sampling",
        "rate_hz": RATE,
        "samples_per_round": args.samples,
        "rounds": args.rounds,
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "results": results,
    }
    path = atomic_write_json(args.out / "node_sampling.json", report)
    for r in results:
        v = r["variants"]
        print(
            f"{r['gait']} (N = {r['intervals']}): "
            + ", ".join(
                f"{k} {row['cpu_per_sample_us']:.1f} us ({100 * row['core_fraction_at_1kHz']:.1f} "
                "% of a core at 1 kHz)"
                for k, row in v.items()
            )
        )
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

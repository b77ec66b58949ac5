"""``compass-dmoc export-bag``: write a walk of a gait as a ROS 2 bag (MCAP or sqlite3).

GAIT is a gait file (.npz) or a registered gait name (controlled-symmetries, passive, ...).
The bag holds the messages of the ``gait_publisher`` node: /joint_states, /joint_torques
(at --rate), /gait_trajectory (once), /gait_step and /stance_leg (every step). OUT ending in
.mcap or .db3 is one file; any other name is a rosbag2 directory. Play it with
``ros2 bag play OUT``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from decimal import Decimal
from typing import Any

from ..gait_file import GaitFileError
from ..gaits.registry import DEFAULT_INTERVALS, UnknownGaitError, gait_names, load_gait
from ..gaits.walking import LEGS
from . import MAX_INTERVALS, HelpFormatter, UserError, check_count

#: Most samples (JointState + torque messages each) one bag holds: a bound on the time and
#: memory of one export.
MAX_BAG_SAMPLES = 10**6


def _seconds(text: str) -> Decimal:
    # Decimal, not float: 1.7e9 s with nanosecond digits exceeds a double's precision.
    try:
        return Decimal(text)
    except ArithmeticError:
        raise argparse.ArgumentTypeError(
            f"expected seconds since the epoch, got {text!r}"
        ) from None


def register(subparsers: Any) -> None:
    """Add the ``export-bag`` sub-command."""
    p = subparsers.add_parser(
        "export-bag",
        help="write a walk of a gait as a ROS 2 bag (MCAP / sqlite3)",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "gait", metavar="GAIT", help=f"gait file (.npz) or gait name ({', '.join(gait_names())})"
    )
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="bag to write")
    p.add_argument("--steps", type=int, default=1, metavar="K", help="steps to walk")
    p.add_argument("--rate", type=float, default=200.0, metavar="HZ", help="sample rate")
    p.add_argument("--first-stance", choices=LEGS, default="left", help="stance leg of step 0")
    p.add_argument("--frame-id", default="world", help="header.frame_id")
    p.add_argument(
        "--start-time",
        type=_seconds,
        default=None,
        metavar="SECONDS",
        help="stamp of the first sample, seconds since the epoch (default: now)",
    )
    p.add_argument(
        "--n-intervals",
        type=int,
        default=DEFAULT_INTERVALS,
        metavar="N",
        help="intervals of a named gait",
    )
    p.add_argument(
        "--storage",
        choices=("mcap", "sqlite3"),
        default=None,
        help="storage of a bag directory (default mcap; files: from the suffix)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate, compute or load the gait, write the bag, print a JSON summary."""
    from ..gaits.bag import BagError, write_bag

    check_count("--steps", args.steps, 1, MAX_BAG_SAMPLES)
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise UserError(f"--rate must be a positive number of Hz, got {args.rate!r}")
    check_count("--n-intervals", args.n_intervals, 1, MAX_INTERVALS)
    start = args.start_time
    if start is not None and not (start.is_finite() and start >= 0):
        raise UserError(f"--start-time must be >= 0 s, got {str(start)!r}")
    print(f"compass-dmoc export-bag: loading gait {args.gait!r} ...", file=sys.stderr)
    try:
        gait = load_gait(args.gait, args.n_intervals)
    except (GaitFileError, UnknownGaitError) as exc:
        raise UserError(str(exc)) from exc
    samples = math.floor(args.steps * gait.step_time * args.rate) + 1
    if samples > MAX_BAG_SAMPLES:
        raise UserError(
            f"{args.steps} step(s) of {gait.step_time:.4g} s at {args.rate:g} Hz are {samples:.3g} "
            f"samples; a bag holds at most {MAX_BAG_SAMPLES:.0e} (lower --steps or --rate)"
        )
    start_ns = None if start is None else int((start * 1_000_000_000).to_integral_value())
    print(
        f"compass-dmoc export-bag: writing {args.steps} step(s) at {args.rate:g} Hz "
        f"to {args.out} ...",
        file=sys.stderr,
    )
    try:
        summary = write_bag(
            gait,
            args.out,
            steps=args.steps,
            rate=args.rate,
            start_time_ns=start_ns,
            first_stance=args.first_stance,
            frame_id=args.frame_id,
            storage=args.storage,
        )
    except BagError as exc:
        raise UserError(str(exc)) from exc
    print(json.dumps({"gait": gait.name, **summary.to_dict()}, indent=2))
    return 0

"""``compass-dmoc limit-cycle``: find a compass-gait limit cycle and summarize it.

Controlled symmetries (default, flat ground, gamma = pi/50) or the passive walker on a
downhill slope; the paper's parameters by default. ``--json`` writes the summary
(:meth:`compass_dmoc.hybrid.limit_cycle.LimitCycle.to_dict`), ``--npz`` the step as a gait file
on 100 intervals.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from ..control.symmetries import controlled_symmetries_limit_cycle
from ..conventions import STATE_FIELDS
from ..hybrid.limit_cycle import LimitCycle, passive_limit_cycle
from ..hybrid.poincare import LimitCycleError
from ..io import atomic_write_json
from ..parameters import PAPER_GAMMA
from . import HelpFormatter, UserError, add_parameter_arguments
from .robot import add_robot_arguments, robot_from_args

CONTROLLERS = ("controlled-symmetries", "passive")
#: Range of gamma [rad] accepted for controlled symmetries: it must mimic a downhill slope,
#: and beyond ~0.5 rad no period-one gait of the compass exists.
GAMMA_RANGE = (0.0, 0.5)


def register(subparsers: Any) -> None:
    """Add the ``limit-cycle`` sub-command."""
    p = subparsers.add_parser(
        "limit-cycle",
        help="find the controlled-symmetries or passive limit cycle",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--controller", choices=CONTROLLERS, default="controlled-symmetries")
    add_parameter_arguments(
        p,
        slope_help="ground slope, positive downhill (default 0 for controlled symmetries, "
        "pi/50 for the passive walker)",
    )
    add_robot_arguments(p)
    p.add_argument(
        "--gamma",
        type=float,
        default=PAPER_GAMMA,
        metavar="RAD",
        help="controlled-symmetries angle (the paper's pi/50)",
    )
    p.add_argument("--json", default=None, metavar="PATH", help="write the summary as JSON")
    p.add_argument(
        "--npz", default=None, metavar="PATH", help="write the step as a gait file (100 intervals)"
    )
    p.set_defaults(func=run)


def _summary(lc: LimitCycle) -> str:
    d = lc.to_dict()
    pr = d["params"]
    lines = [
        f"limit cycle: {d['controller']}"
        + (f" (gamma = {pr['gamma']:.6g} rad)" if pr["gamma"] is not None else ""),
        f"  params: m = {pr['mass_leg']:g} kg, M = {pr['mass_hip']:g} kg, "
        f"l = {pr['leg_length']:g} m, a = {pr['leg_com']:g} m, I_c = {pr['leg_inertia']:g} "
        f"kg m^2, g = {pr['gravity']:g} m/s^2, slope = {pr['slope']:.6g} rad",
        "  state        " + "  ".join(f"{n:>10s}" for n in STATE_FIELDS),
        "  pre-impact   " + "  ".join(f"{lc.pre_impact[i]:10.6f}" for i in range(4)),
        "  post-impact  " + "  ".join(f"{lc.post_impact[i]:10.6f}" for i in range(4)),
        f"  step time    {lc.step_time:.6f} s",
        f"  step length  {lc.step_length:.6f} m",
        f"  int ||u|| dt   {lc.cost['int_norm_u']:.6f} N m s",
        f"  int ||u||^2 dt {lc.cost['int_norm_u_squared']:.6f} N^2 m^2 s",
        f"  impact energy loss {lc.impact_energy_loss:.6f} J",
        "  Floquet multipliers "
        + ", ".join(
            f"{z.real:+.6f}{z.imag:+.6f}j (|{abs(z):.6f}|)" for z in lc.floquet_multipliers
        ),
        f"  stable: {'yes' if lc.stable else 'no'}",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Validate, find the cycle, print, write the files; exit code 0."""
    slope = args.slope
    if slope is None:
        slope = PAPER_GAMMA if args.controller == "passive" else 0.0
    params, model = robot_from_args(args, slope)
    if args.controller == "controlled-symmetries":
        lo, hi = GAMMA_RANGE
        if not (math.isfinite(args.gamma) and lo < args.gamma < hi):
            raise UserError(f"--gamma must be in ({lo:g}, {hi:g}) rad, got {args.gamma!r}")
    elif not slope > 0.0:
        raise UserError(
            f"the passive walker needs a downhill slope: --slope must be > 0 rad, got {slope!r}"
        )
    print(
        f"compass-dmoc limit-cycle: Newton on the Poincare map ({args.controller}) ...",
        file=sys.stderr,
    )
    start = time.perf_counter()
    try:
        if args.controller == "controlled-symmetries":
            lc = controlled_symmetries_limit_cycle(params, args.gamma, model=model)
        else:
            lc = passive_limit_cycle(params, model=model)
    except LimitCycleError as exc:
        raise UserError(f"no limit cycle found: {exc}") from exc
    print(
        f"compass-dmoc limit-cycle: converged in {lc.newton_iterations} Newton iterations, "
        f"{time.perf_counter() - start:.2f} s",
        file=sys.stderr,
    )
    print(_summary(lc))
    if args.json:
        print(f"wrote {atomic_write_json(args.json, lc.to_dict())}")
    if args.npz:
        print(f"wrote {lc.to_gait(100).save(args.npz)}")
    return 0

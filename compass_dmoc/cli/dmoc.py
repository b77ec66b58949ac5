"""``compass-dmoc dmoc``: DMOC between the controlled-symmetries boundary states.

The paper's comparison (section III): the controlled-symmetries limit cycle gives the
post-impact state at t = 0, the pre-impact state at t = T and T; DMOC minimizes the
squared effort (default) from the controlled-symmetries step resampled on the grid,
with the hand-written SQP on ProxSuite. Both integrals, int ||u||_2 dt [N m s] and
int ||u||^2 dt [N^2 m^2 s], are reported for the DMOC optimum and for the
controlled-symmetries step on the same grid (midpoint rule over interval averages),
next to the paper's 8.0032 and 6.5192 N m s. ``--mesh-study`` solves N = 25 ... 400
and prints the observed order instead.

Exit code 0 when the SQP converged, 1 when it ended with another status (infeasible,
max_iterations, ...: the JSON still records the best iterate), 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from ..control.symmetries import controlled_symmetries_limit_cycle
from ..conventions import Actuation, input_map
from ..design import mesh_study, solve_dmoc
from ..io import atomic_write_json
from ..ocp import OBJECTIVES, DMOCProblem, effort_integrals
from ..paper import PAPER
from ..parameters import CompassParameters
from ..solvers import SQPOptions
from . import MAX_INTERVALS, HelpFormatter, UserError, check_count
from .robot import add_robot_arguments, load_robot

#: Default grid of the comparison: the mesh study (observed order 2.00) puts int ||u||
#: at N = 100 within 7e-5 relative of N = 400 (N = 25: 1.1e-3).
DEFAULT_INTERVALS = 100
PAPER_CS_INT_NORM_U = PAPER["cs.int_norm_u"].value
PAPER_DMOC_INT_NORM_U = PAPER["dmoc.int_norm_u"].value


def register(subparsers: Any) -> None:
    """Add the ``dmoc`` sub-command."""
    p = subparsers.add_parser(
        "dmoc",
        help="DMOC on the controlled-symmetries boundary conditions (paper, section III)",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--intervals", type=int, default=DEFAULT_INTERVALS, metavar="N")
    p.add_argument("--objective", choices=OBJECTIVES, default="effort-squared")
    p.add_argument(
        "--actuation", choices=[a.value for a in Actuation], default=Actuation.GENERALIZED.value
    )
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="bound on every interval-average input |u| [N m]",
    )
    p.add_argument(
        "--guess",
        choices=("controlled-symmetries", "straight-line"),
        default="controlled-symmetries",
        help="initial guess of the SQP",
    )
    p.add_argument("--json", type=str, default=None, metavar="PATH", help="write the summary")
    p.add_argument("--npz", type=str, default=None, metavar="PATH", help="write the optimum gait")
    p.add_argument("--mesh-study", action="store_true", help="solve N = 25, 50, 100, 200, 400")
    p.add_argument("--verbose", action="store_true", help="SQP iteration log on stderr")
    add_robot_arguments(p)
    p.set_defaults(func=run)


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _cost_dict(pair: tuple[float, float]) -> dict[str, float]:
    return {"int_norm_u": pair[0], "int_norm_u_squared": pair[1]}


def run(args: argparse.Namespace) -> int:
    """Solve, print the comparison, write JSON/NPZ."""
    n = args.intervals
    check_count("--intervals", n, 2, MAX_INTERVALS)
    if args.torque_limit is not None and not (
        math.isfinite(args.torque_limit) and args.torque_limit > 0
    ):
        raise UserError(f"--torque-limit must be a finite value > 0 N m, got {args.torque_limit}")
    model = None if args.urdf is None else load_robot(args, CompassParameters().gravity, 0.0)
    print("controlled-symmetries limit cycle ...", file=sys.stderr)
    lc = controlled_symmetries_limit_cycle(model=model)
    if args.mesh_study:
        return _run_mesh_study(args, lc, model)
    cs = lc.to_gait(n, name="controlled symmetries")
    try:
        prob = DMOCProblem(
            cs.start_state,
            cs.end_state,
            cs.step_time,
            n,
            args.actuation,
            args.objective,
            torque_limit=args.torque_limit,
            model=model,
            params=cs.params if model is None else None,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.guess == "controlled-symmetries":
        z0 = prob.initial_guess_from(cs.time, cs.q, cs.u, generalized=True)
    else:
        z0 = prob.initial_guess_linear()
    print(
        f"DMOC: N = {n}, objective {args.objective}, actuation {args.actuation}, "
        f"guess {args.guess} ...",
        file=sys.stderr,
    )
    sol = solve_dmoc(prob, z0, options=SQPOptions(verbose=args.verbose))
    # the controlled-symmetries step's inputs in this actuation's input space
    u_cs = cs.u @ np.linalg.pinv(input_map(args.actuation)).T
    cs_costs = effort_integrals(u_cs, prob.h)
    summary = _summary(args, prob, sol, cs_costs, model)
    _print_comparison(sol, cs_costs)
    if args.json:
        atomic_write_json(args.json, summary)
    if args.npz:
        sol.to_gait(f"dmoc {args.objective} N={n}").save(args.npz)
    return 0 if sol.converged else 1


def _run_mesh_study(args: argparse.Namespace, lc: Any, model: Any) -> int:
    """``--mesh-study``: the DMOC optimum at N = 25 ... 400, JSON of the study."""
    cs_fine = lc.to_gait(400)
    study = mesh_study(
        (25, 50, 100, 200, 400),
        args.objective,
        lc.post_impact,
        lc.pre_impact,
        lc.step_time,
        args.actuation,
        guess=lambda prob: prob.initial_guess_from(
            cs_fine.time, cs_fine.q, cs_fine.u, generalized=True
        ),
        printer=print,
        model=model,
    )
    if args.json:
        atomic_write_json(
            args.json,
            {
                "intervals": list(study.intervals),
                "objective": args.objective,
                "objective_values": list(study.objective),
                "int_norm_u_Nms": list(study.int_norm_u),
                "status": list(study.status),
                "observed_order": list(study.observed_order),
            },
        )
    return 0 if all(s == "converged" for s in study.status) else 1


def _summary(
    args: argparse.Namespace, prob: DMOCProblem, sol: Any, cs_costs: Any, model: Any
) -> dict[str, Any]:
    """The JSON summary of one DMOC solve, with units."""
    n = prob.intervals
    return {
        "intervals": n,
        "step_time": prob.step_time,
        "objective": args.objective,
        "actuation": args.actuation,
        "torque_limit": args.torque_limit,
        "guess": args.guess,
        "status": sol.status,
        "message": sol.sqp.message,
        "iterations": sol.sqp.iterations,
        # strict JSON: a non-finite measure (stationarity of an infeasible end) is null
        "kkt_stationarity": _finite_or_none(sol.sqp.stationarity),
        "constraint_violation": _finite_or_none(sol.sqp.violation),
        "solve_time_s": sol.sqp.time_total,
        "qp_time_s": sol.sqp.time_qp,
        # "optimum" only when the SQP converged; otherwise its best (least-violation) iterate
        "dmoc_point": "optimum" if sol.converged else "best iterate",
        "dmoc": _cost_dict((sol.int_norm_u, sol.int_norm_u_squared)),
        "controlled_symmetries": _cost_dict(cs_costs),
        **({"robot": dict(model.identity)} if model is not None else {}),
        "paper": {
            "controlled_symmetries_int_norm_u": PAPER_CS_INT_NORM_U,
            "dmoc_int_norm_u": PAPER_DMOC_INT_NORM_U,
        },
        "units": {
            "step_time": "s",
            "int_norm_u": "N m s",
            "int_norm_u_squared": "N^2 m^2 s",
            "constraint_violation": "N m s",
            "solve_time_s": "s",
        },
    }


def _print_comparison(sol: Any, cs_costs: Any) -> None:
    """The solver's outcome and the DMOC / controlled-symmetries / paper effort table."""
    print(f"status {sol.status} ({sol.sqp.message}) after {sol.sqp.iterations} SQP iterations")
    print(
        f"  stationarity {sol.sqp.stationarity:.2e}, violation {sol.sqp.violation:.2e} N m s, "
        f"{1e3 * sol.sqp.time_total:.1f} ms ({1e3 * sol.sqp.time_qp:.1f} ms in ProxQP)"
    )
    if not sol.converged:
        what = (
            "no input sequence meets the dynamics within the bounds: the least-violation point"
            if sol.status == "infeasible"
            else "the SQP did not converge: its best iterate"
        )
        print(f"  NOT an optimum ({what}, violation {sol.sqp.violation:.3e} N m s)")
    print(f"{'':24s}{'int ||u|| [N m s]':>20s}{'int ||u||^2 [N^2 m^2 s]':>26s}")
    print(f"{'controlled symmetries':24s}{cs_costs[0]:20.4f}{cs_costs[1]:26.4f}")
    label = "DMOC optimum" if sol.converged else f"DMOC {sol.status} iterate"
    print(f"{label:24s}{sol.int_norm_u:20.4f}{sol.int_norm_u_squared:26.4f}")
    print(f"{'paper (CS / DMOC)':24s}{PAPER_CS_INT_NORM_U:12.4f} / {PAPER_DMOC_INT_NORM_U:.4f}")

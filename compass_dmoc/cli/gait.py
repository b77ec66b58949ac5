"""``compass-dmoc gait``: an optimal periodic gait by specific cost of transport.

Simple Hybrid DMOC (the paper's section IV-V) in its one-shot formulation
(:mod:`compass_dmoc.ocp.periodic_gait`): minimizes eta = (1/(W d)) int |dtheta^T B u| dt over one
step whose end is a heel strike and whose start is its reset, from the controlled-symmetries
gait as initial guess, then validates the result (guard, replay in the hybrid simulation,
eta at N and 2N intervals). ``--starts K`` runs a seeded multi-start search over a process
pool and reports the distinct local optima; ``--sweep-step-length A:B:K`` tabulates the lowest
validated eta against the step-length floor with the impact-loss bound (``--plot``). Summary
on stdout, progress on stderr; ``--json`` writes the summary, ``--npz`` the step as a gait
file. Exit code 0 if the gait is validated, 1 if not, 2 for a bad request.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from typing import Any

from ..conventions import STATE_FIELDS
from ..design import (
    START_ITERATIONS,
    UNDER_SCUFF_BOUNDS,
    OptimalGait,
    multi_start,
    optima_distribution,
    optimize_gait,
    start_table,
    sweep_step_length,
)
from ..io import atomic_write_json
from ..ocp import COST_QUADRATURES, FORMULATIONS, GaitBounds, GaitRequestError, GaitSettings
from ..plots import plot_eta_sweep
from . import (
    MAX_INTERVALS,
    HelpFormatter,
    UserError,
    add_parameter_arguments,
    check_count,
)
from .executors import add_scheduler_argument, scheduler_executor
from .progress import Progress, is_iteration
from .robot import add_robot_arguments, robot_from_args

#: Default step-length floor per actuation [m]: the paper's optima (35% and 37% of l = 1 m).
DEFAULT_MIN_STEP = {"full": 0.35, "under": 0.37}
#: Default time intervals per actuation.
DEFAULT_INTERVALS = {"full": GaitSettings().intervals, "under": 30}
#: Default scuff allowance per actuation [m] (``GaitBounds.scuff_depth``): none fully actuated;
#: hip only, the 1 cm of :data:`~compass_dmoc.design.UNDER_SCUFF_BOUNDS`. A rigid compass
#: keeps ``H >= 0`` at every node only by passing both legs through the vertical together;
#: the hip alone times that only at a high cost that grows with N (strict clearance, N = 30:
#: eta 0.119 against an impact-loss bound of 0.027, not mesh-converged).
DEFAULT_SCUFF_DEPTH = {"full": 0.0, "under": UNDER_SCUFF_BOUNDS.scuff_depth}
#: Default bound on |interval-average torque| per actuation [N m]. Hip only, 30 N m: the
#: optimum's hip torque rides the bound (peak and u(0) at 30 N m), and its eta is
#: mesh-converged at N = 30 (measured, 1 cm scuff, d >= 0.37 m: eta 0.0232, 0.0228 at 2N:
#: 1.7 %, VALID; 20 N m: 0.0280, 0.2 %); with 100 N m (not reached, 50 N m gives the same
#: optimum) eta is 0.0218 at N = 30, 0.0184 at 2N: 16 %, NOT VALID (N = 60 passes with 4.9 %).
DEFAULT_TORQUE_LIMIT = {"full": float(GaitBounds().torque_limit or 100.0), "under": 30.0}
#: Most initial guesses of one multi-start search, most trust-region iterations of the
#: stability-aware search: a bound on how long one request may run.
MAX_STARTS = 1000
MAX_ITERATIONS = 10_000


def register(subparsers: Any) -> None:
    """Add the ``gait`` sub-command."""
    p = subparsers.add_parser(
        "gait",
        help="optimal periodic gait by specific cost of transport (Simple Hybrid DMOC)",
        description=__doc__,
        formatter_class=HelpFormatter,
    )
    _add_bound_arguments(p)
    _add_search_arguments(p)
    _add_cost_arguments(p)
    add_scheduler_argument(p)
    add_parameter_arguments(p, slope_help="ground slope, positive downhill (default 0: flat)")
    add_robot_arguments(p)
    p.add_argument("--json", default=None, metavar="PATH", help="write the summary as JSON")
    p.add_argument("--npz", default=None, metavar="PATH", help="write the step as a gait file")
    _add_stability_arguments(p)
    p.set_defaults(func=run)


def _add_bound_arguments(p: Any) -> None:
    """The NLP's bounds: grid, step length and time, torque, foot clearance."""
    b = GaitBounds()
    p.add_argument("--actuation", choices=("full", "under"), default="full")
    p.add_argument(
        "--intervals",
        type=int,
        default=None,
        metavar="N",
        help="time intervals (default "
        + ", ".join(f"{v} {k}" for k, v in DEFAULT_INTERVALS.items())
        + ")",
    )
    p.add_argument(
        "--min-step-length",
        type=float,
        default=None,
        metavar="M",
        help="step-length floor (default "
        + ", ".join(f"{v:g} m {k}" for k, v in DEFAULT_MIN_STEP.items())
        + ")",
    )
    p.add_argument(
        "--max-step-length", type=float, default=b.max_step_length, metavar="M", help="[m]"
    )
    p.add_argument("--min-step-time", type=float, default=b.min_step_time, metavar="S", help="[s]")
    p.add_argument(
        "--max-step-time",
        type=float,
        default=b.max_step_time,
        metavar="S",
        help="step-time ceiling [s]; longer open-loop steps fail the replay",
    )
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="bound on |interval-average torque| [N m] (default "
        + ", ".join(f"{v:g} N m {k}" for k, v in DEFAULT_TORQUE_LIMIT.items())
        + f"; {DEFAULT_TORQUE_LIMIT['full']:g} N m with --strict-clearance)",
    )
    p.add_argument(
        "--scuff-depth",
        type=float,
        default=None,
        metavar="M",
        help="how far the swing foot may dip below the ground at a node [m] (default "
        + ", ".join(f"{v:g} m {k}" for k, v in DEFAULT_SCUFF_DEPTH.items())
        + "): the rigid compass keeps H >= 0 only by passing both legs through the vertical "
        "together, which the hip alone cannot time cheaply (strict clearance, hip only, N = "
        "30: eta 4.5x its impact-loss bound, not mesh-converged); 1 cm, the mid-stance scuff "
        "every compass-gait study ignores, gives a validated hip-only gait",
    )
    p.add_argument(
        "--strict-clearance",
        action="store_true",
        help="swing foot at or above the ground at every node (--scuff-depth 0); hip only, "
        "at a higher cost that is not mesh-converged at N = 30 (NOT VALID)",
    )


def _add_search_arguments(p: Any) -> None:
    """Multi-start search and formulation."""
    p.add_argument(
        "--starts",
        type=int,
        default=1,
        metavar="K",
        help="starts of the multi-start search (1: the controlled-symmetries seed; K > 1: "
        "then, hip only with strict clearance, the same seed continued from the N/2 optimum, "
        "then hip only passive walkers among the other guesses; each solve capped at "
        f"{START_ITERATIONS} iterations); the validated optimum of lowest eta is returned, "
        "the JSON's search.starts lists every start (label, status, eta, eta at 2N, valid, "
        "iterations, CPU s, returned) and search.optima the distinct local optima (eta, "
        "impact-loss bound, T, d, valid, which starts reached each)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the guesses")
    p.add_argument("--formulation", choices=FORMULATIONS, default="one-shot")


def _add_cost_arguments(p: Any) -> None:
    """Cost quadrature and the step-length sweep."""
    p.add_argument(
        "--cost-quadrature",
        choices=COST_QUADRATURES,
        default=GaitSettings().cost_quadrature,
        help="discretization of int |power| dt: endpoint power (sees sign changes inside an "
        "interval) or the paper's interval work",
    )
    p.add_argument(
        "--work-per-actuator",
        action="store_true",
        help="cost sum_i |p_i| (each actuator pays for its own braking) instead of the paper's "
        "|sum_i p_i| (endpoint-power quadrature only)",
    )
    p.add_argument(
        "--sweep-step-length",
        default=None,
        metavar="A:B:K",
        help="instead: lowest validated eta for K step-length floors from A to B m",
    )
    p.add_argument(
        "--plot",
        default=None,
        metavar="PATH",
        help="with --sweep-step-length: write the figure (PNG/SVG)",
    )


def _add_stability_arguments(p: Any) -> None:
    """The stability-aware optimization after the optimum."""
    sa = p.add_argument_group(
        "stability-aware optimization (compass_dmoc.design.stable_gait.stability_aware_optimum)"
    )
    sa.add_argument(
        "--max-spectral-radius",
        type=float,
        default=None,
        metavar="RHO",
        help="then minimize eta of the optimized gait's open-loop replay subject to max "
        "|Floquet multiplier| <= RHO (shooting on torque knots); --npz/--json write that gait",
    )
    sa.add_argument(
        "--stability-knots", type=int, default=8, metavar="K", help="torque knots (default 8)"
    )
    sa.add_argument(
        "--stability-iterations",
        type=int,
        default=40,
        metavar="N",
        help="trust-region iterations (default 40)",
    )


def _summary(r: OptimalGait) -> str:
    v = r.validation
    what = f"{r.settings.actuation} actuation, {r.settings.intervals} intervals, {r.formulation}"
    if r.converged:
        head = [f"optimal gait ({what}): {'VALID' if r.valid else 'NOT VALID'}"]
    else:
        meaning = {
            "infeasible": "no gait meets these bounds (the violation has a local minimum > 0 "
            "here); below is that point",
        }.get(r.solver.status, "the solver stopped; below is its best iterate, not an optimum")
        head = [
            f"NO optimal gait ({what}): solver {r.solver.status}, constraint violation "
            f"{r.solver.violation:.3e}",
            f"  {meaning}",
        ]
    lines = head + [
        f"  eta              {r.eta:.6f}   (impact-loss bound {r.impact_loss_bound:.6f})",
        f"  step length      {r.step_length:.6f} m",
        f"  step time        {r.step_time:.6f} s",
        f"  speed            {r.speed:.6f} m/s",
        f"  peak torque      ankle {r.peak_torque['ankle']:.3f} N m, "
        f"hip {r.peak_torque['hip']:.3f} N m",
        f"  hip torque t=0   {r.hip_torque_start:.3f} N m",
        "  state        " + "  ".join(f"{n:>10s}" for n in STATE_FIELDS),
        "  start        " + "  ".join(f"{x:10.6f}" for x in r.start_state),
        "  end          " + "  ".join(f"{x:10.6f}" for x in r.end_state),
        f"  solver       {r.solver.method} {r.solver.status}, {r.solver.iterations} iterations,"
        f" {r.solver.wall_time:.2f} s",
    ]
    if v is not None:
        lines += [
            f"  replay       {v.replay_status}: step {v.replay_step_length:.4f} m in "
            f"{v.replay_step_time:.4f} s, end-state error {v.replay_state_error:.3g}",
            f"  mesh         eta(N) = {v.eta_N:.6f}, eta(2N) = {v.eta_2N:.6f}",
            f"  replayed     eta = {v.eta_replay:.6f} (int |p| dt / W d of the replayed torques)",
            f"  touch nodes  {list(v.touch_nodes)}",
        ]
        lines += [f"  invalid: {reason}" for reason in v.reasons]
    return "\n".join(lines)


PROGRESS_PREFIX = "compass-dmoc gait: "


def _progress(msg: str) -> None:
    print(f"{PROGRESS_PREFIX}{msg}", file=sys.stderr, flush=True)


def _parse_sweep(text: str) -> list[float]:
    try:
        a, b, k = text.split(":")
        lo, hi, n = float(a), float(b), int(k)
    except ValueError:
        raise UserError(f"--sweep-step-length must be A:B:K (m, m, count), got {text!r}") from None
    if not (0.0 < lo <= hi and n >= 1):
        raise UserError(f"--sweep-step-length needs 0 < A <= B and K >= 1, got {text!r}")
    return [lo] if n == 1 else [lo + (hi - lo) * i / (n - 1) for i in range(n)]


def _sweep(args: argparse.Namespace, settings: GaitSettings) -> int:
    lengths = _parse_sweep(args.sweep_step_length)
    for d in lengths:
        try:
            settings.with_(bounds=replace(settings.bounds, min_step_length=d,
                                          max_step_length=max(d, settings.bounds.max_step_length))
                           ).check()  # fmt: skip
        except GaitRequestError as exc:
            raise UserError(str(exc)) from exc
    scheduler = scheduler_executor(args.scheduler)
    _progress(f"sweep over {len(lengths)} step-length floors, {args.starts} start(s) each")
    with scheduler as executor, Progress(PROGRESS_PREFIX, len(lengths), unit="floor") as bar:
        pts = sweep_step_length(settings, lengths, max(1, args.starts), args.seed, executor,
                                progress=bar)  # fmt: skip
    print(f"lowest validated eta vs step-length floor ({args.actuation} actuation)")
    print("  d_min [m]      eta      T [s]   speed [m/s]  impact bound")
    for p in pts:
        row = p.to_dict()
        print(f"  {p.min_step_length:8.3f}  {row['eta']:9.6f}  {row['step_time_s']:7.3f}  "
              f"{row['speed_mps']:10.4f}  {row['impact_loss_lower_bound']:10.6f}")  # fmt: skip
    if args.json:
        out = {"actuation": args.actuation, "points": [p.to_dict() for p in pts],
               "settings": settings.to_dict()}  # fmt: skip
        print(f"wrote {atomic_write_json(args.json, out)}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        plot_eta_sweep(ax, {args.actuation: pts})
        fig.tight_layout()
        fig.savefig(args.plot)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0


def request_settings(args: argparse.Namespace) -> GaitSettings:
    """The :class:`GaitSettings` of a parsed request, with the per-actuation defaults
    (:data:`DEFAULT_INTERVALS`, :data:`DEFAULT_MIN_STEP`, :data:`DEFAULT_SCUFF_DEPTH`,
    :data:`DEFAULT_TORQUE_LIMIT`) for the options not given; :class:`UserError` for a bad
    one."""
    act = args.actuation
    lo = DEFAULT_MIN_STEP[act] if args.min_step_length is None else args.min_step_length
    n = DEFAULT_INTERVALS[act] if args.intervals is None else args.intervals
    if args.strict_clearance and args.scuff_depth not in (None, 0.0):
        raise UserError(
            "--strict-clearance is --scuff-depth 0; it contradicts --scuff-depth "
            f"{args.scuff_depth}"
        )
    if args.strict_clearance:
        depth = 0.0
    elif args.scuff_depth is None:
        depth = DEFAULT_SCUFF_DEPTH[act]
    else:
        depth = args.scuff_depth
    if args.torque_limit is not None:
        limit = args.torque_limit
    elif depth > 0.0:
        limit = DEFAULT_TORQUE_LIMIT[act]
    else:
        # the hip-only 30 N m belongs to the scuff allowance: with H >= 0 at every node the
        # hip needs more (measured, N = 30: the solve ends infeasible at 30 N m; eta 0.119 at
        # 100 N m)
        limit = DEFAULT_TORQUE_LIMIT["full"]
    if not (math.isfinite(limit) and limit > 0.0):
        raise UserError(f"--torque-limit must be > 0 N m, got {limit}")
    try:
        bounds = GaitBounds(
            min_step_length=lo,
            max_step_length=args.max_step_length,
            min_step_time=args.min_step_time,
            max_step_time=args.max_step_time,
            torque_limit=limit,
            scuff_depth=depth,
        )
        params, model = robot_from_args(args, 0.0 if args.slope is None else args.slope)
        settings = GaitSettings(
            actuation=act,
            intervals=n,
            bounds=bounds,
            params=params,
            model=model,
            cost_quadrature=args.cost_quadrature,
            work_per_actuator=args.work_per_actuator,
        )
        settings.check()
    except GaitRequestError as exc:
        raise UserError(str(exc)) from exc
    return settings


def run(args: argparse.Namespace) -> int:
    """Validate the request, optimize, print, write files; exit code 0 (1 if not valid)."""
    settings = request_settings(args)
    n = settings.intervals
    check_count("--intervals", n, 4, MAX_INTERVALS)
    check_count("--starts", args.starts, 1, MAX_STARTS)
    if getattr(args, "max_spectral_radius", None) is not None:
        _check_stability_args(args)
    if args.sweep_step_length is not None:
        return _sweep(args, settings)
    if args.scheduler is not None and args.starts == 1:
        raise UserError("--scheduler runs the starts of --starts K > 1 or a --sweep-step-length")
    scheduler = scheduler_executor(args.scheduler)
    print(_settings_line(settings, _defaults_used(args)))
    print(
        f"compass-dmoc gait: optimizing ({args.actuation}, N = {n}), then "
        "validating (replay, 2N mesh check) ...",
        file=sys.stderr,
    )
    start = time.perf_counter()
    if args.starts == 1:
        cpu0 = time.process_time()
        with Progress(PROGRESS_PREFIX, unit="gait"):
            result = optimize_gait(settings, formulation=args.formulation)
        runs, cpu = [result], [time.process_time() - cpu0]
        found = [result]
    else:
        with scheduler as executor, Progress(PROGRESS_PREFIX, args.starts, unit="start") as bar:
            ms = multi_start(settings, args.starts, args.seed, executor,
                             formulation=args.formulation, progress=bar)  # fmt: skip
        runs, cpu = list(ms.runs), list(ms.cpu_times)
        found = list(ms.optima) or runs[:1]
        result = ms.returned
    print(f"compass-dmoc gait: done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    if len(found) > 1:
        print(f"{len(found)} distinct local optima (eta, valid): "
              + ", ".join(f"{o.eta:.6f} {'yes' if o.valid else 'no'}" for o in found))  # fmt: skip
    print(_summary(result))
    if getattr(args, "max_spectral_radius", None) is not None:
        return _stability_aware(args, settings, result)
    if args.json:
        payload = result.to_dict()
        payload["search"] = {
            "defaults": _defaults_used(args),
            "returned": result.start_label,
            "starts": start_table(runs, result, cpu),
            "optima": optima_distribution(runs),
        }
        print(f"wrote {atomic_write_json(args.json, payload)}")
    if args.npz:
        print(f"wrote {result.gait.save(args.npz)}")
    return 0 if result.valid else 1


def _defaults_used(args: argparse.Namespace) -> list[str]:
    """The options of the request that took their per-actuation default."""
    out = []
    if args.intervals is None:
        out.append("--intervals")
    if args.min_step_length is None:
        out.append("--min-step-length")
    if args.scuff_depth is None and not args.strict_clearance:
        out.append("--scuff-depth")
    if args.torque_limit is None:
        out.append("--torque-limit")
    return out


def _settings_line(settings: GaitSettings, defaults: list[str]) -> str:
    """One line with what is optimized; ``(default)`` marks the per-actuation defaults."""
    b = settings.bounds

    def mark(option: str) -> str:
        return " (default)" if option in defaults else ""

    if b.scuff_depth > 0.0:
        clearance = (
            f"swing foot >= -{b.scuff_depth:g} m at the nodes{mark('--scuff-depth')}; "
            "--strict-clearance for H >= 0"
        )
    else:
        clearance = "swing foot at or above the ground at every node (strict clearance)"
    limit = "none" if b.torque_limit is None else f"{b.torque_limit:g} N m"
    return (
        f"settings: {settings.actuation} actuation, N = {settings.intervals}"
        f"{mark('--intervals')}, step length >= {b.min_step_length:g} m"
        f"{mark('--min-step-length')}, T in [{b.min_step_time:g}, {b.max_step_time:g}] s, "
        f"|torque| <= {limit}{mark('--torque-limit')}, {clearance}"
    )


def _check_stability_args(args: argparse.Namespace) -> None:
    """``--max-spectral-radius`` and its knobs: a finite bound > 0, >= 2 knots."""
    from ..design.stable_gait import check_spectral_radius_bound

    try:
        check_spectral_radius_bound(args.max_spectral_radius)
    except ValueError:
        raise UserError(
            "--max-spectral-radius must be a finite number > 0 (a bound on max |Floquet "
            f"multiplier| of the open-loop replay), got {args.max_spectral_radius}"
        ) from None
    if args.stability_knots < 2 or args.stability_iterations < 0:
        raise UserError(
            f"--stability-knots must be >= 2 and --stability-iterations >= 0, got "
            f"{args.stability_knots} and {args.stability_iterations}"
        )
    check_count("--stability-knots", args.stability_knots, 2, MAX_INTERVALS)
    check_count("--stability-iterations", args.stability_iterations, 0, MAX_ITERATIONS)
    if args.sweep_step_length is not None:
        raise UserError("--max-spectral-radius applies to one gait, not --sweep-step-length")


def _stability_aware(args: argparse.Namespace, settings: GaitSettings, result: OptimalGait) -> int:
    """``--max-spectral-radius``: re-optimize the optimizer's gait under the bound; exit 0 if
    the returned gait meets it, 1 if not."""
    from ..design.stable_gait import stability_aware_optimum

    with Progress(
        PROGRESS_PREFIX, args.stability_iterations, unit="iteration", counts=is_iteration
    ) as bar:
        sa = stability_aware_optimum(
            result.gait,
            args.max_spectral_radius,
            knots=args.stability_knots,
            max_iterations=args.stability_iterations,
            min_step_length=settings.bounds.min_step_length,
            torque_limit=settings.bounds.torque_limit,
            progress=bar,
        )
    r = sa.result
    print(
        f"stability-aware gait (open-loop rho <= {r.rho_max:g}, {args.stability_knots} torque "
        f"knots): {r.status}, {'meets the bound' if sa.meets_bound else 'DOES NOT meet the bound'}"
    )
    print(f"  initial          eta {sa.initial_eta:.6f}, rho {sa.initial_spectral_radius:.4f}")
    print(f"  result           eta {r.eta:.6f}, rho {r.spectral_radius:.4f}")
    print(f"  step length      {r.step_length:.6f} m, step time {r.step_time:.6f} s")
    print(f"  search           {r.iterations} iterations, {r.evaluations} cycles; {r.message}")
    if args.json:
        summary = sa.to_dict()
        payload = {
            "rho": summary["spectral_radius"],
            "eta": summary["eta"],
            "stability_aware": summary,
            "optimizer": result.to_dict(),
        }
        print(f"wrote {atomic_write_json(args.json, payload)}")
    if args.npz:
        if sa.gait is None:
            print("no gait to write: the search found no limit cycle", file=sys.stderr)
        else:
            print(f"wrote {sa.gait.save(args.npz)}")
    return 0 if sa.meets_bound else 1

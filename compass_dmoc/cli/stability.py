"""``compass-dmoc stability``: stability, robustness and cost of tracking of a gait.

GAIT is a gait file (``.npz``) or a registered gait name. The gait is replayed or tracked
by ``--controller`` (:mod:`compass_dmoc.control`: ``feedforward``, ``feedforward-phase``,
``pd-time``, ``phase``, or ``lqr-time``, whose gains come from a periodic discrete-time LQR
on the linearized step-to-step map; a DMOC gait's torques are replayed piecewise-constant
by default, see ``--interpolation``; the phase-indexed ones use ``--phase``, the stance
angle or, for a gait whose stance angle is not monotone, a linear phase variable) and
analysed (:mod:`compass_dmoc.analysis`): Floquet multipliers of the closed-loop Poincare map,
basin slices, push recovery, robustness to +-10% model errors, and the cost of tracking
over ``--steps`` steps against the gait's own eta. A gait stored with generalized forces
(the controlled-symmetries gait) is converted to ``--actuation`` (full by default).
Progress goes to stderr; ``--json`` writes every number, ``--figures DIR`` the figures.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.basins import basin_grid
from ..analysis.pushes import push_recovery_runs
from ..analysis.report import StabilityReport, analyze, format_table, table_row
from ..analysis.robustness import DEFAULT_MODEL_ERRORS
from ..control.factory import CONTROLLER_NAMES, make_controller
from ..control.gains import PDGains, PhaseGains
from ..control.lqr import LQRWeights
from ..control.reference import (
    INTERPOLATIONS,
    PHASE_VARIABLES,
    GaitReference,
    GaitReferenceError,
    reference_system,
    with_actuation,
)
from ..control.tuning import tune_gains
from ..design.stable_gait import stability_aware_gait
from ..gait_file import Gait, GaitFileError
from ..gaits.registry import UnknownGaitError, load_gait
from ..io import atomic_write_json
from ..parallel import InlineExecutor, default_executor
from . import MAX_INTERVALS, UserError, check_count
from .executors import add_scheduler_argument, scheduler_executor
from .progress import Progress, is_iteration

#: Most simulated steps of the cost of tracking, most trust-region iterations of --rho-max:
#: a bound on how long one request may run.
MAX_STEPS = 1000
MAX_ITERATIONS = 10_000


def register(subparsers: Any) -> None:
    """Add the ``stability`` sub-command."""
    p = subparsers.add_parser(
        "stability",
        help="Floquet multipliers, basin, push recovery, model errors and tracking cost",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("gait", metavar="GAIT", help="gait file (.npz) or registered gait name")
    _add_controller_arguments(p)
    _add_gain_arguments(p)
    p.add_argument("--steps", type=int, default=20, help="steps for the cost of tracking")
    p.add_argument("--quick", action="store_true", help="Floquet multipliers and eta only")
    p.add_argument(
        "--rho-max",
        default=None,
        metavar="R[,R...]",
        help="stability-aware optimization instead of the analysis: minimize eta of the "
        "open-loop (feed-forward) gait subject to rho <= R, from GAIT, for each bound",
    )
    p.add_argument("--knots", type=int, default=8, help="torque knots of --rho-max (default 8)")
    p.add_argument(
        "--iterations", type=int, default=40, help="trust-region iterations of --rho-max"
    )
    p.add_argument(
        "--npz-dir", default=None, metavar="DIR", help="--rho-max: write each optimized gait here"
    )
    p.add_argument("--json", default=None, metavar="PATH", help="write the report as JSON")
    p.add_argument("--figures", default=None, metavar="DIR", help="write the figures here")
    add_scheduler_argument(p)
    p.set_defaults(func=run)


def _add_controller_arguments(p: Any) -> None:
    """Which controller tracks the gait, with which feed-forward and phase."""
    p.add_argument(
        "--controller",
        choices=(*CONTROLLER_NAMES, "all"),
        default="phase",
        help="controller (default phase); 'all' runs every one the gait admits and prints "
        "the gait x controller table",
    )
    p.add_argument(
        "--interpolation",
        choices=("auto", *INTERPOLATIONS),
        default="auto",
        help="feed-forward torque between the gait's nodes for feedforward and pd-time "
        "(auto: piecewise-constant for DMOC gaits, as DMOC applies them, spline otherwise; "
        "the phase-indexed controllers always use the spline)",
    )
    p.add_argument(
        "--phase",
        choices=PHASE_VARIABLES,
        default="auto",
        help="phase variable of feedforward-phase and phase: stance (theta_s), linear "
        "(theta_s - kappa theta_ns, kappa from the gait), auto (stance if theta_s is "
        "monotone, else linear)",
    )
    p.add_argument(
        "--actuation",
        choices=("full", "under"),
        default=None,
        help="actuation to track with (default: the gait's own; full for generalized gaits)",
    )


def _add_gain_arguments(p: Any) -> None:
    """Feedback gains, their tuning and the torque saturation."""
    p.add_argument("--kp", default=None, metavar="K[,K]", help="proportional gain(s) [N m/rad]")
    p.add_argument("--kd", default=None, metavar="K[,K]", help="derivative gain(s) [N m s/rad]")
    p.add_argument(
        "--kv", type=float, default=None, metavar="K", help="phase-rate gain [N m s/rad]"
    )
    p.add_argument(
        "--lqr-q",
        default=None,
        metavar="Q,Q,Q,Q",
        help="lqr-time state weights on (theta_s, theta_ns, dtheta_s, dtheta_ns) errors "
        "[default 1e4,1e4,1e2,1e2]",
    )
    p.add_argument(
        "--lqr-r", type=float, default=None, metavar="R", help="lqr-time input weight [default 1]"
    )
    p.add_argument(
        "--tune", action="store_true", help="pick the gains by minimizing the spectral radius"
    )
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="saturate the feedback controllers' torques at +-NM (default: none)",
    )


def _floats(text: str | None, label: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--{label} must be comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise UserError(f"--{label} must be finite, got {text!r}")
    return vals


def _gains(args: argparse.Namespace, n_u: int) -> PDGains | PhaseGains | LQRWeights | None:
    kp, kd = _floats(args.kp, "kp"), _floats(args.kd, "kd")
    lqr_q = _floats(args.lqr_q, "lqr-q")
    if args.controller == "lqr-time":
        if kp is not None or kd is not None or args.kv is not None:
            raise UserError("lqr-time takes --lqr-q and --lqr-r, not --kp/--kd/--kv")
        if lqr_q is None and args.lqr_r is None:
            return None
        if lqr_q is not None and (len(lqr_q) != 4 or min(lqr_q) < 0.0):
            raise UserError(f"--lqr-q needs 4 non-negative weights, got {args.lqr_q!r}")
        if args.lqr_r is not None and not (math.isfinite(args.lqr_r) and args.lqr_r > 0.0):
            raise UserError(f"--lqr-r must be a positive number, got {args.lqr_r}")
        default = LQRWeights()
        q = default.q if lqr_q is None else (lqr_q[0], lqr_q[1], lqr_q[2], lqr_q[3])
        return LQRWeights(q=q, r=default.r if args.lqr_r is None else args.lqr_r)
    if lqr_q is not None or args.lqr_r is not None:
        raise UserError("--lqr-q/--lqr-r apply to --controller lqr-time only")
    if args.controller == "pd-time":
        if kp is None and kd is None:
            return None
        if kp is None or kd is None or len(kp) != n_u or len(kd) != n_u:
            raise UserError(
                f"pd-time needs --kp and --kd with {n_u} value(s) each (one per actuated joint)"
            )
        return PDGains(kp=kp, kd=kd)
    if args.controller == "phase":
        if kp is None and kd is None and args.kv is None:
            return None
        if kp is None or kd is None or len(kp) != 1 or len(kd) != 1:
            raise UserError("phase needs one --kp and one --kd (and optionally --kv)")
        return PhaseGains(kp=kp[0], kd=kd[0], kv=args.kv or 0.0)
    if kp is not None or kd is not None or args.kv is not None:
        raise UserError(f"controller {args.controller!r} has no gains")
    return None


def _fmt(v: float | None, spec: str = ".4g") -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return format(v, spec)


def summary_table(report: StabilityReport) -> str:
    """The readable summary printed by the command."""
    fl = report.floquet
    lines = [
        f"gait {report.gait_name!r} ({report.actuation}), controller {report.controller_name} "
        f"({report.interpolation} feed-forward)",
        f"  gains: {report.gains or 'none (open loop)'}",
        f"  fixed point: {fl.message}",
        "  |Floquet multipliers|: "
        + ", ".join(f"{abs(z):.4f}" for z in fl.multipliers)
        + f"  -> {'stable' if fl.stable else 'UNSTABLE'} (rho = {_fmt(fl.spectral_radius)})",
        f"  reference eta (gait file): {report.reference_eta:.5f}",
    ]
    if report.nominal is not None:
        lines.append(
            f"  eta over {report.nominal.steps} simulated steps from x*: {report.nominal.eta:.5f}"
        )
    if report.basin:
        lines.append("  basin slices:")
        for b in report.basin:
            lim = " (search limit)" if b.at_limit else ""
            lines.append(
                f"    {'+' if b.sign > 0 else '-'}{b.coordinate:10s} {b.radius:8.4g} {b.unit}{lim}"
            )
    if report.push is not None:
        pr = report.push
        lines.append(
            f"  max hip push at mid-step: forward {pr.forward:.3g} N s, backward "
            f"{pr.backward:.3g} N s"
        )
    if report.model_errors:
        lines.append("  model error      walks  eta(20 steps)  rho(settled)  |x* shift|")
        for c in report.model_errors:
            lines.append(
                f"    {c.parameter:10s} {c.change:+4.0%}  {'yes' if c.walks else 'NO ':5s}"
                f"  {_fmt(c.cost.eta, '.5f'):>12s}  {_fmt(c.settled.spectral_radius):>12s}"
                f"  {_fmt(c.shift, '.3g'):>10s}"
            )
    lines.append(f"  ({report.elapsed:.1f} s)")
    return "\n".join(lines)


def _figures(report: StabilityReport, system: Any, controller: Any, out: Path) -> list[Path]:
    from ..plots.figure import new_figure, save_figure
    from ..plots.stability import (
        plot_basin_grid,
        plot_basin_radii,
        plot_multipliers,
        plot_push_recovery,
    )

    label = f"{report.gait_name} / {report.controller_name}"
    paths: list[Path] = []
    fig = new_figure(5.5, 5.5)
    plot_multipliers(fig.add_subplot(), {label: report.floquet.multipliers})
    paths += save_figure(fig, out / "multipliers", ("png",))
    cycle = report.floquet.cycle
    if cycle is None:
        return paths
    if report.basin:
        fig = new_figure()
        plot_basin_radii(fig.add_subplot(), {label: report.basin})
        paths += save_figure(fig, out / "basin_radii", ("png",))
    print("basin grid (11 x 11 simulations of up to 25 steps)...", file=sys.stderr)
    with Progress("", 11, unit="row") as bar:
        grid = basin_grid(system, controller, cycle.post_impact, n=11, progress=bar)
    fig = new_figure(5.5, 4.5)
    plot_basin_grid(fig.add_subplot(), grid)
    paths += save_figure(fig, out / "basin_slice", ("png",))
    if report.push is not None:
        top = max(1e-3, min(report.push.forward, 40.0))
        impulses = [-0.5 * top, 0.25 * top, 0.5 * top, 0.9 * top, 1.2 * top]
        runs = push_recovery_runs(system, controller, cycle, impulses)
        fig = new_figure()
        plot_push_recovery(fig.add_subplot(), runs)
        paths += save_figure(fig, out / "push_recovery", ("png",))
    return paths


def _jsonable(obj: Any) -> Any:
    """Plain JSON: numpy scalars to Python, non-finite floats to null."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def run(args: argparse.Namespace) -> int:
    try:
        gait = load_gait(args.gait)
    except (GaitFileError, UnknownGaitError) as exc:
        raise UserError(str(exc)) from None
    check_count("--steps", args.steps, 1, MAX_STEPS)
    actuation = args.actuation or ("full" if gait.actuation == "generalized" else gait.actuation)
    try:
        gait = with_actuation(gait, actuation)
    except GaitReferenceError as exc:
        raise UserError(str(exc)) from None
    if args.rho_max is not None:
        return _stability_aware(args, gait)
    names = CONTROLLER_NAMES if args.controller == "all" else (args.controller,)
    if args.scheduler is not None and len(names) > 1:
        return _analyses_on_cluster(args, gait, names)
    if args.controller == "all" and (
        args.kp or args.kd or args.kv is not None or args.tune or args.lqr_q or args.lqr_r
    ):
        raise UserError(
            "--controller all uses the default gains: drop --kp/--kd/--kv/--lqr-q/--lqr-r/--tune"
        )
    if args.controller == "all" and args.figures:
        raise UserError("--figures needs a single --controller")
    reports = []
    # One controller with --scheduler: its walks (basin slices, pushes, model errors) run on
    # the cluster. Otherwise one local pool for every controller's walks (--quick has one
    # walk per controller).
    with ExitStack() as stack:
        executor = stack.enter_context(scheduler_executor(args.scheduler))
        if executor is None:
            executor = stack.enter_context(InlineExecutor() if args.quick else default_executor())
        for name in names:
            args.controller = name
            try:
                built = _controller(args, gait)
            except UserError as exc:
                if len(names) == 1:
                    raise
                print(f"skipping {name}: {exc}", file=sys.stderr)
                continue
            system, controller = built
            print(f"== {gait.name} / {name}", file=sys.stderr)
            # One message each: Floquet, cost of tracking, basin, push, every model error.
            parts = 2 if args.quick else 4 + len(DEFAULT_MODEL_ERRORS)
            with Progress("", parts, unit="part") as bar:
                report = _analysis(args, system, controller, gait, executor, progress=bar)
            print(summary_table(report))
            reports.append(report)
    if len(names) > 1:
        print()
        print(format_table([table_row(r) for r in reports]))
    if args.json:
        payload: Any = reports[0].to_dict() if len(names) == 1 else {
            "reports": [r.to_dict() for r in reports],
            "table": [table_row(r) for r in reports],
        }  # fmt: skip
        atomic_write_json(args.json, _jsonable(payload))
    if args.figures and reports:
        for path in _figures(reports[0], system, controller, Path(args.figures)):
            print(f"wrote {path}", file=sys.stderr)
    return 0


def _analysis(
    args: argparse.Namespace,
    system: Any,
    controller: Any,
    gait: Gait,
    executor: Executor,
    progress: Callable[[str], None] | None = None,
) -> StabilityReport:
    """:func:`~compass_dmoc.analysis.report.analyze` with the command's options (``--quick``:
    Floquet multipliers and the cost of tracking only; ``--steps``), its walks on
    ``executor``."""
    return analyze(
        system,
        controller,
        gait,
        basin=not args.quick,
        push=not args.quick,
        model_errors=not args.quick,
        n_steps=args.steps,
        progress=progress,
        executor=executor,
    )


def _own_arrays(gait: Gait) -> Gait:
    """``gait`` with arrays of its own: on a Dask worker its arrays may view unaligned bytes
    of the received message, which SciPy's spline routines (the tracking references)
    reject; a copy is aligned and C-ordered."""
    arrays = {
        k: np.array(getattr(gait, k), dtype=float, order="C") for k in ("time", "q", "dq", "u")
    }
    return dataclasses.replace(gait, **arrays)  # type: ignore[arg-type]


def _remote_analysis(args: argparse.Namespace, gait: Gait) -> tuple[str, Any, Any] | str:
    """One controller's analysis, on a Dask worker: ``(summary, table row, report dict)``,
    or the reason the gait does not admit the controller. Returned as text and plain data
    because the report holds the (unpicklable) hybrid system."""
    gait = _own_arrays(gait)
    try:
        system, controller = _controller(args, gait)
    except UserError as exc:
        return str(exc)
    # a Dask worker is a daemonic process, which may not start a pool of its own
    report = _analysis(args, system, controller, gait, InlineExecutor())
    return summary_table(report), table_row(report), report.to_dict()


def _analyses_on_cluster(args: argparse.Namespace, gait: Any, names: Sequence[str]) -> int:
    """``--controller all --scheduler``: one task per controller; output as without it."""
    tasks = []
    for name in names:
        task_args = copy.copy(args)
        task_args.controller = name
        tasks.append(task_args)
    with scheduler_executor(args.scheduler) as executor:
        assert executor is not None
        futures = [executor.submit(_remote_analysis, a, gait) for a in tasks]
        with Progress("", len(futures), unit="analysis") as bar:
            results = []
            for name, fut in zip(names, futures, strict=True):
                results.append(fut.result())
                bar(f"== {gait.name} / {name}: done")
    rows, dicts = [], []
    for name, result in zip(names, results, strict=True):
        if isinstance(result, str):
            print(f"skipping {name}: {result}", file=sys.stderr)
            continue
        summary, row, as_dict = result
        print(summary)
        rows.append(row)
        dicts.append(as_dict)
    print()
    print(format_table(rows))
    if args.json:
        atomic_write_json(args.json, _jsonable({"reports": dicts, "table": rows}))
    return 0


def _stability_aware(args: argparse.Namespace, gait: Any) -> int:
    """``--rho-max``: the eta-vs-stability curve by :func:`stability_aware_gait`."""
    bounds = _floats(args.rho_max, "rho-max") or ()
    if not bounds or any(r <= 0.0 for r in bounds):
        raise UserError(f"--rho-max needs positive bounds, got {args.rho_max!r}")
    if args.knots < 3 or args.iterations < 1:
        raise UserError("--knots must be >= 3 and --iterations >= 1")
    check_count("--knots", args.knots, 3, MAX_INTERVALS)
    check_count("--iterations", args.iterations, 1, MAX_ITERATIONS)
    if args.scheduler is not None and len(bounds) == 1:
        raise UserError("--scheduler runs the bounds of --rho-max R,R,...; one bound runs here")
    results = []
    with scheduler_executor(args.scheduler) as executor:
        found = _bounds_on_cluster(args, gait, bounds, executor) if executor else None
    for k, rho in enumerate(bounds):
        if found is not None:
            res = found[k]
        else:
            print(f"== eta minimization with rho <= {rho:g}", file=sys.stderr)
            with Progress("", args.iterations, unit="iteration", counts=is_iteration) as bar:
                res = stability_aware_gait(
                    gait,
                    rho,
                    knots=args.knots,
                    max_iterations=args.iterations,
                    progress=bar,
                )
        results.append(res)
        if args.npz_dir and res.gait is not None:
            path = res.gait.save(Path(args.npz_dir) / f"stability_aware_rho_{rho:g}.npz")
            print(f"wrote {path}", file=sys.stderr)
    print(f"stability-aware optimization from gait {gait.name!r} ({gait.actuation})")
    print("  rho_max   status          eta      rho      step [m]  T [s]")
    for r in results:
        print(
            f"  {r.rho_max:7.3g}   {r.status:14s}  {_fmt(r.eta, '.5f'):>7s}  "
            f"{_fmt(r.spectral_radius, '.4f'):>7s}  {_fmt(r.step_length, '.4f'):>8s}  "
            f"{_fmt(r.step_time, '.4f'):>6s}"
        )
    if args.json:
        atomic_write_json(args.json, _jsonable({"stability_aware": [r.to_dict() for r in results]}))
    return 0


def _remote_bound(gait: Gait, rho_max: float, knots: int, iterations: int) -> Any:
    """:func:`stability_aware_gait` of ``gait`` under ``rho_max``, on a Dask worker."""
    return stability_aware_gait(_own_arrays(gait), rho_max, knots=knots, max_iterations=iterations)


def _bounds_on_cluster(
    args: argparse.Namespace, gait: Any, bounds: Sequence[float], executor: Executor
) -> list[Any]:
    """``--rho-max R,R,... --scheduler``: one :func:`stability_aware_gait` per bound."""
    futures = [
        executor.submit(_remote_bound, gait, rho, args.knots, args.iterations) for rho in bounds
    ]
    with Progress("", len(futures), unit="bound") as bar:
        out = []
        for rho, fut in zip(bounds, futures, strict=True):
            out.append(fut.result())
            bar(f"== eta minimization with rho <= {rho:g}: done")
    return out


def _controller(args: argparse.Namespace, gait: Any) -> tuple[Any, Any]:
    """``(system, controller)`` for ``args.controller`` on ``gait`` (gains, tuning)."""
    try:
        gains = _gains(args, gait.u.shape[1])
        system = reference_system(gait)
        interpolation = None if args.interpolation == "auto" else args.interpolation
        if args.controller in ("feedforward-phase", "phase"):
            interpolation = None
        if args.tune:
            if args.controller not in ("pd-time", "phase"):
                raise UserError(f"--tune needs controller pd-time or phase, not {args.controller}")
            assert not isinstance(gains, LQRWeights)  # _gains gives those to lqr-time only
            print("tuning gains (Nelder-Mead on log-gains, minimizing rho)...", file=sys.stderr)
            search = tune_gains(
                gait, args.controller, gains, system=system,
                progress=lambda m: print(m, file=sys.stderr), interpolation=interpolation,
                phase=args.phase,
            )  # fmt: skip
            gains = search.gains
            print(
                f"tuned: rho {search.initial_spectral_radius:.4f} -> {search.spectral_radius:.4f}",
                file=sys.stderr,
            )
        reference = GaitReference(gait, phase=args.phase)
        controller = make_controller(
            args.controller, reference, gains, args.torque_limit, interpolation
        )
    except (GaitReferenceError, ValueError) as exc:
        raise UserError(str(exc)) from None
    return system, controller

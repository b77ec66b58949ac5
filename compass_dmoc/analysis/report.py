r"""Everything for one gait x controller (:func:`analyze`: Floquet multipliers, basin
slices, push recovery, robustness, cost of tracking, as :class:`StabilityReport`) and
the summary table (:func:`table_row`, :func:`format_table`).

Accuracy and cost: the Floquet analysis and the cost of tracking integrate at the
reference tolerance (rtol 1e-11), the basin and push walks at :data:`WALK_RTOL` (1e-8),
about half the ODE steps; a cost-of-tracking walk that has settled on its cycle
(:data:`SETTLED_TOL`) counts its remaining steps as copies of the last one.
:func:`analyze` runs the walks as independent jobs (one per basin direction, push
direction and model error) on a ``concurrent.futures`` executor, a process pool by
default (:mod:`compass_dmoc.parallel`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from typing import Any

from numpy.typing import NDArray

from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem
from ..hybrid.limit_cycle import LimitCycle
from ..hybrid.simulation import REFERENCE_RTOL
from ..hybrid.system import Controller
from ..parallel import InlineExecutor, Job, default_executor, job_result, submit_jobs
from .basins import BasinSlice, basin_jobs
from .cost_of_transport import SETTLED_TOL, TrackingCost, gait_eta, tracking_cost
from .floquet import WALK_RTOL, FloquetResult, floquet_analysis
from .pushes import PushRecovery, push_jobs, push_recovery
from .robustness import DEFAULT_MODEL_ERRORS, RobustnessCase, robustness_jobs, say_case

Array = NDArray[Any]


@dataclass
class StabilityReport:
    """All figures of merit of one gait under one controller.

    Attributes
    ----------
    gait_name, controller_name, actuation : str
    gains : dict, the controller gains used (named, with units)
    floquet : FloquetResult
    reference_eta : the gait's own discrete ``eta``
    nominal : TrackingCost over ``n_steps`` from the fixed point (None if no fixed point)
    basin : list of BasinSlice (empty if skipped or no fixed point)
    push : PushRecovery or None
    model_errors : list of RobustnessCase
    elapsed : s
    interpolation : feed-forward torque between the nodes ("spline", "piecewise-constant")
    """

    gait_name: str
    controller_name: str
    actuation: str
    gains: dict[str, Any]
    floquet: FloquetResult
    reference_eta: float
    nominal: TrackingCost | None
    basin: list[BasinSlice] = field(default_factory=list)
    push: PushRecovery | None = None
    model_errors: list[RobustnessCase] = field(default_factory=list)
    elapsed: float = 0.0
    interpolation: str = "spline"

    @property
    def basin_radius(self) -> float:
        """Smallest basin radius over the angle direction(s) [rad] (NaN if not computed)."""
        r = [b.radius for b in self.basin if b.unit == "rad"]
        return float(min(r)) if r else math.nan

    @property
    def basin_rate_radius(self) -> float:
        """Smallest basin radius over the rate directions [rad/s] (NaN if not computed)."""
        r = [b.radius for b in self.basin if b.unit == "rad/s"]
        return float(min(r)) if r else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {
            "gait": self.gait_name,
            "controller": self.controller_name,
            "actuation": self.actuation,
            "interpolation": self.interpolation,
            "gains": self.gains,
            "floquet": self.floquet.to_dict(),
            "reference_eta": self.reference_eta,
            "nominal": self.nominal.to_dict() if self.nominal is not None else None,
            "basin": [b.to_dict() for b in self.basin],
            "basin_radius_rad": _finite_or_none(self.basin_radius),
            "basin_rate_radius_rad_per_s": _finite_or_none(self.basin_rate_radius),
            "push": self.push.to_dict() if self.push is not None else None,
            "model_errors": [c.to_dict() for c in self.model_errors],
            "elapsed_s": self.elapsed,
            "units": {
                "angles": "rad",
                "rates": "rad/s",
                "impulse": "N s",
                "work": "J",
                "eta": "1 (specific cost of transport)",
            },
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


# About 80 lines: the one-call analysis, a sequence of the independent studies it gathers.
def analyze(
    system: SimpleHybridSystem,
    controller: Controller,
    gait: Gait,
    *,
    basin: bool = True,
    push: bool = True,
    model_errors: bool = True,
    n_steps: int = 20,
    basin_iterations: int = 8,
    progress: Callable[[str], None] | None = None,
    rtol: float = WALK_RTOL,
    executor: Executor | None = None,
    early_verdicts: bool = True,
) -> StabilityReport:
    """Floquet multipliers, basin slices, push recovery, model errors and the cost of
    tracking of ``gait`` under ``controller`` on ``system`` (module docstring).

    The Floquet analysis runs here at the reference accuracy; then the walks (the cost of
    tracking and each model error at the reference accuracy, stopped once settled; each
    basin slice and push direction at the ODE tolerance ``rtol``) are independent jobs on
    ``executor``: None makes a process pool of
    :func:`compass_dmoc.parallel.default_executor` (one worker per core) for this call;
    :class:`compass_dmoc.parallel.InlineExecutor` runs them in this process; any other
    ``concurrent.futures.Executor`` (e.g. a Dask client's ``get_executor()``) works too.
    The report is the same whichever executor runs the jobs. ``early_verdicts``: the basin
    and push walks stop once the fixed point's linearized Poincare map shows them
    converging (:func:`run_steps`; False: every walk takes all its steps).
    """
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    gains = dict(getattr(controller, "gains", {}) or {})
    fl = floquet_analysis(system, controller, gait.start_state)
    say(f"Floquet: {fl.message}; rho = {fl.spectral_radius:.4f}")
    report = StabilityReport(
        gait.name, controller.name, system.actuation, gains, fl, gait_eta(gait), None
    )
    report.interpolation = str(getattr(controller, "interpolation", "spline"))
    if fl.cycle is None:
        report.elapsed = time.perf_counter() - t0
        return report
    groups = _job_groups(
        system,
        controller,
        fl.fixed_point,
        fl.cycle,
        basin,
        push,
        model_errors,
        n_steps,
        basin_iterations,
        rtol,
        early_verdicts,
    )
    jobs = [job for group in groups.values() for job in group]
    kinds = [kind for kind, group in groups.items() for _ in group]

    def done(i: int, result: Any) -> None:
        if kinds[i] == "basin":
            say(f"  basin {result.sign:+d} {result.coordinate}: {result.radius:.4g} {result.unit}")
        elif kinds[i] == "push":
            say(f"  push {'forward' if jobs[i][1][3] > 0 else 'backward'}: {result[0]:.3g} N s")
        elif kinds[i] == "model_errors":
            say_case(progress, result)
        else:
            say(f"cost of tracking over {n_steps} steps: eta = {result.eta:.5f}")

    own = executor is None and len(jobs) > 1  # one job gains nothing from a pool
    pool = executor if executor is not None else (default_executor() if own else InlineExecutor())
    try:
        results = _gather(pool, jobs, done)
    finally:
        if own:
            pool.shutdown()
    _store_walks(report, groups, kinds, results, basin, push, say)
    report.elapsed = time.perf_counter() - t0
    return report


def _job_groups(
    system: SimpleHybridSystem,
    controller: Controller,
    xs: Array,
    cycle: LimitCycle,
    basin: bool,
    push: bool,
    model_errors: bool,
    n_steps: int,
    basin_iterations: int,
    rtol: float,
    early_verdicts: bool,
) -> dict[str, list[Job]]:
    """The walks of :func:`analyze` from the fixed point ``xs`` of the closed loop's limit
    cycle ``cycle``, as jobs by kind (the options are :func:`analyze`'s)."""
    ref = REFERENCE_RTOL  # the cost of tracking's walks (WALK_RTOL comment)
    linear = cycle.poincare_jacobian if early_verdicts else None
    # the longest jobs first, so that the last ones to start are short
    return {
        "model_errors": (
            robustness_jobs(system, controller, xs, DEFAULT_MODEL_ERRORS, n_steps, ref)
            if model_errors
            else []
        ),
        "nominal": [(tracking_cost, (system, controller, xs, n_steps, ref, SETTLED_TOL))],
        "push": push_jobs(system, controller, cycle, 60.0, basin_iterations, 0.5, 25, rtol, linear)
        if push
        else [],
        "basin": basin_jobs(system, controller, xs, None, None, basin_iterations, 25, rtol, linear)
        if basin
        else [],
    }


def _store_walks(
    report: StabilityReport,
    groups: dict[str, list[Job]],
    kinds: Sequence[str],
    results: Sequence[Any],
    basin: bool,
    push: bool,
    say: Callable[[str], None],
) -> None:
    """Put the results of the walks of :func:`analyze` (``results[i]`` of kind
    ``kinds[i]``) into ``report``."""
    by_kind: dict[str, list[Any]] = {kind: [] for kind in groups}
    for kind, result in zip(kinds, results, strict=True):
        by_kind[kind].append(result)
    report.nominal = by_kind["nominal"][0]
    if basin:
        report.basin = by_kind["basin"]
        say(
            "basin: "
            + ", ".join(f"{b.sign:+d} {b.coordinate}: {b.radius:.4g}" for b in report.basin)
        )
    if push:
        report.push = push_recovery(by_kind["push"], 0.5)
        say(f"push: forward {report.push.forward:.3g} N s, backward {report.push.backward:.3g} N s")
    report.model_errors = by_kind["model_errors"]


def _gather(executor: Executor, jobs: Sequence[Job], done: Callable[[int, Any], None]) -> list[Any]:
    """The results of ``jobs`` in order; ``done(i, result)`` as each one finishes (in this
    process, right after the job; on a pool, in the order they complete)."""
    if isinstance(executor, InlineExecutor):
        out = []
        for i, (fn, args) in enumerate(jobs):
            out.append(fn(*args))
            done(i, out[-1])
        return out
    futures = submit_jobs(executor, jobs)
    index = {f: i for i, f in enumerate(futures)}
    results: list[Any] = [None] * len(jobs)
    for future in as_completed(futures):
        i = index[future]
        results[i] = job_result(executor, future)
        done(i, results[i])
    return results


def table_row(report: StabilityReport) -> dict[str, Any]:
    """One row of the gait x controller table: named fields with units in their names."""
    row: dict[str, Any] = {
        "gait": report.gait_name,
        "actuation": report.actuation,
        "controller": report.controller_name,
        "interpolation": report.interpolation,
        "max_abs_multiplier": report.floquet.spectral_radius,
        "basin_radius_rad": report.basin_radius,
        "basin_rate_radius_rad_per_s": report.basin_rate_radius,
        "max_push_N_s": report.push.max_push if report.push is not None else math.nan,
        "push_forward_N_s": report.push.forward if report.push is not None else math.nan,
        "push_backward_N_s": report.push.backward if report.push is not None else math.nan,
        "eta_reference": report.reference_eta,
        "eta_nominal": report.nominal.eta if report.nominal is not None else math.nan,
    }
    for case in report.model_errors:
        key = f"eta_{case.parameter}_{'+' if case.change > 0 else '-'}{abs(case.change):.0%}"
        row[key] = case.cost.eta if case.walks else math.nan
    return row


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown table of :func:`table_row` rows (NaN: not computed / the walker fell)."""
    if not rows:
        return ""
    keys = list(rows[0])
    for r in rows[1:]:
        keys += [k for k in r if k not in keys]

    def cell(v: Any) -> str:
        if isinstance(v, float):
            if not math.isfinite(v):
                return "-" if math.isnan(v) else "inf"
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(r.get(k, math.nan)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)

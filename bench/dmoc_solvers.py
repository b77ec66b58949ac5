"""Benchmark: the same DMOC NLP, from the same initial guess, with four solvers.

* ``sqp``: our hand-written SQP on ProxSuite (:func:`compass_dmoc.solvers.sqp.solve_sqp`);
* ``sqp-direct``: the same SQP with each QP (this NLP has no inequality rows) solved by a
  banded LU of its KKT system instead of ProxQP (``qp_direct=True``, a reference: what
  ProxQP costs on top of one factorization), in the same run;
* ``ipopt-callbacks``: IPOPT through cyipopt with OUR derivative callbacks (same
  derivatives: this compares algorithms);
* ``ipopt-casadi``: IPOPT through CasADi with its compiled AD (what a user would pick
  instead), the NLP written once more in :mod:`casadi_dmoc`;
* ``slsqp``: scipy's SLSQP with our gradients and Jacobians (dense).

The problem is the paper's comparison (controlled-symmetries boundary states and step
time, minimize int ||u||^2, B = I) at N = 25, 100, 400, from the controlled-symmetries
trajectory and torques resampled on the grid. Reported per solver and N: wall time and
CPU time of this process (medians of the repeats; on a loaded machine the CPU time is the
steadier one), iterations, final objective, constraint violation, relative difference of
the objective to our SQP's, and both times' ratios to our SQP's. Writes JSON and a log-log
plot.

SLSQP is dense (O(n^3) per iteration): it runs the full repeats at N = 25 only, once at
N = 100 (more than 3 minutes per solve here), and not beyond ``--slsqp-max-intervals``
(default 100; at N = 400 it had not finished after 5 minutes). ``--solvers`` picks a
subset (e.g. ``--solvers sqp,ipopt-casadi`` while iterating). The SQP's first solve
at each N builds the QP's symbolic lifting (cached per pattern, see
:mod:`compass_dmoc.solvers.sqp`); ``wall_times_s`` lists every repeat, the first included.

Run: ``make bench`` (or ``python bench/dmoc_solvers.py --out bench/results``).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ipopt_adapter import solve_cyipopt  # noqa: E402

from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle  # noqa: E402
from compass_dmoc.io import atomic_write_json  # noqa: E402
from compass_dmoc.ocp import DMOCProblem  # noqa: E402
from compass_dmoc.solvers import SQPOptions, solve_sqp  # noqa: E402

Row = dict[str, Any]
SOLVERS = ("sqp", "sqp-direct", "ipopt-callbacks", "ipopt-casadi", "slsqp")


def _timed(fns: dict[str, Callable[[], Row]], repeats: int) -> dict[str, Row]:
    """Median wall time of ``repeats`` solves per solver, the solvers taking turns (repeat 1
    of each, then repeat 2 of each, ...): a load change on the machine then hits every
    solver alike instead of the one whose block it falls in."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    cpu_times: dict[str, list[float]] = {k: [] for k in fns}
    solve_times: dict[str, list[float]] = {k: [] for k in fns}
    solve_cpu_times: dict[str, list[float]] = {k: [] for k in fns}
    rows: dict[str, Row] = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            row = fn()
            times[name].append(time.perf_counter() - t0)
            cpu_times[name].append(time.process_time() - c0)
            if "solve_time_s" in row:
                solve_times[name].append(row.pop("solve_time_s"))
                solve_cpu_times[name].append(row.pop("solve_cpu_s"))
            rows[name] = row
    for name, row in rows.items():
        t, c = times[name], cpu_times[name]
        if solve_times[name]:  # time the solve alone (CasADi: not its symbolic build)
            row["total_times_s"] = t
            t, c = solve_times[name], solve_cpu_times[name]
        row["wall_time_s"] = statistics.median(t)
        row["wall_times_s"] = t
        # CPU time of this process (time.process_time): on a loaded machine the wall
        # time also counts the time other processes held the core
        row["cpu_time_s"] = statistics.median(c)
        row["cpu_times_s"] = c
        row["repeats"] = repeats
    return rows


def run_sqp(problem: DMOCProblem, z0: np.ndarray, options: SQPOptions | None = None) -> Row:
    r = solve_sqp(problem, z0, options=options or SQPOptions())
    return {
        "status": r.status,
        "iterations": r.iterations,
        "objective": r.objective,
        "violation": float(np.max(np.abs(problem.constraints(r.x)))),
        "qp_time_s": r.time_qp,
        "x": r.x,
    }


def run_ipopt_callbacks(problem: DMOCProblem, z0: np.ndarray, tol: float) -> Row:
    r = solve_cyipopt(problem, z0, {"tol": tol, "constr_viol_tol": tol})
    return {
        "status": r.status,
        "iterations": r.iterations,
        "objective": float(problem.objective(r.z)),
        "violation": float(np.max(np.abs(problem.constraints(r.z)))),
        "x": r.z,
    }


def run_casadi(problem: DMOCProblem, z0: np.ndarray, tol: float) -> Row:
    from casadi_dmoc import build_and_solve

    q, u = problem.split(z0)
    r = build_and_solve(
        problem.start_state,
        problem.end_state,
        problem.step_time,
        problem.intervals,
        q,
        u,
        problem.params,
        tol,
    )
    return {
        "status": r.status,
        "iterations": r.iterations,
        "objective": r.objective,
        "violation": r.violation,
        "build_time_s": r.build_time_s,
        "solve_time_s": r.solve_time_s,
        "solve_cpu_s": r.solve_cpu_s,
    }


def run_slsqp(problem: DMOCProblem, z0: np.ndarray) -> Row:
    from scipy.optimize import minimize

    cons = {
        "type": "eq",
        "fun": problem.constraints,
        "jac": lambda z: problem.jacobian(z).toarray(),
    }
    r = minimize(
        problem.objective,
        z0,
        jac=problem.gradient,
        constraints=[cons],
        method="SLSQP",
        options={"maxiter": 500, "ftol": 1e-12},
    )
    return {
        "status": str(r.message),
        "iterations": int(r.nit),
        "objective": float(r.fun),
        "violation": float(np.max(np.abs(problem.constraints(r.x)))),
    }


def initial_guess(problem: DMOCProblem, gait: Any) -> np.ndarray:
    """The controlled-symmetries trajectory and torques resampled on the problem's grid."""
    return problem.initial_guess_from(gait.time, gait.q, gait.u, generalized=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench/results", help="output folder [bench/results]")
    ap.add_argument("--intervals", default="25,100,400", help="comma-separated N [25,100,400]")
    ap.add_argument("--repeats", type=int, default=5, help="repeats per solve (median) [5]")
    ap.add_argument("--tol", type=float, default=1e-10, help="IPOPT tol and constr_viol_tol")
    ap.add_argument(
        "--solvers",
        default=",".join(SOLVERS),
        help=f"comma-separated subset of {','.join(SOLVERS)} [all]",
    )
    ap.add_argument(
        "--slsqp-max-intervals",
        type=int,
        default=100,
        help="run SLSQP only up to this N [100]: it is dense, O(n^3) per iteration, and at "
        "N = 400 had not finished after 5 minutes",
    )
    args = ap.parse_args(argv)
    chosen = [s.strip() for s in args.solvers.split(",") if s.strip()]
    unknown = sorted(set(chosen) - set(SOLVERS))
    if unknown or not chosen:
        ap.error(f"--solvers must be a comma-separated subset of {SOLVERS}, got {args.solvers!r}")
    out = Path(args.out)
    ns = [int(s) for s in args.intervals.split(",")]

    cycle = controlled_symmetries_limit_cycle()
    gait = cycle.to_gait(2000, "controlled-symmetries")
    rows: list[Row] = []
    skipped: list[int] = []
    for n in ns:
        problem = DMOCProblem(cycle.post_impact, cycle.pre_impact, cycle.step_time, n)
        z0 = initial_guess(problem, gait)
        runners: dict[str, tuple[Callable[[], Row], int]] = {
            "sqp": (lambda p=problem, z=z0: run_sqp(p, z), args.repeats),
            "sqp-direct": (
                lambda p=problem, z=z0: run_sqp(p, z, SQPOptions(qp_direct=True)),
                args.repeats,
            ),
            "ipopt-callbacks": (
                lambda p=problem, z=z0: run_ipopt_callbacks(p, z, args.tol),
                args.repeats,
            ),
            "ipopt-casadi": (lambda p=problem, z=z0: run_casadi(p, z, args.tol), args.repeats),
            # SLSQP is dense (O(n^3) per iteration; > 3 min per solve at N = 100): one
            # repeat beyond N = 25, none beyond --slsqp-max-intervals.
            "slsqp": (lambda p=problem, z=z0: run_slsqp(p, z), args.repeats if n <= 25 else 1),
        }
        ref: float | None = None
        if "slsqp" in chosen and n > args.slsqp_max_intervals:
            skipped.append(n)
            print(f"N = {n:4d}  slsqp skipped (--slsqp-max-intervals)", file=sys.stderr)
        fast = {k: fn for k, (fn, _) in runners.items() if k in chosen and k != "slsqp"}
        timed = _timed(fast, args.repeats)
        if "slsqp" in chosen and n <= args.slsqp_max_intervals:
            fn, reps = runners["slsqp"]
            timed.update(_timed({"slsqp": fn}, reps))
        for name, row in timed.items():
            row.pop("x", None)
            row.update(solver=name, intervals=n, n_variables=problem.n_variables)
            if ref is None:  # our SQP's objective (the first solver run)
                ref = row["objective"]
            row["objective_rel_diff_to_sqp"] = abs(row["objective"] - ref) / abs(ref)
            rows.append(row)
            print(
                f"N = {n:4d}  {name:16s} {row['wall_time_s'] * 1e3:9.2f} ms"
                f" (cpu {row['cpu_time_s'] * 1e3:8.2f} ms)"
                f"  it = {row['iterations']:4d}"
                f"  J = {row['objective']:.12f}  viol = {row['violation']:.1e}  [{row['status']}]",
                file=sys.stderr,
            )
    ratios, cpu_ratios = {}, {}
    for n in ns:
        by = {r["solver"]: r for r in rows if r["intervals"] == n}
        if "sqp" in by:
            ratios[str(n)] = {k: by[k]["wall_time_s"] / by["sqp"]["wall_time_s"] for k in by}
            cpu_ratios[str(n)] = {k: by[k]["cpu_time_s"] / by["sqp"]["cpu_time_s"] for k in by}
    summary = {
        "benchmark": "dmoc_solvers",
        "problem": (
            "DMOC between the controlled-symmetries boundary states, min int ||u||^2 dt, B = I"
        ),
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor(),
        },
        "units": {
            "wall_time_s": "s (median of repeats)",
            "cpu_time_s": "s (median of repeats, process CPU time)",
            "objective": "N^2 m^2 s",
        },
        "rows": rows,
        "time_ratio_to_sqp": ratios,
        "cpu_time_ratio_to_sqp": cpu_ratios,
        "slsqp_skipped_intervals": skipped,
        "slsqp_max_intervals": args.slsqp_max_intervals,
    }
    atomic_write_json(out / "dmoc_solvers.json", summary)
    _plot(rows, out / "dmoc_solvers.png")
    print(f"wrote {out / 'dmoc_solvers.json'} and {out / 'dmoc_solvers.png'}", file=sys.stderr)
    return 0


def _plot(rows: list[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name in dict.fromkeys(r["solver"] for r in rows):
        pts = [(r["intervals"], r["wall_time_s"]) for r in rows if r["solver"] == name]
        ax.loglog(*zip(*pts, strict=True), "o-", label=name)
    ax.set_xlabel("intervals N")
    ax.set_ylabel("wall time [s] (median)")
    ax.set_title("DMOC, min int ||u||^2 dt: time vs N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())

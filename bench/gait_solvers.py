"""Benchmark: the one-shot periodic-gait NLP, from the same start, with three solvers.

* ``sqp``: our SQP, ``solve_nlp(problem, z0, method="sqp")`` (scaled variables, the
  options of :data:`compass_dmoc.design.nlp.GAIT_SQP_OPTIONS`, no trust-constr finish);
* ``ipopt-cyipopt``: IPOPT through cyipopt with OUR callbacks (objective, gradient,
  constraints, sparse Jacobian, the problem's exact Lagrangian Hessian), on the same
  scaled variables and objective (:func:`compass_dmoc.design.nlp.variable_scales`,
  :data:`~compass_dmoc.design.nlp.OBJECTIVE_SCALE`): the same derivatives, so this
  compares algorithms;
* ``ipopt-casadi``: IPOPT on the same NLP written once more in CasADi
  (:mod:`casadi_gait`, built from the physics with CasADi's AD; same scaling), what a user
  would write instead of our SQP.

The problem is what ``compass-dmoc gait`` solves (:func:`compass_dmoc.design.solve_one_shot`'s
building blocks: :class:`PeriodicGaitProblem` around the controlled-symmetries seed and its
crossing node, ``problem.initial_guess(seed)`` as the start), fully actuated and hip only,
default :class:`GaitBounds` with the step-length floor varied, at N intervals. Before
anything is timed, the CasADi NLP is compared with ours at the start and at a random point
(eta, every row group, linear rows and bounds, Jacobian, Lagrangian Hessian: relative
difference <= 1e-10, else the run stops with exit 1); after the solves also at our SQP's
answer.

Per case and solver: wall time and process CPU time (medians of the repeats, the solvers
taking turns, each solve in a forked child process stopped at ``--max-solve-cpu-seconds``
of CPU time, our SQP having no time limit of its own: a stopped solver is not repeated and
its time ratio is a lower bound; nor is a solve longer than ``--repeat-below-seconds``;
CasADi: the IPOPT call, its symbolic build reported apart; each SQP solve builds its QP
patterns anew), iterations, status, converged (the solver's success and our re-checked
violation of rows, bounds and linear rows <= 1e-6: IPOPT relaxes its bounds by 1e-8
relative), eta, and the same-optimum check against our SQP (eta difference; T and the
pre-impact state). Prints the time ratios ours / IPOPT-cyipopt and ours / IPOPT-CasADi.
Writes ``gait_solvers.json`` and ``gait_solvers.png`` after every case (N outermost), so a
stopped run leaves the cases it finished: ``cases_run`` of ``cases_planned``, ``complete``;
also the median time ratios over the cases and at each N.

Run: ``make bench`` (the default grid: N = 24, 48, 96, both actuations, floors 0.2, 0.35,
0.5 m, 3 repeats; 11 min on 2 cores under a load of ~2-5, most of it our SQP, at N = 96 at
its CPU limit) or ``python bench/gait_solvers.py --quick`` (N = 24, floor 0.35 m, 1 repeat;
about 10 s).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from casadi_gait import CasadiIpopt, build_gait_nlp, compare_with  # noqa: E402
from ipopt_adapter import Row, interleaved_medians, solve_cyipopt  # noqa: E402

from compass_dmoc.design import (
    OBJECTIVE_SCALE,
    controlled_symmetries_guess,
    solve_nlp,
    total_violation,
    variable_scales,
)
from compass_dmoc.io import atomic_write_json  # noqa: E402
from compass_dmoc.ocp import (
    GaitBounds,
    GaitSettings,
    PeriodicGaitProblem,
    crossing_node,
    resample_path,
)

SOLVERS = ("sqp", "ipopt-cyipopt", "ipopt-casadi")
#: Largest relative difference between the CasADi NLP and ours that counts as the same NLP.
SAME_NLP_TOL = 1e-10
#: Converged also needs this re-checked violation: IPOPT relaxes every bound by 1e-8
#: relative (bound_relax_factor), 1e-6 on the 100 N m torque limits.
FEASIBILITY_TOL = 1e-6
#: Same optimum: eta within this relative tolerance, T and the pre-impact state within 10x
#: it (the criterion of compass_dmoc.design.multistart.same_optimum).
SAME_OPTIMUM_TOL = 1e-5


def build_case(
    actuation: str, intervals: int, min_step_length: float, scuff_depth: float
) -> tuple[PeriodicGaitProblem, np.ndarray]:
    """The CLI's problem and start (as :func:`solve_one_shot` builds them)."""
    bounds = replace(GaitBounds(), min_step_length=min_step_length, scuff_depth=scuff_depth)
    settings = GaitSettings(actuation=actuation, intervals=intervals, bounds=bounds)
    seed = controlled_symmetries_guess(settings.params)
    kc = crossing_node(resample_path(seed, intervals))
    problem = PeriodicGaitProblem(settings, crossing_node=kc)
    return problem, problem.initial_guess(seed)


def _row(problem: PeriodicGaitProblem, z: np.ndarray, status: str, ok: bool, it: int) -> Row:
    viol = total_violation(problem, z)
    return {
        "status": status,
        "converged": bool(ok and viol <= FEASIBILITY_TOL),
        "iterations": int(it),
        "eta": float(problem.objective(z)),
        "violation": float(viol),
        "z": z,
    }


def run_sqp(problem: PeriodicGaitProblem, z0: np.ndarray, max_iterations: int) -> Row:
    z, _, rep = solve_nlp(problem, z0, max_iterations=max_iterations, method="sqp")
    row = _row(problem, z, rep.status, rep.status == "converged", rep.iterations)
    row["message"] = rep.message
    return row


def run_cyipopt(problem: PeriodicGaitProblem, z0: np.ndarray, options: dict[str, Any]) -> Row:
    r = solve_cyipopt(problem, z0, options, variable_scales(problem), OBJECTIVE_SCALE)
    row = _row(problem, r.z, r.status, r.success, r.iterations)
    row["solve_time_s"] = r.solve_time_s
    return row


def run_casadi(problem: PeriodicGaitProblem, z0: np.ndarray, solver: CasadiIpopt) -> Row:
    r = solver.solve(z0)
    row = _row(problem, r.z, r.status, r.success, r.iterations)
    row["solve_time_s"] = r.solve_time_s
    row["build_time_s"] = r.build_time_s
    return row


def _timeout_row(seconds: float) -> Row:
    return {
        "status": f"timeout: stopped at its CPU-time limit, {seconds:g} s",
        "converged": False,
        "iterations": None,
        "eta": None,
        "violation": None,
        "z": None,
    }


def _check_same_nlp(diffs: dict[str, float], what: str) -> None:
    bad = {k: v for k, v in diffs.items() if not v <= SAME_NLP_TOL}
    if bad:
        raise SystemExit(
            f"gait_solvers: the CasADi NLP differs from ours {what}: "
            + ", ".join(f"{k} {v:.2e}" for k, v in bad.items())
            + f" (relative, tolerance {SAME_NLP_TOL:g})"
        )


def _same_optimum(problem: PeriodicGaitProblem, za: np.ndarray, zb: np.ndarray) -> Row:
    a, b = problem.unpack(za), problem.unpack(zb)
    ea, eb = problem.objective(za), problem.objective(zb)
    end = float(
        np.max(np.abs(np.r_[a["q"][-1], a["end_velocity"]] - np.r_[b["q"][-1], b["end_velocity"]]))
    )
    rel = abs(ea - eb) / max(abs(eb), 1e-12)
    return {
        "eta_diff_to_sqp": float(ea - eb),
        "eta_rel_diff_to_sqp": float(rel),
        "step_time_diff_to_sqp_s": float(a["step_time"] - b["step_time"]),
        "end_state_diff_to_sqp": end,
        "same_optimum_as_sqp": bool(
            rel <= SAME_OPTIMUM_TOL
            and abs(a["step_time"] - b["step_time"]) <= 10 * SAME_OPTIMUM_TOL
            and end <= 10 * SAME_OPTIMUM_TOL
        ),
    }


def run_case(
    actuation: str,
    n: int,
    d_min: float,
    args: argparse.Namespace,
    chosen: list[str],
    ipopt_options: dict[str, Any],
) -> list[Row]:
    problem, z0 = build_case(actuation, n, d_min, args.scuff_depth)
    s = variable_scales(problem)
    nlp = build_gait_nlp(problem.settings, problem.crossing_node, s, OBJECTIVE_SCALE)
    rng = np.random.default_rng(n)
    lb, ub = problem.bounds()
    z_rand = np.clip(z0 + 0.05 * s * rng.standard_normal(z0.size), lb, ub)
    diffs = compare_with(problem, nlp, [z0, z_rand])
    _check_same_nlp(diffs, f"at the start or a random point ({actuation}, N = {n})")
    fns = {
        "sqp": lambda: run_sqp(problem, z0, args.max_iterations),
        "ipopt-cyipopt": lambda: run_cyipopt(problem, z0, ipopt_options),
    }
    if "ipopt-casadi" in chosen:
        casadi_solver = CasadiIpopt(nlp, ipopt_options)
        fns["ipopt-casadi"] = lambda: run_casadi(problem, z0, casadi_solver)
    timed = interleaved_medians(
        {k: fns[k] for k in chosen},
        args.repeats,
        args.max_solve_cpu_seconds,
        _timeout_row,
        args.repeat_below_seconds,
    )
    ref_z = timed["sqp"]["z"] if "sqp" in timed else None
    if ref_z is not None and np.all(np.isfinite(ref_z)):
        at_sol = compare_with(problem, nlp, [ref_z])
        _check_same_nlp(at_sol, f"at our SQP's answer ({actuation}, N = {n})")
        diffs = {k: max(v, at_sol.get(k, 0.0)) for k, v in diffs.items()}
    rows = []
    for name, row in timed.items():
        if ref_z is not None and row["z"] is not None:
            row.update(_same_optimum(problem, row["z"], ref_z))
        row.pop("z")
        row.update(
            solver=name,
            actuation=actuation,
            intervals=n,
            min_step_length_m=d_min,
            n_variables=problem.n_variables,
            n_equalities=problem.n_equalities,
            casadi_vs_ours_max_rel_diff=max(diffs.values()),
        )
        rows.append(row)
        print(
            f"{actuation:5s} N = {n:3d} d >= {d_min:.2f}  {name:14s} "
            f"{row['wall_time_s']:8.3f} s (cpu {_fmt(row['cpu_time_s'], 3):>7} s)  "
            f"it = {row['iterations'] if row['iterations'] is not None else '-':>4}  "
            f"eta = {row['eta'] if row['eta'] is not None else math.nan:.6f}  "
            f"{'converged' if row['converged'] else 'NOT converged'}"
            f" [{row['status']}]",
            file=sys.stderr,
            flush=True,
        )
    return rows


def _ratios(rows: list[Row], key: str = "wall_time_s") -> dict[str, dict[str, float]]:
    """Per case: ours / each IPOPT's ``key`` (wall or CPU time; a timed-out solve counts
    with its time limit, so its ratio is a lower bound)."""
    out: dict[str, dict[str, float]] = {}
    keys = dict.fromkeys((r["actuation"], r["intervals"], r["min_step_length_m"]) for r in rows)
    for act, n, d in keys:
        by = {
            r["solver"]: r
            for r in rows
            if (r["actuation"], r["intervals"], r["min_step_length_m"]) == (act, n, d)
        }
        if "sqp" not in by:
            continue
        case = f"{act} N={n} d>={d:g}"
        out[case] = {
            f"sqp/{k}": None if by["sqp"][key] is None or by[k][key] is None
            else by["sqp"][key] / by[k][key]
            for k in by
            if k != "sqp"
        }  # fmt: skip
    return out


def _median_ratios(
    rows: list[Row], ratios: dict[str, dict[str, float | None]]
) -> dict[str, dict[str, float | None]]:
    """Median over the cases of each ratio of :func:`_ratios`, over all cases ("all") and
    at each N (a timed-out solve's lower bound counts as its value)."""
    n_of = {
        f"{r['actuation']} N={r['intervals']} d>={r['min_step_length_m']:g}": r["intervals"]
        for r in rows
    }
    groups = {"all": list(ratios)} | {
        f"N={n}": [c for c in ratios if n_of[c] == n] for n in sorted(set(n_of.values()))
    }
    out: dict[str, dict[str, float | None]] = {}
    for g, cases in groups.items():
        keys = dict.fromkeys(k for c in cases for k in ratios[c])
        vals = {k: [ratios[c][k] for c in cases if ratios[c].get(k) is not None] for k in keys}
        out[g] = {k: statistics.median(v) if v else None for k, v in vals.items()}
    return out


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _versions() -> dict[str, str]:
    import casadi
    import cyipopt

    return {
        "python": platform.python_version(),
        "casadi": str(casadi.__version__),
        "cyipopt": str(cyipopt.__version__),
        "ipopt_cyipopt": ".".join(map(str, cyipopt.IPOPT_VERSION)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench/results", help="output folder [bench/results]")
    ap.add_argument("--intervals", default="24,48,96", help="comma-separated N [24,48,96]")
    ap.add_argument("--actuations", default="full,under", help="[full,under]")
    ap.add_argument(
        "--min-step-lengths", default="0.2,0.35,0.5", help="step-length floors, m [0.2,0.35,0.5]"
    )
    ap.add_argument("--scuff-depth", type=float, default=0.0, help="m [0: strict clearance]")
    ap.add_argument("--repeats", type=int, default=3, help="repeats per solve (median) [3]")
    ap.add_argument("--max-iterations", type=int, default=3000, help="NLP iterations [3000]")
    ap.add_argument("--tol", type=float, default=1e-8, help="IPOPT tol and constr_viol_tol")
    ap.add_argument(
        "--max-solve-cpu-seconds",
        type=float,
        default=60.0,
        help="CPU-time limit of one solve (its child process is stopped; IPOPT also gets it "
        "as max_cpu_time) [60]",
    )
    ap.add_argument(
        "--repeat-below-seconds",
        type=float,
        default=20.0,
        help="a solver whose solve took longer (wall) is not repeated in that case [20]",
    )
    ap.add_argument("--solvers", default=",".join(SOLVERS), help=f"subset of {SOLVERS}")
    ap.add_argument(
        "--quick", action="store_true", help="N = 24, d >= 0.35 m, 1 repeat (overrides)"
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.intervals, args.min_step_lengths, args.repeats = "24", "0.35", 1
    chosen = [s.strip() for s in args.solvers.split(",") if s.strip()]
    if not chosen or set(chosen) - set(SOLVERS):
        ap.error(f"--solvers must be a comma-separated subset of {SOLVERS}, got {args.solvers!r}")
    chosen = [s for s in SOLVERS if s in chosen]
    try:
        ns = [int(s) for s in args.intervals.split(",")]
        floors = [float(s) for s in args.min_step_lengths.split(",")]
    except ValueError:
        ap.error("--intervals and --min-step-lengths must be comma-separated numbers")
    acts = [a.strip() for a in args.actuations.split(",") if a.strip()]
    if not acts or set(acts) - {"full", "under"}:
        ap.error(f"--actuations must be a subset of full,under, got {args.actuations!r}")
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    ipopt_options: dict[str, Any] = {
        "tol": args.tol,
        "constr_viol_tol": args.tol,
        "max_iter": args.max_iterations,
        "max_cpu_time": args.max_solve_cpu_seconds,
    }
    out = Path(args.out)
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    # N outermost: a run stopped early has every case of its smaller N.
    planned = [(act, n, d) for n in ns for act in acts for d in floors]
    rows: list[Row] = []
    for i, (act, n, d) in enumerate(planned):
        rows.extend(run_case(act, n, d, args, chosen, ipopt_options))
        # Written after every case, so that a run stopped early leaves its finished cases.
        summary = _summary(rows, chosen, args, ipopt_options, planned, i + 1, load_start, t0)
        atomic_write_json(out / "gait_solvers.json", summary)
        _plot(rows, out / "gait_solvers.png")
    ratios = summary["time_ratio_sqp_over_ipopt"]
    cpu_ratios = summary["cpu_time_ratio_sqp_over_ipopt"]
    print("time ratios, ours / IPOPT (wall; cpu):", file=sys.stderr)
    for case, rat in ratios.items():
        print(
            f"{case:24s} "
            + "  ".join(f"{k} = {_fmt(v)}; {_fmt(cpu_ratios[case][k])}" for k, v in rat.items()),
            file=sys.stderr,
        )
    print(f"median ratios (wall): {summary['median_time_ratio_sqp_over_ipopt']}", file=sys.stderr)
    print(f"converged: {summary['converged_counts']}", file=sys.stderr)
    print(f"wrote {out / 'gait_solvers.json'} and {out / 'gait_solvers.png'}", file=sys.stderr)
    return 0


def _summary(
    rows: list[Row],
    chosen: list[str],
    args: argparse.Namespace,
    ipopt_options: dict[str, Any],
    planned: list[tuple[str, int, float]],
    cases_run: int,
    load_start: tuple[float, float, float],
    t0: float,
) -> dict[str, Any]:
    """The JSON of the cases run so far (``complete`` once every planned case ran)."""
    ratios = _ratios(rows)
    cpu_ratios = _ratios(rows, "cpu_time_s")
    counts = {
        k: {
            "converged": sum(r["converged"] for r in rows if r["solver"] == k),
            "cases": sum(r["solver"] == k for r in rows),
        }
        for k in chosen
    }
    summary = {
        "benchmark": "gait_solvers",
        "problem": (
            "one-shot periodic-gait NLP (PeriodicGaitProblem, endpoint-power eta), "
            "controlled-symmetries start, default GaitBounds with min_step_length varied, "
            f"scuff_depth {args.scuff_depth} m"
        ),
        "scaling": {
            "objective_scale": OBJECTIVE_SCALE,
            "variables": "compass_dmoc.design.nlp.variable_scales (as solve_nlp)",
        },
        "ipopt_options": ipopt_options,
        "criteria": {
            "converged": "solver success and re-checked violation (rows, bounds, linear rows) "
            f"<= {FEASIBILITY_TOL:g}",
            "same_optimum": f"eta relative difference <= {SAME_OPTIMUM_TOL:g}, T and "
            f"pre-impact state within {10 * SAME_OPTIMUM_TOL:g}",
            "same_nlp": "CasADi NLP vs ours at the start, a random point and our SQP's "
            f"answer: eta, rows, linear rows, bounds, Jacobian, Hessian <= {SAME_NLP_TOL:g} "
            "relative",
        },
        "machine": {
            **_versions(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_start": list(load_start),
            "load_average_end": list(os.getloadavg()),
        },
        "total_time_s": time.perf_counter() - t0,
        "complete": cases_run == len(planned),
        "cases_planned": [
            {"actuation": a, "intervals": n, "min_step_length_m": d} for a, n, d in planned
        ],  # fmt: skip
        "cases_run": cases_run,
        "repeats": args.repeats,
        "max_solve_cpu_seconds": args.max_solve_cpu_seconds,
        "repeat_below_seconds": args.repeat_below_seconds,
        "units": {
            "wall_time_s": "s, median of repeats (each solve in a child process)",
            "cpu_time_s": "s, process CPU time of the child, median",
            "eta": "1",
        },
        "rows": rows,
        "time_ratio_sqp_over_ipopt": ratios,
        "cpu_time_ratio_sqp_over_ipopt": cpu_ratios,
        "median_time_ratio_sqp_over_ipopt": _median_ratios(rows, ratios),
        "median_cpu_time_ratio_sqp_over_ipopt": _median_ratios(rows, cpu_ratios),
        "converged_counts": counts,
    }
    return summary


def _plot(rows: list[Row], path: Path) -> None:
    """Wall time (top) and iterations (bottom) against N, one column per actuation; a red
    x marks a solve that did not converge (a timed-out one sits at the time limit)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    acts = list(dict.fromkeys(r["actuation"] for r in rows))
    floors = list(dict.fromkeys(r["min_step_length_m"] for r in rows))
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    fig, axes = plt.subplots(
        2, len(acts), figsize=(5.5 * len(acts), 7.5), squeeze=False, sharex=True
    )
    colors = {"sqp": "C0", "ipopt-cyipopt": "C1", "ipopt-casadi": "C2"}
    styles = ["o-", "s--", "^:", "d-."]
    for col, act in enumerate(acts):
        for name in solvers:
            for i, d in enumerate(floors):
                sel = sorted(
                    (r for r in rows if r["solver"] == name and r["actuation"] == act
                     and r["min_step_length_m"] == d),
                    key=lambda r: r["intervals"],
                )  # fmt: skip
                for ax, key in ((axes[0, col], "wall_time_s"), (axes[1, col], "iterations")):
                    pts = [(r["intervals"], r[key], r["converged"]) for r in sel
                           if r[key] is not None]  # fmt: skip
                    if not pts:
                        continue
                    x, y, ok = zip(*pts, strict=True)
                    ax.loglog(x, y, styles[i % len(styles)], color=colors.get(name, "k"),
                              label=f"{name}, d >= {d:g} m", mfc="none")  # fmt: skip
                    bad = [(a, b) for a, b, c in pts if not c]
                    if bad:
                        ax.loglog(*zip(*bad, strict=True), "x", color="r", ms=10)
        axes[0, col].set_title(f"gait NLP, {act} actuation (red x: not converged)")
        axes[0, col].set_ylabel("wall time [s] (median)")
        axes[1, col].set_ylabel("iterations")
        axes[1, col].set_xlabel("intervals N")
        for ax in axes[:, col]:
            ax.grid(True, which="both", alpha=0.3)
        axes[0, col].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())

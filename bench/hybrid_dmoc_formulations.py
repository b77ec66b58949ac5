"""Benchmark: one-shot vs nested Simple Hybrid DMOC, both actuations.

For each actuation, the same problem (N intervals, the default bounds with T <= 0.8 s) is
solved from the controlled-symmetries guess by the one-shot NLP and by the paper's nested
two-layer method (outer: our SQP; inner DMOC solves: our SQP, trust-constr only as the
fallback of :meth:`OuterGaitProblem.solve_inner`), and by the nested method started at the
one-shot optimum; wall time, NLP / outer SQP iterations, inner solves (and how many needed
the fallback or did not converge), the solvers used and the optimum are written to
``bench/results/hybrid_dmoc_formulations.json``.

    .venv/bin/python bench/hybrid_dmoc_formulations.py [--intervals 8]
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any

from compass_dmoc.hybrid_dmoc import (
    GaitBounds,
    GaitSettings,
    PeriodicGaitProblem,
    SolverReport,
    solve_nested,
    solve_one_shot,
)
from compass_dmoc.io import atomic_write_json
from compass_dmoc.sqp import SQPOptions


def run(intervals: int, out: str, outer_iterations: int) -> dict[str, object]:
    rows: list[dict[str, object]] = []
    doc: dict[str, object] = {
        "benchmark": "hybrid_dmoc_formulations",
        "intervals": intervals,
        "outer_iterations_max": outer_iterations,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "results": rows,
    }
    for actuation, d_min in (("full", 0.35), ("under", 0.37)):
        settings = GaitSettings(
            actuation=actuation,
            intervals=intervals,
            bounds=GaitBounds(min_step_length=d_min, max_step_time=0.8),
        )
        opts = SQPOptions(max_iterations=outer_iterations, tol_stationarity=1e-6, qp_eps_abs=1e-10)
        for name in ("one-shot", "nested"):
            print(f"{actuation:5s} {name:8s} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            if name == "one-shot":
                prob, z, rep = solve_one_shot(settings)
            else:
                prob, z, rep = solve_nested(settings, sqp_options=opts)
            wall = time.perf_counter() - t0
            rows.append(_row(actuation, name, prob, z, rep, wall))
            print(f"      {rows[-1]}", file=sys.stderr, flush=True)
            atomic_write_json(out, doc)  # after every row: a long nested run keeps the rest
            if name == "one-shot":
                one_shot = (prob, z, rep)
        prob, z, rep = one_shot
        if rep.status == "converged":
            # the nested method started at the one-shot optimum (a feasible inner problem)
            name = "nested from one-shot optimum"
            print(f"{actuation:5s} {name} ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            prob, z, rep = solve_nested(settings, prob.to_gait(z), sqp_options=opts)
            rows.append(_row(actuation, name, prob, z, rep, time.perf_counter() - t0))
            print(f"      {rows[-1]}", file=sys.stderr, flush=True)
            atomic_write_json(out, doc)
    return doc


def _row(
    actuation: str, name: str, prob: PeriodicGaitProblem, z: Any, rep: SolverReport, wall: float
) -> dict[str, object]:
    v = prob.unpack(z)
    nested = name.startswith("nested")
    counts = re.search(r"inner solves not converged: (\d+)/", rep.message) if nested else None
    fallback = re.search(r"trust-constr fallback in (\d+)/", rep.method) if nested else None
    return {
        "actuation": actuation,
        "formulation": name,
        "status": rep.status,
        "wall_time_s": wall,
        "iterations": rep.iterations,
        "inner_solves": rep.inner_solves,
        "eta": prob.objective(z),
        "step_time_s": v["T"],
        "step_length_m": v["sd"],
        "violation": rep.violation,
        "method": rep.method,
        # solve_nlp's method of the one-shot NLP ("sqp", or "sqp+trust-constr"
        # when its fallback finished), resp. of every inner DMOC solve
        "one_shot_solver": None if nested else rep.method,
        "outer_solver": "sqp" if nested else None,
        "inner_solver": "sqp (trust-constr fallback)" if nested else None,
        "inner_trust_constr_fallbacks": (
            (int(fallback.group(1)) if fallback else 0) if nested else 0
        ),
        "inner_not_converged": int(counts.group(1)) if counts else 0,
        "message": rep.message,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--intervals", type=int, default=8)
    ap.add_argument("--outer-iterations", type=int, default=40, help="outer SQP iteration cap")
    ap.add_argument(
        "--out", default=str(Path(__file__).parent / "results" / "hybrid_dmoc_formulations.json")
    )
    args = ap.parse_args()
    run(args.intervals, args.out, args.outer_iterations)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

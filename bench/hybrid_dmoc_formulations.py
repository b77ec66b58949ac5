"""Benchmark: one-shot vs nested Simple Hybrid DMOC, both actuations.

For each actuation, the same problem (N intervals, the default bounds with T <= 0.8 s) is
solved from the controlled-symmetries guess by the one-shot NLP and by the paper's nested
two-layer method (:func:`solve_nested` with its default outer options, outer: our SQP;
inner DMOC solves: our SQP, trust-constr only as the fallback of
:meth:`OuterGaitProblem.solve_inner`; hip only through phase 1, since no hip-only path
joins the seed's boundary data); wall and CPU time, NLP / outer SQP iterations, inner
solves (and how many needed the fallback or did not converge), the solvers used, the
optimum, and per actuation the nested/one-shot CPU-time ratio and the relative eta
difference are written to ``bench/results/hybrid_dmoc_formulations.json``.

    .venv/bin/python bench/hybrid_dmoc_formulations.py [--intervals 24] \
        [--actuations full,under] [--hessian-init fd,exact] [--append] [--max-cpu-seconds 600]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from compass_dmoc.design import SolverReport, solve_nested, solve_one_shot
from compass_dmoc.design.nested import NESTED_CPU_BUDGET_S, NESTED_OUTER_OPTIONS
from compass_dmoc.io import atomic_write_json
from compass_dmoc.ocp import GaitBounds, GaitSettings, PeriodicGaitProblem


def run(
    intervals: int,
    out: str,
    outer_iterations: int,
    actuations: list[str],
    hessian_inits: list[str],
    append: bool,
    max_cpu_seconds: float = NESTED_CPU_BUDGET_S,
) -> dict[str, object]:
    rows: list[dict[str, object]] = []
    ratios: list[dict[str, object]] = []
    if append and Path(out).exists():
        old = json.loads(Path(out).read_text())
        rows.extend(old["results"])
        ratios.extend(old["comparison"])
    doc: dict[str, object] = {
        "benchmark": "hybrid_dmoc_formulations",
        "intervals": intervals,
        "outer_iterations_max": outer_iterations,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "max_cpu_seconds": max_cpu_seconds,
        "load_average_start": list(os.getloadavg()),
        "results": rows,
        "comparison": ratios,
    }
    for actuation in actuations:
        d_min = {"full": 0.35, "under": 0.37}[actuation]
        settings = GaitSettings(
            actuation=actuation,
            intervals=intervals,
            bounds=GaitBounds(min_step_length=d_min, max_step_time=0.8),
        )
        opts = replace(NESTED_OUTER_OPTIONS, max_iterations=outer_iterations)
        cpu_s: dict[str, float] = {}
        eta: dict[str, float] = {}
        converged: dict[str, bool] = {}
        for name in ["one-shot"] + [f"nested ({h} Hessian start)" for h in hessian_inits]:
            print(f"{actuation:5s} {name:8s} ...", file=sys.stderr, flush=True)
            t0, c0 = time.perf_counter(), time.process_time()
            if name == "one-shot":
                prob, z, rep = solve_one_shot(settings)
            else:
                h = name.split("(")[1].split()[0]
                prob, z, rep = solve_nested(
                    settings, sqp_options=opts, hessian_init=h, max_cpu_seconds=max_cpu_seconds
                )
            wall, cpu_s[name] = time.perf_counter() - t0, time.process_time() - c0
            eta[name], converged[name] = prob.objective(z), rep.status == "converged"
            rows.append(_row(actuation, name, prob, z, rep, wall, cpu_s[name]))
            print(f"      {rows[-1]}", file=sys.stderr, flush=True)
            atomic_write_json(out, doc)  # after every row: a long nested run keeps the rest
        for name in cpu_s:
            if name != "one-shot":
                ratios.append(
                    {
                        "actuation": actuation,
                        "formulation": name,
                        "cpu_time_ratio_nested_over_one_shot": cpu_s[name] / cpu_s["one-shot"],
                        "eta_relative_difference": abs(eta[name] / eta["one-shot"] - 1.0),
                        "both_converged": converged["one-shot"] and converged[name],
                    }
                )
        doc["load_average_end"] = list(os.getloadavg())
        atomic_write_json(out, doc)
    return doc


def _row(
    actuation: str,
    name: str,
    prob: PeriodicGaitProblem,
    z: Any,
    rep: SolverReport,
    wall: float,
    cpu: float,
) -> dict[str, object]:
    v = prob.unpack(z)
    nested = name.startswith("nested")
    counts = re.search(r"inner solves not converged: (\d+)/", rep.message) if nested else None
    inner_its = re.search(r"inner iterations: (\d+)", rep.message) if nested else None
    fallback = re.search(r"trust-constr fallback in (\d+)/", rep.method) if nested else None
    return {
        "actuation": actuation,
        "formulation": name,
        "status": rep.status,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "iterations": rep.iterations,
        "inner_solves": rep.inner_solves,
        "eta": prob.objective(z),
        "step_time_s": v["step_time"],
        "step_length_m": v["step_length"],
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
        # inner SQP + trust-constr fallback iterations of all inner solves
        "inner_iterations": int(inner_its.group(1)) if inner_its else 0,
        "message": rep.message,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--intervals", type=int, default=24)
    ap.add_argument("--outer-iterations", type=int, default=60, help="outer SQP iteration cap")
    ap.add_argument(
        "--out", default=str(Path(__file__).parent / "results" / "hybrid_dmoc_formulations.json")
    )
    ap.add_argument("--actuations", default="full,under", help="comma-separated")
    ap.add_argument(
        "--hessian-init", default="fd", help="comma-separated starts of the outer BFGS model"
    )
    ap.add_argument("--append", action="store_true", help="add to the rows already in --out")
    ap.add_argument(
        "--max-cpu-seconds", type=float, default=NESTED_CPU_BUDGET_S,
        help="CPU budget of each nested solve",
    )  # fmt: skip
    args = ap.parse_args()
    run(args.intervals, args.out, args.outer_iterations, args.actuations.split(","),
        args.hessian_init.split(","), args.append, args.max_cpu_seconds)  # fmt: skip
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

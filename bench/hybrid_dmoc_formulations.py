"""Benchmark: one-shot vs nested Simple Hybrid DMOC, both actuations.

For each actuation, the same problem (N intervals, the default bounds with T <= 0.8 s) is
solved from the controlled-symmetries guess by the one-shot NLP and by the paper's nested
two-layer method; wall time, NLP / outer SQP iterations, inner solves and the optimum are
written to ``bench/results/hybrid_dmoc_formulations.json``.

    .venv/bin/python bench/hybrid_dmoc_formulations.py [--intervals 8]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

from compass_dmoc.hybrid_dmoc import GaitBounds, GaitSettings, solve_nested, solve_one_shot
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
            v = prob.unpack(z)
            rows.append(
                {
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
                }
            )
            print(f"      {rows[-1]}", file=sys.stderr, flush=True)
            atomic_write_json(out, doc)  # after every row: a long nested run keeps the rest
    return doc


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

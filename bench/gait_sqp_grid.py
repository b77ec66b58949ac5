"""Does our SQP alone converge on the one-shot periodic-gait NLP? (issue 13)

For each actuation, step-length floor and N of the grid: the one-shot problem
(:class:`compass_dmoc.ocp.periodic_gait.PeriodicGaitProblem`) from the seed ``compass-dmoc gait``
uses (the controlled-symmetries gait; hip-only: its least-squares hip torque), solved by
:func:`compass_dmoc.design.nlp.solve_nlp` with ``method="sqp"`` (no trust-constr).
Records the status, SQP iterations, eta, process time of the solve (its own worker's CPU,
so that solves running side by side do not inflate each other's figure) and the SQP's
message. The grid points run in a process pool (``--jobs``); the records and a summary per
(actuation, N) (converged count, iterations, CPU) go to one JSON file, written atomically.

    .venv/bin/python bench/gait_sqp_grid.py [--actuation full under] [--intervals 24 48 96]
        [--floors 0.1,0.2,0.3,0.4,0.5,0.6] [--jobs 2] [--max-iterations 500] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

from compass_dmoc.cli.gait import DEFAULT_SCUFF_DEPTH, DEFAULT_TORQUE_LIMIT
from compass_dmoc.design import solve_one_shot
from compass_dmoc.ocp import GaitBounds, GaitSettings

DEFAULT_OUT = Path(__file__).parent / "results" / "gait_sqp_grid.json"


def run_one(
    actuation: str, n: int, floor: float, scuff: float | None, method: str, max_iterations: int
) -> dict[str, Any]:
    """One solve of the grid; returns its record."""
    # the CLI's per-actuation defaults (hip only: 1 cm scuff allowance, 30 N m)
    depth = DEFAULT_SCUFF_DEPTH[actuation] if scuff is None else scuff
    bounds = replace(
        GaitBounds(),
        min_step_length=floor,
        scuff_depth=depth,
        torque_limit=DEFAULT_TORQUE_LIMIT[actuation] if depth > 0.0 else GaitBounds().torque_limit,
    )
    settings = GaitSettings(actuation=actuation, intervals=n, bounds=bounds)
    t0 = time.process_time()
    prob, z, rep = solve_one_shot(settings, method=method, max_iterations=max_iterations)
    cpu = time.process_time() - t0
    return {
        "actuation": actuation,
        "intervals": n,
        "min_step_length": floor,
        "scuff_depth": depth,
        "method": rep.method,
        "status": rep.status,
        "iterations": rep.iterations,
        "eta": float(prob.objective(z)),
        "violation": rep.violation,
        "stationarity": rep.stationarity,
        "cpu_s": cpu,
        "message": rep.message,
    }


def summarize(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (actuation, N): points, converged count, median iterations and total CPU of the
    converged solves, total CPU of all."""
    out = []
    keys = sorted({(r["actuation"], r["intervals"]) for r in records})
    for act, n in keys:
        rs = [r for r in records if r["actuation"] == act and r["intervals"] == n]
        conv = [r for r in rs if r["status"] == "converged"]
        its = sorted(r["iterations"] for r in conv)
        out.append(
            {
                "actuation": act,
                "intervals": n,
                "points": len(rs),
                "converged": len(conv),
                "median_iterations_converged": its[len(its) // 2] if its else None,
                "cpu_s_total": sum(r["cpu_s"] for r in rs),
            }
        )
    return out


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (a temporary file, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actuation", nargs="+", choices=("full", "under"), default=["full", "under"])
    ap.add_argument("--intervals", type=int, nargs="+", default=[24, 48, 96])
    ap.add_argument("--floors", default="0.1,0.2,0.3,0.4,0.5,0.6")
    ap.add_argument("--scuff-depth", type=float, default=None, help="default: the CLI's")
    ap.add_argument("--method", default="sqp", choices=("sqp", "auto", "trust-constr"))
    ap.add_argument("--max-iterations", type=int, default=500)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args()
    floors = [float(x) for x in args.floors.split(",")]
    points = [(a, n, d) for a in args.actuation for n in args.intervals for d in floors]
    records: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [
            pool.submit(run_one, a, n, d, args.scuff_depth, args.method, args.max_iterations)
            for a, n, d in points
        ]
        for fut in futures:
            rec = fut.result()
            records.append(rec)
            print(
                f"{rec['actuation']:5s} N={rec['intervals']:3d} d>={rec['min_step_length']:.2f} "
                f"{rec['status']:15s} it={rec['iterations']:4d} eta={rec['eta']:.6f} "
                f"cpu={rec['cpu_s']:.1f}s {str(rec['message'])[:80]}",
                flush=True,
            )
            # rewritten after every point: a run stopped early keeps what it finished
            write_json(
                args.out,
                {
                    "command": vars(args) | {"out": str(args.out)},
                    "wall_s": time.perf_counter() - t0,
                    "complete": len(records) == len(points),
                    "summary": summarize(records),
                    "records": records,
                },
            )
    for s in summarize(records):
        print(s)


if __name__ == "__main__":
    main()

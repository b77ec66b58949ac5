"""Does our SQP alone converge on the one-shot periodic-gait NLP? (issue 13)

For each actuation, step-length floor and N of the grid: the one-shot problem
(:class:`compass_dmoc.hybrid_dmoc.PeriodicGaitProblem`) from the seed ``compass-dmoc gait``
uses (the controlled-symmetries gait), solved by :func:`compass_dmoc.hybrid_dmoc.solve_nlp`
with ``method="sqp"`` (no trust-constr). Records the status, SQP iterations, eta, process
time, the SQP's message and how its iterations ended (the last history entries).
Results as JSON lines (one run per line, appended) so that parts of the grid can be run
separately on a shared machine.

    .venv/bin/python bench/gait_sqp_grid.py --actuation full --intervals 24 \\
        --floors 0.1,0.2,0.3,0.4,0.5,0.6 [--scuff-depth 0.0] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from compass_dmoc.hybrid_dmoc import GaitBounds, GaitSettings, solve_one_shot

DEFAULT_OUT = Path(__file__).parent / "results" / "gait_sqp_grid.jsonl"


def run_one(actuation: str, n: int, floor: float, scuff: float, method: str) -> dict[str, object]:
    """One solve of the grid; returns its record."""
    bounds = replace(GaitBounds(), min_step_length=floor, scuff_depth=scuff)
    settings = GaitSettings(actuation=actuation, intervals=n, bounds=bounds)
    t0 = time.process_time()
    prob, z, rep = solve_one_shot(settings, method=method)
    cpu = time.process_time() - t0
    return {
        "actuation": actuation,
        "intervals": n,
        "min_step_length": floor,
        "scuff_depth": scuff,
        "method": rep.method,
        "status": rep.status,
        "iterations": rep.iterations,
        "eta": float(prob.objective(z)),
        "violation": rep.violation,
        "stationarity": rep.stationarity,
        "cpu_s": cpu,
        "message": rep.message,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actuation", choices=("full", "under"), default="full")
    ap.add_argument("--intervals", type=int, nargs="+", default=[24])
    ap.add_argument("--floors", default="0.1,0.2,0.3,0.4,0.5,0.6")
    ap.add_argument("--scuff-depth", type=float, default=0.0)
    ap.add_argument("--method", default="sqp", choices=("sqp", "auto", "trust-constr"))
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for n in args.intervals:
        for floor in (float(x) for x in args.floors.split(",")):
            rec = run_one(args.actuation, n, floor, args.scuff_depth, args.method)
            print(
                f"{rec['actuation']:5s} N={n:3d} d>={floor:.2f} {rec['status']:15s} "
                f"it={rec['iterations']:4d} eta={rec['eta']:.6f} cpu={rec['cpu_s']:.1f}s "
                f"{str(rec['message'])[:90]}",
                flush=True,
            )
            with args.out.open("a") as f:
                f.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main()

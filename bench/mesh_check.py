"""What does the 2N mesh check of ``compass-dmoc gait`` cost, with and without the
N optimum's multipliers as its dual start? (issue 13)

For each actuation (the CLI's defaults: N = 30; hip only 1 cm scuff allowance, 30 N m): the
one-shot problem solved by our SQP from the controlled-symmetries seed, then the 2N
continuation of :func:`compass_dmoc.design.optimize.mesh_check_eta` (the N optimum prolonged by
:meth:`~compass_dmoc.ocp.periodic_gait.PeriodicGaitProblem.initial_guess`, our SQP with
:data:`~compass_dmoc.design.nlp.GAIT_SQP_CONTINUATION_OPTIONS`) with two dual starts:
``"own"`` (the SQP's least-squares multipliers, as without ``multipliers``) and
``"prolonged"`` (:meth:`~compass_dmoc.ocp.periodic_gait.PeriodicGaitProblem.prolong_multipliers`),
and the replay of :func:`~compass_dmoc.analysis.validation.validate_gait`.

The SQP's iteration count on this NLP changes with round-off (a QP that ProxQP finishes
within its small budget at one ``delta`` and not at another), so each 2N solve is repeated
from the prolonged point times ``1 + 1e-12 xi`` (``xi`` standard normal, one seed per
repetition; seed 0: unperturbed). Records: iterations, status, eta at 2N, process time of
each solve (its own worker's CPU); a summary per (actuation, dual start): median and range.

    .venv/bin/python bench/mesh_check.py [--actuation full under] [--repeats 3] [--jobs 2]
        [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from compass_dmoc.analysis import validate_gait
from compass_dmoc.cli.gait import (
    DEFAULT_INTERVALS,
    DEFAULT_MIN_STEP,
    DEFAULT_SCUFF_DEPTH,
    DEFAULT_TORQUE_LIMIT,
)
from compass_dmoc.design import controlled_symmetries_guess, inside_step_time, solve_nlp
from compass_dmoc.design.nlp import GAIT_SQP_CONTINUATION_OPTIONS
from compass_dmoc.ocp import (
    GaitBounds,
    GaitSettings,
    PeriodicGaitProblem,
    crossing_node,
    resample_path,
)

DEFAULT_OUT = Path(__file__).parent / "results" / "mesh_check.json"
DUAL_STARTS = ("own", "prolonged")


def cli_settings(actuation: str) -> GaitSettings:
    """The settings ``compass-dmoc gait --actuation ACTUATION`` optimizes by default."""
    bounds = GaitBounds(
        min_step_length=DEFAULT_MIN_STEP[actuation],
        torque_limit=DEFAULT_TORQUE_LIMIT[actuation],
        scuff_depth=DEFAULT_SCUFF_DEPTH[actuation],
    )
    return GaitSettings(actuation=actuation, intervals=DEFAULT_INTERVALS[actuation], bounds=bounds)


def coarse_solve(actuation: str) -> dict[str, Any]:
    """The N solve; returns its record with the optimum (z) and its multipliers (lam)."""
    settings = cli_settings(actuation)
    guess = controlled_symmetries_guess(settings.params)
    n = settings.intervals
    prob = PeriodicGaitProblem(settings, crossing_node=crossing_node(resample_path(guess, n)))
    t0 = time.process_time()
    z, lam, rep = solve_nlp(prob, prob.initial_guess(guess), method="sqp")
    cpu = time.process_time() - t0
    gait = prob.to_gait(z)
    t0 = time.process_time()
    validation = validate_gait(gait, None, prob.objective(z))
    replay_cpu = time.process_time() - t0
    return {
        "actuation": actuation,
        "intervals": n,
        "status": rep.status,
        "iterations": rep.iterations,
        "cpu_s": cpu,
        "eta": float(prob.objective(z)),
        "replay_cpu_s": replay_cpu,
        "replay_state_error": validation.replay_state_error,
        "z": z.tolist(),
        "lam": lam.tolist(),
    }


def fine_solve(coarse: dict[str, Any], dual: str, seed: int) -> dict[str, Any]:
    """One 2N continuation from the N optimum of ``coarse``; returns its record."""
    settings = cli_settings(coarse["actuation"])
    n = settings.intervals
    z, lam = np.asarray(coarse["z"]), np.asarray(coarse["lam"])
    prob = PeriodicGaitProblem(settings)
    start = inside_step_time(prob.to_gait(z), settings.bounds)
    fine = PeriodicGaitProblem(
        settings.with_(intervals=2 * n), crossing_node=crossing_node(resample_path(start, 2 * n))
    )
    z0 = fine.initial_guess(start)
    if seed:
        z0 = z0 * (1.0 + 1e-12 * np.random.default_rng(seed).standard_normal(z0.size))
    t0 = time.process_time()
    lam0 = fine.prolong_multipliers(prob, lam, z0) if dual == "prolonged" else None
    zf, _, rep = solve_nlp(
        fine, z0, method="sqp", sqp_options=GAIT_SQP_CONTINUATION_OPTIONS, lam0=lam0
    )
    return {
        "actuation": coarse["actuation"],
        "intervals": 2 * n,
        "dual_start": dual,
        "seed": seed,
        "status": rep.status,
        "iterations": rep.iterations,
        "cpu_s": time.process_time() - t0,
        "eta": float(fine.objective(zf)),
    }


def summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Median and range of iterations and CPU of converged solves, and the etas reached."""
    ok = [r for r in records if r["status"] == "converged"]
    if not ok:
        return {"converged": 0, "runs": len(records)}
    its = [r["iterations"] for r in ok]
    cpu = [r["cpu_s"] for r in ok]
    return {
        "converged": len(ok),
        "runs": len(records),
        "iterations_median": statistics.median(its),
        "iterations_range": [min(its), max(its)],
        "cpu_s_median": statistics.median(cpu),
        "cpu_s_range": [min(cpu), max(cpu)],
        "etas": sorted({round(r["eta"], 9) for r in ok}),
    }


def write_json(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(payload, fh, indent=1)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actuation", nargs="+", default=["full", "under"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args()
    with ProcessPoolExecutor(args.jobs) as pool:
        coarse = list(pool.map(coarse_solve, args.actuation))
        jobs = [(c, d, s) for c in coarse for d in DUAL_STARTS for s in range(args.repeats)]
        fine = list(pool.map(fine_solve, *zip(*jobs, strict=True)))
    payload: dict[str, Any] = {
        "coarse": [{k: v for k, v in c.items() if k not in ("z", "lam")} for c in coarse],
        "fine": fine,
        "summary": {
            f"{a} {d}": summary([r for r in fine if r["actuation"] == a and r["dual_start"] == d])
            for a in args.actuation
            for d in DUAL_STARTS
        },
        "load_average": os.getloadavg(),
    }
    write_json(args.out, payload)
    print(json.dumps(payload["summary"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

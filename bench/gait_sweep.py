"""eta against the step-length floor, both actuations, in one figure.

Issue "Simple Hybrid DMOC", beyond the paper's two points: for each floor d_min in
0.1..0.6 m a multi-start search (:func:`compass_dmoc.design.multistart.sweep_step_length`), its
lowest converged optimum's discrete eta (validated or not), the continuous-time eta of its
replayed torques, T and speed, and the impact-loss lower bound beside it.
Fully actuated on N = 24 intervals with the default bounds; hip only as the gait
command's hip-only default: N = 30, the swing foot allowed 1 cm below the ground
(``GaitBounds.scuff_depth``, why: its docstring) and |interval torque| <= 30 N m.
Both with the default endpoint-power cost (``GaitSettings.cost_quadrature``).
Every (actuation, floor) point is one job on a process pool of one worker per core
(:func:`compass_dmoc.parallel.default_executor`; ``--workers``), each point printed as it
finishes with its wall time; the JSON records each point's wall and CPU time, each start's
solver status, message, iterations and validation reasons (why a floor has no converged or
no valid optimum), the whole run's wall and CPU time and the machine's load.
Writes ``bench/results/gait_sweep_{full,under}.json`` and ``bench/results/gait_sweep.png``.

    .venv/bin/python bench/gait_sweep.py [--starts 1] [--points 6] [--actuation full|under]
    .venv/bin/python bench/gait_sweep.py --replot    # the figure from the JSON files
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from concurrent.futures import as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from compass_dmoc.design import SweepPoint, multi_start, start_table
from compass_dmoc.io import atomic_write_json
from compass_dmoc.ocp import GaitBounds, GaitSettings
from compass_dmoc.parallel import (
    InlineExecutor,
    available_cores,
    default_executor,
    job_result,
    submit_jobs,
)
from compass_dmoc.plots import plot_eta_sweep

CASES: dict[str, GaitSettings] = {
    "full": GaitSettings(actuation="full", intervals=24),
    "under": GaitSettings(
        actuation="under",
        intervals=30,
        bounds=replace(GaitBounds(), scuff_depth=0.01, torque_limit=30.0),
    ),
}


def sweep_point(
    settings: GaitSettings, floor: float, starts: int
) -> tuple[SweepPoint, list[dict[str, Any]], float, float]:
    """One floor of the sweep (a job), as :func:`~compass_dmoc.design.multistart.sweep_step_length`
    does it: its :class:`SweepPoint`, one row per start (:func:`start_table` with the
    solver's method and message and the validation's reasons, so that a floor without a
    converged or valid optimum says why), its wall time and the worker's CPU time for it [s]."""
    t0, c0 = time.perf_counter(), time.process_time()
    bnd = replace(settings.bounds, min_step_length=floor,
                  max_step_length=max(settings.bounds.max_step_length, floor))  # fmt: skip
    # the starts of one floor run in this worker: no pool inside a pool's job
    res = multi_start(settings.with_(bounds=bnd), starts, 0, InlineExecutor())
    low = res.optima[0] if res.optima else None
    point = SweepPoint(floor, res.best_valid, len(res.optima), low)
    table = start_table(res.runs, res.returned, res.cpu_times)
    rows = [
        {**row, "method": r.solver.method, "message": r.solver.message,
         "reasons": [] if r.validation is None else list(r.validation.reasons)}
        for row, r in zip(table, res.runs, strict=True)
    ]  # fmt: skip
    return point, rows, time.perf_counter() - t0, time.process_time() - c0


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _line(
    key: str, point: SweepPoint | dict[str, Any], wall: float | None, cpu: float | None = None
) -> str:
    row = point.to_dict() if isinstance(point, SweepPoint) else point
    if str(row.get("status", "")).startswith("not finished"):
        return f"  {key:5s} d >= {row['min_step_length_m']:.2f} m: {row['status']}"
    low = row["lowest_converged"] or {}
    reasons = "; ".join(low.get("reasons") or [])
    if not low and row.get("starts"):
        reasons = "no converged start: " + "; ".join(
            f"{r['start']} {r['status']} ({r['message']})" for r in row["starts"]
        )
    return (
        f"  {key:5s} d >= {row['min_step_length_m']:.2f} m ({wall or 0.0:.0f} s, "
        f"{cpu or 0.0:.0f} s CPU): eta "
        f"{low.get('eta', np.nan):.6f} (replayed {low.get('eta_replay', np.nan):.6f}, bound "
        f"{low.get('impact_loss_lower_bound', np.nan):.6f}), T {low.get('step_time_s', np.nan):.3f}"
        f" s, valid {low.get('valid')}" + (f" ({reasons})" if reasons else "")
    )


def _unfinished(floor: float, deadline: float) -> dict[str, Any]:
    return {
        "min_step_length_m": floor,
        "lowest_converged": None,
        "status": f"not finished within the deadline of {deadline:g} s",
        "wall_time_s": None,
    }


def run_sweeps(
    cases: dict[str, GaitSettings],
    lengths: list[float],
    starts: int,
    workers: int | None,
    deadline: float | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Every (actuation, floor) point as one job on a pool: per actuation the points in
    floor order (:meth:`SweepPoint.to_dict` with its wall time). With ``deadline`` [s] the
    points still running then are recorded as unfinished and their workers stopped."""
    tasks = [(key, d) for key in cases for d in lengths]
    executor = default_executor(workers)
    done: dict[int, dict[str, Any]] = {}
    try:
        jobs = [(sweep_point, (cases[key], d, starts)) for key, d in tasks]
        futures = submit_jobs(executor, jobs)
        index = {f: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures, timeout=deadline):
                i = index[future]
                point, starts_rows, wall, cpu = job_result(executor, future)
                low = point.lowest or point.best
                its = None if low is None else int(low.solver.iterations)
                done[i] = {**point.to_dict(), "wall_time_s": wall, "cpu_time_s": cpu,
                           "iterations_lowest": its, "starts": starts_rows}  # fmt: skip
                print(f"[{len(done)}/{len(tasks)}]" + _line(tasks[i][0], done[i], wall, cpu),
                      file=sys.stderr)  # fmt: skip
        except TimeoutError:
            print(f"deadline of {deadline:g} s reached: {len(tasks) - len(done)} point(s) "
                  "unfinished", file=sys.stderr)  # fmt: skip
            # a pool cannot cancel a running job: stop its workers (ProcessPoolExecutor's
            # own process table), so that nothing keeps computing after the run
            workers_left = list(getattr(executor, "_processes", {}).values())
            executor.shutdown(wait=False, cancel_futures=True)
            for proc in workers_left:
                proc.terminate()
                proc.join()
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    out: dict[str, list[dict[str, Any]]] = {key: [] for key in cases}
    for i, (key, d) in enumerate(tasks):
        out[key].append(done.get(i) or _unfinished(d, deadline or 0.0))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=1, help="initial guesses per floor")
    ap.add_argument("--points", type=int, default=6, help="floors from 0.1 to 0.6 m")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument(
        "--actuation", choices=(*CASES, "both"), default="both", help="which sweep to run"
    )
    ap.add_argument(
        "--replot", action="store_true", help="only redraw the figure from the JSON files"
    )
    ap.add_argument("--workers", type=int, default=None, help="pool size (default: cores)")
    ap.add_argument("--deadline", type=float, default=None, help="stop after this many seconds [s]")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lengths = [float(d) for d in np.linspace(0.1, 0.6, args.points)]
    cases = {} if args.replot else {
        k: v for k, v in CASES.items() if args.actuation in (k, "both")
    }  # fmt: skip
    if cases:
        load0, wall0, cpu0 = os.getloadavg()[0], time.perf_counter(), _cpu_s()
        results = run_sweeps(cases, lengths, args.starts, args.workers, args.deadline)
        run: dict[str, Any] = {
            "wall_time_s": time.perf_counter() - wall0,
            "cpu_time_s": _cpu_s() - cpu0,
            "workers": args.workers or available_cores(),
            "load_average_1min_before_after": [load0, os.getloadavg()[0]],
            "actuations": sorted(cases),
            "deadline_s": args.deadline,
        }
        for key, settings in cases.items():
            doc = {
                "actuation": key,
                "points": results[key],
                "settings": settings.to_dict(),
                "run": run,
            }
            print(f"wrote {atomic_write_json(out / f'gait_sweep_{key}.json', doc)}")
            for row in results[key]:
                print(_line(key, row, row["wall_time_s"], row.get("cpu_time_s")))
        print(f"sweep: {run['wall_time_s']:.0f} s wall, {run['cpu_time_s']:.0f} s CPU")
    # the figure always comes from the files, so one actuation can be re-run alone
    sweeps = {}
    for key in CASES:
        path = out / f"gait_sweep_{key}.json"
        if path.is_file():
            sweeps[key] = json.loads(path.read_text())["points"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    plot_eta_sweep(ax, sweeps)
    fig.tight_layout()
    tmp = out / ".gait_sweep.png.tmp"
    fig.savefig(tmp, format="png", dpi=130)
    tmp.replace(out / "gait_sweep.png")
    plt.close(fig)
    print(f"wrote {out / 'gait_sweep.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the full stability analysis of one gait and controller, before and after.

``compass-dmoc stability GAIT --controller C`` is :func:`compass_dmoc.stability.analyze`
(Floquet multipliers, 6 basin slices, 2 push directions, 6 perturbed plants, the cost of
tracking over 20 steps). Two settings of the same code, taking turns per controller:

* ``reference``: the basin and push walks at the reference ODE accuracy (rtol 1e-11), all
  jobs in this process, one after the other;
* ``default``: the basin and push walks at :data:`compass_dmoc.stability.WALK_RTOL` and
  every job on a process pool with one worker per core
  (:func:`compass_dmoc.parallel.default_executor`).

Both share the rest of the code (the cost of tracking at 1e-11, stopped once settled; the
Floquet analysis): the ratio measures the walk tolerance and the pool only, not the
commit-to-commit change (for that, time ``compass-dmoc stability`` on both commits).

Per run: wall time, CPU time (this process and its workers), the machine's load average
before and after, and the table's numbers (:func:`compass_dmoc.stability.table_row`);
per controller the largest relative change of each number between the two settings and
the speed-up. ``--settings default`` skips the slow reference runs.

Run: ``python bench/stability_speed.py --out bench/results`` (every controller of
:data:`compass_dmoc.tracking.CONTROLLER_NAMES`; ``--controllers phase,lqr-time`` for some;
``--settings default`` without the slow reference runs).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import sys
import time
from pathlib import Path
from typing import Any

from compass_dmoc.gaits import load_gait
from compass_dmoc.io import atomic_write_json
from compass_dmoc.parallel import InlineExecutor, available_cores, default_executor
from compass_dmoc.simulation import REFERENCE_RTOL
from compass_dmoc.stability import WALK_RTOL, analyze, table_row
from compass_dmoc.tracking import (
    CONTROLLER_NAMES,
    make_controller,
    reference_system,
    with_actuation,
)

SETTINGS = ("reference", "default")


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_once(gait_name: str, controller: str, setting: str) -> dict[str, Any]:
    """One full analysis (the CLI's defaults) with ``setting``; times include building the
    controller (the LQR design of lqr-time) as the command does."""
    load0 = os.getloadavg()[0]
    wall0, cpu0 = time.perf_counter(), _cpu_s()
    gait = load_gait(gait_name)
    if gait.actuation == "generalized":
        gait = with_actuation(gait, "full")
    system = reference_system(gait)
    ctrl = make_controller(controller, gait)
    executor = InlineExecutor() if setting == "reference" else default_executor()
    rtol = REFERENCE_RTOL if setting == "reference" else WALK_RTOL
    try:
        report = analyze(system, ctrl, gait, rtol=rtol, executor=executor)
    finally:
        executor.shutdown()
    return {
        "setting": setting,
        "walk_rtol": rtol,
        "workers": 1 if setting == "reference" else available_cores(),
        "wall_time_s": time.perf_counter() - wall0,
        "cpu_time_s": _cpu_s() - cpu0,
        "load_average_1min_before_after": [load0, os.getloadavg()[0]],
        "table_row": table_row(report),
    }


def _relative_changes(ref: dict[str, Any], new: dict[str, Any]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for key, a in ref.items():
        b = new.get(key)
        if isinstance(a, float) and isinstance(b, float):
            if math.isnan(a) and math.isnan(b):
                out[key] = 0.0
            elif a == b:
                out[key] = 0.0
            else:
                out[key] = abs(b - a) / abs(a) if a != 0 and math.isfinite(a) else None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gait", default="optimal-full")
    ap.add_argument("--controllers", default=",".join(CONTROLLER_NAMES))
    ap.add_argument("--settings", default=",".join(SETTINGS), help="reference,default")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args(argv)
    settings = [s for s in args.settings.split(",") if s]
    if not settings or any(s not in SETTINGS for s in settings):
        print(f"stability_speed: error: --settings takes {', '.join(SETTINGS)}", file=sys.stderr)
        return 2
    rows = []
    for controller in args.controllers.split(","):
        runs = {}
        for setting in settings:
            print(f"{args.gait} / {controller}: {setting} ...", file=sys.stderr, flush=True)
            runs[setting] = run_once(args.gait, controller, setting)
            r = runs[setting]
            print(
                f"  {r['wall_time_s']:.1f} s wall, {r['cpu_time_s']:.1f} s CPU, load "
                f"{r['load_average_1min_before_after']}",
                file=sys.stderr,
            )
        row: dict[str, Any] = {"gait": args.gait, "controller": controller, "runs": runs}
        if len(runs) == 2:
            ref, new = runs["reference"], runs["default"]
            row["speedup_wall"] = ref["wall_time_s"] / new["wall_time_s"]
            row["speedup_cpu"] = ref["cpu_time_s"] / new["cpu_time_s"]
            row["relative_change_of_table_numbers"] = _relative_changes(
                ref["table_row"], new["table_row"]
            )
        rows.append(row)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": "stability_speed",
        "command": "compass-dmoc stability GAIT --controller C (analyze, CLI defaults)",
        "machine": {"cores": available_cores(), "platform": platform.platform()},
        "rows": rows,
    }
    atomic_write_json(out / "stability_speed.json", payload)
    print(f"wrote {out / 'stability_speed.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

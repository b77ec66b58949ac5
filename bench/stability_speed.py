"""Benchmark: the full stability analysis of one gait and controller, before and after.

``compass-dmoc stability GAIT --controller C`` is :func:`compass_dmoc.analysis.report.analyze`
(Floquet multipliers, 6 basin slices, 2 push directions, 6 perturbed plants, the cost of
tracking over 20 steps). Three settings of the same code, taking turns per controller:

* ``reference``: the basin and push walks at the reference ODE accuracy (rtol 1e-11), all
  jobs in this process, one after the other;
* ``full-walks``: as ``default`` but every basin and push walk takes all its steps
  (``analyze(..., early_verdicts=False)``);
* ``default``: the basin and push walks at :data:`compass_dmoc.analysis.floquet.WALK_RTOL`, each
  stopped once the Floquet linearization shows it converging, and every job on a process
  pool with one worker per core (:func:`compass_dmoc.parallel.default_executor`).

All share the rest of the code (the cost of tracking at 1e-11, stopped once settled; the
Floquet analysis): the ratios measure the walk tolerance, the pool and the early verdicts
only, not the commit-to-commit change (for that, time ``compass-dmoc stability`` on both commits).

Per run: wall time, CPU time (this process and its workers, and each apart), the machine's
load average before and after, and the table's numbers
(:func:`compass_dmoc.analysis.report.table_row`); per controller the largest relative change
of each number of ``default`` against each other setting run, and the speed-ups.
``--settings default`` skips the slow reference runs.

Run: ``OMP_NUM_THREADS=1 python bench/stability_speed.py --out bench/results`` (every
controller of :data:`compass_dmoc.control.factory.CONTROLLER_NAMES` on ``--gait``, then the
``--also`` cases, by default ``optimal-under:phase``; ``--controllers phase,lqr-time`` for
some; ``--settings full-walks,default`` without the slow reference runs). The CPU time of
one analysis depends on the machine's state (on the same code it measured 3-4x more in an
earlier session than in a later one at a higher load): compare runs of one session only.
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

from compass_dmoc.analysis.floquet import WALK_RTOL
from compass_dmoc.analysis.report import analyze, table_row
from compass_dmoc.control.factory import CONTROLLER_NAMES, make_controller
from compass_dmoc.control.reference import reference_system, with_actuation
from compass_dmoc.gaits.registry import load_gait
from compass_dmoc.hybrid.simulation import REFERENCE_RTOL
from compass_dmoc.io import atomic_write_json
from compass_dmoc.parallel import InlineExecutor, available_cores, default_executor

SETTINGS = ("reference", "full-walks", "default")


def _cpu_s() -> tuple[float, float]:
    """CPU seconds of this process and of its reaped children (the pool's workers, counted
    once the pool has shut down)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def run_once(gait_name: str, controller: str, setting: str) -> dict[str, Any]:
    """One full analysis (the CLI's defaults) with ``setting``; times include building the
    controller (the LQR design of lqr-time) as the command does."""
    load0 = os.getloadavg()
    wall0, (own0, kids0) = time.perf_counter(), _cpu_s()
    gait = load_gait(gait_name)
    if gait.actuation == "generalized":
        gait = with_actuation(gait, "full")
    system = reference_system(gait)
    ctrl = make_controller(controller, gait)
    executor = InlineExecutor() if setting == "reference" else default_executor()
    rtol = REFERENCE_RTOL if setting == "reference" else WALK_RTOL
    try:
        report = analyze(
            system, ctrl, gait, rtol=rtol, executor=executor, early_verdicts=setting == "default"
        )
    finally:
        executor.shutdown()
    wall = time.perf_counter() - wall0
    own, kids = _cpu_s()
    return {
        "setting": setting,
        "walk_rtol": rtol,
        "workers": 1 if setting == "reference" else available_cores(),
        "wall_time_s": wall,
        "cpu_time_s": (own - own0) + (kids - kids0),
        "cpu_time_main_process_s": own - own0,
        "cpu_time_workers_s": kids - kids0,
        "load_average_1min_before_after": [load0[0], os.getloadavg()[0]],
        "load_average_1_5_15min_before": list(load0),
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
    ap.add_argument(
        "--also",
        default="optimal-under:phase",
        help="more GAIT:CONTROLLER cases after those of --gait, comma-separated ('' for none)",
    )
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args(argv)
    settings = [s for s in args.settings.split(",") if s]
    if not settings or any(s not in SETTINGS for s in settings):
        print(f"stability_speed: error: --settings takes {', '.join(SETTINGS)}", file=sys.stderr)
        return 2
    cases = [(args.gait, c) for c in args.controllers.split(",") if c]
    for item in (a for a in args.also.split(",") if a):
        gait_name, sep, controller = item.partition(":")
        if not sep or controller not in CONTROLLER_NAMES:
            print(
                f"stability_speed: error: --also takes GAIT:CONTROLLER, got {item!r}",
                file=sys.stderr,
            )
            return 2
        cases.append((gait_name, controller))
    rows = []
    for gait_name, controller in cases:
        runs = {}
        for setting in settings:
            print(f"{gait_name} / {controller}: {setting} ...", file=sys.stderr, flush=True)
            runs[setting] = run_once(gait_name, controller, setting)
            r = runs[setting]
            print(
                f"  {r['wall_time_s']:.1f} s wall, {r['cpu_time_s']:.1f} s CPU, load "
                f"{r['load_average_1min_before_after']}",
                file=sys.stderr,
            )
        row: dict[str, Any] = {"gait": gait_name, "controller": controller, "runs": runs}
        for base in ("reference", "full-walks"):
            if base in runs and "default" in runs:
                ref, new = runs[base], runs["default"]
                row[f"speedup_wall_vs_{base}"] = ref["wall_time_s"] / new["wall_time_s"]
                row[f"speedup_cpu_vs_{base}"] = ref["cpu_time_s"] / new["cpu_time_s"]
                row[f"relative_change_of_table_numbers_vs_{base}"] = _relative_changes(
                    ref["table_row"], new["table_row"]
                )
        rows.append(row)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": "stability_speed",
        "command": "compass-dmoc stability GAIT --controller C (analyze, CLI defaults)",
        "machine": {
            "cores": available_cores(),
            "platform": platform.platform(),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        },
        "rows": rows,
    }
    atomic_write_json(out / "stability_speed.json", payload)
    print(f"wrote {out / 'stability_speed.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

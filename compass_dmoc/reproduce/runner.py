"""Running the stages: :func:`run_reproduce` runs (or takes from the cache) each stage in
order with the stages it requires, and writes ``results.json``, ``report.md`` and
``report.html``; :func:`run_stage` runs one stage into its record.
"""

from __future__ import annotations

import os
import platform
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_json, atomic_write_text
from ..paper import PAPER
from .cache import cache_key, cache_load, cache_store, code_hash, dependency_versions
from .report import render_html, render_report
from .stage import Log, Stage, StageContext, registered_stages, stage_by_name

RESULTS_FORMAT = "compass_dmoc.reproduce/1"


def _package_version() -> str:
    try:
        return metadata.version("compass_dmoc")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def paper_table() -> dict[str, dict[str, Any]]:
    """:data:`~compass_dmoc.paper.PAPER` as JSON (what ``results.json`` carries under
    ``paper``)."""
    return {
        k: {
            "value": v.value,
            "unit": v.unit,
            "decimals": v.decimals,
            "description": v.description,
            "where": v.where,
        }
        for k, v in PAPER.items()
    }


def _stderr_log(start: float) -> Log:
    def log(msg: str) -> None:
        print(
            f"[reproduce {time.perf_counter() - start:7.1f} s] {msg}", file=sys.stderr, flush=True
        )

    return log


def cpu_seconds() -> float:
    """CPU time [s] of this process and of its ended child processes (user + system).

    A stage's worker pools are shut down, so their processes reaped, before the stage
    returns: the difference around a stage is the CPU time of all its work.
    """
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _finish_comparisons(
    values: Mapping[str, Any], comparisons: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """Comparison rows with the paper's value and the differences, all as numbers."""
    rows = []
    for c in comparisons:
        paper = PAPER[c["paper"]]
        v = values[c["value"]]
        ours = v["value"]
        row: dict[str, Any] = {
            "value": c["value"],
            "paper_key": c["paper"],
            "quantity": paper.description,
            "metric": c["metric"],
            "unit": paper.unit,
            "paper": paper.value,
            "paper_decimals": paper.decimals,
            "ours": ours,
        }
        if isinstance(ours, (int, float)) and not isinstance(ours, bool):
            diff = float(ours) - paper.value
            row["abs_diff"] = diff
            row["rel_diff"] = abs(diff) / abs(paper.value) if paper.value != 0 else None
            # Agreement to the paper's printed digits: |ours - paper| <= half a unit of the
            # last printed decimal.
            row["within_printed_digits"] = bool(
                abs(diff) <= 0.5 * 10.0 ** (-paper.decimals) + 1e-15
            )
        else:
            row["abs_diff"] = row["rel_diff"] = row["within_printed_digits"] = None
        rows.append(row)
    return rows


def run_stage(
    stage: Stage,
    quick: bool,
    out: Path,
    upstream: dict[str, dict[str, Any]],
    upstream_keys: Sequence[str],
    code: str,
    use_cache: bool,
    log: Log,
    verbose: bool,
) -> dict[str, Any]:
    """Run (or fetch from the cache) one stage; returns its record (never raises)."""
    settings = stage.settings(quick)
    key = cache_key(stage, settings, upstream_keys, code)
    t0, cpu0 = time.perf_counter(), cpu_seconds()
    if use_cache:
        cached = cache_load(out, stage, key)
        if cached is not None:
            cached["cached"] = True
            cached["run_time_s"] = time.perf_counter() - t0
            log(f"{stage.name}: cached result ({cached['wall_time_s']:.2f} s when computed)")
            return cached
    ctx = StageContext(stage, settings, quick, out, upstream, log, verbose)
    record: dict[str, Any] = {
        "name": stage.name,
        "title": stage.title,
        "section": stage.section,
        "settings": settings,
        "cache_key": key,
    }
    try:
        stage.run(ctx)
        status, error = "ok", None
    except Exception as exc:  # a failing stage is reported, the others still run
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        log(f"{stage.name}: FAILED: {error}")
        traceback.print_exc(file=sys.stderr)
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
    record.update(
        {
            "status": status,
            "error": error,
            "solver_settings": ctx.solver_settings,
            "warnings": ctx.warnings,
            "values": ctx.values,
            "comparisons": _finish_comparisons(ctx.values, ctx.comparisons)
            if status == "ok"
            else [],
            "figures": ctx.figures,
            "tables": ctx.tables,
            "artifacts": ctx.artifacts,
            "wall_time_s": wall,
            "cpu_time_s": cpu,
            "run_time_s": wall,
            "cached": False,
        }
    )
    if status == "ok":
        cache_store(out, stage, key, record)
    return record


def _selected(todo: list[Stage], only: Sequence[str] | None) -> list[Stage]:
    """The stages of ``todo`` named in ``only`` and the ones they require (all if no
    ``only``), in ``todo``'s order."""
    if only:
        unknown = [n for n in only if stage_by_name(n, todo) is None]
        if unknown:
            raise ValueError(f"unknown stages {unknown}; known: {[s.name for s in todo]}")
        wanted = set(only)
        for s in reversed(todo):  # pull in requirements
            if s.name in wanted:
                wanted.update(s.requires)
        todo = [s for s in todo if s.name in wanted]
    return todo


def _skipped_record(stage: Stage, quick: bool, missing: Sequence[str]) -> dict[str, Any]:
    """The record of a stage not run because the stages ``missing`` did not succeed."""
    return {
        "name": stage.name,
        "title": stage.title,
        "section": stage.section,
        "settings": stage.settings(quick),
        "status": "skipped",
        "error": f"requires stage(s) {missing}, which did not succeed",
        "solver_settings": {},
        "warnings": [],
        "values": {},
        "comparisons": [],
        "figures": [],
        "artifacts": [],
        "wall_time_s": 0.0,
        "cpu_time_s": 0.0,
        "run_time_s": 0.0,
        "cached": False,
        "cache_key": None,
    }


def run_reproduce(
    out: str | Path = "results",
    quick: bool = False,
    use_cache: bool = True,
    stages: Sequence[Stage] | None = None,
    only: Sequence[str] | None = None,
    verbose: bool = True,
    log: Log | None = None,
) -> dict[str, Any]:
    """Run the stages into ``out`` and write ``results.json``, ``report.md``, ``report.html``.

    Parameters
    ----------
    out : output directory (created)
    quick : coarse settings (every stage, in under a minute)
    use_cache : reuse results from ``out/.cache`` when settings and code are unchanged
    stages : the stages to run (default: the registered ones, :data:`.stage.STAGES`)
    only : run just these stage names (and the ones they require)
    verbose : pass the solvers' iteration logs to stderr

    Returns the results dictionary (what ``results.json`` holds).
    """
    t_start, cpu_start = time.perf_counter(), cpu_seconds()
    log = log or _stderr_log(t_start)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = _selected(list(registered_stages() if stages is None else stages), only)
    code = code_hash()
    records: dict[str, dict[str, Any]] = {}
    for i, stage in enumerate(todo, 1):
        log(f"stage {i}/{len(todo)}: {stage.name} -- {stage.title}")
        missing = [r for r in stage.requires if records.get(r, {}).get("status") != "ok"]
        if missing:
            records[stage.name] = _skipped_record(stage, quick, missing)
            log(f"{stage.name}: skipped ({records[stage.name]['error']})")
            continue
        upstream = {r: records[r] for r in stage.requires}
        keys = [str(records[r]["cache_key"]) for r in stage.requires]
        rec = run_stage(stage, quick, out_dir, upstream, keys, code, use_cache, log, verbose)
        records[stage.name] = rec
        log(
            f"{stage.name}: {rec['status']} in {rec['run_time_s']:.2f} s"
            + ("" if rec["cached"] else f" (CPU {rec['cpu_time_s']:.2f} s)")
        )
    results: dict[str, Any] = {
        "format": RESULTS_FORMAT,
        "run": {
            "quick": bool(quick),
            "package_version": _package_version(),
            "code_hash": code,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "dependencies": dependency_versions(),
            "total_time_s": time.perf_counter() - t_start,
            "total_cpu_time_s": cpu_seconds() - cpu_start,
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "paper": paper_table(),
        "stages": [records[s.name] for s in todo],
    }
    write_outputs(out_dir, results)
    log(f"wrote {out_dir / 'report.md'}, report.html, results.json")
    return results


def write_outputs(out: Path, results: Mapping[str, Any]) -> None:
    """``results.json``, ``report.md`` and ``report.html`` (atomic writes)."""
    atomic_write_json(out / "results.json", dict(results))
    atomic_write_text(out / "report.md", render_report(results))
    atomic_write_text(out / "report.html", render_html(results, out))

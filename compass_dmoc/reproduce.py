r"""``compass-dmoc reproduce``: the paper's experiments end to end, with figures and a report.

A run is a list of registered **stages** (:data:`STAGES`, extended by
:func:`register_stage`). Each stage computes named numbers with units, compares some of
them with the paper's (the one table :data:`PAPER`), writes figures, gait files and GIFs
into the output directory, and is summarized by one paragraph. A run writes

* ``results.json`` -- every number of the report, with its unit (format
  :data:`RESULTS_FORMAT`);
* ``report.md`` and ``report.html`` -- rendered from ``results.json`` alone by
  :func:`render_report` and :func:`render_html` (the HTML embeds its figures: SVG inline,
  PNG/GIF as base64), so the report never carries a typed-in number;
* ``figures/`` (PNG, and SVG for the paper's figures), ``gaits/`` (NPZ gait files),
  ``animations/`` (GIF).

Cache: a stage's record and files are kept in ``DIR/.cache/<stage>-<key>/``, the key a
SHA-256 of the stage's settings, the keys of the stages it depends on, and the source
code of the package (every ``.py`` file of :mod:`compass_dmoc`), so a second run with
nothing changed copies results instead of computing them.

Progress (stage names, timings, the SQP's iteration log) goes to stderr.

Adding a stage (e.g. the optimal periodic gaits of the paper's Sec. V, Figs. 4-7)::

    def settings(quick: bool) -> dict:           # JSON, hashed into the cache key
        return {"intervals": 20 if quick else 60, "actuation": "full"}

    def run(ctx: StageContext) -> None:
        gait = ...                               # compute, from ctx.settings
        ctx.value("cost_of_transport", eta, "1", "specific cost of transport")
        ctx.compare("cost_of_transport", "opt_full.cost_of_transport", "eta, midpoint rule")
        ctx.save_gait(gait, "optimal_full")
        ctx.save_figure(plots.comparison_figure([cs, gait]), "fig4_optimal_full", "Fig. 4: ...")
        ctx.save_animation(gait, "optimal_full", "Fully actuated optimal gait (GIF).")

    def summary(record: Mapping) -> str:         # numbers only from record (fmt, _val, _cmp)
        return f"... {_val(record, 'cost_of_transport')} ..."

    register_stage(Stage("optimal_full", "Optimal gait, fully actuated", "paper Sec. V, "
                         "Figs. 4-5", settings, run, summary, requires=("controlled_symmetries",)))

The paper's values such a stage compares with are already in :data:`PAPER`
(``opt_full.*``, ``opt_under.*``); upstream files are found with ``ctx.upstream_file``.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
import os
import platform
import re
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .conventions import STATE_FIELDS
from .gait_file import Gait
from .io import atomic_write_bytes, atomic_write_json, atomic_write_text
from .paper import PAPER
from .parallel import (
    InlineExecutor,
    Job,
    available_cores,
    default_executor,
    job_result,
    submit_jobs,
)
from .parameters import PAPER_GAMMA, CompassParameters

RESULTS_FORMAT = "compass_dmoc.reproduce/1"


def _package_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("compass_dmoc")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def paper_table() -> dict[str, dict[str, Any]]:
    """:data:`PAPER` as JSON (what ``results.json`` carries under ``paper``)."""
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


# -- stages ---------------------------------------------------------------------------------------
Log = Callable[[str], None]


@dataclass(frozen=True)
class Stage:
    """One experiment of the reproduction.

    Attributes
    ----------
    name : identifier (``results.json`` key, cache directory, ``--only`` argument)
    title : heading in the report
    section : where in the paper (``"Sec. III, Fig. 2"``)
    settings : ``quick -> dict`` of JSON-serializable settings; hashed into the cache key
    run : ``run(ctx)`` computes, recording values, comparisons and files through ``ctx``
    summary : ``summary(record) -> str``, the report's paragraph, built only from the record
        (the stage's part of ``results.json``)
    requires : names of stages whose records and files ``run`` reads (``ctx.upstream``)
    """

    name: str
    title: str
    section: str
    settings: Callable[[bool], dict[str, Any]]
    run: Callable[[StageContext], None]
    summary: Callable[[Mapping[str, Any]], str]
    requires: tuple[str, ...] = ()


#: The registered stages, in run order.
STAGES: list[Stage] = []


def register_stage(stage: Stage, replace: bool = False) -> Stage:
    """Append ``stage`` to :data:`STAGES` (or replace the one of the same name)."""
    for i, s in enumerate(STAGES):
        if s.name == stage.name:
            if not replace:
                raise ValueError(f"a stage named {stage.name!r} is already registered")
            STAGES[i] = stage
            return stage
    STAGES.append(stage)
    return stage


def stage_by_name(name: str, stages: Sequence[Stage] | None = None) -> Stage | None:
    for s in STAGES if stages is None else stages:
        if s.name == name:
            return s
    return None


class StageContext:
    """What a stage's ``run`` works with, and where it records its results.

    Attributes
    ----------
    settings : the stage's settings (``Stage.settings(quick)``)
    quick : coarse run
    out : output directory
    upstream : records of the stages named in ``Stage.requires``
    log : progress printer (stderr)
    verbose : pass solver logs through
    """

    def __init__(
        self,
        stage: Stage,
        settings: dict[str, Any],
        quick: bool,
        out: Path,
        upstream: dict[str, dict[str, Any]],
        log: Log,
        verbose: bool,
    ) -> None:
        self.stage = stage
        self.settings = settings
        self.quick = quick
        self.out = out
        self.upstream = upstream
        self.log = log
        self.verbose = verbose
        self.values: dict[str, dict[str, Any]] = {}
        self.comparisons: list[dict[str, Any]] = []
        self.figures: list[dict[str, Any]] = []
        self.artifacts: list[str] = []
        self.solver_settings: dict[str, Any] = {}
        self.warnings: list[str] = []
        self.tables: list[dict[str, Any]] = []

    # -- numbers -------------------------------------------------------------------------------
    def value(self, name: str, value: Any, unit: str, description: str) -> Any:
        """Record a named result (a number, bool or short string) with its unit."""
        if isinstance(value, (np.floating, np.integer)):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            value = None  # JSON has no nan/inf; the report prints "n/a"
        self.values[name] = {"value": value, "unit": unit, "description": description}
        return value

    def compare(self, name: str, paper_key: str, metric: str) -> None:
        """Put value ``name`` next to the paper's ``paper_key`` in the report's table."""
        if paper_key not in PAPER:
            raise KeyError(f"{paper_key!r} is not in the paper table")
        if name not in self.values:
            raise KeyError(f"value {name!r} must be recorded before it is compared")
        self.comparisons.append({"value": name, "paper": paper_key, "metric": metric})

    def warn(self, message: str) -> None:
        """Something the reader must know (a solver that did not converge, ...): listed in the
        report under the stage and printed at the end of the run; the stage still counts."""
        self.warnings.append(message)
        self.log(f"{self.stage.name}: WARNING: {message}")

    def table(self, key: str, caption: str, header: Sequence[str], rows: Sequence[Any]) -> None:
        """A table of raw results (numbers, bools, short strings, None), shown under the
        summary; cells are formatted by :func:`fmt` when the report is rendered."""
        self.tables.append(
            {
                "key": key,
                "caption": caption,
                "header": list(header),
                "rows": [[self._plain(c) for c in row] for row in rows],
            }
        )

    @staticmethod
    def _plain(value: Any) -> Any:
        if isinstance(value, (np.floating, np.integer)):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    def setting(self, name: str, value: Any) -> None:
        """A setting found while running (solver, tolerances, ...), shown with the settings."""
        self.solver_settings[name] = value

    # -- files ---------------------------------------------------------------------------------
    def _rel(self, path: Path) -> str:
        rel = path.resolve().relative_to(self.out.resolve()).as_posix()
        if rel not in self.artifacts:
            self.artifacts.append(rel)
        return rel

    def save_figure(self, fig: Any, key: str, caption: str, svg: bool = True) -> list[str]:
        """Save a figure as ``figures/<key>.png`` (and ``.svg``), with its caption."""
        from .plots import save_figure

        paths = save_figure(fig, self.out / "figures" / key, ("png", "svg") if svg else ("png",))
        files = [self._rel(p) for p in paths]
        self.figures.append({"key": key, "caption": caption, "files": files})
        return files

    def save_gait(self, gait: Gait, key: str) -> Path:
        """Write ``gaits/<key>.npz``."""
        path = gait.save(self.out / "gaits" / f"{key}.npz")
        self._rel(path)
        return path

    def save_animation(self, gait: Gait, key: str, caption: str, steps: int = 4) -> str:
        """Write ``animations/<key>.gif`` (several steps of ``gait``)."""
        from .plots import animate_gait

        path = animate_gait(gait, self.out / "animations" / f"{key}.gif", steps=steps)
        rel = self._rel(path)
        self.figures.append({"key": key, "caption": caption, "files": [rel]})
        return rel

    def upstream_file(self, stage: str, suffix: str) -> Path:
        """The file of an upstream stage whose relative path ends with ``suffix``."""
        for rel in self.upstream[stage].get("artifacts", []):
            if rel.endswith(suffix):
                return self.out / rel
        raise KeyError(f"stage {stage!r} wrote no file ending with {suffix!r}")

    def upstream_value(self, stage: str, name: str) -> Any:
        return self.upstream[stage]["values"][name]["value"]


# -- cache ----------------------------------------------------------------------------------------
def code_hash() -> str:
    """SHA-256 over the source of every ``.py`` file of the package (path and content)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


#: Distributions whose version changes numbers or figures; part of every cache key.
DEPENDENCIES = ("numpy", "scipy", "matplotlib", "proxsuite", "pin")


def dependency_versions() -> dict[str, str]:
    """Installed versions of :data:`DEPENDENCIES` (``"missing"`` if not installed)."""
    from importlib import metadata

    out = {}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def cache_key(
    stage: Stage, settings: Mapping[str, Any], upstream_keys: Sequence[str], code: str
) -> str:
    """The cache key of a stage run (hex SHA-256 of settings, upstream keys, code, library
    versions)."""
    blob = json.dumps(
        {
            "stage": stage.name,
            "settings": settings,
            "upstream": list(upstream_keys),
            "code": code,
            "dependencies": dependency_versions(),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def _cache_dir(out: Path, stage: Stage, key: str) -> Path:
    return out / ".cache" / f"{stage.name}-{key[:20]}"


def _cache_load(out: Path, stage: Stage, key: str) -> dict[str, Any] | None:
    entry = _cache_dir(out, stage, key)
    try:
        record = json.loads((entry / "record.json").read_text())
    except (OSError, ValueError):
        return None
    if record.get("cache_key") != key:
        return None
    for rel in record.get("artifacts", []):
        src = entry / "files" / rel
        if not src.is_file():
            return None
        data = src.read_bytes()
        dst = out / rel
        if not dst.is_file() or dst.read_bytes() != data:
            atomic_write_bytes(dst, data)
    return dict(record)


def _cache_store(out: Path, stage: Stage, key: str, record: Mapping[str, Any]) -> None:
    entry = _cache_dir(out, stage, key)
    for rel in record.get("artifacts", []):
        atomic_write_bytes(entry / "files" / rel, (out / rel).read_bytes())
    atomic_write_json(entry / "record.json", dict(record))


# -- running --------------------------------------------------------------------------------------
def _no_log(message: str) -> None:
    """A log that drops ``message``."""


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
        cached = _cache_load(out, stage, key)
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
        _cache_store(out, stage, key, record)
    return record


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
    stages : the stages to run (default: :data:`STAGES`)
    only : run just these stage names (and the ones they require)
    verbose : pass the solvers' iteration logs to stderr

    Returns the results dictionary (what ``results.json`` holds).
    """
    t_start, cpu_start = time.perf_counter(), cpu_seconds()
    log = log or _stderr_log(t_start)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = list(STAGES if stages is None else stages)
    if only:
        unknown = [n for n in only if stage_by_name(n, todo) is None]
        if unknown:
            raise ValueError(f"unknown stages {unknown}; known: {[s.name for s in todo]}")
        wanted = set(only)
        for s in reversed(todo):  # pull in requirements
            if s.name in wanted:
                wanted.update(s.requires)
        todo = [s for s in todo if s.name in wanted]
    code = code_hash()
    records: dict[str, dict[str, Any]] = {}
    for i, stage in enumerate(todo, 1):
        log(f"stage {i}/{len(todo)}: {stage.name} -- {stage.title}")
        missing = [r for r in stage.requires if records.get(r, {}).get("status") != "ok"]
        if missing:
            records[stage.name] = {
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


# -- number formatting (the only place numbers become text) ---------------------------------------
def fmt(x: Any) -> str:
    """A result as text: 6 significant digits, scientific outside [1e-3, 1e6)."""
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if x == 0.0:
            return "0"
        if not math.isfinite(x):
            return str(x)
        if 1e-3 <= abs(x) < 1e6:
            return f"{x:.6g}"
        return f"{x:.3e}"
    if isinstance(x, (list, tuple)):
        return ", ".join(fmt(v) for v in x)
    return str(x)


def fmt_rel(x: Any) -> str:
    """A relative difference, e.g. ``1.23e-04``."""
    return "n/a" if x is None else f"{float(x):.2e}"


def fmt_paper(value: float, decimals: int) -> str:
    """A paper number as printed."""
    return f"{value:.{decimals}f}"


def fmt_time(x: Any) -> str:
    return "n/a" if x is None else f"{float(x):.2f}"


# -- the report as blocks, rendered to Markdown and HTML ------------------------------------------
Block = tuple[Any, ...]


def _settings_rows(d: Mapping[str, Any], prefix: str = "") -> list[list[str]]:
    rows: list[list[str]] = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            rows.extend(_settings_rows(v, f"{prefix}{k}."))
        else:
            rows.append([f"{prefix}{k}", fmt(v)])
    return rows


def report_blocks(results: Mapping[str, Any]) -> list[Block]:
    """The report's content as blocks ``(kind, ...)``: h1, h2, h3, p, table, figure."""
    run = results["run"]
    blocks: list[Block] = [
        ("h1", "compass_dmoc: reproduction of Pekarek, Ames & Marsden (2007)"),
        (
            "p",
            "Discrete Mechanics and Optimal Control applied to the compass gait biped. Every "
            "number below is read from results.json, which this run wrote; the paper's values "
            "are the ones it prints. Relative difference = |ours - paper| / |paper|; 'digits' "
            "says whether ours rounds to the paper's printed value.",
        ),
    ]
    summary_rows = [
        ["mode", "quick (coarse settings)" if run["quick"] else "full"],
        ["package version", str(run["package_version"])],
        ["code hash (SHA-256 of the package source)", str(run["code_hash"])[:16]],
        ["Python", str(run["python"])],
        [
            "libraries",
            ", ".join(
                f"{k} {v}" for k, v in run.get("dependencies", {"numpy": run["numpy"]}).items()
            ),
        ],
        ["total wall time [s]", fmt_time(run["total_time_s"])],
        ["total CPU time [s] (all processes)", fmt_time(run.get("total_cpu_time_s"))],
        [
            "load averages at the end (one, five, fifteen minutes)",
            fmt(run["load_average"]) if run.get("load_average") else "n/a",
        ],
        ["random seed", "none: every stage is deterministic"],
    ]
    blocks.append(("table", ["run", "value"], summary_rows))
    stage_rows = [
        [
            s["name"],
            s["status"] + (" (cached)" if s.get("cached") else ""),
            fmt_time(s.get("wall_time_s")),
            fmt_time(s.get("cpu_time_s")),
            fmt_time(s.get("run_time_s")),
        ]
        for s in results["stages"]
    ]
    blocks.append(
        (
            "table",
            ["stage", "status", "compute time [s]", "CPU time [s]", "time this run [s]"],
            stage_rows,
        )
    )
    for s in results["stages"]:
        blocks.extend(_stage_blocks(s))
    return blocks


def _stage_blocks(s: Mapping[str, Any]) -> list[Block]:
    blocks: list[Block] = [("h2", f"{s['title']} ({s['section']})")]
    if s["status"] != "ok":
        blocks.append(("p", f"Status: {s['status']}. {s.get('error') or ''}".strip()))
    else:
        stage = stage_by_name(s["name"])
        if stage is not None:
            try:
                blocks.append(("p", stage.summary(s)))
            except (KeyError, TypeError, ValueError) as exc:
                # results.json written by another version of the stage: say so, do not crash
                blocks.append(("p", f"(No summary: this record lacks {exc!s}; rerun the stage.)"))
    for w in s.get("warnings", []):
        blocks.append(("p", f"Warning: {w}"))
    for t in s.get("tables", []) if s["status"] == "ok" else []:
        blocks.append(("h3", t["caption"]))
        blocks.append(("table", t["header"], [[fmt(c) for c in row] for row in t["rows"]]))
    if s.get("comparisons"):
        rows = [
            [
                c["quantity"],
                c["metric"],
                c["unit"],
                fmt_paper(c["paper"], c["paper_decimals"]),
                fmt(c["ours"]),
                fmt_rel(c["rel_diff"]),
                fmt(c["within_printed_digits"]),
            ]
            for c in s["comparisons"]
        ]
        blocks.append(("h3", "Paper vs ours"))
        blocks.append(
            (
                "table",
                ["quantity", "metric", "unit", "paper", "ours", "relative difference", "digits"],
                rows,
            )
        )
    if s.get("values"):
        rows = [
            [name, fmt(v["value"]), v["unit"], v["description"]] for name, v in s["values"].items()
        ]
        blocks.append(("h3", "All computed values"))
        blocks.append(("table", ["name", "value", "unit", "description"], rows))
    settings = _settings_rows(s.get("settings", {})) + _settings_rows(s.get("solver_settings", {}))
    settings.append(["compute time [s]", fmt_time(s.get("wall_time_s"))])
    settings.append(["CPU time [s] (all processes)", fmt_time(s.get("cpu_time_s"))])
    if s.get("cached"):
        settings.append(["taken from the cache", "yes"])
    blocks.append(("h3", "Settings"))
    blocks.append(("table", ["setting", "value"], settings))
    for f in s.get("figures", []):
        blocks.append(("figure", f["files"], f["caption"]))
    return blocks


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_report(results: Mapping[str, Any]) -> str:
    """The Markdown report, a pure function of ``results`` (the content of ``results.json``)."""
    lines: list[str] = []
    for b in report_blocks(results):
        kind = b[0]
        if kind == "h1":
            lines += [f"# {b[1]}", ""]
        elif kind == "h2":
            lines += [f"## {b[1]}", ""]
        elif kind == "h3":
            lines += [f"### {b[1]}", ""]
        elif kind == "p":
            lines += [b[1], ""]
        elif kind == "table":
            header, rows = b[1], b[2]
            lines.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            lines.append("|" + "|".join("---" for _ in header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            lines.append("")
        elif kind == "figure":
            files, caption = b[1], b[2]
            shown = next((f for f in files if f.endswith((".png", ".gif"))), files[0])
            others = [f for f in files if f != shown]
            extra = (
                f" ({', '.join(f'[{Path(f).suffix[1:]}]({f})' for f in others)})" if others else ""
            )
            lines += [f"![{_md_cell(caption)}]({shown})", "", f"*{caption}*{extra}", ""]
    return "\n".join(lines).rstrip() + "\n"


_CSS = """
body { font-family: sans-serif; max-width: 70em; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.6em; text-align: left; }
th { background: #eee; }
figure { margin: 1em 0; } figure svg, figure img { max-width: 100%; height: auto; }
figcaption { font-style: italic; font-size: 0.9em; }
"""


def _embed(base: Path, rel: str) -> str:
    path = base / rel
    if not path.is_file():
        return f"<p>(missing file {html.escape(rel)})</p>"
    if rel.endswith(".svg"):
        text = path.read_text()
        return re.sub(r"^<\?xml[^>]*>\s*(<!DOCTYPE[^>]*>\s*)?", "", text)
    mime = {"png": "image/png", "gif": "image/gif"}.get(path.suffix[1:], "application/octet-stream")
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(rel)}" src="data:{mime};base64,{data}">'


def render_html(results: Mapping[str, Any], base: str | Path) -> str:
    """The report as one self-contained HTML page: the same blocks as :func:`render_report`,
    figures read from ``base`` and embedded (SVG inline, PNG and GIF as base64)."""
    base_dir = Path(base)
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        "<title>compass_dmoc reproduction report</title>",
        f"<style>{_CSS}</style></head><body>",
    ]
    for b in report_blocks(results):
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            parts.append(f"<{kind}>{e(b[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{e(b[1])}</p>")
        elif kind == "table":
            head = "".join(f"<th>{e(h)}</th>" for h in b[1])
            body = "".join(
                "<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in b[2]
            )
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "figure":
            files, caption = b[1], b[2]
            shown = next((f for f in files if f.endswith(".svg")), files[0])
            parts.append(
                f"<figure>{_embed(base_dir, shown)}<figcaption>{e(caption)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


# =================================================================================================
# The paper's experiments
# =================================================================================================
def _params_settings() -> dict[str, Any]:
    p = CompassParameters()
    return {"params": p.to_dict(), "gamma": PAPER_GAMMA}


def _val(record: Mapping[str, Any], name: str) -> str:
    v = record["values"][name]
    unit = "" if v["unit"] == "1" else v["unit"]
    return f"{fmt(v['value'])} {unit}".strip()


def _cmp(record: Mapping[str, Any], value: str) -> Mapping[str, Any]:
    for c in record["comparisons"]:
        if c["value"] == value:
            return c
    raise KeyError(value)


# -- 1. controlled-symmetries limit cycle (Sec. III, Fig. 2) --------------------------------------
def _cs_settings(quick: bool) -> dict[str, Any]:
    return {
        **_params_settings(),
        "controller": "controlled-symmetries",
        "actuation": "generalized",
        "gait_intervals": 100 if quick else 400,
        "limit_cycle": "Newton on the Poincare map (compass_dmoc.periodic)",
    }


def _cs_run(ctx: StageContext) -> None:
    from . import plots
    from .controllers import controlled_symmetries_limit_cycle
    from .dmoc import effort_integrals

    st = ctx.settings
    params = CompassParameters(**st["params"])
    ctx.log("finding the controlled-symmetries limit cycle (Newton on the Poincare map)")
    lc = controlled_symmetries_limit_cycle(params, st["gamma"], actuation=st["actuation"])
    d = lc.to_dict()
    for which in ("pre_impact", "post_impact"):
        for i, name in enumerate(STATE_FIELDS):
            unit = "rad" if i < 2 else "rad/s"
            ctx.value(f"{which}.{name}", d[which][name], unit, f"{which.replace('_', '-')} {name}")
            ctx.compare(f"{which}.{name}", f"cs.{which}.{name}", "state entry")
    matching = sum(
        abs(d[w][name] - PAPER[f"cs.{w}.{name}"].value)
        <= 0.5 * 10.0 ** (-PAPER[f"cs.{w}.{name}"].decimals) + 1e-15
        for w in ("pre_impact", "post_impact")
        for name in STATE_FIELDS
    )
    ctx.value("states_compared", 2 * len(STATE_FIELDS), "", "printed state entries compared")
    ctx.value(
        "states_matching_digits", int(matching), "", "state entries that round to the paper's"
    )
    ctx.value("step_time", d["step_time"], "s", "step time T (guard event of the simulation)")
    ctx.compare("step_time", "cs.step_time", "duration of the hybrid interval")
    ctx.value("step_length", d["step_length"], "m", "step length at heel strike")
    ctx.value(
        "int_norm_u",
        d["cost"]["int_norm_u"],
        "N m s",
        "int ||u||_2 dt, integrated with the dynamics (continuous time)",
    )
    ctx.compare("int_norm_u", "cs.int_norm_u", "int ||u||_2 dt, continuous")
    n = int(st["gait_intervals"])
    gait = lc.to_gait(n, name="controlled symmetries")
    jd, jd2 = effort_integrals(gait.u, gait.step_time / n)
    ctx.value(
        "J_d", jd, "N m s", f"discrete cost sum_k h ||(u_k + u_k+1)/2|| on {n} uniform intervals"
    )
    ctx.compare("J_d", "cs.int_norm_u", f"J_d, midpoint rule, N = {n}")
    ctx.value("int_norm_u_squared", d["cost"]["int_norm_u_squared"], "N^2 m^2 s", "int ||u||^2 dt")
    ctx.value("work", d["cost"]["work"], "J", "work of the inputs over the step")
    ctx.value("impact_energy_loss", d["impact_energy_loss"], "J", "kinetic energy lost at impact")
    moduli = sorted((math.hypot(re_, im) for re_, im in d["floquet_multipliers"]), reverse=True)
    for i, m in enumerate(moduli):
        ctx.value(f"floquet_modulus_{i + 1}", m, "1", f"|Floquet multiplier {i + 1}|")
    ctx.value("stable", bool(d["stable"]), "", "all |Floquet multipliers| < 1")
    ctx.value("newton_iterations", d["newton_iterations"], "", "Newton iterations (fixed point)")
    ctx.value(
        "fixed_point_residual", d["fixed_point_residual"], "", "||P(z) - z|| at the fixed point"
    )
    import inspect

    from .hybrid.simulation import integrate_interval

    defaults = inspect.signature(integrate_interval).parameters
    ctx.setting(
        "simulation",
        {
            "integrator": f"scipy {defaults['method'].default}, guard-event location "
            "(compass_dmoc.simulation)",
            "rtol": defaults["rtol"].default,
            "atol": defaults["atol"].default,
        },
    )

    ctx.save_gait(gait, "controlled_symmetries")
    fig = plots.new_figure(6.0, 4.5)
    t = np.linspace(0.0, lc.step_time, 120)
    plots.plot_hybrid_flow(fig.add_subplot(), lc.interval.state(t), params.leg_length)
    fig.suptitle("Hybrid flow over one interval, controlled symmetries (paper Fig. 2)", fontsize=10)
    ctx.save_figure(
        fig,
        "fig2_hybrid_flow",
        "Fig. 2: the controlled-symmetries step in the (H, dH/dt) plane: domain H >= 0 "
        "(shaded), its boundary H = 0, the guard H = 0, dH/dt < 0 (bold), the simulated curve "
        "(dotted, one marker per sample, clockwise). Near mid-stance the curve dips through the "
        "guard set and just below H = 0: the rigid swing foot scuffs the ground beside the "
        "stance foot, which is not a heel strike (that needs the swing foot ahead), so the "
        "step goes on to the impact at the cross.",
    )
    fig = plots.new_figure(11.0, 3.2)
    plots.snapshot_strip(fig.add_subplot(), gait, n_snapshots=9, steps=2)
    fig.set_size_inches(11.0, 2.6)
    ctx.save_figure(
        fig,
        "cs_snapshots",
        "Controlled-symmetries gait to scale: snapshots at evenly spaced times over two steps.",
    )
    ctx.save_animation(
        gait, "controlled_symmetries", "Controlled-symmetries gait, four steps (GIF)."
    )


def _cs_summary(r: Mapping[str, Any]) -> str:
    names = [f"{w}.{n}" for w in ("pre_impact", "post_impact") for n in STATE_FIELDS]
    worst = max((_cmp(r, n) for n in names), key=lambda c: abs(c["abs_diff"]))["value"]
    ok, total = _val(r, "states_matching_digits"), _val(r, "states_compared")
    wc = _cmp(r, worst)
    st, cu, jd = _cmp(r, "step_time"), _cmp(r, "int_norm_u"), _cmp(r, "J_d")
    return (
        f"The limit cycle found by Newton's method on the Poincare map reproduces {ok} of the "
        f"paper's {total} printed state entries to their {wc['paper_decimals']} printed decimals; "
        f"the largest difference is "
        f"in {worst} ({fmt(wc['ours'])} vs {fmt_paper(wc['paper'], 4)}, relative "
        f"{fmt_rel(wc['rel_diff'])}). The step time is {_val(r, 'step_time')} against the paper's "
        f"{fmt_paper(st['paper'], 4)} s (relative difference {fmt_rel(st['rel_diff'])}). The "
        f"effort int ||u||_2 dt is {_val(r, 'int_norm_u')} in continuous time and "
        f"{_val(r, 'J_d')} as the discrete J_d on the DMOC grid, against the paper's "
        f"{fmt_paper(cu['paper'], 4)} N m s (relative differences {fmt_rel(cu['rel_diff'])} and "
        f"{fmt_rel(jd['rel_diff'])}); the paper does not say on which grid it evaluated J_d. "
        f"The largest Floquet multiplier modulus is {_val(r, 'floquet_modulus_1')}, so the gait "
        f"is {'stable' if r['values']['stable']['value'] else 'NOT stable'}, as the paper states."
    )


register_stage(
    Stage(
        "controlled_symmetries",
        "Controlled-symmetries limit cycle",
        "paper Sec. III, Fig. 2",
        _cs_settings,
        _cs_run,
        _cs_summary,
    )
)


# -- 2. DMOC on the controlled-symmetries boundary conditions (Sec. III, Fig. 3) ------------------
def _dmoc_settings(quick: bool) -> dict[str, Any]:
    return {
        "intervals": 25 if quick else 100,
        "objective": "effort-squared",
        "actuation": "generalized",
        "initial_guess": "controlled-symmetries step resampled on the grid",
        "sqp": {"tol_stationarity": 1e-8, "tol_violation": 1e-10, "max_iterations": 100},
    }


def _dmoc_run(ctx: StageContext) -> None:
    from . import plots
    from .controllers import controlled_symmetries_limit_cycle
    from .dmoc import DMOCProblem, effort_integrals, solve_dmoc
    from .sqp import SQPOptions

    st = ctx.settings
    up = ctx.upstream["controlled_symmetries"]["settings"]
    n = int(st["intervals"])
    # The controlled-symmetries step on this grid, straight from the limit cycle (0.6 s):
    # exact nodal values rather than an interpolation of the upstream gait file.
    lc = controlled_symmetries_limit_cycle(
        CompassParameters(**up["params"]), up["gamma"], actuation=up["actuation"]
    )
    cs = lc.to_gait(n, name="controlled symmetries")
    prob = DMOCProblem(
        cs.start_state,
        cs.end_state,
        cs.step_time,
        n,
        st["actuation"],
        st["objective"],
        params=cs.params,
    )
    z0 = prob.initial_guess_from(cs.time, cs.q, cs.u)
    opts = SQPOptions(verbose=ctx.verbose, **st["sqp"])
    ctx.log(f"DMOC: N = {n}, objective {st['objective']}, SQP from the controlled-symmetries guess")
    sol = solve_dmoc(prob, z0, options=opts)
    ctx.log(
        f"SQP {sol.status} after {sol.sqp.iterations} iterations, stationarity "
        f"{sol.sqp.stationarity:.2e}, violation {sol.sqp.violation:.2e}, {sol.sqp.time_total:.2f} s"
    )
    ctx.setting("solver", "hand-written SQP (compass_dmoc.sqp), QP subproblems by ProxSuite ProxQP")
    if not sol.converged:
        ctx.warn(
            f"the SQP did not converge on N = {n} (status {sol.status}: {sol.sqp.message}); the "
            "DMOC numbers are those of its best iterate"
        )
    ctx.value("status", sol.status, "", "SQP status")
    ctx.value("iterations", int(sol.sqp.iterations), "", "SQP iterations")
    ctx.value(
        "kkt_stationarity", sol.sqp.stationarity, "", "scaled KKT stationarity at the optimum"
    )
    ctx.value("constraint_violation", sol.sqp.violation, "N m s", "max |DEL and boundary residual|")
    res = prob.residuals(sol.q, sol.u)
    ctx.value(
        "residual_recheck",
        max(float(np.max(np.abs(v))) for v in res.values()),
        "N m s",
        "max residual re-evaluated from the returned solution",
    )
    ctx.value("solve_time_s", sol.sqp.time_total, "s", "SQP wall time")
    ctx.value("dmoc.int_norm_u", sol.int_norm_u, "N m s", "DMOC optimum, int ||u||_2 dt (midpoint)")
    ctx.compare("dmoc.int_norm_u", "dmoc.int_norm_u", f"J_d = int ||u||_2 dt, midpoint, N = {n}")
    ctx.value(
        "dmoc.int_norm_u_squared",
        sol.int_norm_u_squared,
        "N^2 m^2 s",
        "DMOC optimum, int ||u||^2 dt (the minimized objective)",
    )
    j1, j2 = effort_integrals(cs.u, cs.step_time / n)
    ctx.value(
        "cs.int_norm_u", j1, "N m s", "controlled symmetries on the same grid, int ||u||_2 dt"
    )
    ctx.compare("cs.int_norm_u", "cs.int_norm_u", f"J_d = int ||u||_2 dt, midpoint, N = {n}")
    ctx.value(
        "cs.int_norm_u_squared",
        j2,
        "N^2 m^2 s",
        "controlled symmetries on the same grid, int ||u||^2 dt",
    )
    ctx.value(
        "reduction",
        1.0 - sol.int_norm_u / j1,
        "1",
        "relative reduction of int ||u||_2 dt by DMOC on the same grid",
    )
    ctx.compare("reduction", "dmoc.reduction", "1 - J_d(DMOC) / J_d(CS), same grid")
    gait = sol.to_gait("DMOC" if sol.converged else f"DMOC best iterate ({sol.status})")
    ctx.save_gait(gait, "dmoc_comparison")
    fig = plots.comparison_figure(
        [cs, gait], "Controlled symmetries vs DMOC on its boundary conditions (paper Fig. 3)"
    )
    ctx.save_figure(
        fig,
        "fig3_cs_vs_dmoc",
        "Fig. 3: trajectories, inputs (generalized forces, constant per interval) and phase "
        "portraits of the controlled-symmetries step (solid) and the DMOC "
        + ("optimum" if sol.converged else f"best iterate, NOT converged ({sol.status})")
        + " (dashed).",
    )
    ctx.save_animation(
        gait, "dmoc_comparison", "DMOC step on the controlled-symmetries boundary conditions (GIF)."
    )


def _dmoc_summary(r: Mapping[str, Any]) -> str:
    d, c, red = _cmp(r, "dmoc.int_norm_u"), _cmp(r, "cs.int_norm_u"), _cmp(r, "reduction")
    v = r["values"]
    status = v["status"]["value"]
    below = v["dmoc.int_norm_u"]["value"] < v["cs.int_norm_u"]["value"]
    text = (
        f"Minimizing int ||u||^2 dt between the controlled-symmetries boundary states on "
        f"N = {r['settings']['intervals']} intervals, the SQP ended '{status}' after "
        f"{fmt(v['iterations']['value'])} iterations (residual re-checked from the returned path: "
        f"{_val(r, 'residual_recheck')}). "
    )
    if status != "converged":
        return text + (
            f"The SQP did NOT converge, so the numbers belong to its best iterate, not to an "
            f"optimum, and are not compared in words: its int ||u||_2 dt is "
            f"{_val(r, 'dmoc.int_norm_u')} (paper {fmt_paper(d['paper'], d['paper_decimals'])} "
            f"N m s); the controlled-symmetries step on the same grid costs "
            f"{_val(r, 'cs.int_norm_u')} (paper "
            f"{fmt_paper(c['paper'], c['paper_decimals'])} N m s)."
        )
    return text + (
        f"Evaluated as int ||u||_2 dt, the DMOC result costs {_val(r, 'dmoc.int_norm_u')} "
        f"against the paper's {fmt_paper(d['paper'], d['paper_decimals'])} N m s (relative "
        f"difference {fmt_rel(d['rel_diff'])}), and the controlled-symmetries step on the same "
        f"grid {_val(r, 'cs.int_norm_u')} against {fmt_paper(c['paper'], c['paper_decimals'])} "
        f"N m s ({fmt_rel(c['rel_diff'])}). DMOC {'lowers' if below else 'does NOT lower'} the "
        f"effort, by the fraction {fmt(v['reduction']['value'])} (the paper's two numbers give "
        f"{fmt_paper(red['paper'], red['paper_decimals'])}). The paper reads the closeness of "
        f"the two phase portraits (Fig. 3) as controlled symmetries being near a local optimum."
    )


register_stage(
    Stage(
        "dmoc_comparison",
        "DMOC on the controlled-symmetries boundary conditions",
        "paper Sec. III, Fig. 3",
        _dmoc_settings,
        _dmoc_run,
        _dmoc_summary,
        requires=("controlled_symmetries",),
    )
)


# -- 3. mesh study (beyond the paper) -------------------------------------------------------------
def _mesh_settings(quick: bool) -> dict[str, Any]:
    return {
        "intervals": [10, 20, 40] if quick else [25, 50, 100, 200, 400],
        "objective": "effort-squared",
        "actuation": "generalized",
        "initial_guess": "controlled-symmetries step resampled on each grid",
    }


def _mesh_run(ctx: StageContext) -> None:
    from . import plots
    from .dmoc import mesh_study

    st = ctx.settings
    cs = Gait.load(ctx.upstream_file("controlled_symmetries", "gaits/controlled_symmetries.npz"))
    study = mesh_study(
        st["intervals"],
        st["objective"],
        cs.start_state,
        cs.end_state,
        cs.step_time,
        st["actuation"],
        guess=lambda prob: prob.initial_guess_from(cs.time, cs.q, cs.u),
        printer=ctx.log,
    )
    ctx.setting("solver", "hand-written SQP (compass_dmoc.sqp), default SQPOptions")
    for n, obj, j, status in zip(
        study.intervals, study.objective, study.int_norm_u, study.status, strict=True
    ):
        ctx.value(f"N{n}.objective", obj, "N^2 m^2 s", f"N = {n}: minimized int ||u||^2 dt")
        ctx.value(f"N{n}.int_norm_u", j, "N m s", f"N = {n}: int ||u||_2 dt at the optimum")
        ctx.value(f"N{n}.status", status, "", f"N = {n}: SQP status")
    # Orders and limits from the converged grids only: a failed solve is no optimum.
    ok = [i for i, status in enumerate(study.status) if status == "converged"]
    ns = [study.intervals[i] for i in ok]
    objs = [study.objective[i] for i in ok]
    norms = [study.int_norm_u[i] for i in ok]
    for i, status in enumerate(study.status):
        if status != "converged":
            ctx.warn(f"the SQP did not converge on N = {study.intervals[i]} (status {status})")
    ctx.value("converged_grids", len(ok), "", "grids on which the SQP converged")
    ctx.value("grids", len(study.intervals), "", "grids tried")
    if not ok:
        raise RuntimeError(f"the SQP converged on none of the grids N = {list(study.intervals)}")
    p_obj = plots.observed_order(ns, objs)
    p_norm = plots.observed_order(ns, norms)
    ctx.value(
        "observed_order.objective",
        p_obj,
        "1",
        "observed order of int ||u||^2 dt (3 finest converged N)",
    )
    ctx.value(
        "observed_order.int_norm_u",
        p_norm,
        "1",
        "observed order of int ||u||_2 dt (3 finest converged N)",
    )
    n_fin = ns[-1]
    ctx.value("finest_converged_N", n_fin, "", "finest grid on which the SQP converged")
    ctx.compare(f"N{n_fin}.int_norm_u", "dmoc.int_norm_u", f"int ||u||_2 dt, finest N = {n_fin}")
    j_inf = plots.richardson_limit(ns, norms, p_norm)
    ctx.value(
        "extrapolated.int_norm_u",
        j_inf,
        "N m s",
        "Richardson extrapolation N -> infinity (finest value if no order)",
    )
    ctx.compare("extrapolated.int_norm_u", "dmoc.int_norm_u", "int ||u||_2 dt, N -> infinity")
    ctx.value(
        "discretization_error",
        abs(norms[-1] - j_inf),
        "N m s",
        f"|J_N - J_inf| of int ||u||_2 dt at the finest N = {n_fin}",
    )
    paper = PAPER["dmoc.int_norm_u"].value
    gap = paper - j_inf
    ctx.value("paper_gap", abs(gap), "N m s", "|paper's DMOC value - J_inf| (int ||u||_2 dt)")
    # J_N ~ J_inf + C N^-p: the grid on which our optimum would cost what the paper prints.
    c = (norms[-1] - j_inf) * n_fin**p_norm if math.isfinite(p_norm) else float("nan")
    n_eq = (c / gap) ** (1.0 / p_norm) if math.isfinite(c) and c * gap > 0 else float("nan")
    ctx.value(
        "paper_equivalent_intervals",
        n_eq,
        "",
        "N for which J_inf + C N^-p equals the paper's value (n/a if on the other side)",
    )
    fig = plots.new_figure(11.0, 4.0)
    ax1, ax2 = fig.subplots(1, 2)
    plots.plot_mesh_cost(ax1, ns, norms, r"DMOC optimum, $\int\|u\|_2\,dt$", "N m s", paper=paper)
    plots.plot_mesh_convergence(
        ax2, ns, {r"$\int\|u\|^2 dt$ (minimized)": objs, r"$\int\|u\|_2 dt$": norms}
    )
    fig.suptitle("DMOC on the controlled-symmetries boundary conditions: mesh convergence")
    ctx.save_figure(
        fig,
        "mesh_convergence",
        "Mesh study (converged grids). Left: int ||u||_2 dt of the DMOC optimum vs number of "
        "intervals N, its Richardson limit and the paper's value. Right: relative distance of "
        "both integrals to their Richardson limits (log-log) with the observed orders.",
    )


def _mesh_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    ns = r["settings"]["intervals"]
    failed = [n for n in ns if v[f"N{n}.status"]["value"] != "converged"]
    n_fin = v["finest_converged_N"]["value"]
    fin, ex = _cmp(r, f"N{n_fin}.int_norm_u"), _cmp(r, "extrapolated.int_norm_u")
    text = (
        f"DMOC was solved on N = {fmt(ns)} intervals; the SQP converged on "
        f"{_val(r, 'converged_grids')} of {_val(r, 'grids')} grids"
        + (
            f" (NOT on N = {fmt(failed)}: "
            f"{', '.join(str(v[f'N{n}.status']['value']) for n in failed)}; those are left out "
            f"of the orders and limits below). "
            if failed
            else ". "
        )
        + f"The minimized int ||u||^2 dt converges with observed order "
        f"{_val(r, 'observed_order.objective')} and int ||u||_2 dt with order "
        f"{_val(r, 'observed_order.int_norm_u')} (the midpoint rule is of second order). At the "
        f"finest converged N the effort is {_val(r, f'N{n_fin}.int_norm_u')} (paper "
        f"{fmt_paper(fin['paper'], fin['paper_decimals'])} N m s, relative difference "
        f"{fmt_rel(fin['rel_diff'])}) and its extrapolation to N -> infinity "
        f"{_val(r, 'extrapolated.int_norm_u')} (relative difference {fmt_rel(ex['rel_diff'])}). "
    )
    if v["observed_order.int_norm_u"]["value"] is None:
        return text + (
            "With fewer than three converged grids in a constant ratio no order of convergence "
            "or limit N -> infinity can be estimated, so the 'limit' above is just the finest "
            "converged value."
        )
    if v["paper_gap"]["value"] > v["discretization_error"]["value"]:
        text += (
            f"The paper's value lies {_val(r, 'paper_gap')} from the limit, more than our finest "
            f"grid's discretization error ({_val(r, 'discretization_error')}), so the difference "
            f"is not a mesh effect of our solution"
        )
        n_eq = v["paper_equivalent_intervals"]["value"]
        if n_eq is not None:
            text += (
                f"; on our convergence curve it corresponds to a coarse grid of about "
                f"{fmt(n_eq)} intervals (the paper does not state its N)"
            )
        return text + "."
    return text + (
        f"The paper's value lies within our finest grid's discretization error "
        f"({_val(r, 'discretization_error')}) of the limit."
    )


register_stage(
    Stage(
        "mesh_study",
        "Mesh convergence of the DMOC optimum",
        "beyond the paper",
        _mesh_settings,
        _mesh_run,
        _mesh_summary,
        requires=("controlled_symmetries",),
    )
)


# -- 4. variational integrator vs RK4: energy (beyond the paper) ----------------------------------
def _energy_settings(quick: bool) -> dict[str, Any]:
    return {
        "params": CompassParameters().to_dict(),
        "start_state": {
            "theta_s": math.pi - 0.4,
            "theta_ns": 0.3,
            "dtheta_s": 0.0,
            "dtheta_ns": 0.0,
        },
        "motion": "unforced swing about the hanging equilibrium (theta_s, theta_ns) = (pi, 0), "
        "no impacts",
        "h": 0.03,
        "steps": 2000 if quick else 10000,
        "order_check": {"t_end": 1.0, "steps": [50, 100, 200]},
        "newton_tol": 1e-12,
    }


def _rk4(model: Any, x0: Any, h: float, steps: int) -> Any:
    """Classical explicit Runge-Kutta 4 on ``x' = (dq, M^-1(-C dq - N))``, unforced."""
    from .model import forward_dynamics

    def f(x: Any) -> Any:
        return np.concatenate([x[2:], forward_dynamics(model, x[:2], x[2:], np.zeros(2))])

    out = np.empty((steps + 1, 4))
    out[0] = x = np.asarray(x0, dtype=float)
    for k in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k + 1] = x
    return out


def _energy_run(ctx: StageContext) -> None:
    from scipy.integrate import solve_ivp

    from . import discrete as dm
    from . import plots
    from .conventions import state_from_dict
    from .model import AnalyticCompassModel, forward_dynamics, total_energy

    st = ctx.settings
    model = AnalyticCompassModel(CompassParameters(**st["params"]))
    x0 = state_from_dict(st["start_state"])
    h, steps = float(st["h"]), int(st["steps"])
    # Periods of the linearized swing: omega^2 = eig(M^-1 d2V/dq2) at the hanging equilibrium.
    q_eq = np.array([math.pi, 0.0])
    omega2 = np.linalg.eigvals(
        np.linalg.solve(model.mass_matrix(q_eq), model.gravity_jacobian(q_eq))
    )
    period = float(2.0 * math.pi / math.sqrt(float(np.min(np.real(omega2)))))
    ctx.log(f"variational integrator: {steps} steps of h = {h} s")
    vi = dm.variational_integrator(model, x0, h, steps, tol=st["newton_tol"])
    ctx.log(f"explicit RK4: {steps} steps of h = {h} s")
    rk = _rk4(model, x0, h, steps)
    e0 = float(total_energy(model, x0[:2], x0[2:]))
    e_vi = np.asarray(total_energy(model, vi.q, vi.dq))
    e_rk = np.asarray(total_energy(model, rk[:, :2], rk[:, 2:]))
    err_vi, err_rk = np.abs(e_vi - e0), np.abs(e_rk - e0)
    first, last = slice(0, max(2, steps // 10)), slice(steps // 2, None)
    ctx.value("E0", e0, "J", "initial energy E(0)")
    ctx.value("slow_period", period, "s", "period of the slower linearized swing mode")
    ctx.value("duration", h * steps, "s", "integrated time")
    ctx.value("periods", h * steps / period, "1", "integrated time in slow periods")
    ctx.value("vi.converged", bool(vi.converged), "", "every Newton solve converged")
    ctx.value(
        "vi.max_error_first_tenth", float(err_vi[first].max()), "J", "VI: max |E - E0|, first 10 %"
    )
    ctx.value(
        "vi.max_error_last_half", float(err_vi[last].max()), "J", "VI: max |E - E0|, last half"
    )
    ctx.value(
        "rk4.max_error_first_tenth",
        float(err_rk[first].max()),
        "J",
        "RK4: max |E - E0|, first 10 %",
    )
    ctx.value(
        "rk4.max_error_last_half", float(err_rk[last].max()), "J", "RK4: max |E - E0|, last half"
    )
    ctx.value("rk4.final_error", float(err_rk[-1]), "J", "RK4: |E - E0| at the end")
    ctx.value("vi.final_error", float(err_vi[-1]), "J", "VI: |E - E0| at the end")
    # Orders of convergence of the trajectory (not the energy) against a tight DOP853 run.
    oc = st["order_check"]
    ref = solve_ivp(
        lambda _t, x: np.concatenate([x[2:], forward_dynamics(model, x[:2], x[2:], np.zeros(2))]),
        (0.0, oc["t_end"]),
        x0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    ).y[:2, -1]
    ev, er = [], []
    for n in oc["steps"]:
        hh = oc["t_end"] / n
        ev.append(float(np.max(np.abs(dm.variational_integrator(model, x0, hh, n).q[-1] - ref))))
        er.append(float(np.max(np.abs(_rk4(model, x0, hh, n)[-1, :2] - ref))))
    ctx.value("vi.order", float(math.log2(ev[-2] / ev[-1])), "1", "VI: observed order of q(t_end)")
    ctx.value(
        "rk4.order", float(math.log2(er[-2] / er[-1])), "1", "RK4: observed order of q(t_end)"
    )
    fig = plots.new_figure(7.0, 4.0)
    plots.plot_energy_error(
        fig.add_subplot(),
        vi.time,
        {"variational (midpoint DEL)": e_vi, "explicit RK4": e_rk},
        period=period,
    )
    fig.suptitle(f"Unforced swing, same step h = {h:g} s for both integrators", fontsize=10)
    ctx.save_figure(
        fig,
        "energy_vi_vs_rk4",
        "Energy error of the variational integrator (bounded, oscillating) and of explicit RK4 "
        "(drifting) over many periods of the unforced swing, same step size.",
    )


def _energy_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    vi_ok = v["vi.max_error_last_half"]["value"] <= 1.2 * v["vi.max_error_first_tenth"]["value"]
    rk_grows = v["rk4.max_error_last_half"]["value"] > v["rk4.max_error_first_tenth"]["value"]
    return (
        f"Over {_val(r, 'duration')} ({fmt(v['periods']['value'])} periods of the slow mode) with "
        f"h = {fmt(r['settings']['h'])} s, the variational integrator's energy error "
        f"{'stays bounded' if vi_ok else 'GROWS'}: at most {_val(r, 'vi.max_error_first_tenth')} "
        f"in the first tenth and {_val(r, 'vi.max_error_last_half')} in the last half. Explicit "
        f"RK4 with the same step {'drifts' if rk_grows else 'does not drift'}: "
        f"{_val(r, 'rk4.max_error_first_tenth')} then {_val(r, 'rk4.max_error_last_half')}, "
        f"ending at {_val(r, 'rk4.final_error')}. Both trajectories converge with observed "
        f"orders {_val(r, 'vi.order')} (variational) and {_val(r, 'rk4.order')} (RK4)."
    )


register_stage(
    Stage(
        "energy",
        "Variational integrator vs explicit RK4: energy over many periods",
        "beyond the paper",
        _energy_settings,
        _energy_run,
        _energy_summary,
    )
)


# -- 5. optimal periodic gaits by cost of transport (Sec. V, Figs. 4-7) --------------------------
#: The two optimizations of the paper's Sec. V: (key, actuation, paper-table prefix, figure
#: numbers); the step-length floor and snapshot spacing come from the paper's table.
_OPTIMAL_GAITS: tuple[tuple[str, str, str, tuple[int, int]], ...] = (
    ("full", "full", "opt_full", (4, 5)),
    ("under", "under", "opt_under", (6, 7)),
)
#: Per gait: intervals (full run, --quick), the swing foot's scuff allowance [m] and the
#: bound on |interval torque| [N m]. Hip-only actuation cannot keep H >= 0 at every node
#: cheaply (a rigid compass must then pass both legs through the vertical together): with
#: H >= 0 its optimum is not mesh-converged, with 1 cm allowed (the mid-stance scuff
#: compass-gait studies ignore) it is (``GaitBounds.scuff_depth``). Hip only as the gait
#: command's default, N = 30 with |u| <= 30 N m: the hip torque then stays on the bound
#: where it would spike and eta is mesh-converged at N = 30 (without the bound it needs
#: N = 60, ten minutes of solving and validation on 2 cores; the shipped optimal-under
#: gait is that one).
_OPTIMAL_GRID: dict[str, tuple[int, int, float, float]] = {
    "full": (24, 12, 0.0, 100.0),
    "under": (30, 20, 0.01, 30.0),
}


def _opt_settings(quick: bool) -> dict[str, Any]:
    from dataclasses import asdict

    from .hybrid_dmoc import GaitBounds, GaitSettings, ValidationTolerances

    bounds = asdict(GaitBounds())
    gaits = {}
    for key, actuation, paper, _ in _OPTIMAL_GAITS:
        gaits[key] = {
            "actuation": actuation,
            "min_step_length": PAPER[f"{paper}.step_length_ratio"].value
            * CompassParameters().leg_length,
            "snapshot_spacing": PAPER[f"{paper}.snapshot_spacing"].value,
            "intervals": _OPTIMAL_GRID[key][1 if quick else 0],
            "scuff_depth": _OPTIMAL_GRID[key][2],
            "torque_limit": _OPTIMAL_GRID[key][3],
        }
    return {
        "params": CompassParameters().to_dict(),
        "formulation": "one-shot",
        "solver": "auto",
        "cost_quadrature": GaitSettings().cost_quadrature,
        "initial_guess": "controlled-symmetries limit cycle (full actuation, 200 intervals)",
        "bounds": {
            k: v
            for k, v in bounds.items()
            if k not in ("min_step_length", "scuff_depth", "torque_limit")
        },
        "gaits": gaits,
        "validation": asdict(ValidationTolerances()),
    }


def _opt_label(key: str) -> str:
    return "fully actuated" if key == "full" else "underactuated (hip only)"


def _optimal_gait_job(
    settings: Any, formulation: str, tolerances: Any, method: str
) -> tuple[Any, float]:
    """One optimal gait of the stage (a job): ``(OptimalGait, cpu)``, the solve from the
    controlled-symmetries guess and its validation; ``cpu`` is the job's CPU time [s]."""
    from .hybrid_dmoc import optimize_gait

    cpu0 = time.process_time()
    r = optimize_gait(settings, formulation=formulation, tolerances=tolerances, method=method)
    return r, time.process_time() - cpu0


def _opt_run(ctx: StageContext) -> None:
    from dataclasses import replace

    from . import plots
    from .cost_of_transport import cost_of_transport
    from .hybrid_dmoc import GaitBounds, GaitSettings, ValidationTolerances

    st = ctx.settings
    params = CompassParameters(**st["params"])
    cs = Gait.load(ctx.upstream_file("controlled_symmetries", "gaits/controlled_symmetries.npz"))
    cs_cot = cost_of_transport(cs.q, cs.u, cs.actuation, cs.params, cs.dq[-1])
    ctx.value(
        "cs.eta", cs_cot.eta, "1", "controlled-symmetries gait: specific cost of transport eta"
    )
    ctx.value("cs.step_length", cs_cot.step_length, "m", "controlled-symmetries step length")
    ctx.setting(
        "solver",
        "one-shot periodic NLP (compass_dmoc.hybrid_dmoc) solved by our SQP (compass_dmoc.sqp, "
        "ProxQP subproblems) with exact sparse derivatives, SciPy trust-constr finishing where "
        "the SQP does not converge (each gait's solver_method says which); validation: guard "
        "check, replay in the hybrid simulation, eta at N and 2N",
    )
    # the two optimizations (each solve and its validation) are independent jobs, one per core
    jobs: list[Job] = []
    for key, _, _, _ in _OPTIMAL_GAITS:
        g = st["gaits"][key]
        settings = GaitSettings(
            actuation=g["actuation"],
            intervals=int(g["intervals"]),
            bounds=GaitBounds(
                min_step_length=g["min_step_length"],
                scuff_depth=g["scuff_depth"],
                torque_limit=g["torque_limit"],
                **st["bounds"],
            ),
            params=params,
            cost_quadrature=st["cost_quadrature"],
        )
        ctx.log(
            f"optimal gait, {_opt_label(key)}: N = {g['intervals']}, step length >= "
            f"{g['min_step_length']} m, scuff allowance {g['scuff_depth']} m, "
            f"|u| <= {g['torque_limit']} N m"
        )
        tolerances = ValidationTolerances(**st["validation"])
        jobs.append((_optimal_gait_job, (settings, st["formulation"], tolerances, st["solver"])))
    workers = min(len(jobs), available_cores())
    ctx.setting("parallel", f"the {len(jobs)} gaits as jobs on {workers} worker process(es)")
    pool = default_executor(max_workers=workers)
    try:
        futures = submit_jobs(pool, jobs)
        results = [job_result(pool, f) for f in futures]
    finally:
        pool.shutdown()
    for (key, _, paper, (fig_traj, fig_snap)), (r, cpu) in zip(
        _OPTIMAL_GAITS, results, strict=True
    ):
        g = st["gaits"][key]
        label = _opt_label(key)
        n = int(g["intervals"])
        v = r.validation
        reasons = list(v.reasons) if v is not None else []
        if r.solver.status != "converged":
            reasons.insert(0, f"solver status {r.solver.status}: {r.solver.message}")
        ctx.log(
            f"{label}: solver {r.solver.status} ({r.solver.iterations} iterations, "
            f"{r.solver.wall_time:.1f} s), eta = {r.eta:.5f}, "
            f"{'VALID' if r.valid else 'NOT validated'}; solve and validation CPU {cpu:.1f} s"
        )
        p = f"{key}."
        ctx.value(p + "solver_status", r.solver.status, "", f"{label}: NLP solver status")
        ctx.value(p + "solver_method", r.solver.method, "", f"{label}: solver that finished")
        ctx.value(p + "iterations", int(r.solver.iterations), "", f"{label}: solver iterations")
        ctx.value(p + "solve_time_s", r.solver.wall_time, "s", f"{label}: solver wall time")
        ctx.value(p + "cpu_time_s", cpu, "s", f"{label}: CPU time of the solve and its validation")
        ctx.value(p + "eta", r.eta, "1", f"{label}: specific cost of transport eta at N")
        ctx.compare(
            p + "eta", f"{paper}.cost_of_transport", f"eta, {st['cost_quadrature']}, N = {n}"
        )
        ctx.value(p + "step_length", r.step_length, "m", f"{label}: step length at heel strike")
        ctx.value(
            p + "step_length_ratio",
            r.step_length / params.leg_length,
            "1",
            f"{label}: step length / leg length",
        )
        ctx.compare(p + "step_length_ratio", f"{paper}.step_length_ratio", "d / l at heel strike")
        ctx.value(p + "step_time", r.step_time, "s", f"{label}: step time T")
        ctx.value(p + "speed", r.speed, "m/s", f"{label}: mean speed d / T")
        ctx.value(
            p + "peak_ankle_torque",
            r.peak_torque["ankle"],
            "N m",
            f"{label}: max |interval-average ankle torque|",
        )
        ctx.value(
            p + "peak_hip_torque",
            r.peak_torque["hip"],
            "N m",
            f"{label}: max |interval-average hip torque|",
        )
        ctx.value(
            p + "u_hip_0", r.hip_torque_start, "N m", f"{label}: hip torque on the first interval"
        )
        if key == "under":
            ctx.compare(p + "u_hip_0", f"{paper}.u_hip_0", "hip torque, first interval average")
        ctx.value(
            p + "impact_loss_lower_bound",
            r.impact_loss_bound,
            "1",
            f"{label}: impact energy loss / (W d), a lower bound of eta for this step",
        )
        ctx.value(p + "positive_work", r.positive_work, "J", f"{label}: positive input work")
        ctx.value(p + "negative_work", r.negative_work, "J", f"{label}: negative input work")
        ctx.value(p + "valid", bool(r.valid), "", f"{label}: passed validate_gait")
        ctx.value(
            p + "validation_reasons",
            "; ".join(reasons) if reasons else "none",
            "",
            f"{label}: why the gait is not validated",
        )
        if v is not None:
            ctx.value(p + "eta_2N", v.eta_2N, "1", f"{label}: eta re-optimized on 2N intervals")
            ctx.value(
                p + "mesh_change", v.mesh_change, "1", f"{label}: |eta(2N) - eta(N)| / eta(N)"
            )
            ctx.value(
                p + "replay_state_error",
                v.replay_state_error,
                "rad, rad/s",
                f"{label}: max |x_sim(T^-) - x_N| of the open-loop replay",
            )
            ctx.value(p + "replay_status", v.replay_status, "", f"{label}: replay status")
            ctx.value(
                p + "eta_replay",
                v.eta_replay,
                "1",
                f"{label}: eta of the replayed torques in continuous time (int |p| dt / W d)",
            )
            ctx.compare(p + "eta_replay", f"{paper}.cost_of_transport", "eta, replayed torques")
        if not r.valid:
            ctx.warn(f"the {label} gait is NOT validated: {'; '.join(reasons)}")
        status = "validated" if r.valid else "NOT validated"
        gait = replace(r.gait, name=f"optimal {key} ({status})")
        ctx.save_gait(gait, f"optimal_{key}")
        fig = plots.comparison_figure(
            [cs, gait],
            f"Controlled symmetries vs the {label} optimal gait (paper Fig. {fig_traj})",
        )
        ctx.save_figure(
            fig,
            f"fig{fig_traj}_optimal_{key}",
            f"Fig. {fig_traj}: trajectories, ankle and hip torques (constant per interval) and "
            f"phase portraits of the controlled-symmetries gait (solid) and the {label} optimal "
            f"gait by cost of transport (dashed, {status}, step length >= "
            f"{g['min_step_length']} m, N = {n}).",
        )
        fig = plots.new_figure(11.0, 3.2)
        plots.snapshot_strip(fig.add_subplot(), gait, steps=2, dt=g["snapshot_spacing"])
        fig.set_size_inches(11.0, 2.6)
        ctx.save_figure(
            fig,
            f"fig{fig_snap}_optimal_{key}_snapshots",
            f"Fig. {fig_snap}: the {label} optimal gait ({status}) to scale over two steps, a "
            f"snapshot every {g['snapshot_spacing']} s as in the paper.",
        )
        ctx.save_animation(gait, f"optimal_{key}", f"The {label} optimal gait ({status}), GIF.")


def _opt_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    parts = [
        "Minimizing the specific cost of transport over one periodic step from the "
        f"controlled-symmetries gait (whose own eta is {_val(r, 'cs.eta')}):"
    ]
    for key, _, _, _ in _OPTIMAL_GAITS:
        label = _opt_label(key)
        e = _cmp(r, f"{key}.eta")
        g = r["settings"]["gaits"][key]
        scuff = (
            f", the swing foot allowed {1000 * g['scuff_depth']:g} mm below the ground at a node"
            if g["scuff_depth"] > 0
            else ", the swing foot at or above the ground at every node"
        )
        above = v[f"{key}.eta"]["value"] >= v[f"{key}.impact_loss_lower_bound"]["value"]
        text = (
            f"the {label} optimum (N = {g['intervals']}{scuff}; solver "
            f"{v[f'{key}.solver_status']['value']}) has eta = "
            f"{_val(r, f'{key}.eta')} against the paper's "
            f"{fmt_paper(e['paper'], e['paper_decimals'])} (relative difference "
            f"{fmt_rel(e['rel_diff'])}), with step length {_val(r, f'{key}.step_length')} in "
            f"{_val(r, f'{key}.step_time')} ({_val(r, f'{key}.speed')}), peak torques "
            f"{_val(r, f'{key}.peak_ankle_torque')} (ankle) and "
            f"{_val(r, f'{key}.peak_hip_torque')} (hip), hip torque "
            f"{_val(r, f'{key}.u_hip_0')} on the first interval"
        )
        if key == "under":
            h = _cmp(r, "under.u_hip_0")
            text += f" (paper {fmt_paper(h['paper'], h['paper_decimals'])} N m)"
        # The bound is a continuous-time identity (controls supply the impact loss); the
        # discrete energy of the variational integrator is off by O(h^2), so at coarse N the
        # discrete eta may sit slightly below it; the 2N value says whether it is that.
        eta_2n = v.get(f"{key}.eta_2N", {}).get("value")
        lower = v[f"{key}.impact_loss_lower_bound"]["value"]
        bound = (
            "above it"
            if above
            else "slightly below it, a discretization effect "
            + "(the bound holds in continuous time; the variational integrator's energy is "
            + "exact only to O(h^2))"
            + (
                f", and eta at 2N ({_val(r, f'{key}.eta_2N')}) is back above it"
                if isinstance(eta_2n, (int, float)) and eta_2n >= lower
                else ", and eta at 2N is not above it either: to be investigated"
            )
        )
        text += (
            f"; its impact-loss lower bound is {_val(r, f'{key}.impact_loss_lower_bound')}, "
            f"and eta is {bound}. It is "
            + (
                "validated (no early heel strike, the open-loop replay reaches its end state, "
                "eta is mesh-converged)"
                if v[f"{key}.valid"]["value"]
                else f"NOT validated: {v[f'{key}.validation_reasons']['value']}"
            )
            + "."
        )
        parts.append(text)
    return (
        " ".join(parts[:1])
        + " "
        + " ".join(p[0].upper() + p[1:] for p in parts[1:])
        + " A gait that is not validated is reported with its numbers, not counted as a failure "
        "of the run."
    )


register_stage(
    Stage(
        "optimal_gaits",
        "Optimal periodic gaits by specific cost of transport",
        "paper Sec. V, Figs. 4-7",
        _opt_settings,
        _opt_run,
        _opt_summary,
        requires=("controlled_symmetries",),
    )
)


# =================================================================================================
# Beyond the paper: stability, robustness and cost of tracking (paper Sec. VI, open questions)
# =================================================================================================
#: Gaits of the stability stage (the registered names; ``optimal-under`` once it is registered).
_STABILITY_GAITS = ("controlled-symmetries", "passive", "optimal-full", "optimal-under")
#: Controllers of the stability stage (:data:`compass_dmoc.tracking.CONTROLLER_NAMES`).
_STABILITY_CONTROLLERS = ("feedforward", "pd-time", "phase", "lqr-time")
#: The model-error columns of the table, in :data:`compass_dmoc.stability.DEFAULT_MODEL_ERRORS`.
_MODEL_ERROR_KEYS = (
    "mass_leg-10%",
    "mass_leg+10%",
    "mass_hip-10%",
    "mass_hip+10%",
    "leg_length-10%",
    "leg_length+10%",
)


def _stability_settings(quick: bool) -> dict[str, Any]:
    from .gaits import gait_names
    from .stability import WALK_RTOL

    # quick: the first optimal gait only, Floquet multipliers and one tracked step
    gaits = [g for g in _STABILITY_GAITS if g in gait_names()]
    return {
        "gaits": [g for g in gaits if g.startswith("optimal")][:1] if quick else gaits,
        "controllers": [c for c in _STABILITY_CONTROLLERS if not (quick and c == "phase")],
        "generalized_gaits_tracked_with": "full",
        "feed_forward_interpolation": "piecewise-constant for DMOC gaits, spline otherwise",
        "cost_of_tracking_steps": 1 if quick else 20,
        # basin, push and model-error runs per gait (full runs): not for optimal-under, open
        # loop unstable (max |multiplier| 2.7): with them its four analyses cost 108 s of
        # CPU instead of 2.4 s (measured), twice the stage's twelve other analyses together
        # (53 s), for basin radius 0 under three of the four controllers
        "basin_push_model_errors": [] if quick else [g for g in gaits if g != "optimal-under"],
        "bisection_iterations": 6,
        "push_fraction_of_step": 0.5,
        # ODE tolerance of the basin and push walks; the Floquet multipliers and the cost of
        # tracking at the reference 1e-11 (compass_dmoc.stability.WALK_RTOL)
        "walk_rtol": WALK_RTOL,
        # the stability-aware optimization (full runs only: ~1-2 min per bound)
        "tradeoff_start": "controlled-symmetries",
        "tradeoff_rho_max": [] if quick else [0.2, 0.3, 0.4, 0.5],
        "tradeoff_knots": 8,
        "tradeoff_iterations": 40,
        "tradeoff_min_step_length_m": 0.35,
    }


def _stability_run(ctx: StageContext) -> None:
    # two pools: the gait x controller jobs on one, the trade-off's gradient columns on the
    # other, so that the analyses keep the cores busy while the trade-off's serial steps run
    # in this process. The second pool's workers are spawned (forking while the first pool's
    # threads run is unsafe, see default_executor), not forked from a fork server: spawned
    # workers are this process's children, so their CPU time counts in the stage's.
    analyses = default_executor()
    gradients = None
    if ctx.settings["tradeoff_rho_max"]:
        gradients = default_executor(start_method="spawn")
    ctx.setting(
        "parallel",
        f"gait x controller jobs on {available_cores()} worker process(es)"
        + (
            f"; the trade-off's gradient columns on {available_cores()} more"
            if gradients is not None
            else ""
        ),
    )
    try:
        _stability_stage(ctx, analyses, gradients)
    finally:
        analyses.shutdown()
        if gradients is not None:
            gradients.shutdown()


def _stability_analysis(
    name: str, controller: str, settings: Mapping[str, Any]
) -> tuple[Any, Any, Any, Any, float]:
    """One gait x controller of the stability stage (a job): ``(gait, system, controller,
    StabilityReport, cpu)``, or ``(gait, system, None, reason, cpu)`` if the controller does
    not apply; ``cpu`` is the job's CPU time [s]."""
    cpu0 = time.process_time()
    gait, system, ctrl, report = _analysis(name, controller, settings)
    return gait, system, ctrl, report, time.process_time() - cpu0


def _analysis(name: str, controller: str, settings: Mapping[str, Any]) -> tuple[Any, Any, Any, Any]:
    from .gaits import load_gait
    from .stability import analyze
    from .tracking import GaitReferenceError, make_controller, reference_system, with_actuation

    gait = load_gait(name)
    if gait.actuation == "generalized":
        gait = with_actuation(gait, settings["generalized_gaits_tracked_with"])
    system = reference_system(gait)
    try:
        ctrl = make_controller(controller, gait)
    except (GaitReferenceError, ValueError) as exc:
        return gait, system, None, str(exc)
    full = name in settings["basin_push_model_errors"]
    report = analyze(
        system,
        ctrl,
        gait,
        basin=full,
        push=full,
        model_errors=full,
        n_steps=int(settings["cost_of_tracking_steps"]),
        basin_iterations=int(settings["bisection_iterations"]),
        rtol=float(settings["walk_rtol"]),
        executor=InlineExecutor(),
    )
    return gait, system, ctrl, report


def _stability_stage(ctx: StageContext, executor: Executor, gradients: Executor | None) -> None:
    from . import plots
    from .stability import push_recovery_runs
    from .stability_plots import plot_basin_radii, plot_multipliers, plot_push_recovery

    st = ctx.settings
    ctx.setting(
        "method",
        "Floquet multipliers by Newton on the Poincare map (exact Jacobian); basin radius = "
        "smallest bisected post-impact perturbation (theta_s, both signs) that still converges; "
        "max push = smaller of the forward/backward mid-step hip impulses recovered; eta of "
        "the simulated steps (cost_of_tracking_steps; |power| quadrature) on the nominal plant "
        "and with the leg mass, hip mass or leg length off by 10 %; lqr-time gains by the "
        "periodic discrete-time LQR (compass_dmoc.tracking)",
    )
    # every gait x controller is one job on ``executor``; meanwhile the trade-off's chain of
    # searches runs here (its gradients on ``gradients``); the numbers are recorded here, in
    # the stage's order
    pairs = [(name, cname) for name in st["gaits"] for cname in st["controllers"]]
    jobs: list[Job] = [(_stability_analysis, (name, cname, dict(st))) for name, cname in pairs]
    futures = submit_jobs(executor, jobs)
    tradeoff = None
    if st["tradeoff_rho_max"]:
        tradeoff = _tradeoff_searches(st, gradients if gradients is not None else executor, ctx.log)
    rows: list[list[Any]] = []
    multipliers: dict[str, dict[str, Any]] = {}
    basins: dict[str, dict[str, Any]] = {}
    pushed: tuple[Any, Any, Any, str] | None = None
    for (name, cname), future in zip(pairs, futures, strict=True):
        gait, system, ctrl, rep, cpu = job_result(executor, future)
        full = name in st["basin_push_model_errors"]
        multipliers.setdefault(name, {})
        key = f"{name}.{cname}"
        if ctrl is None:
            ctx.value(key + ".applicable", False, "", f"{name} / {cname}: {rep}")
            rows.append([name, gait.actuation, cname, "not applicable"])
            multipliers[name][cname] = np.zeros(0, complex)  # keeps the figure's styles
            continue
        ctx.log(f"{name} / {cname}: done in {rep.elapsed:.1f} s (CPU {cpu:.1f} s)")
        fl = rep.floquet
        label = f"{name} / {cname}"
        ctx.value(key + ".applicable", True, "", f"{label}: controller built")
        ctx.value(key + ".max_abs_multiplier", fl.spectral_radius, "1", f"{label}: rho")
        ctx.value(key + ".stable", bool(fl.stable), "", f"{label}: all |multipliers| < 1")
        ctx.value(
            key + ".moduli",
            [float(abs(z)) for z in fl.multipliers],
            "1",
            f"{label}: |Floquet multipliers|",
        )
        ctx.value(key + ".eta_reference", rep.reference_eta, "1", f"{label}: gait file eta")
        nominal = rep.nominal.eta if rep.nominal is not None else None
        ctx.value(
            key + ".eta_nominal",
            nominal,
            "1",
            f"{label}: eta over the simulated steps from the fixed point",
        )
        if isinstance(rep.gains, dict) and "kp_N_m_per_rad" in rep.gains:
            ctx.value(
                key + ".gains",
                f"kp {rep.gains['kp_N_m_per_rad']}, kd {rep.gains['kd_N_m_s_per_rad']}"
                + (
                    f", kv {rep.gains['kv_N_m_s_per_rad']}"
                    if "kv_N_m_s_per_rad" in rep.gains
                    else ""
                ),
                "N m/rad, N m s/rad",
                f"{label}: gains",
            )
        if "predicted_moduli" in rep.gains:
            ctx.value(
                key + ".gains",
                "mean K over the step "
                + str(np.round(rep.gains["gains_mean_N_m_per_rad"], 1).tolist()),
                "N m/rad, N m s/rad (columns theta_s, theta_ns, dtheta_s, dtheta_ns)",
                f"{label}: time-varying LQR gains (mean over the step)",
            )
        multipliers[name][cname] = fl.multipliers
        eta_err: list[Any] = [None] * len(_MODEL_ERROR_KEYS)
        basin = basin_rate = push = None
        if full and fl.cycle is not None:
            basin, basin_rate = rep.basin_radius, rep.basin_rate_radius
            push = rep.push.max_push if rep.push is not None else None
            ctx.value(key + ".basin_radius", basin, "rad", f"{label}: basin radius, theta_s")
            ctx.value(key + ".basin_rate_radius", basin_rate, "rad/s", f"{label}: basin, rates")
            ctx.value(key + ".max_push", push, "N s", f"{label}: recovered hip impulse")
            for i, case in enumerate(rep.model_errors):
                eta_err[i] = case.cost.eta if case.walks else None
                ctx.value(
                    f"{key}.eta_{_MODEL_ERROR_KEYS[i]}",
                    eta_err[i],
                    "1",
                    f"{label}: eta, {_MODEL_ERROR_KEYS[i]} (n/a: did not walk)",
                )
            basins.setdefault(name, {})[cname] = rep.basin
            if (
                rep.push is not None
                and rep.push.forward > 0.0
                and (pushed is None or name.startswith("optimal"))
            ):
                pushed = (system, ctrl, fl.cycle, label)
        rows.append(
            [name, gait.actuation, cname, fl.spectral_radius, basin, basin_rate, push]
            + [rep.reference_eta, nominal]
            + eta_err
        )
    header = [
        "gait",
        "actuation",
        "controller",
        "max |multiplier|",
        "basin radius [rad]",
        "basin, rates [rad/s]",
        "max push [N s]",
        "eta of the gait",
        "eta tracked (nominal)",
    ] + [f"eta, {k}" for k in _MODEL_ERROR_KEYS]
    ctx.table(
        "stability_table",
        "Gait x controller: max |Floquet multiplier|, basin radius, max push, cost of tracking",
        header,
        [row + [None] * (len(header) - len(row)) for row in rows],
    )
    fig = plots.new_figure(4.2 * max(1, len(multipliers)), 5.6)
    for i, (name, mult) in enumerate(multipliers.items(), 1):
        ax = fig.add_subplot(1, len(multipliers), i)
        plot_multipliers(ax, mult)
        ax.set_title(name)
    ctx.save_figure(
        fig,
        "stability_multipliers",
        "Floquet multipliers of each gait under each controller, with the unit circle "
        "(outside: unstable).",
        svg=False,
    )
    if basins:
        fig = plots.new_figure(11.0, 3.6 * len(basins))
        for i, (name, slices) in enumerate(basins.items(), 1):
            ax = fig.add_subplot(len(basins), 1, i)
            plot_basin_radii(ax, slices)
            ax.set_title(f"{name}: basin slices (hatched: search limit)")
        ctx.save_figure(
            fig,
            "stability_basin_slices",
            "Basin slices: the largest post-impact perturbation along each section coordinate "
            "from which each closed loop converges (hatched: search limit).",
            svg=False,
        )
    if pushed is not None:
        system, ctrl, cycle, label = pushed
        top = float(min(ctx.values[f"{label.replace(' / ', '.')}.max_push"]["value"] or 1.0, 40.0))
        impulses = [-0.5 * top, 0.25 * top, 0.5 * top, 0.9 * top, 1.2 * top]
        runs = push_recovery_runs(system, ctrl, cycle, impulses, n_steps=15, executor=executor)
        fig = plots.new_figure(7.0, 4.5)
        ax = fig.add_subplot()
        plot_push_recovery(ax, runs)
        ax.set_title(f"Push recovery, {label}: hip impulse at mid-step")
        ctx.save_figure(
            fig,
            "stability_push_recovery",
            f"Push recovery of {label}: deviation of the post-impact state after a horizontal "
            "hip impulse at mid-step, for impulses up to beyond the largest recovered one.",
            svg=False,
        )
    if tradeoff is not None:
        _stability_tradeoff(ctx, tradeoff)


def _tradeoff_searches(
    settings: Mapping[str, Any], executor: Executor, log: Log | None = None
) -> list[Any]:
    """The stability-aware optimizations of the stage (gradient columns on ``executor``),
    one StableGaitResult per bound, by continuation from the tightest bound up: an optimum
    under a bound is feasible under every looser one, so each search starts from the
    cheapest gait found so far (the curve can only fall as the bound loosens; a local search
    from one fixed start does not ensure it). ``log`` hears of each bound as it finishes."""
    from .gaits import load_gait
    from .stability import stability_aware_gait
    from .tracking import with_actuation

    start = with_actuation(load_gait(settings["tradeoff_start"]), "full")
    found: list[tuple[float, Any]] = []  # (eta, gait) of the feasible optima so far
    out = []
    for rho_max in sorted(settings["tradeoff_rho_max"]):
        initial = min(found, key=lambda item: item[0])[1] if found else start
        t0 = time.perf_counter()
        res = stability_aware_gait(
            initial,
            float(rho_max),
            knots=int(settings["tradeoff_knots"]),
            max_iterations=int(settings["tradeoff_iterations"]),
            min_step_length=float(settings["tradeoff_min_step_length_m"]),
            executor=executor,
        )
        out.append(res)
        (log or _no_log)(
            f"stability-aware optimization, rho <= {rho_max}: {res.status} after "
            f"{res.iterations} iterations, {res.evaluations} limit cycles, "
            f"{time.perf_counter() - t0:.1f} s; eta = {res.eta:.5f}, rho = "
            f"{res.spectral_radius:.4f}"
        )
        if res.gait is not None and np.isfinite(res.eta) and res.status != "infeasible":
            found.append((res.eta, with_actuation(res.gait, "full")))
    return out


def _stability_tradeoff(ctx: StageContext, results: Sequence[Any]) -> None:
    """The eta-vs-rho curve of the stability-aware optimization (open loop, full actuation)
    from the searches of :func:`_tradeoff_searches`."""
    from . import plots
    from .gaits import load_gait
    from .stability import TradeoffPoint, pareto_front
    from .stability_plots import plot_stability_tradeoff
    from .tracking import with_actuation

    st = ctx.settings
    start = with_actuation(load_gait(st["tradeoff_start"]), "full")
    start_rho = ctx.values[f"{st['tradeoff_start']}.feedforward.max_abs_multiplier"]["value"]
    start_eta = ctx.values[f"{st['tradeoff_start']}.feedforward.eta_nominal"]["value"]
    rows: list[list[Any]] = []
    points = [(float(start_rho), float(start_eta))]
    for rho_max, res in zip(sorted(st["tradeoff_rho_max"]), results, strict=True):
        key = f"tradeoff.bound_{len(rows)}"
        ctx.value(key + ".rho_max", float(rho_max), "1", "bound on the open-loop rho")
        ctx.value(key + ".status", res.status, "", "trust-region SLP status")
        ctx.value(key + ".eta", res.eta, "1", "eta of the optimized limit cycle")
        ctx.value(key + ".rho", res.spectral_radius, "1", "its open-loop max |multiplier|")
        ctx.value(key + ".step_length", res.step_length, "m", "its step length")
        ctx.value(key + ".iterations", res.iterations, "", "trust-region iterations")
        ctx.value(key + ".limit_cycles", res.evaluations, "", "limit cycles computed")
        rows.append([rho_max, res.status, res.eta, res.spectral_radius, res.step_length])
        if res.gait is not None and np.isfinite(res.eta) and res.status != "infeasible":
            points.append((res.spectral_radius, res.eta))
    ctx.table(
        "stability_tradeoff",
        f"Stability-aware optimization from the {st['tradeoff_start']} gait (fully actuated, "
        "open loop): min eta subject to max |multiplier| <= rho_max, by continuation from "
        "the tightest bound",
        ["rho_max", "status", "eta", "max |multiplier|", "step length [m]"],
        rows,
    )
    tps = [TradeoffPoint(str(i), start, e, r, "feedforward") for i, (r, e) in enumerate(points)]
    front = [(p.spectral_radius, p.eta) for p in pareto_front(tps)]
    fig = plots.new_figure(6.5, 4.5)
    plot_stability_tradeoff(fig.add_subplot(), points, front)
    ctx.save_figure(
        fig,
        "stability_tradeoff",
        "Stability-aware optimization: cost of transport against the open-loop spectral "
        f"radius, from the {st['tradeoff_start']} gait (the point at the largest rho) with "
        "a bound on rho; the Pareto front is the eta-vs-stability curve.",
        svg=False,
    )


def _stability_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    parts = [
        "The paper leaves open whether its optimal gaits are stable and what tracking them "
        "costs. Each gait was replayed open loop (feedforward; a DMOC gait with its "
        "piecewise-constant interval torques, as DMOC applies them) and tracked by joint PD "
        "(pd-time), a phase-indexed virtual-constraint controller (phase) and a time-varying "
        "LQR (lqr-time, gains by the periodic discrete-time Riccati equation on the lifted "
        "step-to-step map, along the replay's own limit cycle); the table gives the largest "
        "Floquet multiplier modulus, the basin radius, the largest recovered push and the "
        "cost of transport of the simulated walk, on the nominal plant and with one "
        "parameter off by 10 %."
    ]
    for name in r["settings"]["gaits"]:
        if f"{name}.feedforward.max_abs_multiplier" not in v:
            continue
        stable = v[f"{name}.feedforward.stable"]["value"]
        text = (
            f"The {name} gait is {'stable' if stable else 'UNSTABLE'} as it is: its open-loop "
            f"replay has max |multiplier| {_val(r, f'{name}.feedforward.max_abs_multiplier')} "
            f"and walks at eta = {_val(r, f'{name}.feedforward.eta_nominal')} (continuous "
            f"|power|) against {_val(r, f'{name}.feedforward.eta_reference')} for the gait "
            "file"
        )
        if f"{name}.lqr-time.max_abs_multiplier" in v:
            text += (
                f"; the LQR tracker brings max |multiplier| to "
                f"{_val(r, f'{name}.lqr-time.max_abs_multiplier')} at eta = "
                f"{_val(r, f'{name}.lqr-time.eta_nominal')}"
            )
        if f"{name}.pd-time.max_abs_multiplier" in v:
            text += (
                f", joint PD to {_val(r, f'{name}.pd-time.max_abs_multiplier')} at eta = "
                f"{_val(r, f'{name}.pd-time.eta_nominal')}"
            )
        if v.get(f"{name}.phase.applicable", {}).get("value") is False:
            text += (
                "; the phase controller does not apply (the stance angle is not monotone "
                "over the step)"
            )
        parts.append(text + ".")
    if any(k.endswith(".feedforward.eta_nominal") and k.startswith("optimal") for k in v):
        parts.append(
            "A DMOC gait's own eta counts the work of each interval as its torque times the "
            "change of the angles over it; the continuous walk under the same "
            "piecewise-constant torques pays for the instantaneous power, whose sign "
            "changes within an interval cancel in that product but not in the integral of "
            "|power|."
        )
    bounds = sorted(k[: -len(".rho_max")] for k in v if k.endswith(".rho_max"))
    if bounds:
        curve = "; ".join(
            f"rho <= {_val(r, b + '.rho_max')}: eta = {_val(r, b + '.eta')} at rho = "
            f"{_val(r, b + '.rho')} ({v[b + '.status']['value']})"
            for b in bounds
        )
        parts.append(
            f"Stability-aware optimization (beyond the paper; open loop, fully actuated, from "
            f"the {r['settings']['tradeoff_start']} gait, torque profile of "
            f"{r['settings']['tradeoff_knots']} knots): {curve}."
        )
    return " ".join(parts)


register_stage(
    Stage(
        "stability",
        "Beyond the paper: stability, robustness and cost of tracking",
        "paper Sec. VI, open questions",
        _stability_settings,
        _stability_run,
        _stability_summary,
    )
)

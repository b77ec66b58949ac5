r"""``compass-dmoc reproduce``: the paper's experiments end to end, with figures and a report.

A run is a list of registered **stages** (:data:`.stage.STAGES`, extended by
:func:`register_stage`; the paper's in :mod:`.stages`, one module each). Each stage
computes named numbers with units, compares some of them with the paper's (the one table
:data:`~compass_dmoc.paper.PAPER`), writes figures, gait files and GIFs into the output
directory, and is summarized by one paragraph. A run (:func:`run_reproduce`) writes

* ``results.json`` -- every number of the report, with its unit (format
  :data:`RESULTS_FORMAT`);
* ``report.md`` and ``report.html`` -- rendered from ``results.json`` alone by
  :func:`render_report` and :func:`render_html` (the HTML embeds its figures: SVG inline,
  PNG/GIF as base64), so the report never carries a typed-in number;
* ``figures/`` (PNG, and SVG for the paper's figures), ``gaits/`` (NPZ gait files),
  ``animations/`` (GIF).

Cache (:mod:`.cache`): a stage's record and files are kept in
``DIR/.cache/<stage>-<key>/``, the key a SHA-256 of the stage's settings, the keys of the
stages it depends on, and the source code of the package (every ``.py`` file of
:mod:`compass_dmoc`), so a second run with nothing changed copies results instead of
computing them.

Progress (stage names, timings, the SQP's iteration log) goes to stderr.

Adding a stage::

    def settings(quick: bool) -> dict:           # JSON, hashed into the cache key
        return {"intervals": 20 if quick else 60, "actuation": "full"}

    def run(ctx: StageContext) -> None:
        gait = ...                               # compute, from ctx.settings
        ctx.value("cost_of_transport", eta, "1", "specific cost of transport")
        ctx.compare("cost_of_transport", "opt_full.cost_of_transport", "eta, midpoint rule")
        ctx.save_gait(gait, "optimal_full")
        ctx.save_figure(plots.comparison_figure([cs, gait]), "fig4_optimal_full", "Fig. 4: ...")
        ctx.save_animation(gait, "optimal_full", "Fully actuated optimal gait (GIF).")

    def summary(record: Mapping) -> str:         # numbers only from record (fmt, val, cmp)
        return f"... {val(record, 'cost_of_transport')} ..."

    register_stage(Stage("optimal_full", "Optimal gait, fully actuated", "paper Sec. V, "
                         "Figs. 4-5", settings, run, summary, requires=("controlled_symmetries",)))

The paper's values such a stage compares with are in :data:`~compass_dmoc.paper.PAPER`
(``opt_full.*``, ``opt_under.*``); upstream files are found with ``ctx.upstream_file``.
"""

from __future__ import annotations

from . import stages
from .cache import DEPENDENCIES, cache_key, code_hash, dependency_versions
from .report import (
    fmt,
    fmt_paper,
    fmt_rel,
    fmt_time,
    render_html,
    render_report,
    report_blocks,
)
from .runner import (
    RESULTS_FORMAT,
    cpu_seconds,
    paper_table,
    run_reproduce,
    run_stage,
    write_outputs,
)
from .stage import Stage, StageContext, register_stage, registered_stages, stage_by_name

__all__ = [
    "DEPENDENCIES",
    "RESULTS_FORMAT",
    "Stage",
    "StageContext",
    "cache_key",
    "code_hash",
    "cpu_seconds",
    "dependency_versions",
    "fmt",
    "fmt_paper",
    "fmt_rel",
    "fmt_time",
    "paper_table",
    "register_stage",
    "registered_stages",
    "render_html",
    "render_report",
    "report_blocks",
    "run_reproduce",
    "run_stage",
    "stage_by_name",
    "stages",
    "write_outputs",
]

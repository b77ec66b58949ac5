"""The report: results as text (:func:`fmt` and its kin, the only place numbers become
text), the report's blocks (:func:`report_blocks`) and their Markdown
(:func:`render_report`) and self-contained HTML (:func:`render_html`) renderings, pure
functions of ``results.json``; :func:`val` and :func:`cmp` read a stage's record for its
summary paragraph.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .stage import stage_by_name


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


# -- reading a stage's record for its summary paragraph ------------------------------------------
def val(record: Mapping[str, Any], name: str) -> str:
    """Value ``name`` of a stage's record as text with its unit (none for ``"1"``)."""
    v = record["values"][name]
    unit = "" if v["unit"] == "1" else v["unit"]
    return f"{fmt(v['value'])} {unit}".strip()


def cmp(record: Mapping[str, Any], value: str) -> Mapping[str, Any]:
    """The comparison row of value ``value`` in a stage's record (``KeyError`` if none)."""
    for c in record["comparisons"]:
        if c["value"] == value:
            return c
    raise KeyError(value)

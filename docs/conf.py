"""Sphinx configuration of the compass_dmoc documentation (``make docs``)."""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "ros2_node")]

project = "compass_dmoc"
author = "the compass_dmoc authors"
copyright = "the compass_dmoc authors, BSD-3-Clause"  # noqa: A001 (Sphinx's name)
release = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
# NumPy-style docstrings ("Parameters\n----------"), as the style guide asks.
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
# numpy.typing.ArrayLike stays one name instead of its expanded union.
autodoc_type_aliases = {"ArrayLike": "ArrayLike", "Array": "Array"}
# Type hints name numpy / third-party aliases Sphinx cannot resolve; they stay plain text.
nitpicky = False

exclude_patterns = ["_build", "*.png"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_theme_options = {"description": "DMOC for the compass-gait biped", "fixed_sidebar": True}


# The docstrings write absolute values and norms as |x| and ||u||, readable in help() and
# beside the paper; in reStructuredText |x| would be a substitution. Outside inline
# literals and literal blocks, the pipes of a docstring are escaped: they stay text.
def _escape_outside_roles(text: str) -> str:
    # Inside `...` (roles such as :math:`|x|`, references) a pipe is no markup: kept.
    pieces = text.split("`")
    return "`".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(pieces))


def _literal_pipes(
    app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    block_indent: int | None = None  # indentation of the line that opened a literal block
    in_literal = False  # inside ``...``, which may span lines
    for i, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if block_indent is not None and line.strip() and indent <= block_indent:
            block_indent = None
        if block_indent is not None:
            continue
        parts = line.split("``")
        for k in range(len(parts)):
            if not in_literal:
                parts[k] = _escape_outside_roles(parts[k])
            if k < len(parts) - 1:
                in_literal = not in_literal
        lines[i] = "``".join(parts)
        if line.rstrip().endswith("::"):
            block_indent = indent


# The project's NumPy sections put shape, units and meaning after the colon
# (``q : (N+1, 2) rad, nodal path``), a description rather than a type: moved to the
# description line before napoleon reads the section, so no prose is parsed as a type.
_SECTIONS = {"Parameters", "Other Parameters", "Attributes", "Returns", "Yields"}
_ENTRY = re.compile(r"^(\s*)([^\s:][^:]*?) : (.+)$")


def _descriptions_after_names(
    app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    out: list[str] = []
    section_indent: int | None = None
    for i, line in enumerate(lines):
        following = lines[i + 1] if i + 1 < len(lines) else ""
        if following.strip() and set(following.strip()) == {"-"}:
            section_indent = len(line) - len(line.lstrip()) if line.strip() in _SECTIONS else None
        entry = _ENTRY.match(line) if section_indent is not None else None
        if entry and len(entry[1]) == section_indent:
            out += [entry[1] + entry[2], entry[1] + "    " + entry[3]]
        else:
            out.append(line)
    lines[:] = out


# Sphinx 9 prints an alias inside a union as TypeAliasForwardRef('ArrayLike'): the name.
_FORWARD_REF = re.compile(r"TypeAliasForwardRef\('([\w.]+)'\)")


def _alias_names(
    app: Any,
    what: str,
    name: str,
    obj: Any,
    options: Any,
    signature: str | None,
    return_annotation: str | None,
) -> tuple[str | None, str | None]:
    def clean(text: str | None) -> str | None:
        return None if text is None else _FORWARD_REF.sub(r"\1", text)

    return clean(signature), clean(return_annotation)


def setup(app: Any) -> None:
    app.connect("autodoc-process-signature", _alias_names)
    app.connect("autodoc-process-docstring", _descriptions_after_names, priority=400)
    app.connect("autodoc-process-docstring", _literal_pipes, priority=600)

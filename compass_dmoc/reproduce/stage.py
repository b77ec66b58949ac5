"""A reproduction stage: its description (:class:`Stage`), the registry of stages in run
order (:data:`STAGES`) and the context a stage's ``run`` records its results through
(:class:`StageContext`: named values with units, comparisons with
:data:`~compass_dmoc.paper.PAPER`, tables, figures, gait files, animations).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..gait_file import Gait
from ..paper import PAPER
from ..plots.biped import animate_gait
from ..plots.figure import save_figure

Log = Callable[[str], None]


def no_log(message: str) -> None:
    """A log that drops ``message``."""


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


def registered_stages() -> list[Stage]:
    """:data:`STAGES`, the registered stages in run order (read at each call, so that a
    replaced registry is the one used)."""
    return STAGES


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

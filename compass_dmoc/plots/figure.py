"""Figures on the Agg canvas (:func:`new_figure`, never ``pyplot``), saved atomically
(:func:`save_figure`), and the colors, line styles and labels every plot shares.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io import atomic_write_bytes

#: One color per leg role (stance, swing) and per physical leg in the drawings.
ANGLE_COLORS = ("#1f77b4", "#d62728")
#: Line styles that tell overlaid gaits apart (the first gait solid).
GAIT_STYLES = ("-", "--", ":", "-.")
ANGLE_LABELS = (r"$\theta_s$", r"$\theta_{ns}$")
RATE_LABELS = (r"$\dot\theta_s$", r"$\dot\theta_{ns}$")
LEG_COLORS = ("#1f77b4", "#ff7f0e")


def gait_style(i: int) -> str:
    """The line style of the ``i``-th overlaid gait (:data:`GAIT_STYLES`, cycled)."""
    return GAIT_STYLES[i % len(GAIT_STYLES)]


def new_figure(width: float = 6.4, height: float = 4.0) -> Figure:
    """A figure on the Agg canvas (no pyplot state), size in inches."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(
    fig: Figure,
    stem: str | os.PathLike[str],
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 150,
) -> list[Path]:
    """Write ``fig`` to ``stem.<fmt>`` for each format, atomically; returns the paths.

    Metadata that changes from run to run (creation dates) is left out, so that equal
    figures give equal files.
    """
    paths: list[Path] = []
    stem_path = Path(stem)
    for fmt in formats:
        buf = io.BytesIO()
        metadata: dict[str, Any] = {"Date": None} if fmt in ("svg", "pdf") else {}
        with matplotlib.rc_context({"svg.hashsalt": "compass_dmoc"}):
            fig.savefig(buf, format=fmt, dpi=dpi, metadata=metadata)
        paths.append(atomic_write_bytes(stem_path.with_suffix(f".{fmt}"), buf.getvalue()))
    return paths

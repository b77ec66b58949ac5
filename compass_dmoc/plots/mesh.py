r"""Beyond the paper: mesh convergence of the DMOC optimum (observed order, Richardson
limit) and the energy error of an integrator over time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import NullFormatter
from numpy.typing import ArrayLike

from .figure import gait_style


def observed_order(intervals: ArrayLike, cost: ArrayLike) -> float:
    """Observed order ``p`` from the three finest meshes (``|J_N - J_inf| ~ N^-p``).

    With ``N_1 < N_2 < N_3`` in a constant ratio ``r``:
    ``p = log(|J_1 - J_2| / |J_2 - J_3|) / log r``. Returns nan if fewer than three meshes
    or if the differences vanish.
    """
    n = np.asarray(intervals, dtype=float)
    j = np.asarray(cost, dtype=float)
    if n.size < 3:
        return float("nan")
    order = np.argsort(n)
    n, j = n[order][-3:], j[order][-3:]
    d1, d2 = abs(j[0] - j[1]), abs(j[1] - j[2])
    if d1 == 0.0 or d2 == 0.0:
        return float("nan")
    r = np.sqrt((n[1] / n[0]) * (n[2] / n[1]))
    return float(np.log(d1 / d2) / np.log(r))


def richardson_limit(intervals: ArrayLike, cost: ArrayLike, order: float | None = None) -> float:
    """``J_inf = J_n + (J_n - J_{n-1}) / (r^p - 1)`` from the two finest meshes (ratio ``r``).

    ``p`` is ``order`` or :func:`observed_order`; without a finite ``p`` the finest value.
    """
    n = np.asarray(intervals, dtype=float)
    j = np.asarray(cost, dtype=float)
    srt = np.argsort(n)
    n, j = n[srt], j[srt]
    p = observed_order(n, j) if order is None else float(order)
    if n.size < 2 or not np.isfinite(p) or p <= 0:
        return float(j[-1])
    r = n[-1] / n[-2]
    return float(j[-1] + (j[-1] - j[-2]) / (r**p - 1.0))


def plot_mesh_cost(
    ax: Axes,
    intervals: ArrayLike,
    cost: ArrayLike,
    label: str,
    unit: str,
    paper: float | None = None,
) -> Line2D:
    """The optimal cost ``J_N`` [unit] against ``N`` (log x), its Richardson limit and,
    if given, the paper's value as horizontal lines."""
    n = np.asarray(intervals, dtype=float)
    j = np.asarray(cost, dtype=float)
    (line,) = ax.semilogx(n, j, "o-", label=label)
    j_inf = richardson_limit(n, j)
    ax.axhline(
        j_inf, color="k", ls="--", lw=0.8, label=rf"Richardson limit $J_\infty$ = {j_inf:.5g}"
    )
    if paper is not None:
        ax.axhline(paper, color="tab:red", ls=":", lw=1.2, label=f"paper: {paper:g}")
    ax.set_xticks(n, [f"{int(v)}" for v in n])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("number of intervals N")
    ax.set_ylabel(f"optimal cost [{unit}]")
    ax.legend(fontsize=7, loc="best")
    return line


def plot_mesh_convergence(
    ax: Axes,
    intervals: ArrayLike,
    costs: Mapping[str, ArrayLike],
) -> list[Line2D]:
    r"""Mesh convergence on log-log axes: ``|J_N - J_\infty| / |J_\infty|`` against ``N``.

    ``costs`` maps a label to the optimum's cost at each ``N`` (any units: the error is
    relative). ``J_\infty`` is the Richardson extrapolation of the two finest meshes with the
    observed order ``p`` of the three finest (:func:`observed_order`), shown in the legend
    with a reference slope ``N^{-p}`` through the coarsest point. With only three meshes the
    finest two lie on that slope by construction; the coarser ones are the check.
    """
    n = np.asarray(intervals, dtype=float)
    srt = np.argsort(n)
    n = n[srt]
    lines: list[Line2D] = []
    for i, (label, cost) in enumerate(costs.items()):
        j = np.asarray(cost, dtype=float)[srt]
        p = observed_order(n, j)
        j_inf = richardson_limit(n, j, p)
        err = np.abs(j - j_inf) / max(abs(j_inf), 1e-300)
        mask = err > 0
        (ln,) = ax.loglog(
            n[mask], err[mask], "o" + gait_style(i), label=f"{label}: observed order p = {p:.2f}"
        )
        lines.append(ln)
        if np.isfinite(p) and mask.any():
            k = int(np.flatnonzero(mask)[0])
            ax.loglog(
                n,
                err[k] * (n / n[k]) ** (-p),
                color=ln.get_color(),
                lw=0.7,
                alpha=0.6,
                label=rf"slope $N^{{-{p:.2f}}}$",
            )
    ax.set_xticks(n, [f"{int(v)}" for v in n])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("number of intervals N")
    ax.set_ylabel(r"relative error $|J_N - J_\infty| / |J_\infty|$ [1]")
    ax.legend(fontsize=7, loc="best")
    return lines


def plot_energy_error(
    ax: Axes,
    time: ArrayLike,
    energy: Mapping[str, ArrayLike],
    period: float | None = None,
) -> list[Line2D]:
    r"""Energy error ``|E(t) - E(0)|`` [J] of unforced integrations on a log axis.

    ``energy`` maps an integrator's name (legend) to its energy history ``E(t_k)`` [J] on
    ``time`` [s] (one grid for all). The raw error is drawn thin; with ``period`` [s] its
    maximum over each period is drawn bold (the envelope that shows boundedness or drift)
    and a top axis counts periods.
    """
    t = np.asarray(time, dtype=float)
    lines: list[Line2D] = []
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    for i, (name, e) in enumerate(energy.items()):
        ea = np.asarray(e, dtype=float)
        err = np.maximum(np.abs(ea - ea[0]), 1e-16)
        (raw,) = ax.semilogy(t[1:], err[1:], lw=0.4, alpha=0.35, color=f"C{i}")
        if period:
            b = max(1, int(round(period / dt)))
            m = (err.size // b) * b
            env = err[:m].reshape(-1, b).max(axis=1)
            tc = t[:m].reshape(-1, b).mean(axis=1)
            (ln,) = ax.semilogy(
                tc, env, gait_style(i), color=f"C{i}", lw=1.8, label=f"{name}: max per period"
            )
        else:
            raw.set_label(name)
            ln = raw
        lines.append(ln)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(r"energy error $|E(t) - E(0)|$ [J]")
    if period:
        per = float(period)

        def to_periods(x: Any) -> Any:
            return np.asarray(x, dtype=float) / per

        def to_seconds(x: Any) -> Any:
            return np.asarray(x, dtype=float) * per

        sec = ax.secondary_xaxis("top", functions=(to_periods, to_seconds))
        sec.set_xlabel("slow-mode periods")
    ax.legend(fontsize=7, loc="best")
    return lines

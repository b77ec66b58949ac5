"""Figures of :mod:`compass_dmoc.analysis`: multipliers, basin slices, push recovery.

Each function draws into a given :class:`~matplotlib.axes.Axes` and returns it; figures
are made with :func:`compass_dmoc.plots.new_figure` (Agg canvas, no pyplot state) and
written with :func:`compass_dmoc.plots.save_figure`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from numpy.typing import ArrayLike

from ..analysis.basins import BasinGrid, BasinSlice
from ..analysis.floquet import ConvergenceRun

__all__ = [
    "plot_basin_grid",
    "plot_basin_radii",
    "plot_multipliers",
    "plot_push_recovery",
    "plot_stability_tradeoff",
]

_UNITS = {"theta_s": "rad", "dtheta_s": "rad/s", "dtheta_ns": "rad/s", "theta_ns": "rad"}
_LABELS = {
    "theta_s": r"$\Delta\theta_s$",
    "dtheta_s": r"$\Delta\dot\theta_s$",
    "dtheta_ns": r"$\Delta\dot\theta_{ns}$",
    "theta_ns": r"$\Delta\theta_{ns}$",
}


def plot_multipliers(ax: Axes, multipliers: Mapping[str, ArrayLike]) -> Axes:
    """Floquet multipliers of each labelled closed loop in the complex plane, with the unit
    circle (the stability boundary). The i-th entry always gets marker and colour ``i``
    (an empty entry is skipped but keeps its style slot, so panels stay consistent); the
    legend sits below the axes, off the multipliers."""
    phi = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(phi), np.sin(phi), color="0.5", lw=1.0, label="unit circle |λ| = 1")
    markers = "osD^vP*X"
    lim = 1.1
    for i, (label, mult) in enumerate(multipliers.items()):
        z = np.asarray(mult, dtype=complex)
        if z.size == 0:
            continue
        rho = float(np.max(np.abs(z)))
        lim = max(lim, 1.1 * rho)
        ax.scatter(
            z.real,
            z.imag,
            marker=markers[i % len(markers)],
            color=f"C{i % 10}",
            s=40,
            label=f"{label} (ρ = {rho:.3f})",
        )
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="0.85", lw=0.8, zorder=0)
    ax.axvline(0.0, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("Re λ (1)")
    ax.set_ylabel("Im λ (1)")
    ax.set_title("Floquet multipliers of the closed-loop Poincaré map")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    return ax


def plot_basin_radii(ax: Axes, slices: Mapping[str, Sequence[BasinSlice]]) -> Axes:
    """Basin radius along each signed section direction, one bar group per closed loop.

    Hatched bars reached the search limit (the radius is a lower bound).
    """
    labels = list(slices)
    if not labels:
        return ax
    dirs = [(s.coordinate, s.sign) for s in slices[labels[0]]]
    width = 0.8 / max(1, len(labels))
    xs = np.arange(len(dirs))
    for i, label in enumerate(labels):
        vals = {(s.coordinate, s.sign): s for s in slices[label]}
        heights = [vals[d].radius if d in vals else np.nan for d in dirs]
        bars = ax.bar(xs + i * width, heights, width, label=label)
        for bar, d in zip(bars, dirs, strict=True):
            if d in vals and vals[d].at_limit:
                bar.set_hatch("//")
    ax.set_xticks(
        xs + 0.4 - width / 2,
        [f"{'+' if s > 0 else '−'}{_LABELS.get(c, c)}\n[{_UNITS.get(c, '')}]" for c, s in dirs],
    )
    ax.set_xlabel("direction of the post-impact perturbation [unit]")
    ax.set_ylabel("largest converging perturbation (rad or rad/s)")
    ax.set_title("Basin slices along the section coordinates (hatched: search limit)")
    ax.legend(fontsize="small")
    return ax


def plot_basin_grid(ax: Axes, grid: BasinGrid, x_star: ArrayLike | None = None) -> Axes:
    """Converging (filled) and failing (empty) perturbations on a 2-D slice of the section."""
    a, b = grid.coordinates
    aa, bb = np.meshgrid(grid.offsets_a, grid.offsets_b)
    ok = grid.converged
    ax.scatter(aa[ok], bb[ok], marker="o", color="tab:green", s=25, label="converges")
    ax.scatter(
        aa[~ok], bb[~ok], marker="x", color="tab:red", s=25, label="falls / does not converge"
    )
    ax.scatter([0.0], [0.0], marker="*", color="k", s=90, label="fixed point x*")
    ax.set_xlabel(f"{_LABELS.get(a, a)} ({_UNITS.get(a, '')})")
    ax.set_ylabel(f"{_LABELS.get(b, b)} ({_UNITS.get(b, '')})")
    ax.set_title("Basin slice: perturbation of the post-impact state")
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return ax


def plot_push_recovery(ax: Axes, runs: Mapping[float, ConvergenceRun]) -> Axes:
    """Deviation ``||x_k - x*||`` of the post-impact states after a hip push, per impulse."""
    for p, run in sorted(runs.items()):
        d = np.maximum(np.asarray(run.deviations, dtype=float), 1e-16)
        k = np.arange(d.size)
        style = "-" if run.converged else "--"
        line = ax.semilogy(k, d, style, marker="o", ms=3, label=f"P = {p:+.3g} N s")[0]
        if not run.converged:
            ax.plot(k[-1], d[-1], "x", color=line.get_color(), ms=9)
    ax.axhline(1e-6, color="0.5", lw=0.8, ls=":", label="convergence tolerance 1e-6")
    ax.set_xlabel("step after the push (1)")
    ax.set_ylabel("post-impact deviation ||x_k − x*||∞ (rad, rad/s)")
    ax.set_title("Push recovery: horizontal hip impulse at mid-step (dashed/x: failed)")
    ax.legend(fontsize="small", ncol=2)
    return ax


def plot_stability_tradeoff(
    ax: Axes, points: Sequence[tuple[float, float]], front: Sequence[tuple[float, float]] = ()
) -> Axes:
    """Cost of transport against the spectral radius: every computed gait ``(rho, eta)``
    and, if given, the Pareto front (the eta-vs-stability curve)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    ax.scatter(pts[:, 0], pts[:, 1], color="tab:blue", s=25, label="optimized gaits")
    if len(front):
        fr = np.asarray(sorted(front), dtype=float).reshape(-1, 2)
        ax.step(fr[:, 0], fr[:, 1], where="post", color="tab:red", label="Pareto front")
    ax.axvline(1.0, color="0.5", ls=":", label="stability limit ρ = 1")
    ax.set_xlabel("spectral radius ρ of the open-loop Poincaré map (1)")
    ax.set_ylabel("specific cost of transport η (1)")
    ax.set_title("Stability-aware optimization: η against ρ (fully actuated)")
    ax.legend(fontsize="small")
    return ax

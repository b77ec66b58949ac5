"""Sweeps of optimal gaits: :func:`plot_eta_sweep`, eta against the step-length floor
(:func:`compass_dmoc.design.multistart.sweep_step_length`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..design.multistart import SweepPoint


def plot_eta_sweep(ax: Any, sweeps: Mapping[str, Sequence[SweepPoint | Mapping[str, Any]]]) -> Any:
    """eta against the step-length floor, per actuation: the lowest converged optimum's
    discrete eta (filled marker: validated, open: not), the continuous-time eta of its
    replayed torques (dotted), and its impact-loss lower bound (dashed); T / speed annotated.

    The points are :class:`SweepPoint` or their :meth:`SweepPoint.to_dict` (a sweep's JSON
    file, reloaded)."""
    for label, pts in sweeps.items():
        rows = [p.to_dict() if isinstance(p, SweepPoint) else dict(p) for p in pts]
        found = [(r["min_step_length_m"], r["lowest_converged"]) for r in rows]
        d = [x for x, o in found if o]
        opt = [o for _, o in found if o]
        eta = [o["eta"] for o in opt]
        (line,) = ax.plot(d, eta, "-", label=f"{label}: discrete eta (DMOC optimum)")
        c = line.get_color()
        for x, o in zip(d, opt, strict=True):
            ax.plot([x], [o["eta"]], "o", color=c, mfc=c if o["valid"] else "none")
            ax.annotate(f"T={o['step_time_s']:.2f}s\nv={o['speed_mps']:.2f}m/s", (x, o["eta"]),
                        fontsize=6, textcoords="offset points", xytext=(2, 4))  # fmt: skip
        rep = [o.get("eta_replay", math.nan) for o in opt]
        ax.plot(d, rep, "s:", color=c, ms=3, label=f"{label}: eta of the replayed torques")
        lb = [o["impact_loss_lower_bound"] for o in opt]
        ax.plot(d, lb, "--", color=c, label=f"{label}: impact-loss bound")
    ax.set_xlabel("step-length bound d_min [m]")
    ax.set_ylabel("specific cost of transport eta [1]")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax

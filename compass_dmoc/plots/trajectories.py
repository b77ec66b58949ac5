r"""The hybrid flow in the (H, dH/dt) plane (paper Fig. 2) and trajectories, inputs and
phase portraits of gaits side by side (Figs. 3, 4, 6).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike, NDArray

from ..conventions import Actuation, input_map
from ..gait_file import Gait
from .figure import ANGLE_COLORS, ANGLE_LABELS, gait_style, new_figure

Array = NDArray[Any]


def swing_foot_height(x: ArrayLike, leg_length: float) -> tuple[Array, Array]:
    r"""``H = l(cos theta_s - cos theta_ns)`` [m] and its rate ``dH/dt`` [m/s].

    ``dH/dt = l(-sin(theta_s) dtheta_s + sin(theta_ns) dtheta_ns)``; ``x`` is ``(..., 4)``
    ``(theta_s, theta_ns, dtheta_s, dtheta_ns)``.
    """
    s = np.asarray(x, dtype=float)
    if s.shape[-1:] != (4,):
        raise ValueError(f"states must have a last axis of size 4, got shape {s.shape}")
    h = leg_length * (np.cos(s[..., 0]) - np.cos(s[..., 1]))
    dh = leg_length * (-np.sin(s[..., 0]) * s[..., 2] + np.sin(s[..., 1]) * s[..., 3])
    return h, dh


def plot_hybrid_flow(
    ax: Axes,
    x: ArrayLike,
    leg_length: float,
    label: str = "integral curve c(t)",
    marker_every: int | None = None,
) -> Line2D:
    r"""The flow over one hybrid interval in the ``(H, dH/dt)`` plane (the paper's Fig. 2).

    ``H`` is the paper's flat-ground unilateral constraint ``l(cos theta_s - cos theta_ns)``.

    The domain ``D = {H >= 0}`` is shaded, its boundary ``H^{-1}(0)`` is the vertical line
    ``H = 0``, and the guard ``G = {H = 0, dH/dt < 0}`` (heel strike) is the bold lower half
    of that line. The curve is drawn dotted with markers at the simulation's samples
    (``marker_every`` thins them), starting at the post-impact state (circle) and ending on
    the guard at the pre-impact state (cross). Near mid-stance a rigid compass's swing foot
    scuffs the ground (``H`` dips to or just below 0 with the legs side by side); that is not
    an impact and is annotated.

    Parameters
    ----------
    x : (n, 4) states along the interval, ``(theta_s, theta_ns, dtheta_s, dtheta_ns)``
    leg_length : m
    """
    h, dh = swing_foot_height(x, leg_length)
    n = h.shape[0]
    every = marker_every or max(1, n // 60)
    pad_h = 0.15 * max(float(np.max(np.abs(h))), 1e-3)
    pad_v = 0.15 * max(float(np.max(np.abs(dh))), 1e-3)
    lo_h, hi_h = min(float(h.min()), 0.0) - pad_h, float(h.max()) + pad_h
    lo_v, hi_v = float(dh.min()) - pad_v, float(dh.max()) + pad_v
    ax.axvspan(0.0, hi_h, color="0.93", zorder=0, label=r"domain $D = \{H \geq 0\}$")
    ax.plot([0, 0], [0, hi_v], color="0.3", lw=1.0, label=r"boundary $H^{-1}(0)$")
    ax.plot([0, 0], [lo_v, 0], color="k", lw=4.0, solid_capstyle="butt", label=r"guard $G$")
    (line,) = ax.plot(
        h, dh, ls=":", color=ANGLE_COLORS[0], marker=".", ms=3, markevery=every, label=label
    )
    ax.plot(h[0], dh[0], "o", color="tab:green", ms=7, label="post-impact state (t = 0)")
    ax.plot(h[-1], dh[-1], "X", color="tab:red", ms=8, label="pre-impact state (t = T)")
    # The scuff: an interior minimum of H at or below (numerically) the ground.
    k = int(np.argmin(h[n // 5 : n - n // 5])) + n // 5 if n >= 10 else -1
    if k > 0 and h[k] < 0.02 * (hi_h - lo_h):
        ax.annotate(
            "mid-stance scuff\n(not an impact)",
            xy=(h[k], dh[k]),
            xytext=(0.3 * hi_h, dh[k] - 0.3 * (hi_v - lo_v)),
            arrowprops={"arrowstyle": "->", "color": "0.4"},
            fontsize=8,
        )
    ax.set_xlim(lo_h, hi_h)
    ax.set_ylim(lo_v, hi_v)
    ax.set_xlabel(r"swing-foot height $H = l(\cos\theta_s - \cos\theta_{ns})$ [m]")
    ax.set_ylabel(r"$\dot H$ [m/s]")
    ax.legend(fontsize=7, loc="upper right")
    return line


def plot_trajectories(ax: Axes, gaits: Sequence[Gait]) -> list[Line2D]:
    """``theta_s(t)`` and ``theta_ns(t)`` [rad] of each gait (color: leg, style: gait)."""
    lines: list[Line2D] = []
    for i, g in enumerate(gaits):
        for j in range(2):
            (ln,) = ax.plot(
                g.time,
                g.q[:, j],
                gait_style(i),
                color=ANGLE_COLORS[j],
                label=f"{ANGLE_LABELS[j]} {g.name}",
            )
            lines.append(ln)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("leg angle [rad]")
    ax.set_title("trajectories", fontsize=10)
    ax.legend(fontsize=7)
    return lines


def _inputs_in(gait: Gait, space: str) -> tuple[Array, tuple[str, ...]]:
    """Interval-average inputs (N, k) of ``gait`` in ``space`` and their labels."""
    u = gait.interval_inputs()
    if space == "native":
        if gait.actuation == Actuation.GENERALIZED.value:
            return u, (r"$u_{\theta_s}$", r"$u_{\theta_{ns}}$")
        return u, gait.input_names
    tau = u @ gait.input_map.T  # generalized forces of (theta_s, theta_ns)
    if space == "generalized":
        return tau, (r"$u_{\theta_s}$", r"$u_{\theta_{ns}}$")
    if space == "actuator":
        # tau = A^T (ankle, hip): ankle = tau_s + tau_ns, hip = tau_ns.
        full = np.linalg.solve(input_map(Actuation.FULL), tau.T).T
        return full, ("ankle", "hip")
    raise ValueError(f"space must be 'native', 'generalized' or 'actuator', got {space!r}")


def plot_inputs(ax: Axes, gaits: Sequence[Gait], space: str = "auto") -> list[Any]:
    """Inputs [N m] of each gait as steps (constant = interval average, the gait's rule).

    ``space``: ``"native"`` (each gait's own inputs), ``"generalized"`` (``B u``, the forces
    on ``theta_s`` and ``theta_ns``), ``"actuator"`` (ankle and hip torques), or
    ``"auto"``: native if all gaits share one actuation, else actuator torques.
    """
    if space == "auto":
        space = "native" if len({g.actuation for g in gaits}) == 1 else "actuator"
    if space == "native" and gaits and gaits[0].actuation == Actuation.GENERALIZED.value:
        space_label = "generalized force"
    else:
        space_label = {"actuator": "torque", "generalized": "generalized force"}.get(
            space, "torque"
        )
    artists: list[Any] = []
    for i, g in enumerate(gaits):
        u, names = _inputs_in(g, space)
        for j in range(u.shape[1]):
            if space == "actuator" and g.actuation == Actuation.UNDER.value and j == 0:
                continue  # no ankle torque: nothing to draw
            color = ANGLE_COLORS[j] if u.shape[1] == 2 else ANGLE_COLORS[1]
            artists.append(
                ax.stairs(
                    u[:, j],
                    g.time,
                    ls=gait_style(i),
                    color=color,
                    baseline=None,
                    label=f"{names[j]} {g.name}",
                )
            )
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"{space_label} [N m]")
    ax.set_title("inputs (constant per interval)", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    return artists


def plot_phase_portrait(ax: Axes, gaits: Sequence[Gait], show_impacts: bool = True) -> list[Line2D]:
    """``(theta, dtheta)`` of both legs for each gait [rad, rad/s].

    With ``show_impacts`` a thin grey segment joins the swing leg's pre-impact point to the
    stance leg's post-impact point of the same gait (after the swap the swing leg becomes
    the stance leg), which closes the limit cycle of a periodic gait.
    """
    lines: list[Line2D] = []
    for i, g in enumerate(gaits):
        for j in range(2):
            (ln,) = ax.plot(
                g.q[:, j],
                g.dq[:, j],
                gait_style(i),
                color=ANGLE_COLORS[j],
                label=f"{ANGLE_LABELS[j]} {g.name}",
            )
            lines.append(ln)
            ax.plot(g.q[0, j], g.dq[0, j], "o", color=ANGLE_COLORS[j], ms=4)
        if show_impacts:
            ax.plot(
                [g.q[-1, 1], g.q[0, 0]],
                [g.dq[-1, 1], g.dq[0, 0]],
                color="0.5",
                lw=0.7,
                ls=gait_style(i),
                label="impact" if i == 0 else None,
            )
            ax.plot(
                [g.q[-1, 0], g.q[0, 1]],
                [g.dq[-1, 0], g.dq[0, 1]],
                color="0.5",
                lw=0.7,
                ls=gait_style(i),
            )
    ax.set_xlabel(r"leg angle $\theta$ [rad]")
    ax.set_ylabel(r"angular velocity $\dot\theta$ [rad/s]")
    ax.set_title("phase portrait (o: t = 0)", fontsize=10)
    ax.legend(fontsize=7, loc="center")  # the cycle leaves its middle empty
    return lines


def comparison_figure(
    gaits: Sequence[Gait], title: str | None = None, space: str = "auto"
) -> Figure:
    """Trajectories, inputs and phase portrait of overlaid gaits (Figs. 3, 4, 6)."""
    if not gaits:
        raise ValueError("comparison_figure needs at least one gait")
    fig = new_figure(13.0, 4.8)
    axes = fig.subplots(1, 3)
    plot_trajectories(axes[0], gaits)
    plot_inputs(axes[1], gaits, space=space)
    plot_phase_portrait(axes[2], gaits)
    for ax in axes:  # legends under the panels, where they hide no curve
        handles, labels = ax.get_legend_handles_labels()
        ax.legend(
            handles,
            labels,
            fontsize=7,
            ncols=2,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.16),
            frameon=False,
        )
    if title:
        fig.suptitle(title)
    return fig

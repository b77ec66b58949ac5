r"""Figures of the paper (Figs. 2-7) and of the checks beyond it, drawn with matplotlib.

Every plot function takes the :class:`~matplotlib.axes.Axes` (or, for a multi-panel
figure, the :class:`~matplotlib.figure.Figure`) to draw into and returns what it drew;
nothing here calls ``pyplot`` (figures are created on the Agg canvas by
:func:`new_figure`), so the module is safe on a machine without a display and in tests.

Inputs are :class:`~compass_dmoc.gait_file.Gait` objects, or plain arrays where a gait
does not fit (a dense simulated interval, a mesh study, an energy history).

Geometry of the drawing (:func:`biped_points`): with the stance foot at ``p`` and the
absolute angles of :mod:`compass_dmoc.conventions` (counter-clockwise from the upward
vertical),

.. math::

    p_\mathrm{hip} = p + l(-\sin\theta_s, \cos\theta_s), \qquad
    p_\mathrm{swing} = p_\mathrm{hip} + l(\sin\theta_{ns}, -\cos\theta_{ns}),

the leg masses ``m`` sit at mid-leg and the hip mass ``M`` at the hip. The ground is the
line through the first stance foot with slope ``-tan(slope)`` (positive slope = downhill
toward +x, the walking direction).
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display needed, and never an interactive window

import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.collections import PathCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from .conventions import Actuation, input_map  # noqa: E402
from .gait_file import Gait  # noqa: E402
from .io import atomic_write_bytes  # noqa: E402
from .parameters import CompassParameters  # noqa: E402

Array = NDArray[Any]

__all__ = [
    "BipedArtists",
    "animate_gait",
    "biped_points",
    "comparison_figure",
    "draw_biped",
    "draw_ground",
    "gait_world_states",
    "new_figure",
    "observed_order",
    "plot_energy_error",
    "plot_hybrid_flow",
    "plot_inputs",
    "plot_mesh_convergence",
    "plot_mesh_cost",
    "richardson_limit",
    "plot_phase_portrait",
    "plot_trajectories",
    "save_figure",
    "snapshot_strip",
    "swing_foot_height",
]

#: One color per leg role (stance, swing) and per physical leg in the drawings.
ANGLE_COLORS = ("#1f77b4", "#d62728")
#: Line styles that tell overlaid gaits apart (the first gait solid).
GAIT_STYLES = ("-", "--", ":", "-.")
ANGLE_LABELS = (r"$\theta_s$", r"$\theta_{ns}$")
RATE_LABELS = (r"$\dot\theta_s$", r"$\dot\theta_{ns}$")
LEG_COLORS = ("#1f77b4", "#ff7f0e")


# -- figures and files ------------------------------------------------------------------------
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


# -- hybrid flow (Fig. 2) ------------------------------------------------------------------------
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


# -- trajectories, inputs, phase portraits (Figs. 3, 4, 6) --------------------------------------
def _style(i: int) -> str:
    return GAIT_STYLES[i % len(GAIT_STYLES)]


def plot_trajectories(ax: Axes, gaits: Sequence[Gait]) -> list[Line2D]:
    """``theta_s(t)`` and ``theta_ns(t)`` [rad] of each gait (color: leg, style: gait)."""
    lines: list[Line2D] = []
    for i, g in enumerate(gaits):
        for j in range(2):
            (ln,) = ax.plot(
                g.time,
                g.q[:, j],
                _style(i),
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
                    ls=_style(i),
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
                _style(i),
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
                ls=_style(i),
                label="impact" if i == 0 else None,
            )
            ax.plot(
                [g.q[-1, 0], g.q[0, 1]],
                [g.dq[-1, 0], g.dq[0, 1]],
                color="0.5",
                lw=0.7,
                ls=_style(i),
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


# -- the biped to scale (Figs. 5, 7) -------------------------------------------------------------
def biped_points(
    q: ArrayLike, leg_length: float, stance_foot: ArrayLike = (0.0, 0.0)
) -> dict[str, Array]:
    """World positions [m] of stance foot, hip, swing foot and the two leg masses.

    ``q`` : (..., 2) rad; returns arrays of shape (..., 2) keyed ``stance_foot``, ``hip``,
    ``swing_foot``, ``stance_mass``, ``swing_mass``.
    """
    qq = np.asarray(q, dtype=float)
    p = np.broadcast_to(np.asarray(stance_foot, dtype=float), qq.shape)
    ts, tn = qq[..., 0], qq[..., 1]
    hip = p + leg_length * np.stack([-np.sin(ts), np.cos(ts)], axis=-1)
    swing = hip + leg_length * np.stack([np.sin(tn), -np.cos(tn)], axis=-1)
    return {
        "stance_foot": p.copy(),
        "hip": hip,
        "swing_foot": swing,
        "stance_mass": 0.5 * (p + hip),
        "swing_mass": 0.5 * (hip + swing),
    }


@dataclass
class BipedArtists:
    """What :func:`draw_biped` drew: the two leg segments and the mass dots."""

    stance_leg: Line2D
    swing_leg: Line2D
    masses: PathCollection


def _mass_sizes(params: CompassParameters, scale: float) -> Array:
    # Marker area proportional to mass: stance-leg mass, swing-leg mass, hip mass.
    return scale * np.array([params.mass_leg, params.mass_leg, params.mass_hip])


def draw_biped(
    ax: Axes,
    q: ArrayLike,
    params: CompassParameters | None = None,
    stance_foot: ArrayLike = (0.0, 0.0),
    leg_colors: tuple[str, str] = LEG_COLORS,
    alpha: float = 1.0,
    mass_scale: float = 8.0,
    lw: float = 2.0,
) -> BipedArtists:
    """Draw the compass at configuration ``q`` (rad) to scale, stance foot at ``stance_foot``.

    Legs are segments of length ``l`` in data coordinates; masses are dots with area
    proportional to mass (``mass_scale`` points^2 per kg). The caller keeps the axes'
    aspect equal (:func:`snapshot_strip` and :func:`animate_gait` do).
    ``leg_colors`` = (stance leg, swing leg).
    """
    params = params or CompassParameters()
    pts = biped_points(q, params.leg_length, stance_foot)
    p, hip, sw = pts["stance_foot"], pts["hip"], pts["swing_foot"]
    (stance,) = ax.plot([p[0], hip[0]], [p[1], hip[1]], color=leg_colors[0], lw=lw, alpha=alpha)
    (swing,) = ax.plot([hip[0], sw[0]], [hip[1], sw[1]], color=leg_colors[1], lw=lw, alpha=alpha)
    centers = np.array([pts["stance_mass"], pts["swing_mass"], hip])
    masses = ax.scatter(
        centers[:, 0],
        centers[:, 1],
        s=_mass_sizes(params, mass_scale),
        color="k",
        alpha=alpha,
        zorder=3,
    )
    return BipedArtists(stance, swing, masses)


def draw_ground(ax: Axes, params: CompassParameters, x_range: tuple[float, float]) -> Line2D:
    """The ground through the origin, ``z = -tan(slope) x`` [m], hatched underneath."""
    x = np.array(x_range, dtype=float)
    z = -np.tan(params.slope) * x
    depth = 0.05 * params.leg_length
    ax.fill_between(x, z - depth, z, color="0.85", hatch="///", edgecolor="0.6", lw=0.0)
    (line,) = ax.plot(x, z, color="0.2", lw=1.2)
    return line


def gait_world_states(gait: Gait, times: ArrayLike) -> tuple[Array, Array, Array]:
    """Configuration, stance-foot position and stance-leg identity at world times.

    The gait is one step of a periodic walk: step ``k`` covers ``[k T, (k+1) T]`` and its
    stance foot is where the swing foot of step ``k - 1`` struck, so the feet move forward
    step by step. Returns ``q`` (n, 2) rad, ``foot`` (n, 2) m, and ``leg`` (n,) int: the
    physical leg (0 or 1) that is the stance leg (the legs swap roles at every impact).
    """
    t = np.asarray(times, dtype=float)
    period = gait.step_time
    n_steps = max(1, int(np.ceil(float(t.max()) / period - 1e-9)))
    # t = k T exactly belongs to the end of step k - 1 only at the very end of the walk.
    k = np.clip(np.floor(t / period + 1e-12).astype(int), 0, n_steps - 1)
    local = np.clip(t - k * period, 0.0, period)
    q, _, _ = gait.sample(local)
    end = biped_points(gait.q[-1], gait.params.leg_length)
    step = end["swing_foot"] - end["stance_foot"]  # one step's displacement of the feet [m]
    foot = k[:, None] * step[None, :]
    return q, foot, k % 2


def snapshot_strip(
    ax: Axes,
    gait: Gait,
    n_snapshots: int = 6,
    steps: int = 1,
    spacing: float | None = None,
    dt: float | None = None,
) -> list[BipedArtists]:
    """Snapshots of the biped at evenly spaced times over ``steps`` steps (Figs. 5, 7).

    Drawn to scale (equal aspect, legs of length ``l``) on the ground line. With
    ``spacing = 0`` every snapshot sits at its true position (a chronophotograph); with
    ``spacing > 0`` [m] snapshot ``i`` is shifted right by ``i * spacing`` so that the
    frames do not overlap, as in the paper, while the stance foot still advances by the
    true step length from step to step (the foot marks show where each stance foot is).
    Default spacing: ``l`` minus the mean advance per snapshot. Each snapshot is
    labelled with its time. With ``dt`` [s] the snapshots are ``dt`` apart from ``t = 0``
    (``n_snapshots`` is then ignored).
    """
    if n_snapshots < 1 or steps < 1:
        raise ValueError("n_snapshots and steps must be >= 1")
    if dt is not None and not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    p = gait.params
    l = p.leg_length
    if dt is None:
        times = np.linspace(0.0, steps * gait.step_time, n_snapshots)
    else:  # the paper's way: a fixed time between snapshots (Fig. 5: ~0.18 s)
        times = np.arange(0.0, steps * gait.step_time + 1e-9, dt)
        n_snapshots = times.size
    q, foot, leg = gait_world_states(gait, times)
    step_x = float(biped_points(gait.q[-1], l)["swing_foot"][0])
    advance = step_x * steps / max(n_snapshots - 1, 1)  # mean true advance per snapshot [m]
    if spacing is None:
        spacing = max(0.0, 1.0 * l - advance)
    slope_dir = np.array([np.cos(p.slope), -np.sin(p.slope)])
    artists: list[BipedArtists] = []
    xs: list[float] = []
    for i in range(n_snapshots):
        offset = i * spacing * slope_dir
        colors = LEG_COLORS if leg[i] == 0 else LEG_COLORS[::-1]
        a = draw_biped(ax, q[i], p, stance_foot=foot[i] + offset, leg_colors=(colors[0], colors[1]))
        artists.append(a)
        pts = biped_points(q[i], l, foot[i] + offset)
        xs.extend([pts["stance_foot"][0], pts["swing_foot"][0], pts["hip"][0]])
        ax.plot(*(foot[i] + offset), marker="^", color="0.3", ms=5)
        if spacing > 0:
            ax.text(
                pts["hip"][0],
                pts["hip"][1] + 0.1 * l,
                f"t = {times[i]:.2f} s",
                ha="center",
                fontsize=7,
            )
    lo, hi = min(xs) - 0.2 * l, max(xs) + 0.2 * l
    draw_ground(ax, p, (lo, hi))
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.15 * l - abs(np.tan(p.slope)) * max(abs(lo), abs(hi)), 1.45 * l)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]" + (f" (frames shifted by {spacing:.2f} m each)" if spacing else ""))
    ax.set_ylabel("z [m]")
    ax.legend(
        handles=[
            Line2D([], [], color=LEG_COLORS[0], lw=2, label="leg 1"),
            Line2D([], [], color=LEG_COLORS[1], lw=2, label="leg 2"),
            Line2D([], [], color="0.3", marker="^", ls="", label="stance foot"),
        ],
        fontsize=7,
        loc="upper center",
        ncols=3,
        frameon=False,
    )
    return artists


def animate_gait(
    gait: Gait,
    path: str | os.PathLike[str],
    steps: int = 4,
    frames: int = 100,
    dpi: int = 60,
) -> Path:
    """An animated GIF [real time] of ``steps`` steps of ``gait``, written atomically.

    About ``frames`` frames spread evenly over ``steps * T`` seconds, played in real time
    (the spacing is rounded to whole centiseconds, the GIF's time unit); the
    camera is fixed, the biped walks across it, legs keep their colors through the swaps.
    The static part (axes, ground) is rendered once and only the biped is redrawn per
    frame (blitting), then Pillow writes the GIF: a full redraw per frame is ~10x slower.
    """
    from PIL import Image

    if steps < 1 or frames < 2:
        raise ValueError("animate_gait needs steps >= 1 and frames >= 2")
    p = gait.params
    l = p.leg_length
    total = steps * gait.step_time
    # GIF frame durations are whole centiseconds: choose that spacing, then the frame count,
    # so that the animation plays in real time.
    centis = max(2, int(round(100.0 * total / (frames - 1))))
    times = np.arange(int(np.floor(100.0 * total / centis + 1e-9)) + 1) * (centis / 100.0)
    frames = times.size
    q, foot, leg = gait_world_states(gait, times)
    pts = biped_points(q, l, foot)
    xs = np.concatenate([pts["stance_foot"][:, 0], pts["swing_foot"][:, 0], pts["hip"][:, 0]])
    lo, hi = float(xs.min()) - 0.2 * l, float(xs.max()) + 0.2 * l
    fig = new_figure(max(3.0, 1.6 * (hi - lo) / l), 2.4)
    fig.set_dpi(dpi)
    ax = fig.add_subplot()
    draw_ground(ax, p, (lo, hi))
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.15 * l - abs(np.tan(p.slope)) * max(abs(lo), abs(hi)), 1.25 * l)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(gait.name, fontsize=9)
    biped = draw_biped(ax, q[0], p, stance_foot=foot[0])
    label = ax.text(0.02, 0.85, "", transform=ax.transAxes, fontsize=8)
    moving: list[Any] = [biped.stance_leg, biped.swing_leg, biped.masses, label]
    for artist in moving:
        artist.set_animated(True)
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    canvas.draw()  # lays out and renders everything that does not move
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for i in range(frames):
        b = {k: v[i] for k, v in pts.items()}
        biped.stance_leg.set_data(
            [b["stance_foot"][0], b["hip"][0]], [b["stance_foot"][1], b["hip"][1]]
        )
        biped.swing_leg.set_data(
            [b["hip"][0], b["swing_foot"][0]], [b["hip"][1], b["swing_foot"][1]]
        )
        colors = LEG_COLORS if leg[i] == 0 else LEG_COLORS[::-1]
        biped.stance_leg.set_color(colors[0])
        biped.swing_leg.set_color(colors[1])
        biped.masses.set_offsets(np.array([b["stance_mass"], b["swing_mass"], b["hip"]]))
        label.set_text(f"t = {times[i]:.2f} s")
        canvas.restore_region(background)
        for artist in moving:
            ax.draw_artist(artist)
        rgba = np.asarray(canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[..., :3].copy()).quantize(colors=32))
    buf = io.BytesIO()
    images[0].save(
        buf, format="GIF", save_all=True, append_images=images[1:], duration=10 * centis, loop=0
    )
    return atomic_write_bytes(path, buf.getvalue())


# -- beyond the paper: mesh convergence and integrator energy ------------------------------------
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
            n[mask], err[mask], "o" + _style(i), label=f"{label}: observed order p = {p:.2f}"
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
                tc, env, _style(i), color=f"C{i}", lw=1.8, label=f"{name}: max per period"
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

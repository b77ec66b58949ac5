r"""The biped to scale: its drawing, snapshot strips over steps (paper Figs. 5, 7) and
animated GIFs.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from ..gait_file import Gait
from ..io import atomic_write_bytes
from ..parameters import CompassParameters
from .figure import LEG_COLORS, new_figure

Array = NDArray[Any]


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

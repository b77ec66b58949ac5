"""Figures: files of plausible size, axes labelled with units, the biped drawn to scale."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from compass_dmoc import plots
from compass_dmoc.gait_file import Gait
from compass_dmoc.parameters import CompassParameters

ALPHA = 0.2884


def _gait(name: str = "test gait", n: int = 40, actuation: str = "generalized", **p: float) -> Gait:
    """A smooth step from (+alpha, -alpha) to (-alpha, +alpha); the physics is not needed here."""
    t = np.linspace(0.0, 0.74, n + 1)
    s = t / t[-1]
    q = np.stack([ALPHA - 2 * ALPHA * s, -ALPHA + 2 * ALPHA * (3 * s**2 - 2 * s**3)], axis=1)
    dq = np.gradient(q, t, axis=0)
    nu = 1 if actuation == "under" else 2
    u = np.stack([np.cos(2 * np.pi * s + k) for k in range(nu)], axis=1)
    return Gait(name, t, q, dq, u, actuation, CompassParameters(**p))


def _labelled(ax: Axes) -> None:
    """Both axis labels present and carrying a unit in brackets (counts have none)."""
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        assert label, "unlabelled axis"
        if not label.startswith("number of"):
            assert "[" in label and "]" in label, f"axis label {label!r} lacks a unit"


def _save(fig: Figure, tmp_path: Path, stem: str, min_kb: float = 8.0) -> None:
    paths = plots.save_figure(fig, tmp_path / stem)
    assert [p.suffix for p in paths] == [".png", ".svg"]
    for p in paths:
        size = p.stat().st_size
        assert min_kb * 1024 < size < 3 * 1024 * 1024, f"{p.name}: {size} bytes"
    with Image.open(paths[0]) as im:
        w, h = im.size
    assert w >= 400 and h >= 250


def test_comparison_figure_has_labelled_panels_and_legends(tmp_path: Path) -> None:
    a, b = _gait("controlled symmetries"), _gait("DMOC")
    fig = plots.comparison_figure([a, b], "test")
    axes = fig.get_axes()
    assert len(axes) == 3
    for ax in axes:
        _labelled(ax)
        legend = ax.get_legend()
        assert legend is not None
        texts = [t.get_text() for t in legend.get_texts()]
        # every gait is named in each panel's legend
        assert any("controlled symmetries" in t for t in texts) and any("DMOC" in t for t in texts)
    _save(fig, tmp_path, "cmp", min_kb=30)


def test_inputs_mixed_actuations_are_shown_as_actuator_torques() -> None:
    full, under = _gait("FA", actuation="full"), _gait("UA", actuation="under")
    fig = plots.new_figure()
    ax = fig.add_subplot()
    artists = plots.plot_inputs(ax, [full, under])
    assert len(artists) == 3  # ankle + hip of FA, hip of UA (no ankle torque to draw)
    assert ax.get_ylabel() == "torque [N m]"
    # the drawn steps are the interval averages of the hip torque
    hip_ua = artists[-1].get_data().values
    np.testing.assert_allclose(hip_ua, under.interval_inputs()[:, 0], atol=1e-12)


def test_hybrid_flow_marks_domain_boundary_and_guard(tmp_path: Path) -> None:
    g = _gait()
    x = np.hstack([g.q, g.dq])
    fig = plots.new_figure(5, 4)
    ax = fig.add_subplot()
    line = plots.plot_hybrid_flow(ax, x, g.params.leg_length)
    h, dh = plots.swing_foot_height(x, g.params.leg_length)
    np.testing.assert_allclose(line.get_xdata(), np.cos(g.q[:, 0]) - np.cos(g.q[:, 1]))
    np.testing.assert_allclose(line.get_ydata(), dh)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("guard" in t for t in labels) and any("H^{-1}(0)" in t for t in labels)
    guard = next(ln for ln in ax.get_lines() if ln.get_label() == r"guard $G$")
    assert np.all(np.asarray(guard.get_xdata()) == 0.0) and np.max(guard.get_ydata()) == 0.0
    _labelled(ax)
    _save(fig, tmp_path, "flow")


@pytest.mark.parametrize(
    ("q", "length", "foot"),
    [((0.3, -0.3), 1.0, (0.0, 0.0)), ((-0.1, 0.45), 0.8, (1.5, -0.2)), ((0.0, 0.0), 1.3, (0, 0))],
)
def test_biped_is_drawn_to_scale(q: tuple[float, float], length: float, foot: tuple) -> None:
    params = CompassParameters(leg_length=length)
    fig = plots.new_figure()
    ax = fig.add_subplot()
    art = plots.draw_biped(ax, q, params, stance_foot=foot)
    for leg in (art.stance_leg, art.swing_leg):
        x, z = np.asarray(leg.get_xdata()), np.asarray(leg.get_ydata())
        assert np.hypot(x[1] - x[0], z[1] - z[0]) == pytest.approx(length, rel=1e-12)
    sx, sz = art.stance_leg.get_data()
    assert (sx[0], sz[0]) == pytest.approx(foot)
    # absolute angles, counter-clockwise from the upward vertical
    assert np.arctan2(-(sx[1] - sx[0]), sz[1] - sz[0]) == pytest.approx(q[0])
    wx, wz = art.swing_leg.get_data()
    assert np.arctan2(-(wx[0] - wx[1]), wz[0] - wz[1]) == pytest.approx(q[1])
    # masses: legs at mid-leg, hip at the hip; dot area proportional to mass
    offsets = art.masses.get_offsets()
    np.testing.assert_allclose(offsets[0], [(sx[0] + sx[1]) / 2, (sz[0] + sz[1]) / 2])
    np.testing.assert_allclose(offsets[2], [sx[1], sz[1]])
    sizes = art.masses.get_sizes()
    assert sizes[2] / sizes[0] == pytest.approx(params.mass_hip / params.mass_leg)


def test_walk_moves_the_stance_foot_forward_step_by_step() -> None:
    g = _gait()
    period = g.step_time
    q, foot, leg = plots.gait_world_states(g, [0.0, 0.5 * period, 1.2 * period, 2.5 * period])
    step = plots.biped_points(g.q[-1], g.params.leg_length)["swing_foot"]
    assert step[0] == pytest.approx(2 * np.sin(ALPHA))  # flat ground: the step length
    np.testing.assert_allclose(foot, [[0, 0], [0, 0], step, 2 * step], atol=1e-12)
    assert leg.tolist() == [0, 0, 1, 0]
    # the new stance foot is where the previous swing foot struck
    end = plots.biped_points(g.q[-1], g.params.leg_length, stance_foot=foot[0])["swing_foot"]
    np.testing.assert_allclose(foot[2], end, atol=1e-12)


def test_snapshot_strip_equal_aspect_and_ground(tmp_path: Path) -> None:
    g = _gait(slope=0.05)
    fig = plots.new_figure(10, 3)
    ax = fig.add_subplot()
    arts = plots.snapshot_strip(ax, g, n_snapshots=7, steps=2)
    assert len(arts) == 7
    assert ax.get_aspect() == 1.0
    _labelled(ax)
    # legs remain of length l in every snapshot
    for a in arts:
        x, z = a.swing_leg.get_data()
        assert np.hypot(x[1] - x[0], z[1] - z[0]) == pytest.approx(1.0)
    _save(fig, tmp_path, "strip")
    fig = plots.new_figure(10, 3)
    arts = plots.snapshot_strip(fig.add_subplot(), g, dt=0.18)
    assert len(arts) == 5  # t = 0, 0.18, ..., 0.72 within one 0.74 s step


def test_animation_is_a_small_gif_with_the_requested_frames(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # What keeps the animation cheap is blitting: the figure is rendered in full once and
    # only the biped's artists are drawn per frame. Count the renders, not the seconds.
    full_renders: list[int] = []
    artist_draws: list[int] = []
    real_draw, real_draw_artist = FigureCanvasAgg.draw, Axes.draw_artist

    def counting_draw(self: FigureCanvasAgg) -> None:
        full_renders.append(1)
        real_draw(self)

    def counting_draw_artist(self: Axes, a: Artist) -> None:
        artist_draws.append(1)
        real_draw_artist(self, a)

    monkeypatch.setattr(FigureCanvasAgg, "draw", counting_draw)
    monkeypatch.setattr(Axes, "draw_artist", counting_draw_artist)
    path = plots.animate_gait(_gait(), tmp_path / "walk.gif", steps=3, frames=60)
    monkeypatch.undo()
    size = path.stat().st_size
    assert 10_000 < size < 1_000_000
    with Image.open(path) as im:
        assert im.format == "GIF" and 50 <= im.n_frames <= 70
        # real time: (frames - 1) x frame duration spans the three steps, to one frame
        span = (im.n_frames - 1) * im.info["duration"] / 1000.0
        assert abs(span - 3 * 0.74) <= im.info["duration"] / 1000.0
        # one full render; per frame the two legs, the masses and the time label
        assert len(full_renders) == 1
        assert len(artist_draws) == 4 * im.n_frames


def test_observed_order_and_mesh_figures(tmp_path: Path) -> None:
    n = np.array([25, 50, 100, 200, 400])
    j = 6.49 + 3.0 / n**2
    assert plots.observed_order(n, j) == pytest.approx(2.0, abs=1e-9)
    assert plots.richardson_limit(n, j) == pytest.approx(6.49, abs=1e-12)
    assert np.isnan(plots.observed_order(n[:2], j[:2]))
    fig = plots.new_figure(10, 4)
    ax1, ax2 = fig.subplots(1, 2)
    plots.plot_mesh_cost(ax1, n, j, "J", "N m s", paper=6.5192)
    lines = plots.plot_mesh_convergence(ax2, n, {"J": j, "K": 1.0 + 1.0 / n})
    assert ax2.get_xscale() == "log" and ax2.get_yscale() == "log"
    texts = [t.get_text() for t in ax2.get_legend().get_texts()]
    assert "J: observed order p = 2.00" in texts and "K: observed order p = 1.00" in texts
    assert len(lines) == 2
    for ax in (ax1, ax2):
        _labelled(ax)
    _save(fig, tmp_path, "mesh")


def test_energy_plot_envelope(tmp_path: Path) -> None:
    t = np.linspace(0.0, 100.0, 10_001)
    vi = 300.0 + 1e-4 * np.sin(3.0 * t)
    rk = 300.0 - 1e-6 * t
    fig = plots.new_figure(7, 4)
    ax = fig.add_subplot()
    lines = plots.plot_energy_error(ax, t, {"VI": vi, "RK4": rk}, period=2.0)
    env_rk = np.asarray(lines[1].get_ydata())
    assert np.all(np.diff(env_rk) > 0)  # the drift shows as a rising envelope
    assert np.asarray(lines[0].get_ydata()).max() <= 1e-4 + 1e-12
    _labelled(ax)
    _save(fig, tmp_path, "energy")


def test_plots_never_touch_pyplot(tmp_path: Path) -> None:
    code = (
        "import sys, numpy as np\n"
        "from compass_dmoc import plots\n"
        "fig = plots.new_figure(); ax = fig.add_subplot()\n"
        "plots.draw_biped(ax, np.zeros(2))\n"
        f"plots.save_figure(fig, {str(tmp_path / 'x')!r})\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="last axis of size 4"):
        plots.swing_foot_height(np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueError, match="at least one gait"):
        plots.comparison_figure([])
    fig = plots.new_figure()
    with pytest.raises(ValueError, match="space must be"):
        plots.plot_inputs(fig.add_subplot(), [_gait()], space="joint")

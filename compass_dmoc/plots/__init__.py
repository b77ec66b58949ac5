r"""Figures of the paper (Figs. 2-7) and of the checks beyond it, drawn with matplotlib.

Every plot function takes the :class:`~matplotlib.axes.Axes` (or, for a multi-panel
figure, the :class:`~matplotlib.figure.Figure`) to draw into and returns what it drew;
nothing here calls ``pyplot`` (figures are created on the Agg canvas by
:func:`new_figure`), so the package is safe on a machine without a display and in tests.

Inputs are :class:`~compass_dmoc.gait_file.Gait` objects, or plain arrays where a gait
does not fit (a dense simulated interval, a mesh study, an energy history).

One module per kind of figure: :mod:`.figure` (canvas, saving, shared styles),
:mod:`.trajectories`, :mod:`.biped`, :mod:`.mesh`, :mod:`.stability`, :mod:`.sweeps`.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # no display needed, and never an interactive window

from .biped import (  # noqa: E402
    BipedArtists,
    animate_gait,
    biped_points,
    draw_biped,
    draw_ground,
    gait_world_states,
    snapshot_strip,
)
from .figure import (  # noqa: E402
    new_figure,
    save_figure,
)
from .mesh import (  # noqa: E402
    observed_order,
    plot_energy_error,
    plot_mesh_convergence,
    plot_mesh_cost,
    richardson_limit,
)
from .stability import (  # noqa: E402
    plot_basin_grid,
    plot_basin_radii,
    plot_multipliers,
    plot_push_recovery,
    plot_stability_tradeoff,
)
from .sweeps import plot_eta_sweep  # noqa: E402
from .trajectories import (  # noqa: E402
    comparison_figure,
    plot_hybrid_flow,
    plot_inputs,
    plot_phase_portrait,
    plot_trajectories,
    swing_foot_height,
)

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
    "plot_basin_grid",
    "plot_basin_radii",
    "plot_energy_error",
    "plot_eta_sweep",
    "plot_hybrid_flow",
    "plot_inputs",
    "plot_mesh_convergence",
    "plot_mesh_cost",
    "plot_multipliers",
    "plot_phase_portrait",
    "plot_push_recovery",
    "plot_stability_tradeoff",
    "plot_trajectories",
    "richardson_limit",
    "save_figure",
    "snapshot_strip",
    "swing_foot_height",
]

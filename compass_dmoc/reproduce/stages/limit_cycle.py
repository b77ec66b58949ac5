"""Stage ``controlled_symmetries``: the controlled-symmetries limit cycle of the paper's
Sec. III, Fig. 2 (fixed point of the Poincare map, step time, step cost ``J_d = int
||u||_2 dt`` in continuous time and on the DMOC grid, Floquet multipliers), compared with
the paper's printed values.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ... import plots
from ...control.symmetries import controlled_symmetries_limit_cycle
from ...conventions import STATE_FIELDS
from ...hybrid.simulation import integrate_interval
from ...ocp import effort_integrals
from ...paper import PAPER
from ...parameters import PAPER_GAMMA, CompassParameters
from ..report import cmp, fmt, fmt_paper, fmt_rel, val
from ..stage import Stage, StageContext


def _params_settings() -> dict[str, Any]:
    p = CompassParameters()
    return {"params": p.to_dict(), "gamma": PAPER_GAMMA}


# -- 1. controlled-symmetries limit cycle (Sec. III, Fig. 2) --------------------------------------
def _cs_settings(quick: bool) -> dict[str, Any]:
    return {
        **_params_settings(),
        "controller": "controlled-symmetries",
        "actuation": "generalized",
        "gait_intervals": 100 if quick else 400,
        "limit_cycle": "Newton on the Poincare map (compass_dmoc.hybrid.limit_cycle)",
    }


def _cs_run(ctx: StageContext) -> None:
    st = ctx.settings
    params = CompassParameters(**st["params"])
    ctx.log("finding the controlled-symmetries limit cycle (Newton on the Poincare map)")
    lc = controlled_symmetries_limit_cycle(params, st["gamma"], actuation=st["actuation"])
    d = lc.to_dict()
    for which in ("pre_impact", "post_impact"):
        for i, name in enumerate(STATE_FIELDS):
            unit = "rad" if i < 2 else "rad/s"
            ctx.value(f"{which}.{name}", d[which][name], unit, f"{which.replace('_', '-')} {name}")
            ctx.compare(f"{which}.{name}", f"cs.{which}.{name}", "state entry")
    matching = sum(
        abs(d[w][name] - PAPER[f"cs.{w}.{name}"].value)
        <= 0.5 * 10.0 ** (-PAPER[f"cs.{w}.{name}"].decimals) + 1e-15
        for w in ("pre_impact", "post_impact")
        for name in STATE_FIELDS
    )
    ctx.value("states_compared", 2 * len(STATE_FIELDS), "", "printed state entries compared")
    ctx.value(
        "states_matching_digits", int(matching), "", "state entries that round to the paper's"
    )
    ctx.value("step_time", d["step_time"], "s", "step time T (guard event of the simulation)")
    ctx.compare("step_time", "cs.step_time", "duration of the hybrid interval")
    ctx.value("step_length", d["step_length"], "m", "step length at heel strike")
    ctx.value(
        "int_norm_u",
        d["cost"]["int_norm_u"],
        "N m s",
        "int ||u||_2 dt, integrated with the dynamics (continuous time)",
    )
    ctx.compare("int_norm_u", "cs.int_norm_u", "int ||u||_2 dt, continuous")
    n = int(st["gait_intervals"])
    gait = lc.to_gait(n, name="controlled symmetries")
    jd, jd2 = effort_integrals(gait.u, gait.step_time / n)
    ctx.value(
        "J_d", jd, "N m s", f"discrete cost sum_k h ||(u_k + u_k+1)/2|| on {n} uniform intervals"
    )
    ctx.compare("J_d", "cs.int_norm_u", f"J_d, midpoint rule, N = {n}")
    ctx.value("int_norm_u_squared", d["cost"]["int_norm_u_squared"], "N^2 m^2 s", "int ||u||^2 dt")
    ctx.value("work", d["cost"]["work"], "J", "work of the inputs over the step")
    ctx.value("impact_energy_loss", d["impact_energy_loss"], "J", "kinetic energy lost at impact")
    moduli = sorted((math.hypot(re_, im) for re_, im in d["floquet_multipliers"]), reverse=True)
    for i, m in enumerate(moduli):
        ctx.value(f"floquet_modulus_{i + 1}", m, "1", f"|Floquet multiplier {i + 1}|")
    ctx.value("stable", bool(d["stable"]), "", "all |Floquet multipliers| < 1")
    ctx.value("newton_iterations", d["newton_iterations"], "", "Newton iterations (fixed point)")
    ctx.value(
        "fixed_point_residual", d["fixed_point_residual"], "", "||P(z) - z|| at the fixed point"
    )
    defaults = inspect.signature(integrate_interval).parameters
    ctx.setting(
        "simulation",
        {
            "integrator": f"scipy {defaults['method'].default}, guard-event location "
            "(compass_dmoc.hybrid.simulation)",
            "rtol": defaults["rtol"].default,
            "atol": defaults["atol"].default,
        },
    )

    _cs_files(ctx, lc, gait, params)


def _cs_files(ctx: StageContext, lc: Any, gait: Any, params: CompassParameters) -> None:
    """The gait file, Fig. 2 (the hybrid flow), the snapshot strip and the GIF of ``lc``."""
    ctx.save_gait(gait, "controlled_symmetries")
    fig = plots.new_figure(6.0, 4.5)
    t = np.linspace(0.0, lc.step_time, 120)
    plots.plot_hybrid_flow(fig.add_subplot(), lc.interval.state(t), params.leg_length)
    fig.suptitle("Hybrid flow over one interval, controlled symmetries (paper Fig. 2)", fontsize=10)
    ctx.save_figure(
        fig,
        "fig2_hybrid_flow",
        "Fig. 2: the controlled-symmetries step in the (H, dH/dt) plane: domain H >= 0 "
        "(shaded), its boundary H = 0, the guard H = 0, dH/dt < 0 (bold), the simulated curve "
        "(dotted, one marker per sample, clockwise). Near mid-stance the curve dips through the "
        "guard set and just below H = 0: the rigid swing foot scuffs the ground beside the "
        "stance foot, which is not a heel strike (that needs the swing foot ahead), so the "
        "step goes on to the impact at the cross.",
    )
    fig = plots.new_figure(11.0, 3.2)
    plots.snapshot_strip(fig.add_subplot(), gait, n_snapshots=9, steps=2)
    fig.set_size_inches(11.0, 2.6)
    ctx.save_figure(
        fig,
        "cs_snapshots",
        "Controlled-symmetries gait to scale: snapshots at evenly spaced times over two steps.",
    )
    ctx.save_animation(
        gait, "controlled_symmetries", "Controlled-symmetries gait, four steps (GIF)."
    )


def _cs_summary(r: Mapping[str, Any]) -> str:
    names = [f"{w}.{n}" for w in ("pre_impact", "post_impact") for n in STATE_FIELDS]
    worst = max((cmp(r, n) for n in names), key=lambda c: abs(c["abs_diff"]))["value"]
    ok, total = val(r, "states_matching_digits"), val(r, "states_compared")
    wc = cmp(r, worst)
    st, cu, jd = cmp(r, "step_time"), cmp(r, "int_norm_u"), cmp(r, "J_d")
    return (
        f"The limit cycle found by Newton's method on the Poincare map reproduces {ok} of the "
        f"paper's {total} printed state entries to their {wc['paper_decimals']} printed decimals; "
        f"the largest difference is "
        f"in {worst} ({fmt(wc['ours'])} vs {fmt_paper(wc['paper'], 4)}, relative "
        f"{fmt_rel(wc['rel_diff'])}). The step time is {val(r, 'step_time')} against the paper's "
        f"{fmt_paper(st['paper'], 4)} s (relative difference {fmt_rel(st['rel_diff'])}). The "
        f"effort int ||u||_2 dt is {val(r, 'int_norm_u')} in continuous time and "
        f"{val(r, 'J_d')} as the discrete J_d on the DMOC grid, against the paper's "
        f"{fmt_paper(cu['paper'], 4)} N m s (relative differences {fmt_rel(cu['rel_diff'])} and "
        f"{fmt_rel(jd['rel_diff'])}); the paper does not say on which grid it evaluated J_d. "
        f"The largest Floquet multiplier modulus is {val(r, 'floquet_modulus_1')}, so the gait "
        f"is {'stable' if r['values']['stable']['value'] else 'NOT stable'}, as the paper states."
    )


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "controlled_symmetries",
    "Controlled-symmetries limit cycle",
    "paper Sec. III, Fig. 2",
    _cs_settings,
    _cs_run,
    _cs_summary,
)

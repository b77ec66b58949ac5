"""Stage ``dmoc_comparison``: DMOC on the controlled-symmetries boundary conditions (paper
Sec. III, Fig. 3): minimize ``int ||u||^2 dt`` by our SQP from the controlled-symmetries
step and compare ``J_d = int ||u||_2 dt`` of both with the paper's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ... import plots
from ...control.symmetries import controlled_symmetries_limit_cycle
from ...design import solve_dmoc
from ...ocp import DMOCProblem, effort_integrals
from ...parameters import CompassParameters
from ...solvers import SQPOptions
from ..report import cmp, fmt, fmt_paper, fmt_rel, val
from ..stage import Stage, StageContext


# -- 2. DMOC on the controlled-symmetries boundary conditions (Sec. III, Fig. 3) ------------------
def _dmoc_settings(quick: bool) -> dict[str, Any]:
    return {
        "intervals": 25 if quick else 100,
        "objective": "effort-squared",
        "actuation": "generalized",
        "initial_guess": "controlled-symmetries step resampled on the grid",
        "sqp": {"tol_stationarity": 1e-8, "tol_violation": 1e-10, "max_iterations": 100},
    }


def _dmoc_run(ctx: StageContext) -> None:
    st = ctx.settings
    up = ctx.upstream["controlled_symmetries"]["settings"]
    n = int(st["intervals"])
    # The controlled-symmetries step on this grid, straight from the limit cycle (0.6 s):
    # exact nodal values rather than an interpolation of the upstream gait file.
    lc = controlled_symmetries_limit_cycle(
        CompassParameters(**up["params"]), up["gamma"], actuation=up["actuation"]
    )
    cs = lc.to_gait(n, name="controlled symmetries")
    prob = DMOCProblem(
        cs.start_state,
        cs.end_state,
        cs.step_time,
        n,
        st["actuation"],
        st["objective"],
        params=cs.params,
    )
    z0 = prob.initial_guess_from(cs.time, cs.q, cs.u)
    opts = SQPOptions(verbose=ctx.verbose, **st["sqp"])
    ctx.log(f"DMOC: N = {n}, objective {st['objective']}, SQP from the controlled-symmetries guess")
    sol = solve_dmoc(prob, z0, options=opts)
    ctx.log(
        f"SQP {sol.status} after {sol.sqp.iterations} iterations, stationarity "
        f"{sol.sqp.stationarity:.2e}, violation {sol.sqp.violation:.2e}, {sol.sqp.time_total:.2f} s"
    )
    ctx.setting(
        "solver", "hand-written SQP (compass_dmoc.solvers.sqp), QP subproblems by ProxSuite ProxQP"
    )
    if not sol.converged:
        ctx.warn(
            f"the SQP did not converge on N = {n} (status {sol.status}: {sol.sqp.message}); the "
            "DMOC numbers are those of its best iterate"
        )
    ctx.value("status", sol.status, "", "SQP status")
    ctx.value("iterations", int(sol.sqp.iterations), "", "SQP iterations")
    ctx.value(
        "kkt_stationarity", sol.sqp.stationarity, "", "scaled KKT stationarity at the optimum"
    )
    ctx.value("constraint_violation", sol.sqp.violation, "N m s", "max |DEL and boundary residual|")
    res = prob.residuals(sol.q, sol.u)
    ctx.value(
        "residual_recheck",
        max(float(np.max(np.abs(v))) for v in res.values()),
        "N m s",
        "max residual re-evaluated from the returned solution",
    )
    ctx.value("solve_time_s", sol.sqp.time_total, "s", "SQP wall time")
    ctx.value("dmoc.int_norm_u", sol.int_norm_u, "N m s", "DMOC optimum, int ||u||_2 dt (midpoint)")
    ctx.compare("dmoc.int_norm_u", "dmoc.int_norm_u", f"J_d = int ||u||_2 dt, midpoint, N = {n}")
    ctx.value(
        "dmoc.int_norm_u_squared",
        sol.int_norm_u_squared,
        "N^2 m^2 s",
        "DMOC optimum, int ||u||^2 dt (the minimized objective)",
    )
    j1, j2 = effort_integrals(cs.u, cs.step_time / n)
    ctx.value(
        "cs.int_norm_u", j1, "N m s", "controlled symmetries on the same grid, int ||u||_2 dt"
    )
    ctx.compare("cs.int_norm_u", "cs.int_norm_u", f"J_d = int ||u||_2 dt, midpoint, N = {n}")
    ctx.value(
        "cs.int_norm_u_squared",
        j2,
        "N^2 m^2 s",
        "controlled symmetries on the same grid, int ||u||^2 dt",
    )
    ctx.value(
        "reduction",
        1.0 - sol.int_norm_u / j1,
        "1",
        "relative reduction of int ||u||_2 dt by DMOC on the same grid",
    )
    ctx.compare("reduction", "dmoc.reduction", "1 - J_d(DMOC) / J_d(CS), same grid")
    _dmoc_files(ctx, sol, cs)


def _dmoc_files(ctx: StageContext, sol: Any, cs: Any) -> None:
    """The DMOC gait file, Fig. 3 (``sol`` against the controlled-symmetries step ``cs``) and
    the GIF."""
    gait = sol.to_gait("DMOC" if sol.converged else f"DMOC best iterate ({sol.status})")
    ctx.save_gait(gait, "dmoc_comparison")
    fig = plots.comparison_figure(
        [cs, gait], "Controlled symmetries vs DMOC on its boundary conditions (paper Fig. 3)"
    )
    ctx.save_figure(
        fig,
        "fig3_cs_vs_dmoc",
        "Fig. 3: trajectories, inputs (generalized forces, constant per interval) and phase "
        "portraits of the controlled-symmetries step (solid) and the DMOC "
        + ("optimum" if sol.converged else f"best iterate, NOT converged ({sol.status})")
        + " (dashed).",
    )
    ctx.save_animation(
        gait, "dmoc_comparison", "DMOC step on the controlled-symmetries boundary conditions (GIF)."
    )


def _dmoc_summary(r: Mapping[str, Any]) -> str:
    d, c, red = cmp(r, "dmoc.int_norm_u"), cmp(r, "cs.int_norm_u"), cmp(r, "reduction")
    v = r["values"]
    status = v["status"]["value"]
    below = v["dmoc.int_norm_u"]["value"] < v["cs.int_norm_u"]["value"]
    text = (
        f"Minimizing int ||u||^2 dt between the controlled-symmetries boundary states on "
        f"N = {r['settings']['intervals']} intervals, the SQP ended '{status}' after "
        f"{fmt(v['iterations']['value'])} iterations (residual re-checked from the returned path: "
        f"{val(r, 'residual_recheck')}). "
    )
    if status != "converged":
        return text + (
            f"The SQP did NOT converge, so the numbers belong to its best iterate, not to an "
            f"optimum, and are not compared in words: its int ||u||_2 dt is "
            f"{val(r, 'dmoc.int_norm_u')} (paper {fmt_paper(d['paper'], d['paper_decimals'])} "
            f"N m s); the controlled-symmetries step on the same grid costs "
            f"{val(r, 'cs.int_norm_u')} (paper "
            f"{fmt_paper(c['paper'], c['paper_decimals'])} N m s)."
        )
    return text + (
        f"Evaluated as int ||u||_2 dt, the DMOC result costs {val(r, 'dmoc.int_norm_u')} "
        f"against the paper's {fmt_paper(d['paper'], d['paper_decimals'])} N m s (relative "
        f"difference {fmt_rel(d['rel_diff'])}), and the controlled-symmetries step on the same "
        f"grid {val(r, 'cs.int_norm_u')} against {fmt_paper(c['paper'], c['paper_decimals'])} "
        f"N m s ({fmt_rel(c['rel_diff'])}). DMOC {'lowers' if below else 'does NOT lower'} the "
        f"effort, by the fraction {fmt(v['reduction']['value'])} (the paper's two numbers give "
        f"{fmt_paper(red['paper'], red['paper_decimals'])}). The paper reads the closeness of "
        f"the two phase portraits (Fig. 3) as controlled symmetries being near a local optimum."
    )


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "dmoc_comparison",
    "DMOC on the controlled-symmetries boundary conditions",
    "paper Sec. III, Fig. 3",
    _dmoc_settings,
    _dmoc_run,
    _dmoc_summary,
    requires=("controlled_symmetries",),
)

"""Stage ``mesh_study`` (beyond the paper): the DMOC optimum on a sequence of grids, its
observed order of convergence, Richardson limit ``N -> infinity`` and the distance of the
paper's ``J_d`` from it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ... import plots
from ...design import mesh_study
from ...gait_file import Gait
from ...paper import PAPER
from ..report import cmp, fmt, fmt_paper, fmt_rel, val
from ..stage import Stage, StageContext


# -- 3. mesh study (beyond the paper) -------------------------------------------------------------
def _mesh_settings(quick: bool) -> dict[str, Any]:
    return {
        "intervals": [10, 20, 40] if quick else [25, 50, 100, 200, 400],
        "objective": "effort-squared",
        "actuation": "generalized",
        "initial_guess": "controlled-symmetries step resampled on each grid",
    }


def _mesh_run(ctx: StageContext) -> None:
    st = ctx.settings
    cs = Gait.load(ctx.upstream_file("controlled_symmetries", "gaits/controlled_symmetries.npz"))
    study = mesh_study(
        st["intervals"],
        st["objective"],
        cs.start_state,
        cs.end_state,
        cs.step_time,
        st["actuation"],
        guess=lambda prob: prob.initial_guess_from(cs.time, cs.q, cs.u),
        printer=ctx.log,
    )
    ctx.setting("solver", "hand-written SQP (compass_dmoc.solvers.sqp), default SQPOptions")
    for n, obj, j, status in zip(
        study.intervals, study.objective, study.int_norm_u, study.status, strict=True
    ):
        ctx.value(f"N{n}.objective", obj, "N^2 m^2 s", f"N = {n}: minimized int ||u||^2 dt")
        ctx.value(f"N{n}.int_norm_u", j, "N m s", f"N = {n}: int ||u||_2 dt at the optimum")
        ctx.value(f"N{n}.status", status, "", f"N = {n}: SQP status")
    # Orders and limits from the converged grids only: a failed solve is no optimum.
    ok = [i for i, status in enumerate(study.status) if status == "converged"]
    ns = [study.intervals[i] for i in ok]
    objs = [study.objective[i] for i in ok]
    norms = [study.int_norm_u[i] for i in ok]
    for i, status in enumerate(study.status):
        if status != "converged":
            ctx.warn(f"the SQP did not converge on N = {study.intervals[i]} (status {status})")
    ctx.value("converged_grids", len(ok), "", "grids on which the SQP converged")
    ctx.value("grids", len(study.intervals), "", "grids tried")
    if not ok:
        raise RuntimeError(f"the SQP converged on none of the grids N = {list(study.intervals)}")
    p_obj = plots.observed_order(ns, objs)
    p_norm = plots.observed_order(ns, norms)
    ctx.value(
        "observed_order.objective",
        p_obj,
        "1",
        "observed order of int ||u||^2 dt (3 finest converged N)",
    )
    ctx.value(
        "observed_order.int_norm_u",
        p_norm,
        "1",
        "observed order of int ||u||_2 dt (3 finest converged N)",
    )
    n_fin = ns[-1]
    ctx.value("finest_converged_N", n_fin, "", "finest grid on which the SQP converged")
    ctx.compare(f"N{n_fin}.int_norm_u", "dmoc.int_norm_u", f"int ||u||_2 dt, finest N = {n_fin}")
    j_inf = plots.richardson_limit(ns, norms, p_norm)
    ctx.value(
        "extrapolated.int_norm_u",
        j_inf,
        "N m s",
        "Richardson extrapolation N -> infinity (finest value if no order)",
    )
    ctx.compare("extrapolated.int_norm_u", "dmoc.int_norm_u", "int ||u||_2 dt, N -> infinity")
    ctx.value(
        "discretization_error",
        abs(norms[-1] - j_inf),
        "N m s",
        f"|J_N - J_inf| of int ||u||_2 dt at the finest N = {n_fin}",
    )
    paper = PAPER["dmoc.int_norm_u"].value
    gap = paper - j_inf
    ctx.value("paper_gap", abs(gap), "N m s", "|paper's DMOC value - J_inf| (int ||u||_2 dt)")
    # J_N ~ J_inf + C N^-p: the grid on which our optimum would cost what the paper prints.
    c = (norms[-1] - j_inf) * n_fin**p_norm if math.isfinite(p_norm) else float("nan")
    n_eq = (c / gap) ** (1.0 / p_norm) if math.isfinite(c) and c * gap > 0 else float("nan")
    ctx.value(
        "paper_equivalent_intervals",
        n_eq,
        "",
        "N for which J_inf + C N^-p equals the paper's value (n/a if on the other side)",
    )
    _mesh_figure(ctx, ns, norms, objs, paper)


def _mesh_figure(
    ctx: StageContext, ns: list[Any], norms: list[Any], objs: list[Any], paper: float
) -> None:
    """The mesh-convergence figure of the converged grids ``ns`` (costs ``norms`` and
    objectives ``objs``) with the paper's value ``paper``."""
    fig = plots.new_figure(11.0, 4.0)
    ax1, ax2 = fig.subplots(1, 2)
    plots.plot_mesh_cost(ax1, ns, norms, r"DMOC optimum, $\int\|u\|_2\,dt$", "N m s", paper=paper)
    plots.plot_mesh_convergence(
        ax2, ns, {r"$\int\|u\|^2 dt$ (minimized)": objs, r"$\int\|u\|_2 dt$": norms}
    )
    fig.suptitle("DMOC on the controlled-symmetries boundary conditions: mesh convergence")
    ctx.save_figure(
        fig,
        "mesh_convergence",
        "Mesh study (converged grids). Left: int ||u||_2 dt of the DMOC optimum vs number of "
        "intervals N, its Richardson limit and the paper's value. Right: relative distance of "
        "both integrals to their Richardson limits (log-log) with the observed orders.",
    )


def _mesh_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    ns = r["settings"]["intervals"]
    failed = [n for n in ns if v[f"N{n}.status"]["value"] != "converged"]
    n_fin = v["finest_converged_N"]["value"]
    fin, ex = cmp(r, f"N{n_fin}.int_norm_u"), cmp(r, "extrapolated.int_norm_u")
    text = (
        f"DMOC was solved on N = {fmt(ns)} intervals; the SQP converged on "
        f"{val(r, 'converged_grids')} of {val(r, 'grids')} grids"
        + (
            f" (NOT on N = {fmt(failed)}: "
            f"{', '.join(str(v[f'N{n}.status']['value']) for n in failed)}; those are left out "
            f"of the orders and limits below). "
            if failed
            else ". "
        )
        + f"The minimized int ||u||^2 dt converges with observed order "
        f"{val(r, 'observed_order.objective')} and int ||u||_2 dt with order "
        f"{val(r, 'observed_order.int_norm_u')} (the midpoint rule is of second order). At the "
        f"finest converged N the effort is {val(r, f'N{n_fin}.int_norm_u')} (paper "
        f"{fmt_paper(fin['paper'], fin['paper_decimals'])} N m s, relative difference "
        f"{fmt_rel(fin['rel_diff'])}) and its extrapolation to N -> infinity "
        f"{val(r, 'extrapolated.int_norm_u')} (relative difference {fmt_rel(ex['rel_diff'])}). "
    )
    if v["observed_order.int_norm_u"]["value"] is None:
        return text + (
            "With fewer than three converged grids in a constant ratio no order of convergence "
            "or limit N -> infinity can be estimated, so the 'limit' above is just the finest "
            "converged value."
        )
    if v["paper_gap"]["value"] > v["discretization_error"]["value"]:
        text += (
            f"The paper's value lies {val(r, 'paper_gap')} from the limit, more than our finest "
            f"grid's discretization error ({val(r, 'discretization_error')}), so the difference "
            f"is not a mesh effect of our solution"
        )
        n_eq = v["paper_equivalent_intervals"]["value"]
        if n_eq is not None:
            text += (
                f"; on our convergence curve it corresponds to a coarse grid of about "
                f"{fmt(n_eq)} intervals (the paper does not state its N)"
            )
        return text + "."
    return text + (
        f"The paper's value lies within our finest grid's discretization error "
        f"({val(r, 'discretization_error')}) of the limit."
    )


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "mesh_study",
    "Mesh convergence of the DMOC optimum",
    "beyond the paper",
    _mesh_settings,
    _mesh_run,
    _mesh_summary,
    requires=("controlled_symmetries",),
)

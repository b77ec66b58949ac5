"""Stage ``optimal_gaits``: the optimal periodic gaits by specific cost of transport
``eta`` of the paper's Sec. V, Figs. 4-7 (fully actuated and hip only), each solved from
the controlled-symmetries gait and validated, compared with the paper's ``eta``, step
length and hip torque.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, replace
from typing import Any

from ... import plots
from ...analysis import ValidationTolerances
from ...analysis.cost_of_transport import cost_of_transport
from ...design import optimize_gait
from ...gait_file import Gait
from ...ocp import GaitBounds, GaitSettings
from ...paper import PAPER
from ...parallel import Job, available_cores, default_executor, job_result, submit_jobs
from ...parameters import CompassParameters
from ..report import cmp, fmt_paper, fmt_rel, val
from ..stage import Stage, StageContext

# -- 5. optimal periodic gaits by cost of transport (Sec. V, Figs. 4-7) --------------------------
#: The two optimizations of the paper's Sec. V: (key, actuation, paper-table prefix, figure
#: numbers); the step-length floor and snapshot spacing come from the paper's table.
_OPTIMAL_GAITS: tuple[tuple[str, str, str, tuple[int, int]], ...] = (
    ("full", "full", "opt_full", (4, 5)),
    ("under", "under", "opt_under", (6, 7)),
)
#: Per gait: intervals (full run, --quick), the swing foot's scuff allowance [m] and the
#: bound on |interval torque| [N m]. Hip-only actuation cannot keep H >= 0 at every node
#: cheaply (a rigid compass must then pass both legs through the vertical together): with
#: H >= 0 its optimum is not mesh-converged, with 1 cm allowed (the mid-stance scuff
#: compass-gait studies ignore) it is (``GaitBounds.scuff_depth``). Hip only as the gait
#: command's default, N = 30 with |u| <= 30 N m: the hip torque then stays on the bound
#: where it would spike and eta is mesh-converged at N = 30 (without the bound it needs
#: N = 60, ten minutes of solving and validation on 2 cores; the shipped optimal-under
#: gait is that one).
_OPTIMAL_GRID: dict[str, tuple[int, int, float, float]] = {
    "full": (24, 12, 0.0, 100.0),
    "under": (30, 20, 0.01, 30.0),
}


def _opt_settings(quick: bool) -> dict[str, Any]:
    bounds = asdict(GaitBounds())
    gaits = {}
    for key, actuation, paper, _ in _OPTIMAL_GAITS:
        gaits[key] = {
            "actuation": actuation,
            "min_step_length": PAPER[f"{paper}.step_length_ratio"].value
            * CompassParameters().leg_length,
            "snapshot_spacing": PAPER[f"{paper}.snapshot_spacing"].value,
            "intervals": _OPTIMAL_GRID[key][1 if quick else 0],
            "scuff_depth": _OPTIMAL_GRID[key][2],
            "torque_limit": _OPTIMAL_GRID[key][3],
        }
    return {
        "params": CompassParameters().to_dict(),
        "formulation": "one-shot",
        "solver": "auto",
        "cost_quadrature": GaitSettings().cost_quadrature,
        "initial_guess": "controlled-symmetries limit cycle (full actuation, 200 intervals)",
        "bounds": {
            k: v
            for k, v in bounds.items()
            if k not in ("min_step_length", "scuff_depth", "torque_limit")
        },
        "gaits": gaits,
        "validation": asdict(ValidationTolerances()),
    }


def _opt_label(key: str) -> str:
    return "fully actuated" if key == "full" else "underactuated (hip only)"


def _optimal_gait_job(
    settings: Any, formulation: str, tolerances: Any, method: str
) -> tuple[Any, float]:
    """One optimal gait of the stage (a job): ``(OptimalGait, cpu)``, the solve from the
    controlled-symmetries guess and its validation; ``cpu`` is the job's CPU time [s]."""
    cpu0 = time.process_time()
    r = optimize_gait(settings, formulation=formulation, tolerances=tolerances, method=method)
    return r, time.process_time() - cpu0


def _opt_run(ctx: StageContext) -> None:
    st = ctx.settings
    params = CompassParameters(**st["params"])
    cs = Gait.load(ctx.upstream_file("controlled_symmetries", "gaits/controlled_symmetries.npz"))
    cs_cot = cost_of_transport(cs.q, cs.u, cs.actuation, cs.params, cs.dq[-1])
    ctx.value(
        "cs.eta", cs_cot.eta, "1", "controlled-symmetries gait: specific cost of transport eta"
    )
    ctx.value("cs.step_length", cs_cot.step_length, "m", "controlled-symmetries step length")
    ctx.setting(
        "solver",
        "one-shot periodic NLP (compass_dmoc.ocp) solved by our SQP (compass_dmoc.solvers.sqp, "
        "ProxQP subproblems) with exact sparse derivatives, SciPy trust-constr finishing where "
        "the SQP does not converge (each gait's solver_method says which); validation: guard "
        "check, replay in the hybrid simulation, eta at N and 2N",
    )
    results = _solve_gaits(ctx, params)
    for (key, _, paper, figures), (r, cpu) in zip(_OPTIMAL_GAITS, results, strict=True):
        _record_gait(ctx, key, paper, r, cpu, params)
        _gait_files(ctx, key, r, cs, figures)


def _solve_gaits(ctx: StageContext, params: CompassParameters) -> list[tuple[Any, float]]:
    """The optimizations of :data:`_OPTIMAL_GAITS` (solve and validation, as jobs on a
    worker pool): ``(OptimalGait, cpu)`` per gait."""
    st = ctx.settings
    # the two optimizations (each solve and its validation) are independent jobs, one per core
    jobs: list[Job] = []
    for key, _, _, _ in _OPTIMAL_GAITS:
        g = st["gaits"][key]
        settings = GaitSettings(
            actuation=g["actuation"],
            intervals=int(g["intervals"]),
            bounds=GaitBounds(
                min_step_length=g["min_step_length"],
                scuff_depth=g["scuff_depth"],
                torque_limit=g["torque_limit"],
                **st["bounds"],
            ),
            params=params,
            cost_quadrature=st["cost_quadrature"],
        )
        ctx.log(
            f"optimal gait, {_opt_label(key)}: N = {g['intervals']}, step length >= "
            f"{g['min_step_length']} m, scuff allowance {g['scuff_depth']} m, "
            f"|u| <= {g['torque_limit']} N m"
        )
        tolerances = ValidationTolerances(**st["validation"])
        jobs.append((_optimal_gait_job, (settings, st["formulation"], tolerances, st["solver"])))
    workers = min(len(jobs), available_cores())
    ctx.setting("parallel", f"the {len(jobs)} gaits as jobs on {workers} worker process(es)")
    pool = default_executor(max_workers=workers)
    try:
        futures = submit_jobs(pool, jobs)
        results = [job_result(pool, f) for f in futures]
    finally:
        pool.shutdown()
    return results


def _record_gait(
    ctx: StageContext, key: str, paper: str, r: Any, cpu: float, params: CompassParameters
) -> None:
    """The values of one optimal gait ``r`` (solver, cost of transport, step, torques, work)
    and their comparisons with the paper's ``paper.*``; then its validation."""
    st = ctx.settings
    g = st["gaits"][key]
    label = _opt_label(key)
    n = int(g["intervals"])
    v = r.validation
    reasons = list(v.reasons) if v is not None else []
    if r.solver.status != "converged":
        reasons.insert(0, f"solver status {r.solver.status}: {r.solver.message}")
    ctx.log(
        f"{label}: solver {r.solver.status} ({r.solver.iterations} iterations, "
        f"{r.solver.wall_time:.1f} s), eta = {r.eta:.5f}, "
        f"{'VALID' if r.valid else 'NOT validated'}; solve and validation CPU {cpu:.1f} s"
    )
    p = f"{key}."
    ctx.value(p + "solver_status", r.solver.status, "", f"{label}: NLP solver status")
    ctx.value(p + "solver_method", r.solver.method, "", f"{label}: solver that finished")
    ctx.value(p + "iterations", int(r.solver.iterations), "", f"{label}: solver iterations")
    ctx.value(p + "solve_time_s", r.solver.wall_time, "s", f"{label}: solver wall time")
    ctx.value(p + "cpu_time_s", cpu, "s", f"{label}: CPU time of the solve and its validation")
    ctx.value(p + "eta", r.eta, "1", f"{label}: specific cost of transport eta at N")
    ctx.compare(p + "eta", f"{paper}.cost_of_transport", f"eta, {st['cost_quadrature']}, N = {n}")
    ctx.value(p + "step_length", r.step_length, "m", f"{label}: step length at heel strike")
    ctx.value(
        p + "step_length_ratio",
        r.step_length / params.leg_length,
        "1",
        f"{label}: step length / leg length",
    )
    ctx.compare(p + "step_length_ratio", f"{paper}.step_length_ratio", "d / l at heel strike")
    ctx.value(p + "step_time", r.step_time, "s", f"{label}: step time T")
    ctx.value(p + "speed", r.speed, "m/s", f"{label}: mean speed d / T")
    ctx.value(
        p + "peak_ankle_torque",
        r.peak_torque["ankle"],
        "N m",
        f"{label}: max |interval-average ankle torque|",
    )
    ctx.value(
        p + "peak_hip_torque",
        r.peak_torque["hip"],
        "N m",
        f"{label}: max |interval-average hip torque|",
    )
    ctx.value(
        p + "u_hip_0", r.hip_torque_start, "N m", f"{label}: hip torque on the first interval"
    )
    if key == "under":
        ctx.compare(p + "u_hip_0", f"{paper}.u_hip_0", "hip torque, first interval average")
    ctx.value(
        p + "impact_loss_lower_bound",
        r.impact_loss_bound,
        "1",
        f"{label}: impact energy loss / (W d), a lower bound of eta for this step",
    )
    ctx.value(p + "positive_work", r.positive_work, "J", f"{label}: positive input work")
    ctx.value(p + "negative_work", r.negative_work, "J", f"{label}: negative input work")
    _record_validation(ctx, key, paper, r, reasons)


def _record_validation(ctx: StageContext, key: str, paper: str, r: Any, reasons: list[str]) -> None:
    """The validation verdict of optimal gait ``r`` and its numbers (``reasons``: why it is
    not validated)."""
    label = _opt_label(key)
    p = f"{key}."
    v = r.validation
    ctx.value(p + "valid", bool(r.valid), "", f"{label}: passed validate_gait")
    ctx.value(
        p + "validation_reasons",
        "; ".join(reasons) if reasons else "none",
        "",
        f"{label}: why the gait is not validated",
    )
    if v is not None:
        ctx.value(p + "eta_2N", v.eta_2N, "1", f"{label}: eta re-optimized on 2N intervals")
        ctx.value(p + "mesh_change", v.mesh_change, "1", f"{label}: |eta(2N) - eta(N)| / eta(N)")
        ctx.value(
            p + "replay_state_error",
            v.replay_state_error,
            "rad, rad/s",
            f"{label}: max |x_sim(T^-) - x_N| of the open-loop replay",
        )
        ctx.value(p + "replay_status", v.replay_status, "", f"{label}: replay status")
        ctx.value(
            p + "eta_replay",
            v.eta_replay,
            "1",
            f"{label}: eta of the replayed torques in continuous time (int |p| dt / W d)",
        )
        ctx.compare(p + "eta_replay", f"{paper}.cost_of_transport", "eta, replayed torques")
    if not r.valid:
        ctx.warn(f"the {label} gait is NOT validated: {'; '.join(reasons)}")


def _gait_files(ctx: StageContext, key: str, r: Any, cs: Gait, figures: tuple[int, int]) -> None:
    """The gait file, the trajectory figure against the controlled-symmetries gait ``cs``,
    the snapshot strip and the GIF of optimal gait ``r``."""
    g = ctx.settings["gaits"][key]
    label = _opt_label(key)
    n = int(g["intervals"])
    fig_traj, fig_snap = figures
    status = "validated" if r.valid else "NOT validated"
    gait = replace(r.gait, name=f"optimal {key} ({status})")
    ctx.save_gait(gait, f"optimal_{key}")
    fig = plots.comparison_figure(
        [cs, gait],
        f"Controlled symmetries vs the {label} optimal gait (paper Fig. {fig_traj})",
    )
    ctx.save_figure(
        fig,
        f"fig{fig_traj}_optimal_{key}",
        f"Fig. {fig_traj}: trajectories, ankle and hip torques (constant per interval) and "
        f"phase portraits of the controlled-symmetries gait (solid) and the {label} optimal "
        f"gait by cost of transport (dashed, {status}, step length >= "
        f"{g['min_step_length']} m, N = {n}).",
    )
    fig = plots.new_figure(11.0, 3.2)
    plots.snapshot_strip(fig.add_subplot(), gait, steps=2, dt=g["snapshot_spacing"])
    fig.set_size_inches(11.0, 2.6)
    ctx.save_figure(
        fig,
        f"fig{fig_snap}_optimal_{key}_snapshots",
        f"Fig. {fig_snap}: the {label} optimal gait ({status}) to scale over two steps, a "
        f"snapshot every {g['snapshot_spacing']} s as in the paper.",
    )
    ctx.save_animation(gait, f"optimal_{key}", f"The {label} optimal gait ({status}), GIF.")


def _opt_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    parts = [
        "Minimizing the specific cost of transport over one periodic step from the "
        f"controlled-symmetries gait (whose own eta is {val(r, 'cs.eta')}):"
    ]
    for key, _, _, _ in _OPTIMAL_GAITS:
        label = _opt_label(key)
        e = cmp(r, f"{key}.eta")
        g = r["settings"]["gaits"][key]
        scuff = (
            f", the swing foot allowed {1000 * g['scuff_depth']:g} mm below the ground at a node"
            if g["scuff_depth"] > 0
            else ", the swing foot at or above the ground at every node"
        )
        above = v[f"{key}.eta"]["value"] >= v[f"{key}.impact_loss_lower_bound"]["value"]
        text = (
            f"the {label} optimum (N = {g['intervals']}{scuff}; solver "
            f"{v[f'{key}.solver_status']['value']}) has eta = "
            f"{val(r, f'{key}.eta')} against the paper's "
            f"{fmt_paper(e['paper'], e['paper_decimals'])} (relative difference "
            f"{fmt_rel(e['rel_diff'])}), with step length {val(r, f'{key}.step_length')} in "
            f"{val(r, f'{key}.step_time')} ({val(r, f'{key}.speed')}), peak torques "
            f"{val(r, f'{key}.peak_ankle_torque')} (ankle) and "
            f"{val(r, f'{key}.peak_hip_torque')} (hip), hip torque "
            f"{val(r, f'{key}.u_hip_0')} on the first interval"
        )
        if key == "under":
            h = cmp(r, "under.u_hip_0")
            text += f" (paper {fmt_paper(h['paper'], h['paper_decimals'])} N m)"
        # The bound is a continuous-time identity (controls supply the impact loss); the
        # discrete energy of the variational integrator is off by O(h^2), so at coarse N the
        # discrete eta may sit slightly below it; the 2N value says whether it is that.
        eta_2n = v.get(f"{key}.eta_2N", {}).get("value")
        lower = v[f"{key}.impact_loss_lower_bound"]["value"]
        bound = (
            "above it"
            if above
            else "slightly below it, a discretization effect "
            + "(the bound holds in continuous time; the variational integrator's energy is "
            + "exact only to O(h^2))"
            + (
                f", and eta at 2N ({val(r, f'{key}.eta_2N')}) is back above it"
                if isinstance(eta_2n, (int, float)) and eta_2n >= lower
                else ", and eta at 2N is not above it either: to be investigated"
            )
        )
        text += (
            f"; its impact-loss lower bound is {val(r, f'{key}.impact_loss_lower_bound')}, "
            f"and eta is {bound}. It is "
            + (
                "validated (no early heel strike, the open-loop replay reaches its end state, "
                "eta is mesh-converged)"
                if v[f"{key}.valid"]["value"]
                else f"NOT validated: {v[f'{key}.validation_reasons']['value']}"
            )
            + "."
        )
        parts.append(text)
    return (
        " ".join(parts[:1])
        + " "
        + " ".join(p[0].upper() + p[1:] for p in parts[1:])
        + " A gait that is not validated is reported with its numbers, not counted as a failure "
        "of the run."
    )


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "optimal_gaits",
    "Optimal periodic gaits by specific cost of transport",
    "paper Sec. V, Figs. 4-7",
    _opt_settings,
    _opt_run,
    _opt_summary,
    requires=("controlled_symmetries",),
)

"""Stage ``stability`` (beyond the paper, its Sec. VI open questions): each gait under each
tracking controller: Floquet multipliers, basin radius, largest recovered push, cost of
transport of the tracked walk on the nominal and perturbed plants, and the
stability-aware optimization's ``eta`` against the open-loop spectral radius.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ... import plots
from ...analysis.floquet import WALK_RTOL
from ...analysis.pushes import push_recovery_runs
from ...analysis.report import analyze
from ...control.factory import make_controller
from ...control.reference import GaitReferenceError, reference_system, with_actuation
from ...design.stable_gait import stability_aware_gait
from ...design.tradeoff import TradeoffPoint, pareto_front
from ...gaits.registry import gait_names, load_gait
from ...parallel import (
    InlineExecutor,
    Job,
    available_cores,
    default_executor,
    job_result,
    submit_jobs,
)
from ...plots.stability import (
    plot_basin_radii,
    plot_multipliers,
    plot_push_recovery,
    plot_stability_tradeoff,
)
from ..report import val
from ..stage import Log, Stage, StageContext, no_log

# =================================================================================================
# Beyond the paper: stability, robustness and cost of tracking (paper Sec. VI, open questions)
# =================================================================================================
#: Gaits of the stability stage (the registered names; ``optimal-under`` once it is registered).
_STABILITY_GAITS = ("controlled-symmetries", "passive", "optimal-full", "optimal-under")
#: Controllers of the stability stage (:data:`compass_dmoc.control.factory.CONTROLLER_NAMES`).
_STABILITY_CONTROLLERS = ("feedforward", "pd-time", "phase", "lqr-time")
#: The model-error columns of the table, in
#: :data:`compass_dmoc.analysis.robustness.DEFAULT_MODEL_ERRORS`.
_MODEL_ERROR_KEYS = (
    "mass_leg-10%",
    "mass_leg+10%",
    "mass_hip-10%",
    "mass_hip+10%",
    "leg_length-10%",
    "leg_length+10%",
)


def _stability_settings(quick: bool) -> dict[str, Any]:
    # quick: the first optimal gait only, Floquet multipliers and one tracked step
    gaits = [g for g in _STABILITY_GAITS if g in gait_names()]
    return {
        "gaits": [g for g in gaits if g.startswith("optimal")][:1] if quick else gaits,
        "controllers": [c for c in _STABILITY_CONTROLLERS if not (quick and c == "phase")],
        "generalized_gaits_tracked_with": "full",
        "feed_forward_interpolation": "piecewise-constant for DMOC gaits, spline otherwise",
        "cost_of_tracking_steps": 1 if quick else 20,
        # basin, push and model-error runs per gait (full runs): not for optimal-under, open
        # loop unstable (max |multiplier| 2.7): with them its four analyses cost 108 s of
        # CPU instead of 2.4 s (measured), twice the stage's twelve other analyses together
        # (53 s), for basin radius 0 under three of the four controllers
        "basin_push_model_errors": [] if quick else [g for g in gaits if g != "optimal-under"],
        "bisection_iterations": 6,
        "push_fraction_of_step": 0.5,
        # ODE tolerance of the basin and push walks; the Floquet multipliers and the cost of
        # tracking at the reference 1e-11 (compass_dmoc.analysis.floquet.WALK_RTOL)
        "walk_rtol": WALK_RTOL,
        # the stability-aware optimization (full runs only: ~1-2 min per bound)
        "tradeoff_start": "controlled-symmetries",
        "tradeoff_rho_max": [] if quick else [0.2, 0.3, 0.4, 0.5],
        "tradeoff_knots": 8,
        "tradeoff_iterations": 40,
        "tradeoff_min_step_length_m": 0.35,
    }


def _stability_run(ctx: StageContext) -> None:
    # two pools: the gait x controller jobs on one, the trade-off's gradient columns on the
    # other, so that the analyses keep the cores busy while the trade-off's serial steps run
    # in this process. The second pool's workers are spawned (forking while the first pool's
    # threads run is unsafe, see default_executor), not forked from a fork server: spawned
    # workers are this process's children, so their CPU time counts in the stage's.
    analyses = default_executor()
    gradients = None
    if ctx.settings["tradeoff_rho_max"]:
        gradients = default_executor(start_method="spawn")
    ctx.setting(
        "parallel",
        f"gait x controller jobs on {available_cores()} worker process(es)"
        + (
            f"; the trade-off's gradient columns on {available_cores()} more"
            if gradients is not None
            else ""
        ),
    )
    try:
        _stability_stage(ctx, analyses, gradients)
    finally:
        analyses.shutdown()
        if gradients is not None:
            gradients.shutdown()


def _stability_analysis(
    name: str, controller: str, settings: Mapping[str, Any]
) -> tuple[Any, Any, Any, Any, float]:
    """One gait x controller of the stability stage (a job): ``(gait, system, controller,
    StabilityReport, cpu)``, or ``(gait, system, None, reason, cpu)`` if the controller does
    not apply; ``cpu`` is the job's CPU time [s]."""
    cpu0 = time.process_time()
    gait, system, ctrl, report = _analysis(name, controller, settings)
    return gait, system, ctrl, report, time.process_time() - cpu0


def _analysis(name: str, controller: str, settings: Mapping[str, Any]) -> tuple[Any, Any, Any, Any]:
    gait = load_gait(name)
    if gait.actuation == "generalized":
        gait = with_actuation(gait, settings["generalized_gaits_tracked_with"])
    system = reference_system(gait)
    try:
        ctrl = make_controller(controller, gait)
    except (GaitReferenceError, ValueError) as exc:
        return gait, system, None, str(exc)
    full = name in settings["basin_push_model_errors"]
    report = analyze(
        system,
        ctrl,
        gait,
        basin=full,
        push=full,
        model_errors=full,
        n_steps=int(settings["cost_of_tracking_steps"]),
        basin_iterations=int(settings["bisection_iterations"]),
        rtol=float(settings["walk_rtol"]),
        executor=InlineExecutor(),
    )
    return gait, system, ctrl, report


def _stability_stage(ctx: StageContext, executor: Executor, gradients: Executor | None) -> None:
    st = ctx.settings
    ctx.setting(
        "method",
        "Floquet multipliers by Newton on the Poincare map (exact Jacobian); basin radius = "
        "smallest bisected post-impact perturbation (theta_s, both signs) that still converges; "
        "max push = smaller of the forward/backward mid-step hip impulses recovered; eta of "
        "the simulated steps (cost_of_tracking_steps; |power| quadrature) on the nominal plant "
        "and with the leg mass, hip mass or leg length off by 10 %; lqr-time gains by the "
        "periodic discrete-time LQR (compass_dmoc.control.lqr)",
    )
    # every gait x controller is one job on ``executor``; meanwhile the trade-off's chain of
    # searches runs here (its gradients on ``gradients``); the numbers are recorded here, in
    # the stage's order
    pairs = [(name, cname) for name in st["gaits"] for cname in st["controllers"]]
    jobs: list[Job] = [(_stability_analysis, (name, cname, dict(st))) for name, cname in pairs]
    futures = submit_jobs(executor, jobs)
    tradeoff = None
    if st["tradeoff_rho_max"]:
        tradeoff = _tradeoff_searches(st, gradients if gradients is not None else executor, ctx.log)
    acc = _Collected()
    for (name, cname), future in zip(pairs, futures, strict=True):
        _record_pair(ctx, name, cname, job_result(executor, future), acc)
    _stability_table(ctx, acc.rows)
    _stability_figures(ctx, acc, executor)
    if tradeoff is not None:
        _stability_tradeoff(ctx, tradeoff)


@dataclass
class _Collected:
    """What the gait x controller records gather for the stage's table and figures."""

    rows: list[list[Any]] = field(default_factory=list)
    multipliers: dict[str, dict[str, Any]] = field(default_factory=dict)
    basins: dict[str, dict[str, Any]] = field(default_factory=dict)
    pushed: tuple[Any, Any, Any, str] | None = None


def _record_pair(
    ctx: StageContext, name: str, cname: str, outcome: tuple[Any, ...], acc: _Collected
) -> None:
    """The values of one gait x controller (``outcome`` of :func:`_stability_analysis`):
    Floquet multipliers, cost of tracking, gains and, for the gaits of
    ``basin_push_model_errors``, basin, push and model errors; its table row in ``acc``."""
    gait, system, ctrl, rep, cpu = outcome
    full = name in ctx.settings["basin_push_model_errors"]
    acc.multipliers.setdefault(name, {})
    key = f"{name}.{cname}"
    if ctrl is None:
        ctx.value(key + ".applicable", False, "", f"{name} / {cname}: {rep}")
        acc.rows.append([name, gait.actuation, cname, "not applicable"])
        acc.multipliers[name][cname] = np.zeros(0, complex)  # keeps the figure's styles
        return
    ctx.log(f"{name} / {cname}: done in {rep.elapsed:.1f} s (CPU {cpu:.1f} s)")
    fl = rep.floquet
    label = f"{name} / {cname}"
    ctx.value(key + ".applicable", True, "", f"{label}: controller built")
    ctx.value(key + ".max_abs_multiplier", fl.spectral_radius, "1", f"{label}: rho")
    ctx.value(key + ".stable", bool(fl.stable), "", f"{label}: all |multipliers| < 1")
    ctx.value(
        key + ".moduli",
        [float(abs(z)) for z in fl.multipliers],
        "1",
        f"{label}: |Floquet multipliers|",
    )
    ctx.value(key + ".eta_reference", rep.reference_eta, "1", f"{label}: gait file eta")
    nominal = rep.nominal.eta if rep.nominal is not None else None
    ctx.value(
        key + ".eta_nominal",
        nominal,
        "1",
        f"{label}: eta over the simulated steps from the fixed point",
    )
    _record_gains(ctx, key, label, rep.gains)
    acc.multipliers[name][cname] = fl.multipliers
    eta_err: list[Any] = [None] * len(_MODEL_ERROR_KEYS)
    basin = basin_rate = push = None
    if full and fl.cycle is not None:
        basin, basin_rate, push = _record_robustness(ctx, key, label, rep, eta_err)
        acc.basins.setdefault(name, {})[cname] = rep.basin
        if (
            rep.push is not None
            and rep.push.forward > 0.0
            and (acc.pushed is None or name.startswith("optimal"))
        ):
            acc.pushed = (system, ctrl, fl.cycle, label)
    acc.rows.append(
        [name, gait.actuation, cname, fl.spectral_radius, basin, basin_rate, push]
        + [rep.reference_eta, nominal]
        + eta_err
    )


def _record_gains(ctx: StageContext, key: str, label: str, gains: Any) -> None:
    """The controller's gains (joint PD and phase: kp, kd, kv; LQR: the mean gain matrix)."""
    if isinstance(gains, dict) and "kp_N_m_per_rad" in gains:
        ctx.value(
            key + ".gains",
            f"kp {gains['kp_N_m_per_rad']}, kd {gains['kd_N_m_s_per_rad']}"
            + (f", kv {gains['kv_N_m_s_per_rad']}" if "kv_N_m_s_per_rad" in gains else ""),
            "N m/rad, N m s/rad",
            f"{label}: gains",
        )
    if "predicted_moduli" in gains:
        ctx.value(
            key + ".gains",
            "mean K over the step " + str(np.round(gains["gains_mean_N_m_per_rad"], 1).tolist()),
            "N m/rad, N m s/rad (columns theta_s, theta_ns, dtheta_s, dtheta_ns)",
            f"{label}: time-varying LQR gains (mean over the step)",
        )


def _record_robustness(
    ctx: StageContext, key: str, label: str, rep: Any, eta_err: list[Any]
) -> tuple[Any, Any, Any]:
    """Basin radii, largest recovered push and the eta of each model error (into
    ``eta_err``) of report ``rep``; returns ``(basin, basin_rate, push)``."""
    basin, basin_rate = rep.basin_radius, rep.basin_rate_radius
    push = rep.push.max_push if rep.push is not None else None
    ctx.value(key + ".basin_radius", basin, "rad", f"{label}: basin radius, theta_s")
    ctx.value(key + ".basin_rate_radius", basin_rate, "rad/s", f"{label}: basin, rates")
    ctx.value(key + ".max_push", push, "N s", f"{label}: recovered hip impulse")
    for i, case in enumerate(rep.model_errors):
        eta_err[i] = case.cost.eta if case.walks else None
        ctx.value(
            f"{key}.eta_{_MODEL_ERROR_KEYS[i]}",
            eta_err[i],
            "1",
            f"{label}: eta, {_MODEL_ERROR_KEYS[i]} (n/a: did not walk)",
        )
    return basin, basin_rate, push


def _stability_table(ctx: StageContext, rows: list[list[Any]]) -> None:
    """The gait x controller table."""
    header = [
        "gait",
        "actuation",
        "controller",
        "max |multiplier|",
        "basin radius [rad]",
        "basin, rates [rad/s]",
        "max push [N s]",
        "eta of the gait",
        "eta tracked (nominal)",
    ] + [f"eta, {k}" for k in _MODEL_ERROR_KEYS]
    ctx.table(
        "stability_table",
        "Gait x controller: max |Floquet multiplier|, basin radius, max push, cost of tracking",
        header,
        [row + [None] * (len(header) - len(row)) for row in rows],
    )


def _stability_figures(ctx: StageContext, acc: _Collected, executor: Executor) -> None:
    """Floquet multipliers, basin slices and push recovery (its runs on ``executor``)."""
    fig = plots.new_figure(4.2 * max(1, len(acc.multipliers)), 5.6)
    for i, (name, mult) in enumerate(acc.multipliers.items(), 1):
        ax = fig.add_subplot(1, len(acc.multipliers), i)
        plot_multipliers(ax, mult)
        ax.set_title(name)
    ctx.save_figure(
        fig,
        "stability_multipliers",
        "Floquet multipliers of each gait under each controller, with the unit circle "
        "(outside: unstable).",
        svg=False,
    )
    if acc.basins:
        fig = plots.new_figure(11.0, 3.6 * len(acc.basins))
        for i, (name, slices) in enumerate(acc.basins.items(), 1):
            ax = fig.add_subplot(len(acc.basins), 1, i)
            plot_basin_radii(ax, slices)
            ax.set_title(f"{name}: basin slices (hatched: search limit)")
        ctx.save_figure(
            fig,
            "stability_basin_slices",
            "Basin slices: the largest post-impact perturbation along each section coordinate "
            "from which each closed loop converges (hatched: search limit).",
            svg=False,
        )
    if acc.pushed is not None:
        system, ctrl, cycle, label = acc.pushed
        top = float(min(ctx.values[f"{label.replace(' / ', '.')}.max_push"]["value"] or 1.0, 40.0))
        impulses = [-0.5 * top, 0.25 * top, 0.5 * top, 0.9 * top, 1.2 * top]
        runs = push_recovery_runs(system, ctrl, cycle, impulses, n_steps=15, executor=executor)
        fig = plots.new_figure(7.0, 4.5)
        ax = fig.add_subplot()
        plot_push_recovery(ax, runs)
        ax.set_title(f"Push recovery, {label}: hip impulse at mid-step")
        ctx.save_figure(
            fig,
            "stability_push_recovery",
            f"Push recovery of {label}: deviation of the post-impact state after a horizontal "
            "hip impulse at mid-step, for impulses up to beyond the largest recovered one.",
            svg=False,
        )


def _tradeoff_searches(
    settings: Mapping[str, Any], executor: Executor, log: Log | None = None
) -> list[Any]:
    """The stability-aware optimizations of the stage (gradient columns on ``executor``),
    one StableGaitResult per bound, by continuation from the tightest bound up: an optimum
    under a bound is feasible under every looser one, so each search starts from the
    cheapest gait found so far (the curve can only fall as the bound loosens; a local search
    from one fixed start does not ensure it). ``log`` hears of each bound as it finishes."""
    start = with_actuation(load_gait(settings["tradeoff_start"]), "full")
    found: list[tuple[float, Any]] = []  # (eta, gait) of the feasible optima so far
    out = []
    for rho_max in sorted(settings["tradeoff_rho_max"]):
        initial = min(found, key=lambda item: item[0])[1] if found else start
        t0 = time.perf_counter()
        res = stability_aware_gait(
            initial,
            float(rho_max),
            knots=int(settings["tradeoff_knots"]),
            max_iterations=int(settings["tradeoff_iterations"]),
            min_step_length=float(settings["tradeoff_min_step_length_m"]),
            executor=executor,
        )
        out.append(res)
        (log or no_log)(
            f"stability-aware optimization, rho <= {rho_max}: {res.status} after "
            f"{res.iterations} iterations, {res.evaluations} limit cycles, "
            f"{time.perf_counter() - t0:.1f} s; eta = {res.eta:.5f}, rho = "
            f"{res.spectral_radius:.4f}"
        )
        if res.gait is not None and np.isfinite(res.eta) and res.status != "infeasible":
            found.append((res.eta, with_actuation(res.gait, "full")))
    return out


def _stability_tradeoff(ctx: StageContext, results: Sequence[Any]) -> None:
    """The eta-vs-rho curve of the stability-aware optimization (open loop, full actuation)
    from the searches of :func:`_tradeoff_searches`."""
    st = ctx.settings
    start = with_actuation(load_gait(st["tradeoff_start"]), "full")
    start_rho = ctx.values[f"{st['tradeoff_start']}.feedforward.max_abs_multiplier"]["value"]
    start_eta = ctx.values[f"{st['tradeoff_start']}.feedforward.eta_nominal"]["value"]
    rows: list[list[Any]] = []
    points = [(float(start_rho), float(start_eta))]
    for rho_max, res in zip(sorted(st["tradeoff_rho_max"]), results, strict=True):
        key = f"tradeoff.bound_{len(rows)}"
        ctx.value(key + ".rho_max", float(rho_max), "1", "bound on the open-loop rho")
        ctx.value(key + ".status", res.status, "", "trust-region SLP status")
        ctx.value(key + ".eta", res.eta, "1", "eta of the optimized limit cycle")
        ctx.value(key + ".rho", res.spectral_radius, "1", "its open-loop max |multiplier|")
        ctx.value(key + ".step_length", res.step_length, "m", "its step length")
        ctx.value(key + ".iterations", res.iterations, "", "trust-region iterations")
        ctx.value(key + ".limit_cycles", res.evaluations, "", "limit cycles computed")
        rows.append([rho_max, res.status, res.eta, res.spectral_radius, res.step_length])
        if res.gait is not None and np.isfinite(res.eta) and res.status != "infeasible":
            points.append((res.spectral_radius, res.eta))
    ctx.table(
        "stability_tradeoff",
        f"Stability-aware optimization from the {st['tradeoff_start']} gait (fully actuated, "
        "open loop): min eta subject to max |multiplier| <= rho_max, by continuation from "
        "the tightest bound",
        ["rho_max", "status", "eta", "max |multiplier|", "step length [m]"],
        rows,
    )
    tps = [TradeoffPoint(str(i), start, e, r, "feedforward") for i, (r, e) in enumerate(points)]
    front = [(p.spectral_radius, p.eta) for p in pareto_front(tps)]
    fig = plots.new_figure(6.5, 4.5)
    plot_stability_tradeoff(fig.add_subplot(), points, front)
    ctx.save_figure(
        fig,
        "stability_tradeoff",
        "Stability-aware optimization: cost of transport against the open-loop spectral "
        f"radius, from the {st['tradeoff_start']} gait (the point at the largest rho) with "
        "a bound on rho; the Pareto front is the eta-vs-stability curve.",
        svg=False,
    )


def _stability_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    parts = [
        "The paper leaves open whether its optimal gaits are stable and what tracking them "
        "costs. Each gait was replayed open loop (feedforward; a DMOC gait with its "
        "piecewise-constant interval torques, as DMOC applies them) and tracked by joint PD "
        "(pd-time), a phase-indexed virtual-constraint controller (phase) and a time-varying "
        "LQR (lqr-time, gains by the periodic discrete-time Riccati equation on the lifted "
        "step-to-step map, along the replay's own limit cycle); the table gives the largest "
        "Floquet multiplier modulus, the basin radius, the largest recovered push and the "
        "cost of transport of the simulated walk, on the nominal plant and with one "
        "parameter off by 10 %."
    ]
    for name in r["settings"]["gaits"]:
        if f"{name}.feedforward.max_abs_multiplier" not in v:
            continue
        stable = v[f"{name}.feedforward.stable"]["value"]
        text = (
            f"The {name} gait is {'stable' if stable else 'UNSTABLE'} as it is: its open-loop "
            f"replay has max |multiplier| {val(r, f'{name}.feedforward.max_abs_multiplier')} "
            f"and walks at eta = {val(r, f'{name}.feedforward.eta_nominal')} (continuous "
            f"|power|) against {val(r, f'{name}.feedforward.eta_reference')} for the gait "
            "file"
        )
        if f"{name}.lqr-time.max_abs_multiplier" in v:
            text += (
                f"; the LQR tracker brings max |multiplier| to "
                f"{val(r, f'{name}.lqr-time.max_abs_multiplier')} at eta = "
                f"{val(r, f'{name}.lqr-time.eta_nominal')}"
            )
        if f"{name}.pd-time.max_abs_multiplier" in v:
            text += (
                f", joint PD to {val(r, f'{name}.pd-time.max_abs_multiplier')} at eta = "
                f"{val(r, f'{name}.pd-time.eta_nominal')}"
            )
        if v.get(f"{name}.phase.applicable", {}).get("value") is False:
            text += (
                "; the phase controller does not apply (the stance angle is not monotone "
                "over the step)"
            )
        parts.append(text + ".")
    if any(k.endswith(".feedforward.eta_nominal") and k.startswith("optimal") for k in v):
        parts.append(
            "A DMOC gait's own eta counts the work of each interval as its torque times the "
            "change of the angles over it; the continuous walk under the same "
            "piecewise-constant torques pays for the instantaneous power, whose sign "
            "changes within an interval cancel in that product but not in the integral of "
            "|power|."
        )
    bounds = sorted(k[: -len(".rho_max")] for k in v if k.endswith(".rho_max"))
    if bounds:
        curve = "; ".join(
            f"rho <= {val(r, b + '.rho_max')}: eta = {val(r, b + '.eta')} at rho = "
            f"{val(r, b + '.rho')} ({v[b + '.status']['value']})"
            for b in bounds
        )
        parts.append(
            f"Stability-aware optimization (beyond the paper; open loop, fully actuated, from "
            f"the {r['settings']['tradeoff_start']} gait, torque profile of "
            f"{r['settings']['tradeoff_knots']} knots): {curve}."
        )
    return " ".join(parts)


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "stability",
    "Beyond the paper: stability, robustness and cost of tracking",
    "paper Sec. VI, open questions",
    _stability_settings,
    _stability_run,
    _stability_summary,
)

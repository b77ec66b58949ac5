"""One optimal periodic gait: :func:`optimize_gait` (solve, mesh check, validation) and
its result :class:`OptimalGait`, :func:`solve_one_shot`, the continuations to hip-only
actuation and the shipped hip-only optima (:func:`underactuated_optimum`,
:func:`underactuated_optimum_strict`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.cost_of_transport import cost_of_transport
from ..analysis.validation import GaitValidation, ValidationTolerances, validate_gait
from ..conventions import ACTUATOR_NAMES, input_names, state_to_dict
from ..gait_file import Gait
from ..hybrid import ground_distance
from ..ocp.periodic_gait import PeriodicGaitProblem, crossing_node, resample_path
from ..ocp.settings import FORMULATIONS, GaitRequestError, GaitSettings
from ..solvers import SQPOptions
from .nested import solve_nested
from .nlp import GAIT_SQP_CONTINUATION_OPTIONS, SolverReport, solve_nlp
from .seeds import (
    controlled_symmetries_guess,
    inside_step_time,
)

Array = NDArray[Any]


# ============================================================================================
# Results
# ============================================================================================
@dataclass(frozen=True)
class OptimalGait:
    """An optimized periodic gait with its figures (JSON via :meth:`to_dict`).

    Attributes
    ----------
    eta : specific cost of transport (1) at N intervals
    step_length : m; step_time : s; speed : m/s (``d / T``)
    peak_torque : N m, ``{"ankle": ..., "hip": ...}`` max |interval average| (ankle 0 when
        underactuated)
    hip_torque_start : N m, hip torque on the first interval (the paper's ``u_2(0)``)
    start_state, end_state : (4,) post-impact state at t = 0 and pre-impact state at T
    impact_loss_bound : ``Delta T_impact / (W d)``, the lower bound of eta for this step
    positive_work, negative_work : J over the step
    valid : passed :func:`validate_gait`; validation : its figures
    solver : SolverReport; formulation : "one-shot" or "nested"
    settings : GaitSettings; start_label : which initial guess produced it
    gait : the step as a Gait (the library's gait file)
    """

    eta: float
    step_length: float
    step_time: float
    speed: float
    peak_torque: dict[str, float]
    hip_torque_start: float
    start_state: Array
    end_state: Array
    impact_loss_bound: float
    positive_work: float
    negative_work: float
    valid: bool
    validation: GaitValidation | None
    solver: SolverReport
    formulation: str
    settings: GaitSettings
    start_label: str
    gait: Gait = field(repr=False)

    @property
    def converged(self) -> bool:
        return self.solver.status == "converged"

    def to_dict(self) -> dict[str, Any]:
        """Named fields with units in the names where they are not obvious."""
        return {
            "eta": self.eta,
            "step_length_m": self.step_length,
            "step_time_s": self.step_time,
            "speed_mps": self.speed,
            "peak_torque_Nm": dict(self.peak_torque),
            "hip_torque_start_Nm": self.hip_torque_start,
            "start_state": state_to_dict(self.start_state),
            "end_state": state_to_dict(self.end_state),
            "impact_loss_lower_bound": self.impact_loss_bound,
            "positive_work_J": self.positive_work,
            "negative_work_J": self.negative_work,
            "valid": self.valid,
            "validation": None if self.validation is None else self.validation.to_dict(),
            "solver": self.solver.to_dict(),
            "formulation": self.formulation,
            "start": self.start_label,
            "settings": self.settings.to_dict(),
            "params": self.settings.params.to_dict(),
        }


def optimal_gait_result(
    problem: PeriodicGaitProblem,
    z: Array,
    report: SolverReport,
    formulation: str,
    label: str,
    validation: GaitValidation | None,
) -> OptimalGait:
    v = problem.unpack(z)
    p = problem.params
    meta = {
        "producer": "compass_dmoc.hybrid_dmoc",
        "formulation": formulation,
        "status": report.status,
        "start": label,
        "eta": problem.objective(z),
    }
    cot = cost_of_transport(
        v["q"],
        v["u"],
        problem.actuation,
        p,
        v["end_velocity"],
        quadrature=problem.settings.cost_quadrature,
        dq=problem.nodal_velocities(z),
        step_time=v["step_time"],
        per_actuator=problem.per_actuator,
    )
    ubar = 0.5 * (v["u"][:-1] + v["u"][1:])
    names = input_names(problem.actuation)
    peak = {a: 0.0 for a in ACTUATOR_NAMES}
    hip0 = 0.0
    for i, nm in enumerate(names):
        key = {"tau_theta_s": "ankle", "tau_theta_ns": "hip"}.get(nm, nm)
        peak[key] = float(np.max(np.abs(ubar[:, i])))
        if key == "hip":
            hip0 = float(ubar[0, i])
    d = float(ground_distance(p, v["q"][-1]))
    valid = bool(validation.valid) if validation is not None else False
    if report.status != "converged":
        valid = False
    meta.update({"valid": valid, "step_length_m": d, "step_time_s": v["step_time"]})
    if validation is not None:
        meta.update({"eta_2N": validation.eta_2N, "eta_replay": validation.eta_replay,
                     "replay_state_error": validation.replay_state_error})  # fmt: skip
    gait = problem.to_gait(z, name=f"optimal-{problem.actuation.value}", meta=meta)
    return OptimalGait(
        eta=cot.eta,
        step_length=d,
        step_time=v["step_time"],
        speed=d / v["step_time"],
        peak_torque=peak,
        hip_torque_start=hip0,
        start_state=np.concatenate([v["q"][0], v["start_velocity"]]),
        end_state=np.concatenate([v["q"][-1], v["end_velocity"]]),
        impact_loss_bound=cot.lower_bound,
        positive_work=cot.positive_work,
        negative_work=cot.negative_work,
        valid=valid,
        validation=validation,
        solver=report,
        formulation=formulation,
        settings=problem.settings,
        start_label=label,
        gait=gait,
    )


def solve_one_shot(
    settings: GaitSettings,
    guess: Gait | None = None,
    label: str = "controlled-symmetries",
    max_iterations: int = 3000,
    method: str = "auto",
    sqp_options: SQPOptions | None = None,
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Build :class:`PeriodicGaitProblem` around ``guess`` (its crossing node, its values) and
    solve it with :func:`solve_nlp` (``method``: "sqp", our SQP, or "trust-constr";
    ``sqp_options``: the SQP's, default :data:`GAIT_SQP_OPTIONS`); returns ``(problem, z,
    report)``."""
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    kc = crossing_node(resample_path(g, settings.intervals))
    problem = PeriodicGaitProblem(settings, crossing_node=kc)
    z, _, report = solve_nlp(
        problem, problem.initial_guess(g), max_iterations=max_iterations, method=method,
        sqp_options=sqp_options,
    )  # fmt: skip
    return problem, z, report


def mesh_check_eta(
    settings: GaitSettings,
    optimum: Gait,
    guess: Gait | None = None,
    method: str = "auto",
    multipliers: ArrayLike | None = None,
) -> float | None:
    """eta of the same gait re-optimized on 2N intervals (validation item 3), or None.

    A continuation from the N-interval optimum (its local minimum, continued to the finer
    grid by :meth:`PeriodicGaitProblem.initial_guess`, with
    :data:`GAIT_SQP_CONTINUATION_OPTIONS`), with ``multipliers`` (the N problem's equality
    multipliers at ``optimum``, as :func:`solve_nlp` returns them) prolonged to the fine
    grid as the SQP's dual start (:meth:`PeriodicGaitProblem.prolong_multipliers`; None:
    the SQP's own start). Else from ``guess``: a fresh start may land in another local
    minimum, whose eta says nothing about the discretization error of this one.

    The default is the SQP's own dual start. Measured at the CLI defaults
    (``bench/mesh_check.py``, three round-off perturbations of the start each, load 5-8,
    CPU): fully actuated, 60-103 iterations, median 18.7 s, with the SQP's own start against
    73-101 iterations, median 96 s, with the prolonged multipliers; hip only, 10-16
    iterations, median 3.9 s, against 7-10, median 1.7 s. With the N optimum's multipliers
    the first fully actuated QPs carry the Lagrangian's whole negative curvature while the
    prolonged path still violates the clearance half-planes at the new mid-stance node
    (0.0107 rad), and most QPs at the decreased ``delta`` end on ProxQP's budget.

    The 2N solve runs to the SQP's full tolerance: this NLP is nearly an LP (its reduced
    Hessian's flattest curvature ~1e-7 per (N m)^2), so a KKT residual bounds no distance to
    the optimum and no error of eta (measured, fully actuated default, N = 60: eta fell
    0.6 % over iterations 13 to 55 while the SQP's stationarity measure stayed between 1e-4
    and 2.5e-3). The fine NLP has several local minima within 1e-3 of each other (eta
    0.0088887 to 0.0088960 there); which one a solve ends in, and its iteration count,
    change with round-off.
    """
    fine = settings.with_(intervals=2 * settings.intervals)
    start = inside_step_time(optimum, settings.bounds)
    problem = PeriodicGaitProblem(
        fine, crossing_node=crossing_node(resample_path(start, fine.intervals))
    )
    z0 = problem.initial_guess(start)
    lam0 = None
    if multipliers is not None:
        lam0 = problem.prolong_multipliers(PeriodicGaitProblem(settings), multipliers, z0)
    z, _, report = solve_nlp(
        problem, z0, method=method, sqp_options=GAIT_SQP_CONTINUATION_OPTIONS, lam0=lam0
    )
    if report.status == "converged":
        return float(problem.objective(z))
    if guess is not None:
        pf, zf, rf = solve_one_shot(fine, guess, "mesh check", method=method)
        if rf.status == "converged":
            return float(pf.objective(zf))
    return None


def optimize_gait(
    settings: GaitSettings,
    guess: Gait | None = None,
    label: str = "controlled-symmetries",
    formulation: str = "one-shot",
    validate: bool = True,
    tolerances: ValidationTolerances | None = None,
    method: str = "auto",
    max_iterations: int = 3000,
) -> OptimalGait:
    """Optimize one periodic gait from one initial guess, then validate it.

    ``formulation``: "one-shot" (default) or "nested" (:func:`solve_nested`); ``method``: the
    one-shot solver (:func:`solve_nlp`: our SQP, or "trust-constr"); ``max_iterations`` caps
    the N-interval solve (a bound on a costly start of a multi-start search). A hip-only
    request takes a full-actuation guess's hip torque (least squares, see
    :meth:`PeriodicGaitProblem.initial_guess`). Validation re-solves the one-shot problem at 2N
    intervals (:func:`mesh_check_eta`) and replays the torques. Never raises for a failing
    solve: the result has ``valid = False``.
    """
    settings.check()
    if formulation not in FORMULATIONS:
        raise GaitRequestError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    if formulation == "one-shot":
        problem, z, report = solve_one_shot(
            settings, guess, label, max_iterations=max_iterations, method=method
        )
    else:
        problem, z, report = solve_nested(settings, guess)
    validation = None
    if validate and report.status == "converged":
        gait = problem.to_gait(z)
        g0 = guess if guess is not None else controlled_symmetries_guess(settings.params)
        eta_f = mesh_check_eta(settings, gait, g0, method)
        validation = validate_gait(gait, eta_f, problem.objective(z), tolerances)
    return optimal_gait_result(problem, z, report, formulation, label, validation)

"""Settings, statuses and result of :func:`compass_dmoc.solvers.sqp.solve_sqp`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from ..nlp import Array

STATUSES = ("converged", "max_iterations", "infeasible", "qp_failed", "line_search_failed")


@dataclass(frozen=True)
class SQPOptions:
    """Settings of :func:`solve_sqp` (defaults in brackets).

    tol_stationarity [1e-8], tol_violation [1e-10], max_iterations [100],
    dense_below: use dense ProxQP below this many variables [60],
    qp_eps_abs, qp_eps_rel: ProxQP tolerances [1e-10, 1e-14] (the relative part absorbs
    the round-off floor of ``J^T y``, which grows like 1/h); with ``qp_inexact``,
    ``qp_eps_abs`` is the tolerance of the QPs near the solution, qp_max_iter [1000],
    qp_mu_eq, qp_rho: ProxQP's equality penalty and proximal weight [1e-10, 1e-6]
    (a small ``mu_eq`` makes each QP little more than one regularized KKT solve),
    armijo [1e-4], backtrack [0.5], max_backtracks [30], second_order_correction [True],
    kappa: curvature threshold of the inertia test [1e-10], delta_min [1e-8],
    delta_max [1e10], penalty_margin [1.1], restoration_iterations [60],
    tol_infeasible: relative stationarity of ||c||^2 that, with stalled progress,
    declares infeasibility (see ``_restoration``) [1e-5],
    verbose: print the iteration log to stderr [False],
    qp_lift_hessian: give sparse ProxQP the lifted QP with a block-diagonal Hessian
    (:mod:`compass_dmoc.solvers.sqp.lifting`) [True],
    qp_lift_block: largest block of variables whose Hessian couplings are kept [8],
    qp_direct: for comparison only (the QPs of this SQP go to ProxQP): solve a QP without
    inequality rows (and no variable bounds) by a banded LU of its KKT system
    (:class:`_BandedKKT`) instead, ProxQP only where that system is singular or its band
    too wide [False],
    qp_inexact: inexact SQP, QP tolerance ``clip(qp_inexact_factor * min(violation,
    stationarity), qp_eps_abs, qp_eps_max)`` [True, 1e-2, 1e-6],
    qp_mu_decrease: let ProxQP decrease ``mu_eq`` below ``qp_mu_eq`` [False],
    qp_settings: further ProxQP settings as ``(name, value)`` pairs, applied last [()],
    qp_eps_primal_inf: ProxQP's primal infeasibility threshold; a QP it reports infeasible,
    or that hits its iteration limit, is declared infeasible only if an LP on its linearized
    rows agrees (then no retries: the restoration phase follows); 0 turns ProxQP's test
    off [1e-4], qp_probe_iter: ProxQP iterations of a step's first QP before that LP test;
    a feasible QP then continues with the whole ``qp_max_iter`` budget [50],
    qp_resumes: how many times a QP that hit ``qp_max_iter`` at an iterate meeting its
    linearized rows with positive curvature continues for another ``qp_max_iter``
    iterations at the same ``delta`` before ``delta`` is raised [0].

    Globalization for degenerate, nearly LP-like problems (:mod:`compass_dmoc.solvers.sqp.loop`,
    "Regularized steps"; the defaults keep the plain method):
    qp_retries: QP solves at a larger ``delta`` after ProxQP hits its iteration limit [3],
    qp_step_check: reject a QP solution with ``||J d + c||_inf > qp_step_check *
    max(||c||_inf, tol_violation)`` (0: off) [0],
    delta_initial: ``delta`` of the first QP [0], delta_decrease: divisor of ``delta``
    from one iteration to the next [4], delta_raise: its factor when the curvature test
    or a step fails [10], delta_kkt: cap ``delta <= delta_kkt * max(stationarity,
    violation)`` (proximal SQP; 0: off) [0],
    step_regularizations: how many times a rejected full step (merit up, constraint
    violation not) is replaced by the QP step at ``delta_raise * delta`` before
    backtracking [0], delta_reject_min: smallest ``delta`` of such a re-solve [1e-8],
    delta_keep: after a re-solved or backtracked step the next iteration starts from
    ``delta_keep * delta / (alpha * delta_decrease)`` [2], delta_hold: after a step
    whose first QP needed a larger ``delta`` than the decreased (or KKT-capped) one, this
    many iterations start from the ``delta`` that worked, neither decreased nor capped [0],
    soc_qp: second-order correction by re-solving the QP with ``c(x + d) - J d`` (bounds
    kept) rather than the least-norm equality correction [False],
    penalty: "scalar" (one ``nu``) or "powell" (one weight per row) [scalar],
    penalty_floor: smallest per-row weight [1e-6], penalty_relative: and at least this
    fraction of the largest one [0],
    multipliers_least_squares: without ``lam0``, start from the least-squares multipliers
    of ``J^T lam = -grad f`` rather than zero [False],
    nonmonotone: accept a step against the largest merit of this many previous iterates
    (0: monotone) [0], nonmonotone_below: only where the violation is below this (near
    the feasible set, where the l1 merit's Maratos effect is) [1e-4],
    qp_relax: when no QP step is found, the factors ``theta`` (in order) of the relaxed
    linearization ``J d = -theta c`` to try before the restoration phase [()].

    Convex QPs for ProxQP (:mod:`compass_dmoc.solvers.sqp.convexity`):
    qp_bound_curvature: on each variable predicted to sit on a bound, curvature added to
    ``W`` to make its row diagonally dominant, times this factor (:func:`_bound_curvature`)
    [0: off],
    qp_inertia: raise ``delta`` before the QP until ``[[H, J^T], [J, -eps I]]`` has ``n``
    positive and ``m`` negative eigenvalues (a sparse ``LDL^T``) [False],
    max_cpu_seconds: stop with status ``max_iterations`` (and the best iterate) once the
    solve has used this much CPU time [s], checked before each iteration [inf].
    """

    tol_stationarity: float = 1e-8
    tol_violation: float = 1e-10
    max_iterations: int = 100
    dense_below: int = 60
    qp_eps_abs: float = 1e-10
    qp_eps_rel: float = 1e-14
    qp_max_iter: int = 1000
    qp_mu_eq: float = 1e-10
    qp_rho: float = 1e-6
    armijo: float = 1e-4
    backtrack: float = 0.5
    max_backtracks: int = 30
    second_order_correction: bool = True
    kappa: float = 1e-10
    delta_min: float = 1e-8
    delta_max: float = 1e10
    penalty_margin: float = 1.1
    restoration_iterations: int = 60
    tol_infeasible: float = 1e-5
    verbose: bool = False
    qp_lift_hessian: bool = True
    qp_lift_block: int = 8
    qp_direct: bool = False
    qp_inexact: bool = True
    qp_inexact_factor: float = 1e-2
    qp_eps_max: float = 1e-6
    qp_mu_decrease: bool = False
    qp_settings: tuple[tuple[str, Any], ...] = ()
    qp_retries: int = 3
    qp_step_check: float = 0.0
    delta_initial: float = 0.0
    delta_decrease: float = 4.0
    delta_raise: float = 10.0
    delta_kkt: float = 0.0
    step_regularizations: int = 0
    delta_reject_min: float = 1e-8
    delta_keep: float = 2.0
    soc_qp: bool = False
    penalty: str = "scalar"
    penalty_floor: float = 1e-6
    penalty_relative: float = 0.0
    multipliers_least_squares: bool = False
    nonmonotone: int = 0
    qp_relax: tuple[float, ...] = ()
    nonmonotone_below: float = 1e-4
    qp_eps_primal_inf: float = 1e-4
    qp_probe_iter: int = 50
    qp_resumes: int = 0
    delta_hold: int = 0
    qp_bound_curvature: float = 0.0
    qp_inertia: bool = False
    max_cpu_seconds: float = math.inf


@dataclass(frozen=True)
class SQPResult:
    """Outcome of :func:`solve_sqp`.

    Attributes
    ----------
    status : one of :data:`STATUSES`
    x : (n,) the solution, or the best iterate when not converged
    multipliers_eq : (m,) of ``c(x) = 0``
    multipliers_ineq : (m_in,) of ``l <= C x <= u`` (empty without such rows)
    multipliers_bounds : (n,) of ``lb <= x <= ub`` (zero where unbounded)
    objective, violation, stationarity : at ``x``
    iterations : SQP iterations (QP solves that produced a step)
    time_total, time_qp : wall time [s] of the solve and of the QP solves in it
    history : one dict per iteration (iteration, objective, violation, stationarity,
        step, alpha, delta, penalty, qp_time)
    message : human-readable detail of the status
    """

    status: str
    x: Array
    multipliers_eq: Array
    multipliers_ineq: Array
    multipliers_bounds: Array
    objective: float
    violation: float
    stationarity: float
    iterations: int
    time_total: float
    time_qp: float
    history: list[dict[str, float]] = field(default_factory=list, repr=False)
    message: str = ""

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def with_totals(
        self, iterations: int, time_total: float, time_qp: float, history: list[dict[str, float]]
    ) -> SQPResult:
        """A copy with summed statistics (for solves chained by continuation)."""
        return replace(
            self, iterations=iterations, time_total=time_total, time_qp=time_qp, history=history
        )

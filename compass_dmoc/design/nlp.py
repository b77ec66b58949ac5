"""Solving a periodic-gait NLP: :func:`solve_nlp` (our SQP on scaled variables with
:data:`GAIT_SQP_OPTIONS`, SciPy's trust-constr as finish or alternative), its
:class:`SolverReport`, :func:`variable_scales` and :func:`total_violation`."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..solvers import SQPOptions, solve_sqp

Array = NDArray[Any]


# ============================================================================================
# Solving the one-shot problem
# ============================================================================================
#: Scale of the objective seen by the NLP solver (eta ~ 1e-2 becomes ~ 1).
OBJECTIVE_SCALE: float = 100.0


@dataclass(frozen=True)
class SolverReport:
    """Statistics of one NLP solve.

    Attributes
    ----------
    method : which solver produced the answer: "sqp" (our :func:`compass_dmoc.solvers.solve_sqp`),
        "sqp+trust-constr" (the SQP did not converge, trust-constr finished: the "auto"
        default of :func:`solve_nlp`), "trust-constr" (SciPy's trust-region SQP / interior
        point, exact derivatives), or the nested formulation's description
    status : "converged", "max_iterations", "failed" or "infeasible"
    message : the solver's message
    iterations : NLP iterations; wall_time : s
    violation : max |c| at the returned point (plus bound / inequality violation)
    stationarity : the solver's optimality measure at the returned point
    inner_solves : inner DMOC solves (nested formulation; 0 for one-shot)
    """

    method: str
    status: str
    message: str
    iterations: int
    wall_time: float
    violation: float
    stationarity: float
    inner_solves: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def total_violation(problem: Any, z: Array) -> float:
    """Largest violation at ``z`` of ``problem``'s rows, bounds and linear inequalities:
    ``max(||c(z)||_inf, max(lb - z, z - ub, 0), max(l - C z, C z - u, 0))``.

    Parameters
    ----------
    problem : an NLP in :func:`compass_dmoc.solvers.solve_sqp`'s protocol (``constraints``,
        ``bounds``, ``linear_inequalities``); z : (n_variables,) its variables
    """
    c = np.asarray(problem.constraints(z))
    lb, ub = problem.bounds()
    viol = max(
        float(np.max(np.abs(c), initial=0.0)),
        float(np.max(lb - z, initial=0.0)),
        float(np.max(z - ub, initial=0.0)),
    )
    lin = problem.linear_inequalities()
    if lin is not None:
        cz = lin[0] @ z
        viol = max(
            viol, float(np.max(lin[1] - cz, initial=0.0)), float(np.max(cz - lin[2], initial=0.0))
        )
    return viol


#: :class:`~compass_dmoc.solvers.SQPOptions` of the one-shot periodic-gait NLP (see
#: :func:`solve_nlp`): proximal regularization started at 1 and tied to the KKT error,
#: a rejected step re-solved with a larger regularization before any backtrack, per-row
#: (Powell) l1 penalties, QP second-order corrections, a 3-step nonmonotone merit test
#: near the feasible set, least-squares initial multipliers, a relaxed linearization when
#: no QP step exists, a small ProxQP budget (a QP that is not convex for the current
#: ``delta`` is abandoned early and re-solved with a larger one), plain sparse ProxQP at
#: every size (the lifted QP of :mod:`compass_dmoc.solvers.sqp` is slower here: the ``T`` column
#: couples every node; measured at N = 24: 140 vs 7 ms per solved QP). Each was needed on
#: the fully actuated problem at N = 8..24 (measured).
#:
#: The budget is 10 outer ProxQP iterations of at most 12 inner (semismooth Newton) ones.
#: Nearly every gait QP is nonconvex on the null space of its equality rows (reduced
#: Hessian eigenvalue about -7.6 at N = 30, far beyond any usable ``delta``; the bounds
#: make it solvable), and one that ProxQP cannot finish spends its inner iterations on a
#: nonconvex inner problem: with 30 inner iterations such a QP cost 100-400 ms (80-236
#: inner iterations at ~1.2 ms), a solved one 10-30 ms (2-55), and the rejected QPs were
#: 88 % of the QP time. Measured with 12 (CPU, OMP_NUM_THREADS=1, SQP alone; eta, solves,
#: QP seconds with 30 -> 12): full default N = 30 60 -> 38 iterations, 166 -> 82 QP solves,
#: 12.9 -> 3.3 s (eta 0.0087900 -> 0.0087986, a neighbouring local optimum); hip only N =
#: 30 16 -> 21 iterations, 7.4 -> 2.6 s; N = 24 full 27 -> 33 iterations, 2.2 -> 2.0 s;
#: its 2N re-solve (N = 60 from the N optimum) 83 -> 66 iterations, 81 -> 21 s (eta
#: 0.0088887 -> 0.0085744, from the other N optimum). (8 inner iterations: 5.1 / 6.1 / 1.4
#: s on the first three, 15: 2.9 / 3.1 / 2.2 s; 4 outer iterations instead of 10, or 5 of
#: 20 inner ones: more QPs fail and are resumed, 9.6 and 11.7 s on the first.)
#:
#: Convex QPs (``qp_bound_curvature`` 2, ``qp_inertia``; :mod:`compass_dmoc.solvers.sqp`, "Convex
#: QP subproblems"). Measured, CPU, OMP_NUM_THREADS=1, validation included, ``compass-dmoc
#: gait``: fully actuated 21.9 -> 5.9 s (QPs 203 -> 109, failed 63 -> 13; N solve 3.3 ->
#: 1.6 s, eta 0.0087986 -> 0.0087930, a lower neighbouring optimum; 2N solve 18.4 -> 4.1
#: s), hip only 13.4 -> 5.4 s (QPs 87 -> 64, failed 42 -> 23; the same optima at N and
#: 2N). Factor 1: 10.8 and 7.0 s; a constant curvature 1e4 instead of the Gershgorin one:
#: 13.2 and 5.4 s, and on ``min -x0^2 + x1^2 s.t. x1 = 0.1 x0, |x| <= 1`` ProxQP could not
#: meet its absolute tolerance at the optimum (the step of the bound variable, scaled by
#: 1e4, in the dual residual): ``qp_failed``.
#: CPU-time budget [s] of one SQP solve of the gait NLP (``SQPOptions.max_cpu_seconds``). The
#: CLI's default solves take 1-3 s, N = 48 ones 2-25 s; a solve that stalls (measured: hip
#: only, d >= 0.5 m, N = 30, a restoration phase creeping along the round-off floor of
#: ``||c||``, more than 1200 s) stops here with its best iterate instead.
GAIT_SQP_CPU_SECONDS = 120.0

GAIT_SQP_OPTIONS = SQPOptions(
    max_iterations=500,
    tol_stationarity=1e-8,
    tol_violation=1e-10,
    dense_below=0,
    qp_lift_hessian=False,
    qp_eps_abs=1e-10,
    qp_max_iter=10,
    qp_settings=(("max_iter_in", 12),),
    qp_retries=15,
    qp_resumes=4,
    qp_relax=(0.5, 0.1, 0.01),
    multipliers_least_squares=True,
    qp_step_check=0.5,
    delta_initial=1.0,
    delta_decrease=4.0,
    delta_raise=4.0,
    delta_kkt=1.0,
    step_regularizations=8,
    delta_reject_min=1e-8,
    delta_keep=2.0,
    soc_qp=True,
    penalty="powell",
    nonmonotone=3,
    qp_bound_curvature=2.0,
    qp_inertia=True,
    max_cpu_seconds=GAIT_SQP_CPU_SECONDS,
)

#: :data:`GAIT_SQP_OPTIONS` for a solve started at an optimum of the same NLP on a coarser
#: grid (the 2N mesh check, :func:`~compass_dmoc.design.optimize.mesh_check_eta`): after a step
#: whose first QP needed a larger ``delta``, three iterations keep that ``delta``
#: (``delta_hold``). Measured, fully actuated default (N = 30 -> 60): at 2N nearly every
#: step's first QP, at the decreased or KKT-capped ``delta``, was not convex and cost its
#: whole ProxQP budget (3-10 s, against 0.5-1 s for the QP that then worked); with the
#: hold 37 iterations, 70 s CPU instead of 39, 150 s, the same optimum (eta 0.0088998).
#: (Holding 1 iteration: 31, 83 s; least-squares multipliers of the active inequality rows
#: at the interpolated start: 70 iterations, worse.) Not on the N solve, whose path from
#: the controlled-symmetries seed it would change.
GAIT_SQP_CONTINUATION_OPTIONS = replace(GAIT_SQP_OPTIONS, delta_hold=3)

#: Solvers of :func:`solve_nlp`.
#: ``solve_nlp`` methods: "auto" (our SQP, then trust-constr if the SQP did not converge),
#: "sqp" (ours only), "trust-constr" (SciPy's only).
NLP_METHODS: tuple[str, ...] = ("auto", "sqp", "trust-constr")


def variable_scales(problem: Any) -> Array:
    """Typical magnitudes of the variables (n,): the torques in units of the torque limit
    (100 N m by default), everything else 1. Measured at the fully actuated optimum (N =
    8 and 24): the reduced Hessian's flattest directions are pure torque directions, with
    curvature ~1e-7 per (N m)^2 unscaled, ~1e-3 per unit scaled; without this scaling the
    regularization ``delta I`` of the SQP dominates them and the SQP creeps."""
    core = getattr(problem, "core", problem)
    scales = np.ones(int(core.n_variables))
    slices = getattr(core, "slices", None)
    if slices is not None and "u" in slices:
        lims = core.torque_limits()
        lim = float(np.min(lims)) if np.all(np.isfinite(lims)) else 100.0
        scales[slices["u"]] = max(lim, 1.0)
    cols = getattr(problem, "fcols", None)
    return scales[np.asarray(cols, dtype=np.int64)] if cols is not None else scales


class _ScaledNLP:
    """``problem`` in the variables ``y = z / s`` with the objective times ``scale``: the
    patterns of the Jacobian, Hessian and inequality rows are kept (values rescaled in
    place), so the SQP's QP is set up once."""

    def __init__(self, problem: Any, scale: float, s: Array) -> None:
        self.problem, self.scale, self.s = problem, float(scale), np.asarray(s, dtype=float)
        self.n_variables = problem.n_variables
        self.n_equalities = problem.n_equalities

    def _cols(self, mat: Any) -> sp.csc_matrix:
        out = sp.csc_matrix(mat, copy=True)
        out.data = out.data * self.s[np.repeat(np.arange(out.shape[1]), np.diff(out.indptr))]
        return out

    def objective(self, y: Array) -> float:
        return self.scale * float(self.problem.objective(self.s * y))

    def gradient(self, y: Array) -> Array:
        return self.scale * self.s * np.asarray(self.problem.gradient(self.s * y))

    def constraints(self, y: Array) -> Array:
        return np.asarray(self.problem.constraints(self.s * y))

    def jacobian(self, y: Array) -> sp.csc_matrix:
        return self._cols(self.problem.jacobian(self.s * y))

    def lagrangian_hessian(self, y: Array, lam: Array) -> sp.csc_matrix:
        w = self._cols(self.problem.lagrangian_hessian(self.s * y, np.asarray(lam) / self.scale))
        w.data = w.data * (self.scale * self.s[w.indices])
        return w

    def bounds(self) -> tuple[Array, Array]:
        lb, ub = self.problem.bounds()
        return np.asarray(lb) / self.s, np.asarray(ub) / self.s

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        lin = self.problem.linear_inequalities()
        return None if lin is None else (self._cols(lin[0]), lin[1], lin[2])


def solve_nlp(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int = 3000,
    tolerance: float | None = None,
    objective_scale: float = OBJECTIVE_SCALE,
    feasibility_tolerance: float = 1e-8,
    method: str = "auto",
    sqp_options: SQPOptions | None = None,
    lam0: ArrayLike | None = None,
) -> tuple[Array, Array, SolverReport]:
    r"""Solve ``min f s.t. c = 0, l <= C z <= u, lb <= z <= ub`` with exact derivatives.

    ``method="auto"`` (default): our SQP (below); if it does not converge, trust-constr from
    its last iterate (moved off the step-time bounds), else from ``z0``; the report's
    ``method`` says which solver produced the answer ("sqp" or "sqp+trust-constr").
    Measured (N = 24, floors 0.1..0.6 m, ``bench/gait_sqp_grid.py``): the SQP alone converges
    at all six floors fully actuated and at 0.1..0.4 m hip only (at 0.5 and 0.6 m its
    restoration phase does not converge).

    ``method="sqp"``: our :func:`compass_dmoc.solvers.solve_sqp` on
    ``objective_scale * f`` in the scaled variables of :func:`variable_scales`, with
    :data:`GAIT_SQP_OPTIONS` (``sqp_options`` replaces them; ``max_iterations`` caps the
    iterations; ``tolerance``, if given, the scaled stationarity tolerance, else the
    options' 1e-8; converged means the SQP's KKT test passed and the re-checked violation
    is <= ``feasibility_tolerance``). This NLP is nearly an LP
    (the cost is an l1 norm of the interval works, the optimum puts all positive work into
    one interval) with a nearly singular reduced Hessian in the torques, indefinite
    Lagrangian Hessians away from it and bilinear work rows: the plain SQP's first QPs
    (``W ~ 0`` at ``lam = 0``) are unbounded LPs that ProxQP cannot finish, and its scalar
    l1 merit rejected good steps. ``method="trust-constr"``: SciPy's trust-region SQP /
    barrier method on the same derivatives (kept for comparison).

    ``lam0``: the SQP's initial equality multipliers (those of ``problem``, as returned
    here; trust-constr starts from its own), e.g. a coarser grid's optimum prolonged.

    Returns ``(z, lam_eq, report)``; never raises on a numerical failure.
    """
    if method not in NLP_METHODS:
        raise ValueError(f"method must be one of {NLP_METHODS}, got {method!r}")
    if method == "auto":
        return _solve_nlp_auto(
            problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
            sqp_options, lam0,
        )  # fmt: skip
    if method == "sqp":
        return _solve_nlp_sqp(
            problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
            sqp_options, lam0,
        )  # fmt: skip
    return _solve_nlp_trust_constr(
        problem, z0, max_iterations, 1e-9 if tolerance is None else tolerance, objective_scale,
        feasibility_tolerance,
    )  # fmt: skip


def _solve_nlp_auto(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float | None,
    objective_scale: float,
    feasibility_tolerance: float,
    sqp_options: SQPOptions | None,
    lam0: ArrayLike | None = None,
) -> tuple[Array, Array, SolverReport]:
    z, lam, rep = _solve_nlp_sqp(
        problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
        sqp_options, lam0,
    )  # fmt: skip
    if rep.status in ("converged", "infeasible"):
        # "infeasible" is the restoration phase's certificate (a stationary point of the
        # constraint violation away from zero): trust-constr from there ends infeasible
        # too, after its whole iteration budget (measured: 360 s for d >= 0.9 m with
        # |u| <= 5 N m, N = 30)
        return z, lam, rep
    lb, ub = problem.bounds()
    starts = []
    if np.all(np.isfinite(z)):
        # a warm start exactly on a bound of T stalls trust-constr's barrier
        zs = z.copy()
        cols = problem.positive_columns if hasattr(problem, "positive_columns") else []
        for c in np.asarray(cols, dtype=np.int64):
            width = ub[c] - lb[c]
            if np.isfinite(width) and width > 0.0:
                zs[c] = np.clip(zs[c], lb[c] + 1e-4 * width, ub[c] - 1e-4 * width)
        starts.append(zs)
    starts.append(np.asarray(z0, dtype=float))
    tol = 1e-9 if tolerance is None else tolerance
    best = (z, lam, rep)
    for start in starts:
        zt, lt, rt = _solve_nlp_trust_constr(
            problem, start, max_iterations, tol, objective_scale, feasibility_tolerance
        )
        if rt.status == "converged":
            msg = f"SQP {rep.status} ({rep.message}), {rep.iterations} iterations; {rt.message}"
            iters, wall = rep.iterations + rt.iterations, rep.wall_time + rt.wall_time
            done = replace(
                rt, method="sqp+trust-constr", message=msg, iterations=iters, wall_time=wall
            )
            return zt, lt, done
        if rt.violation < best[2].violation:
            best = (zt, lt, rt)
    return best


def _nlp_status(sqp_status: str, viol: float, feasibility_tolerance: float) -> str:
    if sqp_status == "converged" and viol <= feasibility_tolerance:
        return "converged"
    if sqp_status == "infeasible":  # the restoration phase's certificate, nothing less
        return "infeasible"
    return "max_iterations" if sqp_status == "max_iterations" else "failed"


def _solve_nlp_sqp(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float | None,
    objective_scale: float,
    feasibility_tolerance: float,
    sqp_options: SQPOptions | None,
    lam0: ArrayLike | None = None,
) -> tuple[Array, Array, SolverReport]:
    t0 = time.perf_counter()
    base = sqp_options if sqp_options is not None else GAIT_SQP_OPTIONS
    opts = replace(
        base,
        max_iterations=min(base.max_iterations, int(max_iterations)),
        tol_stationarity=base.tol_stationarity if tolerance is None else float(tolerance),
    )
    s = variable_scales(problem)
    scaled = _ScaledNLP(problem, objective_scale, s)
    lb, ub = problem.bounds()
    y0 = np.clip(np.asarray(z0, dtype=float), lb, ub) / s
    try:
        # the scaled NLP's multipliers are objective_scale times the problem's
        lam_y = None if lam0 is None else float(objective_scale) * np.asarray(lam0, dtype=float)
        res = solve_sqp(scaled, y0, lam0=lam_y, options=opts)
        z = res.x * s
        lam = res.multipliers_eq / float(objective_scale)
        viol = total_violation(problem, z)
        report = SolverReport(
            "sqp",
            _nlp_status(res.status, viol, feasibility_tolerance),
            f"{res.status}: {res.message}",
            int(res.iterations),
            time.perf_counter() - t0,
            viol,
            float(res.stationarity),
        )
    except (ValueError, np.linalg.LinAlgError, FloatingPointError, ArithmeticError) as exc:
        z, lam = np.asarray(z0, dtype=float).copy(), np.zeros(problem.n_equalities)
        report = SolverReport(
            "sqp", "failed", f"solver error: {exc}", 0, time.perf_counter() - t0, math.inf,
            math.inf,
        )  # fmt: skip
    return z, lam, report


def _solve_nlp_trust_constr(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float,
    objective_scale: float,
    feasibility_tolerance: float,
) -> tuple[Array, Array, SolverReport]:
    """SciPy's ``trust-constr`` (Byrd-Omojokun trust-region SQP, barrier for the
    inequalities) on ``objective_scale * f`` with the exact sparse Jacobian and Hessian."""
    from scipy.optimize import Bounds, LinearConstraint, NonlinearConstraint, minimize

    t0 = time.perf_counter()
    z0a = np.asarray(z0, dtype=float)
    lb, ub = problem.bounds()
    sc = float(objective_scale)
    m = problem.n_equalities
    cons: list[Any] = [
        NonlinearConstraint(
            problem.constraints,
            0.0,
            0.0,
            jac=lambda z: problem.jacobian(z).tocsr(),
            hess=lambda z, v: problem.lagrangian_hessian(z, v, obj_factor=0.0),
        )
    ]
    lin = problem.linear_inequalities()
    if lin is not None:
        cons.append(LinearConstraint(lin[0], lin[1], lin[2]))
    zero = np.zeros(m)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                lambda z: sc * problem.objective(z),
                np.clip(z0a, lb, ub),
                jac=lambda z: sc * problem.gradient(z),
                hess=lambda z: sc * problem.lagrangian_hessian(z, zero),
                method="trust-constr",
                constraints=cons,
                bounds=Bounds(lb, ub, keep_feasible=_keep_feasible(problem)),
                options={"maxiter": max_iterations, "gtol": tolerance, "xtol": 1e-13, "verbose": 0},
            )
        z = np.asarray(res.x, dtype=float)
        lam = np.asarray(res.v[0], dtype=float) / sc
        viol = total_violation(problem, z)
        if res.status in (1, 2) and viol <= feasibility_tolerance:
            status = "converged"
        elif viol > 1e-4:
            status = "infeasible"
        elif res.status == 0:
            status = "max_iterations"
        else:
            status = "failed"
        report = SolverReport(
            "trust-constr",
            status,
            str(res.message),
            int(res.nit),
            time.perf_counter() - t0,
            viol,
            float(res.optimality),
        )
    except (ValueError, np.linalg.LinAlgError, FloatingPointError, ArithmeticError) as exc:
        z, lam = z0a.copy(), np.zeros(m)
        report = SolverReport(
            "trust-constr",
            "failed",
            f"solver error: {exc}",
            0,
            time.perf_counter() - t0,
            math.inf,
            math.inf,
        )
    return z, lam, report


def _keep_feasible(problem: Any) -> Array:
    """Variables whose bounds the solver must never leave (the step time: ``h > 0``)."""
    mask = np.zeros(problem.n_variables, dtype=bool)
    cols = getattr(problem, "positive_columns", None)
    if cols is not None:
        mask[np.asarray(cols, dtype=np.int64)] = True
    return mask

"""The SQP iteration, :func:`solve_sqp`.

* **Regularized steps** (options, off by default; :data:`compass_dmoc.design.
  GAIT_SQP_OPTIONS` turns them on). Made for NLPs that are nearly LPs with a nearly
  singular reduced Hessian (the periodic-gait NLP: an l1 cost of interval works, bilinear
  work rows): ``delta`` as a proximal term (started at ``delta_initial``, capped by
  ``delta_kkt`` times the KKT error so the steps become Newton steps near a solution); a
  rejected full step whose constraint violation did not grow is re-solved with a larger
  ``delta`` (a trust-region-like shrink of the step, ``step_regularizations``) before any
  backtrack; the second-order correction re-solves the QP with ``c(x + d) - J d``
  (``soc_qp``, bounds kept); one l1 weight per row (``penalty="powell"``); a nonmonotone
  merit test near the feasible set (``nonmonotone``); least-squares initial multipliers
  (at ``lam = 0`` the Hessian of such an NLP is ~0 and the first QP an unbounded-looking
  LP); a QP solution must satisfy its own linearization (``qp_step_check``: ProxQP
  stopped at its iteration limit can return a divergent iterate, which the plain method
  accepted); a QP stopped by its budget at an iterate that meets its rows with positive
  curvature continues at the same ``delta`` once a raise did not help (``qp_resumes``);
  and, when no QP step exists, the relaxed linearization ``J d = -theta c``
  (``qp_relax``) before the restoration phase.
* **Termination**: scaled stationarity ``||grad L||_inf / s_d <= tol_stationarity``
  (``s_d = max(100, (||lam||_1 + ||z||_1)/(m + m_in))/100``, as in IPOPT) and
  ``max(||c||_inf, bound violation) <= tol_violation``.

Numerical failures never raise: the result carries a status and the best iterate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..nlp import NLP, Array
from .convexity import _bound_curvature, _inertia_delta, _predicted_active
from .evaluator import _abs_max, _csc, _Evaluator, _finite
from .linesearch import _line_search, _Search
from .merit import _least_squares_multipliers
from .options import SQPOptions, SQPResult
from .qp import _QP
from .restoration import RestorationResult, _restoration
from .state import _feasibility_measures, _inequality_rows, _Iterate, _Setup, _State
from .step import _qp_step, _StepQP, _Trial


def solve_sqp(
    problem: NLP,
    x0: ArrayLike,
    lam0: ArrayLike | None = None,
    options: SQPOptions | None = None,
    callback: Callable[[dict[str, float]], None] | None = None,
) -> SQPResult:
    """Solve ``problem`` from ``x0`` (:mod:`compass_dmoc.solvers.sqp`); never raises on
    numerical failure."""
    opts = options or SQPOptions()
    t_start = time.perf_counter()
    n = int(problem.n_variables)
    m = int(problem.n_equalities)
    x = np.asarray(x0, dtype=float).copy()
    if x.shape != (n,):
        raise ValueError(f"x0 must have shape ({n},), got {x.shape}")
    lam = np.zeros(m) if lam0 is None else np.asarray(lam0, dtype=float).copy()

    # -- linear inequality rows: the problem's own, then finite variable bounds ---------
    lb, ub = (np.asarray(v, dtype=float) for v in problem.bounds())
    # start inside the simple bounds: every QP step keeps an iterate there, and the
    # restoration phase then minimizes the violation of the nonlinear rows alone
    x = np.clip(x, lb, ub)
    rows = _inequality_rows(problem, lb, ub, n)
    zin = np.zeros(rows.m)
    ev = _Evaluator(problem, rows.c, rows.lo, rows.up)
    dense = n < opts.dense_below
    qp = _QP(n, m, rows.m, dense, opts)
    c_t = rows.c.T if rows.c is not None else None  # a CSR view, built once
    setup = _Setup(problem, opts, n, m, rows, ev, qp, dense, t_start, callback, c_t)

    pt = _first_point(setup, x, lam, zin)
    if isinstance(pt, SQPResult):
        return pt
    if lam0 is None and opts.multipliers_least_squares:
        # lam = argmin ||grad f + J^T lam||: with lam = 0 the first QP's Hessian is the
        # objective's alone (here nearly zero: an unbounded LP for ProxQP)
        lam = _least_squares_multipliers(pt["J"], pt["g"])
    viol, stat = setup.measures(pt, lam, zin)
    s = _State(pt, lam, zin, viol, stat, delta_last=opts.delta_initial)
    _iterate(setup, s)
    return setup.result(s.status, s.message, s.reported(), s.it, s.qp_time, s.history)


def _first_point(setup: _Setup, x: Array, lam: Array, zin: Array) -> dict[str, Any] | SQPResult:
    """The evaluated starting point, or the ``qp_failed`` result where it cannot be
    evaluated or is not finite."""
    try:
        pt = setup.ev.point(x)
        setup.ev.derivatives(pt)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        point = _Iterate(x, lam, zin, math.nan, math.inf, math.inf)
        return setup.result("qp_failed", f"evaluation failed at x0: {exc}", point, 0, 0.0, [])
    if not _finite(pt["f"], pt["c"], pt["g"]):
        point = _Iterate(x, lam, zin, pt["f"], math.inf, math.inf)
        return setup.result(
            "qp_failed", "non-finite objective or constraints at x0", point, 0, 0.0, []
        )
    return pt


def _iterate(setup: _Setup, s: _State) -> None:
    """SQP iterations from ``s`` until a status is set: QP step, line search, update."""
    opts = setup.opts
    cpu_start = time.process_time()
    while True:
        s.keep_best()
        if s.viol <= opts.tol_violation and s.stat <= opts.tol_stationarity:
            s.status, s.message = "converged", "KKT conditions satisfied"
            return
        if s.it >= opts.max_iterations:
            s.status, s.message = "max_iterations", f"no convergence in {s.it} iterations"
            return
        if time.process_time() - cpu_start >= opts.max_cpu_seconds:
            s.status = "max_iterations"
            s.message = (
                f"CPU-time limit of {opts.max_cpu_seconds:g} s reached after {s.it} iterations"
            )
            return
        sub, delta = _subproblem(setup, s)
        trial, raised = _qp_step(sub, delta)
        if raised:
            s.hold = opts.delta_hold
        if trial.step is None:
            if _no_qp_step(setup, s, sub, trial.qst):
                continue
            return
        if _converged_by_qp_multipliers(setup, s, sub, trial):
            return
        search = _line_search(setup, s, sub, trial)
        s.qp_time += sub.t_qp
        if search.accepted is None:
            _line_search_failed(setup, s)
            return
        _accept(setup, s, sub, trial, search)


def _first_delta(opts: SQPOptions, s: _State) -> float:
    """The regularization ``delta`` the iteration's first QP starts from."""
    delta = 0.0 if s.delta_last == 0.0 else max(opts.delta_min, s.delta_last / opts.delta_decrease)
    if s.hold > 0:
        # the last decrease of delta gave a QP that had to be regularized again: start
        # from the delta that worked (each failed QP costs its whole ProxQP budget)
        s.hold -= 1
        delta = s.delta_last
    elif opts.delta_kkt > 0.0 and s.it > 0:
        # proximal (stabilized) SQP: the regularization falls with the KKT error, so
        # the steps become Newton steps near a solution even where the reduced Hessian
        # is nearly singular
        delta = max(opts.delta_min, min(delta, opts.delta_kkt * max(s.stat, s.viol)))
    return delta


def _subproblem(setup: _Setup, s: _State) -> tuple[_StepQP, float]:
    """The QP subproblem with inertia correction at the current point, and its ``delta``."""
    opts, rows, pt = setup.opts, setup.rows, s.pt
    w = _csc(setup.problem.lagrangian_hessian(pt["x"], s.lam))
    cx = rows.c @ pt["x"] if rows.c is not None else None
    lo_d = rows.lo - cx if cx is not None else None
    up_d = rows.up - cx if cx is not None else None
    delta = _first_delta(opts, s)
    if opts.qp_inexact:
        # inexact SQP: far from the solution a QP accurate to a fraction of the current
        # KKT error gives the same progress; near it, the tolerance falls to qp_eps_abs
        setup.qp.set_tolerance(
            min(opts.qp_eps_max, max(opts.qp_eps_abs, opts.qp_inexact_factor * min(s.viol, s.stat)))
        )
    t_qp = 0.0
    c_max = _abs_max(pt["c"])
    active_rows = np.zeros(rows.m, dtype=bool)
    convexify = opts.qp_bound_curvature > 0.0 or opts.qp_inertia
    if (
        convexify
        and rows.c is not None
        and lo_d is not None
        and up_d is not None
        and cx is not None
    ):
        active_rows = _predicted_active(s.zin, lo_d, up_d, cx)
        if opts.qp_bound_curvature > 0.0 and rows.bidx.size:
            w = _bound_curvature(w, rows.bidx, active_rows[rows.n_lin :], opts.qp_bound_curvature)
    if opts.qp_inertia:
        t0 = time.perf_counter()
        face = pt["J"] if rows.c is None else sp.vstack([pt["J"], rows.c[active_rows]], "csc")
        delta = _inertia_delta(w, face, delta, opts)
        t_qp += time.perf_counter() - t0
    warm = (np.zeros(setup.n), s.lam, s.zin)
    sub = _StepQP(setup.qp, opts, w, pt, rows.c, lo_d, up_d, warm, c_max, t_qp)
    return sub, delta


def _restore(setup: _Setup, s: _State) -> RestorationResult:
    """The restoration phase from the current point (its QP time counted)."""
    rows = setup.rows
    rest = _restoration(setup.problem, setup.ev, s.pt, rows.c, rows.lo, rows.up, setup.opts,
                        setup.dense)  # fmt: skip
    s.qp_time += rest.qp_time
    return rest


def _no_qp_step(setup: _Setup, s: _State, sub: _StepQP, qst: str) -> bool:
    """No QP step: the restoration phase where the QP was infeasible or unfinished.
    True when it found a feasible point to continue from, else the status is set."""
    s.qp_time += sub.t_qp
    if "INFEASIBLE" in qst or "MAX_ITER" in qst:
        rest = _restore(setup, s)
        if rest.state == "feasible":
            s.pt = rest.point
            s.lam = np.zeros(setup.m)
            s.viol, s.stat = setup.measures(s.pt, s.lam, s.zin)
            s.it += 1
            return True
        s.status = "infeasible" if rest.state == "infeasible" else "qp_failed"
        s.message = rest.message
        if s.status == "infeasible":
            s.pt = rest.point
            s.viol, s.stat = _feasibility_measures(s.pt)
    else:
        s.status, s.message = "qp_failed", f"QP subproblem failed ({qst})"
    return False


def _converged_by_qp_multipliers(setup: _Setup, s: _State, sub: _StepQP, trial: _Trial) -> bool:
    """Whether the QP's multipliers certify the current (feasible) point as a KKT point;
    then the state holds them and the status is set."""
    opts = setup.opts
    if trial.theta == 1.0 and s.viol <= opts.tol_violation:
        # the QP's multipliers are a fresh estimate at the current point: there
        # grad L = -(W + delta I) d, so a short step certifies a KKT point that the
        # running estimate (blended by the step lengths, zero at the start) cannot
        # see. A solve started at an optimum then stops there instead of stepping on
        # its Hessian model's error.
        assert trial.step is not None
        _, stat_qp = setup.measures(s.pt, trial.step[1], trial.step[2])
        if stat_qp <= opts.tol_stationarity:
            s.qp_time += sub.t_qp
            s.lam, s.zin, s.stat = trial.step[1], trial.step[2], stat_qp
            s.status, s.message = "converged", "KKT conditions satisfied (QP multipliers)"
            return True
    return False


def _line_search_failed(setup: _Setup, s: _State) -> None:
    """No step decreased the merit: the restoration phase decides the status."""
    rest = _restore(setup, s)
    if rest.state == "infeasible":
        s.status, s.message = "infeasible", rest.message
        s.pt = rest.point
        s.viol, s.stat = _feasibility_measures(s.pt)
    else:
        s.status, s.message = "line_search_failed", "no sufficient decrease of the l1 merit"


def _accept(setup: _Setup, s: _State, sub: _StepQP, trial: _Trial, search: _Search) -> None:
    """Move to the accepted point: multipliers blended by the step length, ``delta``
    carried to the next iteration, the iteration logged."""
    opts, delta, alpha = setup.opts, trial.delta, search.alpha
    accepted = search.accepted
    assert accepted is not None
    s.delta_last = delta
    if opts.step_regularizations > 0 and (search.rejections > 0 or alpha < 1.0):
        # the step was too long for the model: keep the regularization up
        s.delta_last = max(delta, opts.delta_reject_min) * opts.delta_keep / alpha
    if opts.nonmonotone:
        s.recent.append(s.pt)
        del s.recent[: -opts.nonmonotone]
    setup.ev.derivatives(accepted)
    step_norm = _abs_max(accepted["x"] - s.pt["x"])
    s.pt = accepted
    s.lam = s.lam + alpha * (search.y - s.lam)
    s.zin = s.zin + alpha * (search.zq - s.zin) if setup.rows.m else s.zin
    s.it += 1
    s.viol, s.stat = setup.measures(s.pt, s.lam, s.zin)
    setup.log(
        s.history,
        {
            "iteration": float(s.it),
            "objective": s.pt["f"],
            "violation": s.viol,
            "stationarity": s.stat,
            "step": step_norm,
            "alpha": alpha,
            "delta": delta,
            "penalty": s.nu,
            "qp_time": sub.t_qp,
            "qp_tolerance": setup.qp.eps,
            "qp_iterations": setup.qp.last_info.get("qp_iterations", math.nan),
        },
    )

"""The SQP iteration, :func:`solve_sqp`.

* **Regularized steps** (options, off by default; :data:`compass_dmoc.hybrid_dmoc.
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
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..nlp import NLP, Array, linear_inequalities
from .convexity import _bound_curvature, _inertia_delta, _predicted_active, _shifted
from .evaluator import (
    _abs_max,
    _csc,
    _Evaluator,
    _finite,
    _nonneg_max,
    _transpose_product,
)
from .merit import (
    _l1_infeasibility,
    _least_norm_correction,
    _least_squares_multipliers,
    _powell_penalties,
)
from .options import SQPOptions, SQPResult
from .qp import _QP, PRIMAL_INFEASIBLE, _linear_rows_feasible
from .restoration import _restoration
from .step import _resume_converging_qp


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
    bidx = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
    blocks, lows, ups = [], [], []
    lin = linear_inequalities(problem)
    n_lin = 0
    if lin is not None:
        blocks.append(sp.csc_matrix(lin[0]))
        lows.append(np.asarray(lin[1], dtype=float))
        ups.append(np.asarray(lin[2], dtype=float))
        n_lin = blocks[0].shape[0]
    if bidx.size:
        blocks.append(
            sp.csc_matrix((np.ones(bidx.size), (np.arange(bidx.size), bidx)), shape=(bidx.size, n))
        )
        lows.append(lb[bidx])
        ups.append(ub[bidx])
    c_in = sp.vstack(blocks, format="csc") if blocks else None
    lo_in = np.concatenate(lows) if lows else np.zeros(0)
    up_in = np.concatenate(ups) if ups else np.zeros(0)
    m_in = lo_in.size
    zin = np.zeros(m_in)

    ev = _Evaluator(problem, c_in, lo_in, up_in)
    dense = n < opts.dense_below
    qp = _QP(n, m, m_in, dense, opts)
    history: list[dict[str, float]] = []
    qp_time = 0.0
    nu = 1.0
    delta_last = opts.delta_initial
    hold = 0
    nu_vec: tuple[Array, Array] | None = None
    recent: list[dict[str, Any]] = []
    best: tuple[tuple[int, float], Array, Array, Array, float, float, float] | None = None
    status, message = "max_iterations", ""

    def log(rec: dict[str, float]) -> None:
        history.append(rec)
        if callback is not None:
            callback(rec)
        if opts.verbose:
            print(
                f"{int(rec['iteration']):4d} f={rec['objective']: .10e} viol={rec['violation']:.2e}"
                f" stat={rec['stationarity']:.2e} step={rec['step']:.2e} alpha={rec['alpha']:.2e}"
                f" delta={rec['delta']:.1e} qp={1e3 * rec['qp_time']:.2f}ms",
                file=sys.stderr,
            )

    c_in_t = c_in.T if c_in is not None else None  # a CSR view, built once

    def measures(pt: dict[str, Any], lam: Array, zin: Array) -> tuple[float, float]:
        viol = max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"]))
        grad_l = pt["g"] + _transpose_product(pt["J"], lam)
        if c_in_t is not None:
            grad_l = grad_l + c_in_t @ zin
        s_d = max(100.0, (np.abs(lam).sum() + np.abs(zin).sum()) / max(1, m + m_in)) / 100.0
        return viol, _abs_max(grad_l) / s_d

    def measures_feas(pt: dict[str, Any]) -> tuple[float, float]:
        return max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"])), math.inf

    def merit(pt: dict[str, Any], nu: Any) -> float:
        if isinstance(nu, tuple):  # one weight per row (penalty="powell")
            return pt["f"] + float(nu[0] @ np.abs(pt["c"])) + float(nu[1] @ pt["ineq"])
        return pt["f"] + nu * _l1_infeasibility(pt)

    try:
        pt = ev.point(x)
        ev.derivatives(pt)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        return _result(
            "qp_failed",
            x,
            lam,
            zin,
            n_lin,
            bidx,
            n,
            math.nan,
            math.inf,
            math.inf,
            0,
            t_start,
            qp_time,
            history,
            f"evaluation failed at x0: {exc}",
        )
    if not _finite(pt["f"], pt["c"], pt["g"]):
        return _result(
            "qp_failed",
            x,
            lam,
            zin,
            n_lin,
            bidx,
            n,
            pt["f"],
            math.inf,
            math.inf,
            0,
            t_start,
            qp_time,
            history,
            "non-finite objective or constraints at x0",
        )

    it = 0
    if lam0 is None and opts.multipliers_least_squares:
        # lam = argmin ||grad f + J^T lam||: with lam = 0 the first QP's Hessian is the
        # objective's alone (here nearly zero: an unbounded LP for ProxQP)
        lam = _least_squares_multipliers(pt["J"], pt["g"])
    viol, stat = measures(pt, lam, zin)
    while True:
        key = (0, pt["f"]) if viol <= 1e-8 else (1, viol)
        if best is None or key < best[0]:
            best = (key, pt["x"].copy(), lam.copy(), zin.copy(), pt["f"], viol, stat)
        if viol <= opts.tol_violation and stat <= opts.tol_stationarity:
            status, message = "converged", "KKT conditions satisfied"
            break
        if it >= opts.max_iterations:
            status, message = "max_iterations", f"no convergence in {it} iterations"
            break
        # -- QP subproblem with inertia correction ------------------------------------------
        w = _csc(problem.lagrangian_hessian(pt["x"], lam))
        cx = c_in @ pt["x"] if c_in is not None else None
        lo_d = lo_in - cx if cx is not None else None
        up_d = up_in - cx if cx is not None else None
        delta = 0.0 if delta_last == 0.0 else max(opts.delta_min, delta_last / opts.delta_decrease)
        if hold > 0:
            # the last decrease of delta gave a QP that had to be regularized again: start
            # from the delta that worked (each failed QP costs its whole ProxQP budget)
            hold -= 1
            delta = delta_last
        elif opts.delta_kkt > 0.0 and it > 0:
            # proximal (stabilized) SQP: the regularization falls with the KKT error, so
            # the steps become Newton steps near a solution even where the reduced Hessian
            # is nearly singular
            delta = max(opts.delta_min, min(delta, opts.delta_kkt * max(stat, viol)))
        if opts.qp_inexact:
            # inexact SQP: far from the solution a QP accurate to a fraction of the current
            # KKT error gives the same progress; near it, the tolerance falls to qp_eps_abs
            qp.set_tolerance(
                min(opts.qp_eps_max, max(opts.qp_eps_abs, opts.qp_inexact_factor * min(viol, stat)))
            )
        t_qp = 0.0
        c_max = _abs_max(pt["c"])
        active_rows = np.zeros(m_in, dtype=bool)
        if c_in is not None and lo_d is not None and up_d is not None and cx is not None:
            active_rows = _predicted_active(zin, lo_d, up_d, cx)
            if opts.qp_bound_curvature > 0.0 and bidx.size:
                w = _bound_curvature(w, bidx, active_rows[n_lin:], opts.qp_bound_curvature)
        if opts.qp_inertia:
            t0 = time.perf_counter()
            face = pt["J"] if c_in is None else sp.vstack([pt["J"], c_in[active_rows]], "csc")
            delta = _inertia_delta(w, face, delta, opts)
            t_qp += time.perf_counter() - t0

        def qp_step(
            delta: float,
            w: sp.csc_matrix = w,
            pt: dict[str, Any] = pt,
            bounds_d: tuple[Any, Any] = (lo_d, up_d),
            warm: tuple[Array, Array, Array] = (np.zeros(n), lam, zin),
            c_max: float = c_max,
            theta: float = 1.0,
        ) -> tuple[tuple[Array, Array, Array] | None, str, float, Any]:
            """The QP step for ``W + delta I``, ``delta`` raised until the curvature test
            ``d^T (W + delta I) d >= kappa d^T d`` holds; ``(step, status, delta, H)``."""
            nonlocal t_qp
            lo_d, up_d = bounds_d
            retries = 0
            rows_feasible: bool | None = None
            while True:
                h_qp = w if delta == 0.0 else _shifted(w, delta)
                t0 = time.perf_counter()
                probe = rows_feasible is None and opts.qp_probe_iter < opts.qp_max_iter
                ok, qst, d, y, zq = qp.solve(
                    h_qp, pt["g"], pt["J"], -theta * pt["c"], c_in, lo_d, up_d, warm,
                    opts.qp_probe_iter if probe else None,
                )  # fmt: skip
                if not ok and ("PRIMAL_INFEASIBLE" in qst or "MAX_ITER" in qst):
                    # an unfinished or "infeasible" QP: its linearized rows decide, by an
                    # LP (exact, milliseconds at these sizes, independent of delta: once
                    # per step). Retries at a larger delta cannot help an infeasible QP,
                    # and ProxQP does not always certify one: on the sparse backend each
                    # attempt would cost its whole budget (measured: 39 s at N = 100).
                    if rows_feasible is None:
                        rows_feasible = _linear_rows_feasible(
                            pt["J"], -theta * pt["c"], c_in, lo_d, up_d, n
                        )
                    if not rows_feasible:
                        t_qp += time.perf_counter() - t0
                        return None, PRIMAL_INFEASIBLE, delta, h_qp
                    if "PRIMAL_INFEASIBLE" in qst and not qp.strict_primal:
                        qp.make_primal_test_strict()  # a misfire: ProxQP's test off, again
                        t_qp += time.perf_counter() - t0
                        continue
                    if probe:  # feasible, only unfinished: the whole budget
                        ok, qst, d, y, zq = qp.resume()
                if not ok and "MAX_ITER" in qst and retries > 0:
                    # only after a raise of delta did not help: the first QP of a step that
                    # stops on its budget is often one that is not convex for this delta,
                    # and raising delta is the cheaper cure
                    ok, qst, d, y, zq = _resume_converging_qp(
                        qp, (ok, qst, d, y, zq), h_qp, pt["J"], theta * pt["c"], c_max, opts
                    )
                t_qp += time.perf_counter() - t0
                if ok and opts.qp_step_check > 0.0:
                    # a QP "solution" must satisfy its own linearization: ProxQP stopped
                    # at its iteration limit can return a divergent iterate
                    lin_res = _abs_max(pt["J"] @ d + theta * pt["c"])
                    ok = lin_res <= opts.qp_step_check * max(c_max, opts.tol_violation)
                if ok and float(d @ (h_qp @ d)) >= opts.kappa * float(d @ d):
                    return (d, y, zq), str(qst), delta, h_qp
                # wrong inertia, or a nonconvex QP ProxQP cannot finish: regularize more
                retries += 0 if ok else 1
                if (
                    ok
                    or "DUAL_INFEASIBLE" in qst
                    or ("MAX_ITER" in qst and retries <= opts.qp_retries)
                ):
                    delta = opts.delta_min if delta == 0.0 else opts.delta_raise * delta
                    if delta <= opts.delta_max:
                        continue
                return None, str(qst), delta, h_qp

        delta0 = delta
        step, qst, delta, h_qp = qp_step(delta)
        if step is not None and delta > delta0:
            hold = opts.delta_hold
        theta = 1.0
        for relax in opts.qp_relax if step is None else ():
            # relaxed linearization J d = -theta c: with theta -> 0 the QP is feasible
            # (d = 0 satisfies the linear rows at an iterate), whereas at theta = 1 the
            # linearized constraints and the bounds may contradict each other
            step, qst, delta, h_qp = qp_step(delta0, theta=relax)
            if step is not None:
                theta = relax
                break
        if step is None:
            qp_time += t_qp
            if "INFEASIBLE" in qst or "MAX_ITER" in qst:
                rest = _restoration(problem, ev, pt, c_in, lo_in, up_in, opts, dense)
                qp_time += rest[3]
                if rest[0] == "feasible":
                    pt = rest[1]
                    lam = np.zeros(m)
                    viol, stat = measures(pt, lam, zin)
                    it += 1
                    continue
                status = "infeasible" if rest[0] == "infeasible" else "qp_failed"
                message = rest[2]
                if status == "infeasible":
                    pt = rest[1]
                    viol, stat = measures_feas(pt)
            else:
                status, message = "qp_failed", f"QP subproblem failed ({qst})"
            break
        if theta == 1.0 and viol <= opts.tol_violation:
            # the QP's multipliers are a fresh estimate at the current point: there
            # grad L = -(W + delta I) d, so a short step certifies a KKT point that the
            # running estimate (blended by the step lengths, zero at the start) cannot
            # see. A solve started at an optimum then stops there instead of stepping on
            # its Hessian model's error.
            _, stat_qp = measures(pt, step[1], step[2])
            if stat_qp <= opts.tol_stationarity:
                qp_time += t_qp
                lam, zin, stat = step[1], step[2], stat_qp
                status, message = "converged", "KKT conditions satisfied (QP multipliers)"
                break
        # -- line search on the l1 merit function --------------------------------------------
        infeas1 = _l1_infeasibility(pt)
        rejections = 0
        accepted = None
        alpha = 1.0
        while True:
            d, y, zq = step
            if opts.penalty == "powell":
                nu_vec = _powell_penalties(nu_vec, y, zq, opts, rejections == 0)
                weights: Any = nu_vec
            else:
                nu = max(
                    nu,
                    opts.penalty_margin * max(_abs_max(y), _abs_max(zq)),
                )
                weights = nu
            phi0 = merit(pt, weights)
            # nonmonotone (watchdog-like) reference: the largest merit of the last iterates
            phi_ref = phi0
            if recent and viol <= opts.nonmonotone_below:
                phi_ref = max([phi0] + [merit(p_, weights) for p_ in recent])
            penalty1 = theta * (phi0 - pt["f"] if isinstance(weights, tuple) else nu * infeas1)
            dphi = float(pt["g"] @ d) - penalty1
            noise = 1e-14 * (1.0 + abs(phi0))
            trial = ev.point(pt["x"] + d)
            phi_t = merit(trial, weights) if _finite(trial["f"], trial["c"]) else math.inf
            if phi_t <= phi_ref + opts.armijo * min(dphi, 0.0) + noise:
                accepted = trial
                break
            if opts.second_order_correction and math.isfinite(phi_t):
                corr = None
                if opts.soc_qp:
                    # Fletcher's correction: the same QP with the constraints shifted by
                    # their second-order error, c(x) -> c(x + d) - J d, bounds kept
                    t0 = time.perf_counter()
                    ok2, _, d2, _, _ = qp.solve(
                        h_qp, pt["g"], pt["J"], pt["J"] @ d - trial["c"], c_in, lo_d, up_d,
                        (d, y, zq),
                    )  # fmt: skip
                    t_qp += time.perf_counter() - t0
                    corr = d2 - d if ok2 and _finite(d2) else None
                else:
                    corr = _least_norm_correction(pt["J"], trial["c"])
                if corr is not None:
                    soc = ev.point(pt["x"] + d + corr)
                    if _finite(soc["f"], soc["c"]) and (
                        merit(soc, weights) <= phi_ref + opts.armijo * min(dphi, 0.0) + noise
                    ):
                        accepted = soc
                        break
            infeas_t = _l1_infeasibility(trial)
            if rejections < opts.step_regularizations and infeas_t <= max(
                infeas1, opts.tol_violation
            ):
                # the objective's model, not the constraints', was wrong: a shorter step
                # in a better direction (W + delta I with a larger delta, as a trust
                # region would shrink) rather than a backtrack along this one
                rejections += 1
                new_step, _, new_delta, new_h = qp_step(
                    max(opts.delta_raise * delta, opts.delta_reject_min), theta=theta
                )
                if new_step is not None:
                    step, delta, h_qp = new_step, new_delta, new_h
                    continue
            break
        if accepted is None:
            alpha = opts.backtrack
            for _nb in range(1, opts.max_backtracks):
                trial = ev.point(pt["x"] + alpha * d)
                phi_t = merit(trial, weights) if _finite(trial["f"], trial["c"]) else math.inf
                if phi_t <= phi_ref + opts.armijo * alpha * min(dphi, 0.0) + noise:
                    accepted = trial
                    break
                alpha *= opts.backtrack
        qp_time += t_qp
        if accepted is None:
            rest = _restoration(problem, ev, pt, c_in, lo_in, up_in, opts, dense)
            qp_time += rest[3]
            if rest[0] == "infeasible":
                status, message = "infeasible", rest[2]
                pt = rest[1]
                viol, stat = measures_feas(pt)
            else:
                status, message = "line_search_failed", "no sufficient decrease of the l1 merit"
            break
        delta_last = delta
        if opts.step_regularizations > 0 and (rejections > 0 or alpha < 1.0):
            # the step was too long for the model: keep the regularization up
            delta_last = max(delta, opts.delta_reject_min) * opts.delta_keep / alpha
        if opts.nonmonotone:
            recent.append(pt)
            del recent[: -opts.nonmonotone]
        ev.derivatives(accepted)
        step_norm = _abs_max(accepted["x"] - pt["x"])
        pt = accepted
        lam = lam + alpha * (y - lam)
        zin = zin + alpha * (zq - zin) if m_in else zin
        it += 1
        viol, stat = measures(pt, lam, zin)
        log(
            {
                "iteration": float(it),
                "objective": pt["f"],
                "violation": viol,
                "stationarity": stat,
                "step": step_norm,
                "alpha": alpha,
                "delta": delta,
                "penalty": nu,
                "qp_time": t_qp,
                "qp_tolerance": qp.eps,
                "qp_iterations": qp.last_info.get("qp_iterations", math.nan),
            }
        )

    assert best is not None
    if status in ("converged", "infeasible"):  # infeasible: the minimizer of the violation
        xs, ls, zs, fs, vs, ss = pt["x"], lam, zin, pt["f"], viol, stat
    else:
        _, xs, ls, zs, fs, vs, ss = best
    return _result(
        status, xs, ls, zs, n_lin, bidx, n, fs, vs, ss, it, t_start, qp_time, history, message
    )


def _result(
    status: str,
    x: Array,
    lam: Array,
    zin: Array,
    n_lin: int,
    bidx: NDArray[np.int64],
    n: int,
    f: float,
    viol: float,
    stat: float,
    it: int,
    t_start: float,
    qp_time: float,
    history: list[dict[str, float]],
    message: str,
) -> SQPResult:
    zb = np.zeros(n)
    zb[bidx] = zin[n_lin:]
    return SQPResult(
        status,
        np.asarray(x, dtype=float).copy(),
        lam.copy(),
        zin[:n_lin].copy(),
        zb,
        float(f),
        float(viol),
        float(stat),
        it,
        time.perf_counter() - t_start,
        qp_time,
        history,
        message,
    )

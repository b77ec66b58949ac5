"""The QP step of one SQP iteration.

* **Inertia correction** (inertia-free test of Chiang & Zavala, 2016): the step is
  accepted when its curvature ``d^T (W + delta I) d >= kappa d^T d``; otherwise ``delta`` grows
  (x10 from ``delta_min``) and the QP is re-solved. A ``delta`` that was needed is
  reused, divided by 4, at the next iteration. This costs one matrix-vector product
  per iteration instead of an ``LDL^T`` factorization, and ensures a descent direction
  for the merit function below.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import scipy.sparse as sp

from ..nlp import Array
from .convexity import _raised, _shifted
from .evaluator import _abs_max, _finite
from .options import SQPOptions
from .qp import _QP, PRIMAL_INFEASIBLE, _linear_rows_feasible

#: A QP step: the primal step ``d`` and the multipliers ``y`` (of ``J d = -c``) and ``z``
#: (of the linear inequality rows).
Step = tuple[Array, Array, Array]


@dataclass
class _StepQP:
    """The QP of one SQP iteration at the point ``pt``: Hessian ``w`` (bound curvature
    added), the rows ``lo_d <= C d <= up_d`` (``C = c_in``), the warm start, and the time
    spent in its QP solves, ``t_qp`` [s] (accumulated over the re-solves of this
    iteration)."""

    qp: _QP
    opts: SQPOptions
    w: sp.csc_matrix
    pt: dict[str, Any]
    c_in: sp.csc_matrix | None
    lo_d: Array | None
    up_d: Array | None
    warm: Step
    c_max: float
    t_qp: float = 0.0

    def solve(self, delta: float, theta: float = 1.0) -> tuple[Step | None, str, float, Any]:
        """The QP step for ``W + delta I`` and the linearization ``J d = -theta c``,
        ``delta`` raised until the curvature test ``d^T (W + delta I) d >= kappa d^T d``
        holds; ``(step, status, delta, H)``."""
        opts, qp, pt, c_in = self.opts, self.qp, self.pt, self.c_in
        lo_d, up_d, warm = self.lo_d, self.up_d, self.warm
        retries = 0
        rows_feasible: bool | None = None
        while True:
            h_qp = self.w if delta == 0.0 else _shifted(self.w, delta)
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
                        pt["J"], -theta * pt["c"], c_in, lo_d, up_d, pt["x"].size
                    )
                if not rows_feasible:
                    self.t_qp += time.perf_counter() - t0
                    return None, PRIMAL_INFEASIBLE, delta, h_qp
                if "PRIMAL_INFEASIBLE" in qst and not qp.strict_primal:
                    qp.make_primal_test_strict()  # a misfire: ProxQP's test off, again
                    self.t_qp += time.perf_counter() - t0
                    continue
                if probe:  # feasible, only unfinished: the whole budget
                    ok, qst, d, y, zq = qp.resume()
            if not ok and "MAX_ITER" in qst and retries > 0:
                # only after a raise of delta did not help: the first QP of a step that
                # stops on its budget is often one that is not convex for this delta,
                # and raising delta is the cheaper cure
                ok, qst, d, y, zq = _resume_converging_qp(
                    qp, (ok, qst, d, y, zq), h_qp, pt["J"], theta * pt["c"], self.c_max, opts
                )
            self.t_qp += time.perf_counter() - t0
            if ok and opts.qp_step_check > 0.0:
                # a QP "solution" must satisfy its own linearization: ProxQP stopped
                # at its iteration limit can return a divergent iterate
                lin_res = _abs_max(pt["J"] @ d + theta * pt["c"])
                ok = lin_res <= opts.qp_step_check * max(self.c_max, opts.tol_violation)
            if ok and float(d @ (h_qp @ d)) >= opts.kappa * float(d @ d):
                return (d, y, zq), str(qst), delta, h_qp
            # wrong inertia, or a nonconvex QP ProxQP cannot finish: regularize more
            retries += 0 if ok else 1
            if ok or "DUAL_INFEASIBLE" in qst or ("MAX_ITER" in qst and retries <= opts.qp_retries):
                delta = _raised(delta, opts)
                if delta <= opts.delta_max:
                    continue
            return None, str(qst), delta, h_qp


@dataclass
class _Trial:
    """The step of one iteration as the line search sees it: the QP step (None when no
    QP step was found), the QP's status, its ``delta`` and Hessian ``W + delta I``, and the
    factor ``theta`` of the linearization ``J d = -theta c`` it solved."""

    step: Step | None
    qst: str
    delta: float
    h_qp: Any
    theta: float


def _qp_step(sub: _StepQP, delta: float) -> tuple[_Trial, bool]:
    """The QP step from ``delta``; when none exists, the relaxed linearizations of
    ``qp_relax`` in order. Also whether the first QP needed a larger ``delta``."""
    delta0 = delta
    step, qst, delta, h_qp = sub.solve(delta)
    raised = step is not None and delta > delta0
    theta = 1.0
    for relax in sub.opts.qp_relax if step is None else ():
        # relaxed linearization J d = -theta c: with theta -> 0 the QP is feasible
        # (d = 0 satisfies the linear rows at an iterate), whereas at theta = 1 the
        # linearized constraints and the bounds may contradict each other
        step, qst, delta, h_qp = sub.solve(delta0, theta=relax)
        if step is not None:
            theta = relax
            break
    return _Trial(step, qst, delta, h_qp, theta), raised


def _resume_converging_qp(
    qp: _QP,
    outcome: tuple[bool, str, Array, Array, Array],
    h_qp: sp.csc_matrix,
    jac: sp.csc_matrix,
    c: Array,
    c_max: float,
    opts: SQPOptions,
) -> tuple[bool, str, Array, Array, Array]:
    """Continue a QP that ProxQP stopped on its budget (``outcome``, from
    :meth:`_QP.solve`), at most ``opts.qp_resumes`` times, while its iterate meets the
    linearized rows with positive curvature (:func:`_qp_iterate_converging`) and contracts.

    Such a QP converges slowly; it is not the divergent iterate of one that is not convex
    for this ``delta``, and a larger ``delta`` would only shorten the step (measured on the
    rod-leg gait NLP: delta raised 0.2 -> 3e6 over such QPs, steps of 5e-5, a stall). A QP
    whose iterates stop contracting drifts away instead: the resumes end there."""
    ok, qst, d, y, zq = outcome
    resumes, moved = 0, math.inf
    while (
        not ok
        and "MAX_ITER" in qst
        and resumes < opts.qp_resumes
        and _qp_iterate_converging(d, h_qp, jac, c, c_max, opts)
    ):
        resumes += 1
        d_prev = d
        ok, qst, d, y, zq = qp.resume()
        change = _abs_max(d - d_prev)
        if not ok and change >= moved:
            break
        moved = change
    return ok, qst, d, y, zq


def _qp_iterate_converging(
    d: Array, h_qp: sp.csc_matrix, jac: sp.csc_matrix, c: Array, c_max: float, opts: SQPOptions
) -> bool:
    """Whether an unfinished QP iterate ``d`` is worth more ProxQP iterations: finite, of
    curvature ``d^T H d >= kappa d^T d`` and meeting ``J d = -c`` to the step check
    (``qp_step_check * max(||c||_inf, tol_violation)``, or ``||c||_inf`` if it is off)."""
    if not _finite(d):
        return False
    if float(d @ (h_qp @ d)) < opts.kappa * float(d @ d):
        return False
    allowed = (opts.qp_step_check if opts.qp_step_check > 0.0 else 1.0) * max(
        c_max, opts.tol_violation
    )
    return _abs_max(jac @ d + c) <= allowed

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

import scipy.sparse as sp

from ..nlp import Array
from .evaluator import _abs_max, _finite
from .options import SQPOptions
from .qp import _QP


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

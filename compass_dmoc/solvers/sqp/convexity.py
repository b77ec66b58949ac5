"""Convex QPs for ProxQP: the curvature of the variables predicted on a bound and the
inertia test on the face of the predicted active rows.

* **Convex QP subproblems** (``qp_bound_curvature``, ``qp_inertia``; the gait's options turn
  them on). The Lagrangian Hessian of the periodic-gait NLP is strongly indefinite (at N =
  60: about 170 negative eigenvalues, down to -270, from the bilinear power rows), and
  ProxQP, a method for convex QPs, fails on a QP that is nonconvex away from its solution
  even when its active bounds make it convex there: measured on the 203 QPs of the default
  fully actuated gait (N = 30 and its 2N check), 63 failed, each costing its whole budget.
  Two measures: on the variables predicted to sit on a bound, curvature that makes their
  rows of ``W`` diagonally dominant (:func:`_bound_curvature`: exact where the prediction
  is right), and the inertia test of IPOPT on the face of the predicted active rows
  (:func:`_inertia_delta`: ``delta`` raised until ``[[W + delta I, Jf^T], [Jf, -eps I]]``
  has ``m_f`` negative eigenvalues, ``Jf`` the equality Jacobian and the predicted active
  inequality rows; one sparse ``LDL^T``, 1-2 ms at N = 60). The prediction: the rows with
  a nonzero multiplier estimate or met with equality at the iterate. Measured on the
  default gait commands (:data:`compass_dmoc.design.GAIT_SQP_OPTIONS`): 21.9 -> 5.9 s
  fully actuated, 13.4 -> 5.4 s hip only, validation included. The test alone, on the
  face of the equality rows only: 10x the SQP iterations (``delta`` never falls: the
  bounds' blocking is missing).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ..nlp import Array
from .options import SQPOptions


def _shifted(w: sp.csc_matrix, delta: float) -> sp.csc_matrix:
    """``W + delta I`` with the pattern of ``W`` (whose diagonal is stored): a sparse sum
    would drop explicit zeros, change the pattern, and force a new QP set-up."""
    out = w.copy()
    out.setdiag(out.diagonal() + delta)
    return out


def _raised(delta: float, opts: SQPOptions) -> float:
    """The next regularization after ``delta``: ``delta_min`` from zero, else
    ``delta_raise * delta`` (the QP's retries and the inertia test share this sequence)."""
    return opts.delta_min if delta == 0.0 else opts.delta_raise * delta


def _predicted_active(zin: Array, lo_d: Array, up_d: Array, cx: Array) -> NDArray[np.bool_]:
    """The inequality rows ``l <= C x <= u`` predicted active in the next QP: a nonzero
    multiplier estimate, or met with equality at the iterate (``lo_d = l - C x``,
    ``up_d = u - C x``)."""
    return (zin != 0.0) | (np.minimum(-lo_d, up_d) <= 1e-9 * (1.0 + np.abs(cx)))


def _bound_curvature(
    w: sp.csc_matrix, bidx: NDArray[np.intp], active: NDArray[np.bool_], factor: float
) -> sp.csc_matrix:
    """``W + sum_{i in A} rho_i e_i e_i^T`` over the variables ``A`` predicted to sit on a
    bound (``active``, one flag per entry of ``bidx``), with ``rho_i = factor *
    max(0, sum_{j != i} |W_ij| - W_ii)``: each such row of ``W`` becomes diagonally
    dominant (Gershgorin), so the variable takes no part in a direction of negative
    curvature, at a curvature of the Hessian's own scale.

    A variable on its bound that the QP keeps there has the step ``d_i = 0``, where the
    added term ``rho_i d_i^2 / 2`` and its gradient ``rho_i d_i`` vanish: a KKT point of the
    QP with such a predicted active set is a KKT point of the modified QP, with the same
    multipliers, and the modified QP is the more convex one. The term removes negative
    curvature that the bounds block only at the QP's solution (the bilinear power rows of
    the gait NLP: ``W`` has eigenvalues down to -270, on the face of the active bounds
    only a few slightly negative), which ProxQP, a method for convex QPs, otherwise meets on
    its way there. Where the prediction is wrong, it is a proximal term on those variables."""
    cols = bidx[active]
    if cols.size == 0:
        return w
    diag = w.diagonal()
    off = np.asarray(abs(w).sum(axis=1)).ravel() - np.abs(diag)
    out = w.copy()
    diag[cols] += factor * np.maximum(0.0, off[cols] - diag[cols])
    out.setdiag(diag)
    return out


#: Regularization of the multiplier block in the inertia test of :func:`_inertia_delta`.
INERTIA_EPS = 1e-8


def _negative_curvature_count(h: sp.csc_matrix, jac: sp.csc_matrix) -> int | None:
    """Number of negative eigenvalues of ``H + J^T J / eps`` (Sylvester: the inertia of
    ``K = [[H, J^T], [J, -eps I]]`` is that of ``-eps I`` plus that of ``H + J^T J / eps``)
    from a sparse ``LDL^T`` of ``K`` (SuperLU, symmetric minimum-degree order, no pivoting:
    ``D`` is the diagonal of ``U``); None where the factorization pivoted or failed."""
    m = jac.shape[0]
    kkt = sp.bmat([[h, jac.T], [jac, -INERTIA_EPS * sp.eye(m)]], format="csc")
    try:
        lu = spla.splu(
            kkt, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )  # fmt: skip
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int(np.count_nonzero(lu.U.diagonal() < 0.0)) - m


def _inertia_delta(w: sp.csc_matrix, jac: sp.csc_matrix, delta: float, opts: SQPOptions) -> float:
    """The first ``delta`` of the sequence ``delta, delta_raise delta, ...`` (from
    ``delta_min`` if ``delta`` = 0) for which ``W + delta I`` is positive definite on the
    null space of ``J`` (IPOPT's inertia correction, Waechter & Biegler 2006, section 3.1);
    ``delta`` itself where the test cannot be made (a pivoted or failed factorization) or no
    member up to ``delta_max`` passes it (the QP's own retries then raise it further)."""
    trial = delta
    while trial <= opts.delta_max:
        neg = _negative_curvature_count(w if trial == 0.0 else _shifted(w, trial), jac)
        if neg is None:
            return delta
        if neg <= 0:
            return trial
        trial = _raised(trial, opts)
    return delta

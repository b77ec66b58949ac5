r"""KKT certificates of an NLP point that need no multiplier estimate of a solver: the
bounded least-squares fit :func:`kkt_fit_residual` and its use on the one-shot
periodic-gait NLP, :func:`one_shot_kkt_residual` (the stopping test of
:func:`~compass_dmoc.design.nested.solve_nested`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from ..ocp.periodic_gait import PeriodicGaitProblem

Array = NDArray[Any]


def one_shot_kkt_residual(
    core: PeriodicGaitProblem, z: ArrayLike, active_tol: float = 1e-8
) -> float:
    r"""The KKT residual of the one-shot NLP at ``z`` (:func:`kkt_fit_residual` of its
    gradient, rows, bounds and linear inequality rows).

    A nested end point (outer optimum with its inner optimum) is a KKT point of the
    one-shot NLP; this test needs no multiplier of either layer. Where ``J*`` has a kink
    (an inner bound weakly active at the optimum) the inner multipliers of one side and
    :func:`outer_kkt_residual` cannot certify the outer optimum; the joint fit can.
    """
    za = np.asarray(z, dtype=float)
    lb, ub = core.bounds()
    return kkt_fit_residual(
        core.gradient(za), core.jacobian(za), za, lb, ub, core.linear_inequalities(), active_tol
    )


def kkt_fit_residual(
    g: Array,
    jac: Any,
    x: Array,
    lb: Array,
    ub: Array,
    lin: tuple[Any, Array, Array] | None,
    active_tol: float = 1e-8,
) -> float:
    r"""``min ||g + J^T lam + C_A^T mu + nu||_inf`` over the multipliers of every row
    (``lam``), of the linear inequality rows ``l <= C x <= u`` active at ``x`` (``mu``) and
    of the active bounds (``nu``), each of the sign of its active side (>= 0 at an upper,
    <= 0 at a lower one), by a bounded least-squares fit (BVLS): the KKT residual of
    ``min f s.t. c = 0, l <= C x <= u, lb <= x <= ub`` at ``x`` (``g = grad f``, ``jac`` the
    Jacobian of ``c``, ``lin = (C, l, u)`` or None), within ``active_tol``."""
    jd = jac.toarray() if sp.issparse(jac) else np.asarray(jac, dtype=float)
    blocks = [jd.T]
    lows = [np.full(jd.shape[0], -np.inf)]
    ups = [np.full(jd.shape[0], np.inf)]
    eye = np.eye(x.size)
    up = np.flatnonzero(ub - x <= active_tol)
    lo = np.flatnonzero(x - lb <= active_tol)
    blocks += [eye[:, up], eye[:, lo]]
    lows += [np.zeros(up.size), np.full(lo.size, -np.inf)]
    ups += [np.full(up.size, np.inf), np.zeros(lo.size)]
    if lin is not None:
        cmat = sp.csr_matrix(lin[0])
        cz = cmat @ x
        for rows, low, upp in (
            (np.flatnonzero(lin[2] - cz <= active_tol), 0.0, np.inf),
            (np.flatnonzero(cz - lin[1] <= active_tol), -np.inf, 0.0),
        ):
            blocks.append(cmat[rows].toarray().T)
            lows.append(np.full(rows.size, low))
            ups.append(np.full(rows.size, upp))
    a = np.hstack(blocks)
    fit = lsq_linear(
        a, -g, bounds=(np.concatenate(lows), np.concatenate(ups)), method="bvls", tol=1e-14
    )
    return float(np.max(np.abs(g + a @ fit.x), initial=0.0))

"""The l1 merit function, its penalty weights and the multiplier estimates.

* **Globalization**: l1 merit ``phi = f + nu (||c||_1 + sum max(0, viol of l<=Cx<=u))``,
  penalty ``nu >= 1.1 max(|y|_inf, |z|_inf)`` from the QP multipliers, Armijo
  backtracking on the directional derivative ``grad f^T d - nu (||c||_1 + viol)``,
  and a second-order correction (least-norm ``p`` with ``J p = -c(x + d)``) before the
  first backtrack, against the Maratos effect.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..nlp import Array
from .options import SQPOptions


def _l1_infeasibility(pt: dict[str, Any]) -> float:
    """``||c||_1 + sum(ineq)`` of a point, computed once per point (the merit function
    asks for it for every penalty weight and line-search reference)."""
    val = pt.get("l1")
    if val is None:
        val = pt["l1"] = float(np.abs(pt["c"]).sum()) + float(pt["ineq"].sum())
    return val


def _merit(pt: dict[str, Any], weights: Any) -> float:
    """The l1 merit ``f + nu (||c||_1 + sum(ineq))`` of a point, for a scalar ``nu``, or
    ``f + nu_c^T |c| + nu_in^T ineq`` for one weight per row (``penalty="powell"``,
    ``weights = (nu_c, nu_in)``)."""
    if isinstance(weights, tuple):  # one weight per row (penalty="powell")
        return pt["f"] + float(weights[0] @ np.abs(pt["c"])) + float(weights[1] @ pt["ineq"])
    return pt["f"] + weights * _l1_infeasibility(pt)


def _powell_penalties(
    nu: tuple[Array, Array] | None, y: Array, z: Array, opts: SQPOptions, relax: bool
) -> tuple[Array, Array]:
    """Per-row l1 penalty weights (Powell, 1978): ``nu_i >= margin |y_i|``, relaxed towards
    ``margin |y_i|`` as ``nu_i <- max(margin |y_i|, (nu_i + margin |y_i|)/2)`` (``relax``),
    never below ``penalty_floor``. One weight per row keeps rows with small multipliers
    (here: the work-split rows, priced by the objective) from being penalized at the
    price of the stiffest row, which made the l1 merit reject good steps."""
    ya = opts.penalty_margin * np.abs(y)
    za = opts.penalty_margin * np.abs(z)
    if nu is None:
        out = (ya, za)
    elif relax:
        out = (np.maximum(ya, 0.5 * (nu[0] + ya)), np.maximum(za, 0.5 * (nu[1] + za)))
    else:
        out = (np.maximum(nu[0], ya), np.maximum(nu[1], za))
    floor = max(
        opts.penalty_floor,
        opts.penalty_relative
        * max(float(np.max(out[0], initial=0.0)), float(np.max(out[1], initial=0.0))),
    )
    return np.maximum(out[0], floor), np.maximum(out[1], floor)


def _least_squares_multipliers(jac: sp.csc_matrix, g: Array) -> Array:
    """``lam = -(J J^T + eps I)^{-1} J g``, the least-squares solution of ``J^T lam = -g``
    (zeros when ``J J^T`` is singular)."""
    jjt = (jac @ jac.T).tocsc()
    reg = 1e-12 * max(1.0, float(abs(jjt).max()))
    try:
        lam = spla.splu(jjt + reg * sp.identity(jjt.shape[0], format="csc")).solve(-(jac @ g))
    except RuntimeError:
        return np.zeros(jac.shape[0])
    return np.asarray(lam) if np.all(np.isfinite(lam)) else np.zeros(jac.shape[0])


def _least_norm_correction(jac: sp.csc_matrix, c: Array) -> Array | None:
    """``p = -J^T (J J^T + eps I)^{-1} c``: the least-norm ``p`` with ``J p = -c``."""
    jjt = (jac @ jac.T).tocsc()
    reg = 1e-14 * max(1.0, float(abs(jjt).max()))
    try:
        sol = spla.splu(jjt + reg * sp.identity(jjt.shape[0], format="csc")).solve(c)
    except RuntimeError:  # singular J J^T
        return None
    p = -(jac.T @ sol)
    return p if np.all(np.isfinite(p)) else None

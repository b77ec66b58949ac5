"""The NLP evaluated at a point (:class:`_Evaluator`) and the norms the SQP measures it by."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..nlp import NLP, Array


class _Evaluator:
    """Caches f, grad f, c, J at the current iterate."""

    def __init__(self, problem: NLP, c_in: sp.csc_matrix | None, lo: Array, up: Array):
        self.p = problem
        self.c_in, self.lo, self.up = c_in, lo, up

    def point(self, x: Array) -> dict[str, Any]:
        p = self.p
        f = float(p.objective(x))
        c = np.asarray(p.constraints(x), dtype=float)
        return {"x": x, "f": f, "c": c, "ineq": self._ineq_violation(x)}

    def derivatives(self, pt: dict[str, Any]) -> None:
        pt["g"] = np.asarray(self.p.gradient(pt["x"]), dtype=float)
        pt["J"] = _csc(self.p.jacobian(pt["x"]))

    def _ineq_violation(self, x: Array) -> Array:
        if self.c_in is None:
            return np.zeros(0)
        cx = self.c_in @ x
        return np.maximum(0.0, self.lo - cx) + np.maximum(0.0, cx - self.up)


def _csc(mat: Any) -> sp.csc_matrix:
    """``mat`` as CSC, without a copy (or a format check) when it already is one."""
    return mat if sp.isspmatrix_csc(mat) else sp.csc_matrix(mat)


def _finite(*arrays: Any) -> bool:
    # math.isfinite for the scalars (the objective): numpy's wrappers cost microseconds
    return all(
        math.isfinite(a) if isinstance(a, float) else bool(np.isfinite(np.asarray(a, float)).all())
        for a in arrays
    )


def _abs_max(a: Array) -> float:
    """``max(|a|)``, 0 for an empty ``a`` (= ``np.max(np.abs(a), initial=0.0)``, NaN
    propagated, without numpy's Python-level reduction wrapper)."""
    return float(np.abs(a).max()) if a.size else 0.0


def _nonneg_max(a: Array) -> float:
    """``max(a)`` of an array of nonnegative entries (or NaN), 0 when empty."""
    return float(a.max()) if a.size else 0.0


def _transpose_product(jac: sp.csc_matrix, v: Array) -> Array:
    """``J^T v`` for a CSC ``J``: its arrays read as CSR are ``J^T``. scipy's ``J.T``
    builds (and format-checks) a new matrix on every call, 4-5x the product itself at
    N = 25; here the transpose's attributes are copied from a template made once per
    shape. Same kernel (csr_matvec) on the same arrays, so the same result bit for bit."""
    key = (jac.shape, jac.indices.dtype, jac.indptr.dtype)
    tmpl = _TRANSPOSE_TEMPLATES.get(key)
    if tmpl is None:
        if len(_TRANSPOSE_TEMPLATES) >= 64:
            _TRANSPOSE_TEMPLATES.clear()
        # per-matrix state (the arrays, sortedness flags) is not part of the template
        tmpl = {k: val for k, val in jac.T.__dict__.items() if k not in _PER_MATRIX}
        _TRANSPOSE_TEMPLATES[key] = tmpl
    jt = sp.csr_matrix.__new__(sp.csr_matrix)
    jt.__dict__.update(tmpl)
    jt.data, jt.indices, jt.indptr = jac.data, jac.indices, jac.indptr
    return np.asarray(jt @ v)


_TRANSPOSE_TEMPLATES: dict[tuple[Any, ...], dict[str, Any]] = {}
_PER_MATRIX = ("data", "indices", "indptr", "_has_sorted_indices", "_has_canonical_format")

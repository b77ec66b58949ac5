"""Shared pieces of the solver benchmarks: IPOPT through cyipopt on an NLP in
:func:`compass_dmoc.sqp.solve_sqp`'s protocol (our callbacks), and interleaved timing.

The NLP (``objective``, ``gradient``, ``constraints`` = 0, sparse ``jacobian``,
``lagrangian_hessian(z, lam[, obj_factor])``, ``bounds``, ``linear_inequalities``) is
given to IPOPT in the variables ``y = z / scales`` with the objective times
``objective_scale`` (what :func:`compass_dmoc.hybrid_dmoc.solve_nlp` gives our SQP):
rows are the equalities, then the linear rows ``l <= C z <= u``; the Hessian is the
problem's exact Lagrangian Hessian ``S W S`` (lower triangle, IPOPT's convention).
"""

from __future__ import annotations

import inspect
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

Array = NDArray[Any]
Row = dict[str, Any]

#: IPOPT's "infinite" bound.
IPOPT_INF = 1e20


class IpoptCallbacks:
    """cyipopt's problem interface over ``problem`` (module docstring)."""

    def __init__(
        self, problem: Any, z0: Array, scales: Array | None = None, objective_scale: float = 1.0
    ) -> None:
        self.p = problem
        n = int(problem.n_variables)
        self.s = np.ones(n) if scales is None else np.asarray(scales, dtype=float)
        self.scale = float(objective_scale)
        self.m_eq = int(problem.n_equalities)
        lin = problem.linear_inequalities()
        if lin is None:
            self.lin = None
        else:
            self.lin = sp.coo_matrix(lin[0])
            self.lin.data = self.lin.data * self.s[self.lin.col]
        self.lin_bounds = (np.zeros(0), np.zeros(0)) if lin is None else (lin[1], lin[2])
        z0 = np.asarray(z0, dtype=float)
        self._jrows, self._jcols, _ = self._scaled_jacobian(z0)
        params = inspect.signature(problem.lagrangian_hessian).parameters
        self._has_obj_factor = "obj_factor" in params
        self._hrows, self._hcols, _ = self._scaled_hessian(z0, np.ones(self.m_eq), 1.0)
        self.iterations = 0

    @property
    def n_rows(self) -> int:
        return self.m_eq + (0 if self.lin is None else int(self.lin.shape[0]))

    def row_bounds(self) -> tuple[Array, Array]:
        """``(cl, cu)``: 0 for the equalities, ``(l, u)`` for the linear rows."""
        lo, up = self.lin_bounds
        z = np.zeros(self.m_eq)
        return (
            np.concatenate([z, np.maximum(lo, -IPOPT_INF)]),
            np.concatenate([z, np.minimum(up, IPOPT_INF)]),
        )

    def variable_bounds(self) -> tuple[Array, Array]:
        lb, ub = self.p.bounds()
        return (
            np.maximum(np.asarray(lb) / self.s, -IPOPT_INF),
            np.minimum(np.asarray(ub) / self.s, IPOPT_INF),
        )

    def _scaled_jacobian(self, z: Array) -> tuple[Array, Array, Array]:
        """COO ``(rows, cols, values)`` of ``[dc/dz; C] S`` (every stored entry kept)."""
        jac = sp.coo_matrix(self.p.jacobian(z))
        rows, cols, vals = jac.row, jac.col, jac.data * self.s[jac.col]
        if self.lin is not None:
            rows = np.concatenate([rows, self.lin.row + self.m_eq])
            cols = np.concatenate([cols, self.lin.col])
            vals = np.concatenate([vals, self.lin.data])
        return rows, cols, vals

    def _scaled_hessian(self, z: Array, lam: Array, sigma: float) -> tuple[Array, Array, Array]:
        """COO lower triangle of ``S d^2/dz^2 [sigma scale f + lam^T c] S``."""
        f = sigma * self.scale
        if self._has_obj_factor:
            w = self.p.lagrangian_hessian(z, lam, obj_factor=f)
        else:  # a problem whose Lagrangian is f + lam^T c: scale its objective part
            with_f = self.p.lagrangian_hessian(z, lam)
            w = with_f + (f - 1.0) * self.p.lagrangian_hessian(z, np.zeros_like(lam))
        coo = sp.coo_matrix(w)
        low = coo.row >= coo.col
        r, c = coo.row[low], coo.col[low]
        return r, c, coo.data[low] * self.s[r] * self.s[c]

    @staticmethod
    def _values(
        entries: tuple[Array, Array, Array], rows: Array, cols: Array, shape: tuple[int, int]
    ) -> Array:
        """Entries at ``(rows, cols)`` (fast path: the same pattern in the same order;
        else summed by position, absent ones zero)."""
        r, c, v = entries
        if np.array_equal(r, rows) and np.array_equal(c, cols):
            return np.asarray(v)
        mat = sp.csr_matrix((v, (r, c)), shape=shape)
        return np.asarray(mat[rows, cols]).ravel()

    # -- cyipopt's interface -----------------------------------------------------------------
    def intermediate(self, alg_mod: int, iter_count: int, *rest: float) -> bool:
        self.iterations = int(iter_count)
        return True

    def objective(self, y: Array) -> float:
        return self.scale * float(self.p.objective(self.s * y))

    def gradient(self, y: Array) -> Array:
        return self.scale * self.s * np.asarray(self.p.gradient(self.s * y))

    def constraints(self, y: Array) -> Array:
        c = np.asarray(self.p.constraints(self.s * y))
        return c if self.lin is None else np.concatenate([c, self.lin @ y])

    def jacobianstructure(self) -> tuple[Array, Array]:
        return self._jrows, self._jcols

    def jacobian(self, y: Array) -> Array:
        shape = (self.n_rows, self.s.size)
        return self._values(self._scaled_jacobian(self.s * y), self._jrows, self._jcols, shape)

    def hessianstructure(self) -> tuple[Array, Array]:
        return self._hrows, self._hcols

    def hessian(self, y: Array, lam: Array, sigma: float) -> Array:
        w = self._scaled_hessian(self.s * y, np.asarray(lam)[: self.m_eq], sigma)
        return self._values(w, self._hrows, self._hcols, (self.s.size, self.s.size))


@dataclass
class IpoptSolve:
    """IPOPT's answer through cyipopt (``z`` not scaled)."""

    status: str
    success: bool
    iterations: int
    z: Array
    solve_time_s: float


#: cyipopt's status codes that mean a solution to the requested tolerances.
IPOPT_SUCCESS = (0,)


def solve_cyipopt(
    problem: Any,
    z0: Array,
    options: dict[str, Any],
    scales: Array | None = None,
    objective_scale: float = 1.0,
) -> IpoptSolve:
    """IPOPT through cyipopt with ``problem``'s own derivatives from ``z0`` (clipped into the
    bounds), IPOPT ``options`` as given; the time covers the setup and the solve."""
    import cyipopt

    t0 = time.perf_counter()
    lb, ub = problem.bounds()
    z_start = np.clip(np.asarray(z0, dtype=float), lb, ub)
    cb = IpoptCallbacks(problem, z_start, scales, objective_scale)
    xl, xu = cb.variable_bounds()
    cl, cu = cb.row_bounds()
    nlp = cyipopt.Problem(
        n=int(problem.n_variables), m=cb.n_rows, problem_obj=cb, lb=xl, ub=xu, cl=cl, cu=cu
    )
    nlp.add_option("sb", "yes")
    nlp.add_option("print_level", 0)
    for key, val in options.items():
        nlp.add_option(key, val)
    y, info = nlp.solve(z_start / cb.s)
    msg = info["status_msg"]
    return IpoptSolve(
        status=msg.decode() if isinstance(msg, bytes) else str(msg),
        success=int(info["status"]) in IPOPT_SUCCESS,
        iterations=cb.iterations,
        z=np.asarray(y) * cb.s,
        solve_time_s=time.perf_counter() - t0,
    )


def interleaved_medians(fns: dict[str, Callable[[], Row]], repeats: int) -> dict[str, Row]:
    """Run every solver ``repeats`` times, taking turns (repeat 1 of each, then repeat 2 of
    each, ...), so that a load change on the machine hits all alike; each row gets
    ``wall_time_s`` (median), ``wall_times_s`` (all) and ``repeats``. A row that reports
    ``solve_time_s`` is timed by it (e.g. without a symbolic build), else by the call.
    The last repeat's row is kept."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    rows: dict[str, Row] = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            row = fn()
            wall = time.perf_counter() - t0
            times[name].append(float(row.pop("solve_time_s", wall)))
            rows[name] = row
    for name, row in rows.items():
        row["wall_time_s"] = statistics.median(times[name])
        row["wall_times_s"] = times[name]
        row["repeats"] = repeats
    return rows

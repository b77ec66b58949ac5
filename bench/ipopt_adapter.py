"""Shared pieces of the solver benchmarks: IPOPT through cyipopt on an NLP in
:func:`compass_dmoc.solvers.sqp.solve_sqp`'s protocol (our callbacks), and interleaved timing.

The NLP (``objective``, ``gradient``, ``constraints`` = 0, sparse ``jacobian``,
``lagrangian_hessian(z, lam[, obj_factor])``, ``bounds``, ``linear_inequalities``) is
given to IPOPT in the variables ``y = z / scales`` with the objective times
``objective_scale`` (what :func:`compass_dmoc.design.nlp.solve_nlp` gives our SQP):
rows are the equalities, then the linear rows ``l <= C z <= u``; the Hessian is the
problem's exact Lagrangian Hessian ``S W S`` (lower triangle, IPOPT's convention).
"""

from __future__ import annotations

import inspect
import math
import multiprocessing as mp
import resource
import signal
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
        # optional, as in solve_sqp's protocol (the DMOC NLP has none)
        lin = problem.linear_inequalities() if hasattr(problem, "linear_inequalities") else None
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


def call_with_timeout(
    fn: Callable[[], Row], cpu_seconds: float, wall_factor: float = 5.0
) -> tuple[Row | None, float, float]:
    """``fn()`` in a forked child process limited to ``cpu_seconds`` of CPU time (our SQP
    has no time limit of its own; a CPU limit stops the same solve on a loaded machine as
    on a quiet one), and to ``wall_factor`` times that in wall time. Returns ``(row, wall_s,
    cpu_s)``, the times measured in the child around the call (``row["solve_time_s"]``, if
    ``fn`` reports one, replaces the wall time); ``(None, wall_s, cpu_seconds)`` when the
    child was stopped at its CPU limit, ``(None, wall_s, nan)`` at the wall limit; an
    exception in ``fn`` is raised here as RuntimeError with its text."""
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)

    def child() -> None:
        used = time.process_time()
        limit = int(math.ceil(used + cpu_seconds))
        resource.setrlimit(resource.RLIMIT_CPU, (limit, limit + 5))  # SIGXCPU, then KILL
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            row = fn()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            send.send(("ok", row, float(row.pop("solve_time_s", wall)), cpu))
        except Exception as exc:  # reported to the parent, which raises it
            send.send(("error", f"{type(exc).__name__}: {exc}", 0.0, 0.0))
        send.close()

    t_start = time.perf_counter()
    proc = ctx.Process(target=child, daemon=True)
    proc.start()
    send.close()
    msg = None
    deadline = t_start + wall_factor * cpu_seconds
    while msg is None and time.perf_counter() < deadline:
        if recv.poll(0.2):
            try:
                msg = recv.recv()
            except EOFError:  # the child died (its CPU limit): no answer
                break
        elif not proc.is_alive() and not recv.poll(0):
            break
    proc.join(timeout=0.0 if msg is None and time.perf_counter() >= deadline else 2.0)
    killed_here = proc.is_alive()
    if killed_here:
        proc.kill()
    proc.join()
    recv.close()
    if msg is None:
        # stopped by its CPU limit: it used that much; stopped here (wall): unknown
        at_limit = not killed_here and proc.exitcode in (-signal.SIGXCPU, -signal.SIGKILL)
        return None, time.perf_counter() - t_start, cpu_seconds if at_limit else math.nan
    if msg[0] == "error":
        raise RuntimeError(msg[1])
    return msg[1], msg[2], msg[3]


def interleaved_medians(
    fns: dict[str, Callable[[], Row]],
    repeats: int,
    cpu_limit_s: float,
    timeout_row: Callable[[float], Row],
    repeat_below_s: float = math.inf,
) -> dict[str, Row]:
    """Run every solver ``repeats`` times, taking turns (repeat 1 of each, then repeat 2 of
    each, ...), so that a load change on the machine hits all alike; each solve in its own
    child process (:func:`call_with_timeout`, ``cpu_limit_s``). Each row gets
    ``wall_time_s`` and ``cpu_time_s`` (medians; CPU None if no solve finished),
    ``wall_times_s``, ``cpu_times_s`` (all), ``repeats`` and ``timed_out`` (a solve was
    stopped). A solver is not repeated after a stopped solve, nor after one longer than
    ``repeat_below_s`` of wall time (a long solve's time varies less than a short one's).
    The row is the last finished solve's (the solve is deterministic, its time is not), else
    ``timeout_row(cpu_limit_s)``."""
    walls: dict[str, list[float]] = {k: [] for k in fns}
    cpus: dict[str, list[float]] = {k: [] for k in fns}
    rows: dict[str, Row] = {}
    done: set[str] = set()
    for _ in range(repeats):
        for name, fn in fns.items():
            if name in done:
                continue
            row, wall, cpu = call_with_timeout(fn, cpu_limit_s)
            walls[name].append(wall)
            if math.isfinite(cpu):
                cpus[name].append(cpu)
            if row is None:
                done.add(name)
                rows[name] = {**rows.get(name, timeout_row(cpu_limit_s)), "timed_out": True}
                continue
            rows[name] = {**row, "timed_out": False}
            if wall > repeat_below_s:
                done.add(name)
    for name, row in rows.items():
        row["wall_time_s"] = statistics.median(walls[name])
        row["wall_times_s"] = walls[name]
        row["cpu_time_s"] = statistics.median(cpus[name]) if cpus[name] else None
        row["cpu_times_s"] = cpus[name]
        row["repeats"] = len(walls[name])
    return rows

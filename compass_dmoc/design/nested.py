"""The paper's two-layer formulation: the inner problem
(:class:`~compass_dmoc.ocp.inner_gait.InnerGaitProblem`, DMOC between fixed boundary data)
inside :class:`OuterGaitProblem` (boundary data under the guard, reset, step-length and
impact-rate rows, envelope-theorem gradient), :func:`solve_nested`."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..gait_file import Gait
from ..ocp.inner_gait import BoundaryFeasibilityProblem, InnerGaitProblem
from ..ocp.periodic_gait import PeriodicGaitProblem, crossing_node, resample_path
from ..ocp.settings import GaitSettings
from ..solvers import SQPOptions, SQPResult, solve_sqp
from .kkt import kkt_fit_residual, one_shot_kkt_residual
from .nlp import SolverReport, solve_nlp, total_violation
from .seeds import controlled_symmetries_guess

Array = NDArray[Any]


@dataclass
class InnerSolution:
    """One inner solve: the optimum ``x``, multipliers, ``J*`` and the report."""

    x: Array
    lam: Array
    value: float
    report: SolverReport


class OuterGaitProblem:
    r"""The outer layer: boundary data ``p`` and the slacks ``(s_d, s_r)`` under the guard,
    reset, step-length and impact-rate constraints, minimizing the inner optimum ``J*(p)``.

    Protocol of :func:`compass_dmoc.solvers.solve_sqp` (11 variables, 7 rows). ``objective``
    solves the inner problem (warm-started from the inner optimum at the last accepted
    point); ``gradient`` is the envelope-theorem gradient (:class:`InnerGaitProblem`); the
    Hessian is a damped BFGS model of ``J*`` (started from central differences of the
    envelope gradient) plus the exact Hessians of the outer constraints, with its negative
    eigenvalues clipped (our SQP needs a positive definite model: the ratio ``sum e / d`` is
    not convex).
    """

    def __init__(
        self,
        core: PeriodicGaitProblem,
        z0: ArrayLike,
        inner_iterations: int = 500,
        inner_tolerance: float = 1e-10,
        hessian_init: str = "fd",
    ) -> None:
        if hessian_init not in ("fd", "exact", "identity"):
            raise ValueError(
                f"hessian_init must be 'fd', 'exact' or 'identity', got {hessian_init!r}"
            )
        self.hessian_init = hessian_init
        self.core = core
        z = np.asarray(z0, dtype=float)
        self.inner = InnerGaitProblem(core, z)
        self.ecols = np.concatenate(
            [
                self.inner.pcols,
                core.col("step_length", np.arange(1)),
                core.col("impact_rate", np.arange(1)),
            ]
        )
        rs = core.row_slices
        self.rows = np.concatenate(
            [np.arange(core.n_equalities)[rs[k]]
             for k in ("guard", "reset_q", "reset_dq", "length", "rate")]
        )  # fmt: skip
        self.n_variables = int(self.ecols.size)
        self.n_equalities = int(self.rows.size)
        self.inner_iterations = inner_iterations
        self.inner_tolerance = inner_tolerance
        self.inner_solves = 0
        self.inner_fallbacks = 0
        self.inner_failures = 0
        self.inner_iteration_count = 0
        self.inner_time = 0.0
        self._cache: dict[bytes, InnerSolution] = {}
        self._anchor = z[self.inner.fcols].copy()
        self._bfgs: Array | None = None
        self._last: tuple[Array, Array] | None = None
        self._model: tuple[Array, float, Array] | None = None
        self._z = z.copy()
        self.last_gradient_point = self.initial_point()

    #: Iteration cap of the inner SQP before the trust-constr fallback. Measured (full, N =
    #: 8, nested from the controlled-symmetries gait, outer cap 40): with 500, 130 of 137
    #: inner SQP solves converged (6-78 iterations, 21 on average), the 2 that hit the cap
    #: spent 78 s of the 121 s run (trust-constr then converged in 0.4-0.7 s) and the outer
    #: SQP converged; with 150 the run took 43 s but the outer line search failed (428 inner
    #: solves, 15 by trust-constr, whose ``J*`` is ~1e-9 less accurate).
    #: With the proximal outer steps of :data:`NESTED_OUTER_OPTIONS` (same run, outer cap
    #: 40): with 500, one inner SQP solve at a far trial point (T at its lower bound) took
    #: 500 iterations / 41 s, trust-constr then 70 / 1.5 s; with 100, 87 inner solves (4 by
    #: trust-constr) in 22 s CPU, ending at the one-shot eta to 2.4e-7 (relative). N = 24,
    #: full, "exact" Hessian start: with 100, 30 inner solves (2 by trust-constr), 20 s CPU,
    #: the one-shot optimum; with 40, 5 by trust-constr, 28.5 s, a local optimum 0.3 % above.
    inner_sqp_iterations: int = 100

    # -- inner solves ----------------------------------------------------------------------
    def solve_inner(self, p: ArrayLike, start: ArrayLike | None = None) -> InnerSolution:
        """``J*(p)`` and the inner optimum (cached by ``p``): our SQP (:func:`solve_nlp`,
        ``method="sqp"``) warm-started from ``start`` (default: the inner optimum at the last
        accepted outer point). If the SQP ends neither converged nor infeasible, trust-constr
        from the same start (counted in :attr:`inner_fallbacks`); an SQP end with status
        "infeasible" (the restoration phase's certificate) is final: measured on hip-only
        boundary data of the controlled-symmetries gait (N = 8), trust-constr ended
        infeasible too, after 3000 iterations (30-47 s each vs 0.1-0.9 s). Measured on
        fully actuated boundary data (N = 8): SQP 6-8 iterations / 0.02-0.06 s warm,
        trust-constr 58-81 / 0.6-1.0 s, the same ``J*`` (to 2e-9) and envelope gradient (to
        4e-9)."""
        pa = np.asarray(p, dtype=float)
        key = pa.tobytes()
        if key in self._cache:
            return self._cache[key]
        self.inner.set_parameters(pa)
        x0 = self._anchor if start is None else np.asarray(start, dtype=float)
        x, lam, rep = solve_nlp(
            self.inner,
            x0,
            max_iterations=min(self.inner_iterations, self.inner_sqp_iterations),
            tolerance=self.inner_tolerance,
            method="sqp",
        )
        self.inner_time += rep.wall_time
        self.inner_iteration_count += rep.iterations
        if rep.status not in ("converged", "infeasible") and rep.violation <= 1e-4:
            # the SQP stalled near the feasible set (line search / QP failure, iteration
            # cap): trust-constr from the same warm start. Far from it the trial boundary
            # data likely have no inner path: measured (hip only, N = 24, outer trial steps
            # from the phase-1 point) trust-constr then ended infeasible after 500
            # iterations, 19 s; the outer line search only needs the failure to backtrack
            self.inner_fallbacks += 1
            xt, lt, rt = solve_nlp(
                self.inner,
                x0,
                max_iterations=self.inner_iterations,
                tolerance=self.inner_tolerance,
                method="trust-constr",
            )
            self.inner_time += rt.wall_time
            self.inner_iteration_count += rt.iterations
            if rt.status == "converged" or rt.violation < rep.violation:
                x, lam, rep = xt, lt, rt
        self.inner_solves += 1
        if rep.status != "converged":
            self.inner_failures += 1
        value = self.inner.objective(x) if rep.status == "converged" else math.nan
        sol = InnerSolution(x, lam, value, rep)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = sol
        return sol

    def envelope_gradient(self, p: ArrayLike) -> Array:
        """``dJ*/dp`` (9,) from the inner multipliers."""
        sol = self.solve_inner(p)
        self.inner.set_parameters(p)
        return self.inner.envelope_gradient(sol.x, sol.lam)

    # -- protocol --------------------------------------------------------------------------
    def full(self, y: ArrayLike) -> Array:
        z = self._z.copy()
        z[self.ecols] = np.asarray(y, dtype=float)
        return z

    def initial_point(self) -> Array:
        return self._z[self.ecols].copy()

    #: Steps shorter than this (inf-norm of ``p``) use the first-order model of ``J*``.
    model_radius: float = 1e-7

    def objective(self, y: ArrayLike) -> float:
        """``J*(p)``. The inner optimum is known only to the inner solver's tolerance
        (~1e-10): within :attr:`model_radius` of the last accepted point ``p_a`` the value is
        the first-order model ``J*(p_a) + g_a . (p - p_a)``, exact to ``O(|p - p_a|^2)`` below
        that noise, so that the outer line search can accept the last, tiny steps."""
        p = np.asarray(y, dtype=float)[:9]
        if self._model is not None:
            pa, va, ga = self._model
            if float(np.max(np.abs(p - pa))) <= self.model_radius:
                return float(va + ga @ (p - pa))
        return float(self.solve_inner(p).value)

    def gradient(self, y: ArrayLike) -> Array:
        ya = np.asarray(y, dtype=float)
        self.last_gradient_point = ya.copy()
        sol = self.solve_inner(ya[:9])
        if sol.report.status == "converged":
            self._anchor = sol.x.copy()
        g = np.zeros(self.n_variables)
        g[:9] = self.envelope_gradient(ya[:9])
        if (
            self._model is None
            or float(np.max(np.abs(ya[:9] - self._model[0]))) > self.model_radius
        ):
            self._model = (ya[:9].copy(), float(sol.value), g[:9].copy())
        self._update_bfgs(ya[:9], g[:9], sol)
        return g

    def _update_bfgs(self, p: Array, g: Array, sol: InnerSolution) -> None:
        if self._bfgs is None:
            self._bfgs = np.eye(9)
            if self.hessian_init == "exact":
                self.inner.set_parameters(p)
                h = self.inner.value_hessian(sol.x, sol.lam)
            elif self.hessian_init == "fd":
                h = self._fd_hessian(p)
            if self.hessian_init != "identity" and np.all(np.isfinite(h)):
                self._bfgs = h
        elif self._last is not None:
            s = p - self._last[0]
            yv = g - self._last[1]
            b = self._bfgs
            bs = b @ s
            sbs = float(s @ bs)
            if sbs > 1e-16:
                sy = float(s @ yv)
                theta = 1.0 if sy >= 0.2 * sbs else 0.8 * sbs / (sbs - sy)  # Powell damping
                r = theta * yv + (1.0 - theta) * bs
                self._bfgs = b - np.outer(bs, bs) / sbs + np.outer(r, r) / float(s @ r)
        self._last = (p.copy(), g.copy())

    def _fd_hessian(self, p: Array, eps: float = 1e-5) -> Array:
        """Central differences of :meth:`envelope_gradient` (18 inner solves), symmetrized:
        on a kink of ``J*`` (an inner bound weakly active, as at the controlled-symmetries
        start) they average the Hessians of both sides, where :meth:`InnerGaitProblem.
        value_hessian` takes one."""
        cols = []
        for i in range(9):
            e = np.zeros(9)
            e[i] = eps
            cols.append((self.envelope_gradient(p + e) - self.envelope_gradient(p - e)) / (2 * eps))
        h = np.array(cols)
        return np.asarray(0.5 * (h + h.T))

    def constraints(self, y: ArrayLike) -> Array:
        return self.core.constraints(self.full(y))[self.rows]

    def jacobian(self, y: ArrayLike) -> sp.csc_matrix:
        return sp.csc_matrix(self.core.jacobian(self.full(y)).tocsr()[self.rows][:, self.ecols])

    def lagrangian_hessian(self, y: ArrayLike, lam: ArrayLike) -> sp.csc_matrix:
        lf = np.zeros(self.core.n_equalities)
        lf[self.rows] = np.asarray(lam, dtype=float)
        hc = self.core.lagrangian_hessian(self.full(y), lf, obj_factor=0.0).toarray()
        w = hc[np.ix_(self.ecols, self.ecols)]
        if self._bfgs is not None:
            w[:9, :9] += self._bfgs
        ev, vec = np.linalg.eigh(0.5 * (w + w.T))
        floor = 1e-8 * max(1.0, float(np.max(np.abs(ev))))
        return sp.csc_matrix((vec * np.maximum(ev, floor)) @ vec.T)

    def bounds(self) -> tuple[Array, Array]:
        lb, ub = self.core.bounds()
        return lb[self.ecols], ub[self.ecols]

    def linear_inequalities(self) -> None:
        return None


def outer_kkt_residual(outer: OuterGaitProblem, y: ArrayLike, active_tol: float = 1e-8) -> float:
    r"""``min ||grad J* + J^T lam + z||_inf`` over the equality multipliers ``lam`` and the
    multipliers ``z`` of the active bounds (``z >= 0`` at an upper, ``z <= 0`` at a lower
    bound): the outer KKT residual at ``y``, independent of the SQP's multiplier estimates
    (:func:`kkt_fit_residual`)."""
    ya = np.asarray(y, dtype=float)
    lb, ub = outer.bounds()
    return kkt_fit_residual(outer.gradient(ya), outer.jacobian(ya), ya, lb, ub, None, active_tol)


#: Options of the outer :func:`solve_sqp`: the proximal, regularized steps of the one-shot
#: solve (``delta_initial``, ``delta_kkt``, ``step_regularizations``, Powell penalty
#: weights, a nonmonotone merit). ``J*(p)`` is nearly piecewise linear (the inner cost is an
#: l1 norm of the interval works, whose active pattern changes with ``p``), so the plain
#: quasi-Newton QP step is far too long. Measured (full, N = 8, controlled-symmetries start,
#: same central-difference Hessian start): with the plain options every step was cut to
#: alpha = 1/16 and the cost after 6 outer iterations was 0.0350 (one-shot optimum 0.01040);
#: with these, full steps (alpha = 1) and 0.0106 after 9 iterations; ``delta_decrease`` 2
#: (not the one-shot's 4) keeps the proximal weight from collapsing to 1e-6 by iteration 12,
#: where the step then crossed the whole step-time box (T from 0.8 to 0.3 s).
NESTED_OUTER_OPTIONS = SQPOptions(
    max_iterations=100,
    tol_stationarity=1e-6,
    tol_violation=1e-10,
    qp_eps_abs=1e-10,
    delta_initial=1.0,
    delta_kkt=1.0,
    delta_decrease=2.0,
    delta_raise=4.0,
    step_regularizations=8,
    penalty="powell",
    soc_qp=True,
    nonmonotone=3,
    multipliers_least_squares=True,
)


#: Violation and KKT residual (:func:`one_shot_kkt_residual`, unscaled ``eta`` gradient,
#: entries 0.03-0.5) of the one-shot NLP at which :func:`solve_nested` stops. Measured (N =
#: 24, both actuations): 4e-10 / 5e-13 at the one-shot optimum re-solved as inner problem,
#: 2e-4 / 4e-4 with ``T`` 1 ms off it.
ONE_SHOT_KKT_TOLERANCE: float = 1e-8


class _OneShotKKT(Exception):
    """Raised from the outer SQP's callback at an iterate where the one-shot KKT conditions
    hold (the outer SQP's own test cannot see them across a kink of ``J*``)."""

    def __init__(self, y: Array, iteration: int, violation: float, residual: float) -> None:
        super().__init__("one-shot KKT conditions hold")
        self.y, self.iteration, self.violation, self.residual = y, iteration, violation, residual


class _OuterBudgetSpent(Exception):
    """Raised from the outer SQP's callback once the CPU budget of :func:`solve_nested` is
    spent (the outer SQP's own iteration cap ends it with "max_iterations")."""

    def __init__(self, iteration: int, cpu_s: float) -> None:
        super().__init__("outer CPU budget spent")
        self.iteration, self.cpu_s = iteration, cpu_s


#: CPU-time budget [s] of :func:`solve_nested` (this process, phase 1 and every inner solve
#: included); when it is spent the result has status "max_iterations", says so in its
#: message and holds the best outer iterate. Measured (N = 24, T <= 0.8 s,
#: controlled-symmetries seed, CPU, outer cap 60): fully actuated 20 s ("exact" Hessian
#: start) and 47 s ("fd"), hip only 14 s ("fd", cap reached) and > 160 s ("exact", cap
#: reached 36 % above the one-shot eta).
NESTED_CPU_BUDGET_S: float = 600.0


def solve_nested(
    settings: GaitSettings,
    guess: Gait | None = None,
    sqp_options: SQPOptions | None = None,
    hessian_init: str = "fd",
    max_cpu_seconds: float = NESTED_CPU_BUDGET_S,
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """The paper's two-layer Simple Hybrid DMOC: outer SQP (:func:`solve_sqp`) over the
    boundary data with the envelope-theorem gradient, inner DMOC solves by our SQP
    (:meth:`OuterGaitProblem.solve_inner`; trust-constr only as its fallback).

    ``sqp_options``: the outer SQP's (default :data:`NESTED_OUTER_OPTIONS`; its
    ``max_iterations`` is the outer iteration budget). ``max_cpu_seconds``: the CPU-time
    budget (:data:`NESTED_CPU_BUDGET_S`), checked after every outer iteration; when either
    budget is spent the status is "max_iterations", the message says which, and ``z`` is
    the outer iterate of least ``J*`` among those with a converged inner solve and the
    outer rows holding (to 1e-8), with its inner optimum.
    ``hessian_init``: the BFGS model's start, "fd" (:meth:`OuterGaitProblem._fd_hessian`),
    "exact" (:meth:`InnerGaitProblem.value_hessian`) or "identity". Which local optimum the
    outer SQP reaches from a far seed, and at what cost, depends on it
    (bench/hybrid_dmoc_formulations.py, N = 24, controlled-symmetries seed, outer cap 60,
    CPU): full "exact" converged at the one-shot's eta to 1e-10 in 20 s (30 inner solves),
    "fd" to 1e-10 in 45 s (52); hip only "fd" reached the cap 2e-7 above it in 14 s (J*
    has kinks there: the directional derivatives on either side of the one-shot optimum
    differ by 10-70 %, so the outer iterates zig-zag and no KKT test certifies them),
    "exact" ended 36 % above it. The seed goes through phase 1
    (:class:`BoundaryFeasibilityProblem`) first.

    Returns ``(core problem, z, report)`` with ``z`` the full one-shot variable vector
    (outer optimum + inner optimum), ``report.inner_solves`` the number of inner solves and
    ``report.iterations`` the outer SQP iterations.
    """
    if not max_cpu_seconds > 0.0:
        raise ValueError(f"max_cpu_seconds must be > 0, got {max_cpu_seconds!r}")
    t0, c0 = time.perf_counter(), time.process_time()
    core, z0, z1, rep1 = _phase_one(settings, guess)
    opts = sqp_options or NESTED_OUTER_OPTIONS
    phase1 = f"phase 1 {rep1.status} in {rep1.iterations} iterations; "
    method = "nested: outer solve_sqp + inner sqp after phase 1"
    zs = z1 if rep1.status == "converged" else z0
    outer = OuterGaitProblem(core, zs, hessian_init=hessian_init)
    y0 = outer.initial_point()
    start = outer.solve_inner(y0[:9])
    if start.report.status != "converged":
        # measured (hip only, N = 8, controlled-symmetries start without phase 1): the
        # outer SQP spent minutes on infeasible inner solves to end qp_failed
        return _start_failure(settings, core, outer, y0, start, phase1, method, t0)
    res, best = _outer_solve(core, outer, y0, start, opts, c0, max_cpu_seconds)
    return _nested_result(core, outer, res, best, opts, phase1, method, t0)


def _phase_one(
    settings: GaitSettings, guess: Gait | None
) -> tuple[PeriodicGaitProblem, Array, Array, SolverReport]:
    """The one-shot problem around the seed, the seed ``z0`` on it and phase 1 from it:
    ``(core, z0, z1, report)``."""
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    kc = crossing_node(resample_path(g, settings.intervals))
    core = PeriodicGaitProblem(settings, crossing_node=kc)
    z0 = core.initial_guess(g)
    # phase 1 first: it moves the seed onto the one-shot feasible set (the nearest point in
    # its path and boundary data; a feasible seed stays), where J*(p) is defined and the
    # inner solve starts from a feasible path. Measured (N = 24, controlled-symmetries
    # seed, CPU): the inner solve at the seed's own boundary data did not converge for
    # either actuation (full: SQP cap + trust-constr cap, 10.4 s; hip only: infeasible,
    # 2.1 s), phase 1 took 0.06 resp. 0.16 s
    z1, _, rep1 = solve_nlp(BoundaryFeasibilityProblem(core, z0), z0, method="sqp")
    return core, z0, z1, rep1


def _start_failure(
    settings: GaitSettings,
    core: PeriodicGaitProblem,
    outer: OuterGaitProblem,
    y0: Array,
    start: InnerSolution,
    phase1: str,
    method: str,
    t0: float,
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """The "failed" result when no inner path joins the starting boundary data."""
    z = outer.full(y0)
    z[outer.inner.fcols] = start.x
    message = (
        f"{phase1}inner DMOC {start.report.status} at the starting boundary data "
        f"({start.report.message}): no {settings.actuation}-actuated path joins them; "
        "start the nested method from a gait feasible under this actuation (e.g. a "
        "one-shot optimum)"
    )
    report = SolverReport(
        method, "failed", message, 0, time.perf_counter() - t0,
        total_violation(core, z), math.nan, outer.inner_solves,
    )  # fmt: skip
    return core, z, report


def _outer_solve(
    core: PeriodicGaitProblem,
    outer: OuterGaitProblem,
    y0: Array,
    start: InnerSolution,
    opts: SQPOptions,
    c0: float,
    max_cpu_seconds: float,
) -> tuple[SQPResult, dict[str, Any]]:
    """The outer SQP from ``y0``, stopped by its callback where the one-shot KKT conditions
    hold or the CPU budget (counted from the process time ``c0``) is spent; returns its
    result and the best iterate (least ``J*`` with the outer rows holding)."""
    # the best iterate so far: least J* with the outer rows holding (the start, after phase 1)
    best: dict[str, Any] = {"value": math.inf, "y": None}
    z_start = outer.full(y0)
    z_start[outer.inner.fcols] = start.x
    if total_violation(core, z_start) <= 1e-8:
        best["value"], best["y"] = start.value, y0.copy()

    def stop_at_one_shot_kkt(rec: dict[str, float]) -> None:
        # the SQP evaluated the gradient at its new iterate just before this record
        y = outer.last_gradient_point
        sol = outer.solve_inner(y[:9])
        if sol.report.status == "converged":
            z = outer.full(y)
            z[outer.inner.fcols] = sol.x
            viol = total_violation(core, z)
            if viol <= 1e-8 and sol.value < best["value"]:
                best["value"], best["y"] = sol.value, y.copy()
            if viol <= ONE_SHOT_KKT_TOLERANCE:
                kkt = one_shot_kkt_residual(core, z)
                if kkt <= ONE_SHOT_KKT_TOLERANCE:
                    raise _OneShotKKT(y.copy(), int(rec["iteration"]), viol, kkt)
        spent = time.process_time() - c0
        if spent > max_cpu_seconds:
            raise _OuterBudgetSpent(int(rec["iteration"]), spent)

    try:
        res = solve_sqp(outer, y0, options=opts, callback=stop_at_one_shot_kkt)
    except _OuterBudgetSpent as stop:
        yb = best["y"] if best["y"] is not None else outer.last_gradient_point
        res = SQPResult(
            "max_iterations", yb, np.zeros(outer.n_equalities), np.zeros(0),
            np.zeros(outer.n_variables), outer.objective(yb), math.nan, math.nan,
            stop.iteration, 0.0, 0.0, message=(
                f"CPU budget of {max_cpu_seconds:.0f} s spent ({stop.cpu_s:.0f} s) after "
                f"{stop.iteration} outer iterations; best iterate J* = {best['value']:.9g}"
            ),
        )  # fmt: skip
    except _OneShotKKT as stop:
        res = SQPResult(
            "converged", stop.y, np.zeros(outer.n_equalities), np.zeros(0),
            np.zeros(outer.n_variables), outer.objective(stop.y), stop.violation, stop.residual,
            stop.iteration,
            0.0, 0.0, message=(
                f"KKT conditions of the one-shot NLP hold at the outer iterate {stop.iteration}"
                f" (residual {stop.residual:.1e})"
            ),
        )  # fmt: skip
    return res, best


def _nested_result(
    core: PeriodicGaitProblem,
    outer: OuterGaitProblem,
    res: SQPResult,
    best: dict[str, Any],
    opts: SQPOptions,
    phase1: str,
    method: str,
    t0: float,
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """The full one-shot point at the outer result (or the best iterate, if better) with
    its inner optimum, and the report: converged where the outer KKT conditions hold."""
    y = res.x
    if res.status != "converged" and best["y"] is not None:
        sol = outer.solve_inner(y[:9])
        if not sol.value <= best["value"]:  # NaN (inner solve failed) included
            y = best["y"]
    sol = outer.solve_inner(y[:9])
    z = outer.full(y)
    z[outer.inner.fcols] = sol.x
    viol = total_violation(core, z)
    kkt = outer_kkt_residual(outer, y)
    message = f"{phase1}outer: {res.message}"
    if res.status != "converged" and viol <= 1e-8 and kkt <= opts.tol_stationarity:
        # the outer line search stalls on the inner solver's noise once the steps are
        # ~1e-12; the KKT conditions, checked independently, hold there
        message += f"; outer KKT residual {kkt:.2e} verified by a multiplier fit"
        res = replace(res, status="converged")
    ok = res.status == "converged" and sol.report.status == "converged" and viol <= 1e-8
    status = "converged" if ok else ("infeasible" if res.status == "infeasible" else res.status)
    if status == "converged" and not ok:  # pragma: no cover
        status = "failed"
    if outer.inner_fallbacks:
        method += f" (trust-constr fallback in {outer.inner_fallbacks}/{outer.inner_solves})"
    message += (
        f"; inner solves not converged: {outer.inner_failures}/{outer.inner_solves}, inner "
        f"iterations: {outer.inner_iteration_count}"
    )
    report = SolverReport(
        method, status,
        f"{message}; inner: {sol.report.message}", res.iterations,
        time.perf_counter() - t0, viol, min(res.stationarity, kkt), outer.inner_solves,
    )  # fmt: skip
    return core, z, report

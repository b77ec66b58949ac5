"""The restoration phase: Newton / Levenberg-Marquardt on ``1/2 ||c||^2``.

* **Infeasibility**: when the QP is infeasible or the line search stalls, a
  Gauss-Newton restoration minimizes ``1/2 ||c||^2`` under the linear inequalities; if
  it reaches a stationary point (``||J^T c + C^T z||`` small relative to ``||J|| ||c||``)
  with ``||c||_inf`` above the tolerance, the status is ``"infeasible"``; if it
  reaches a feasible point the SQP continues from there. Its QPs are posed in units of
  ``||c||_inf`` (ProxQP's tolerances are absolute: near a feasible point ``d = 0`` met them).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..nlp import NLP, Array
from .evaluator import _abs_max, _Evaluator, _finite
from .options import SQPOptions
from .qp import _QP

#: Below this multiple of ``tol_violation`` a stalled restoration certifies nothing.
RESTORATION_ROUNDOFF = 1000.0

#: ProxQP iteration budget of a restoration QP (at least), and of its Newton step's QP.
RESTORATION_QP_MAX_ITER = 1000
RESTORATION_NEWTON_QP_MAX_ITER = 30


#: Levenberg-Marquardt shifts tried per restoration step (x100 each) before it gives up.
RESTORATION_LM_SHIFTS = 8


def _restoration_step(
    jac: sp.csc_matrix,
    c: Array,
    delta: float,
    c_in: sp.csc_matrix | None,
    lo_d: Array | None,
    up_d: Array | None,
    z: Array,
    dense: bool,
    opts: SQPOptions,
) -> tuple[Array, Array] | None:
    r"""The bounded Levenberg-Marquardt step of ``1/2 ||c||^2``, as a QP in ``(d, r)``:

    .. math:: \min \tfrac12 \|r\|^2 + \tfrac{\delta}{2} \|d\|^2 \quad
        \text{s.t.}\ J d - r = -c,\ lo_d \le C d \le up_d,

    i.e. ``min 1/2 ||J d + c||^2 + delta/2 ||d||^2``, with ``J`` as equality rows rather
    than inside ``J^T J`` (on which ProxQP took 30-5000 iterations per QP, measured on the
    gait NLP; in this form, as in the SQP's own QPs, a few). Returns ``(d, z)`` (``z``:
    the multipliers of the ``C`` rows, those of ``J^T c + C^T z = 0`` at a stationary
    point), or None when ProxQP fails."""
    m, n = jac.shape
    hq = sp.diags(np.concatenate([np.full(n, delta), np.ones(m)]), format="csc")
    aq = sp.hstack([jac, -sp.identity(m, format="csc")], format="csc")
    cq = (
        None if c_in is None else sp.hstack([c_in, sp.csc_matrix((c_in.shape[0], m))], format="csc")
    )
    qp = _QP(n + m, m, 0 if c_in is None else c_in.shape[0], dense, opts)
    ok, x, zq = _solve_in_units_of_c(qp, c, hq, np.zeros(n + m), aq, -c, cq, lo_d, up_d,
                                     (np.zeros(n + m), c, z))  # fmt: skip
    return (x[:n], zq) if ok else None


def _solve_in_units_of_c(
    qp: _QP,
    c: Array,
    h: sp.csc_matrix,
    g: Array,
    a: sp.csc_matrix | None,
    b: Array | None,
    c_in: sp.csc_matrix | None,
    lo: Array | None,
    up: Array | None,
    warm: tuple[Array, Array, Array],
) -> tuple[bool, Array, Array]:
    r"""A restoration QP ``min 1/2 x^T h x + g^T x s.t. a x = b, lo <= C x <= up`` solved
    in the variable ``x / s`` with ``s = ||c||_inf`` (1 if zero): ``g, b, lo, up`` and the
    warm start divided by ``s``, the solution ``x`` and the multipliers ``z`` of the
    ``C`` rows multiplied back; ``(accepted, x, z)``.

    The restoration steps are proportional to ``c`` while ProxQP's stopping test is
    absolute (1e-10): posed in absolute units, ``x = 0`` met it once ``||J^T c|| <
    1e-10`` and the restoration stalled there (measured: ``||c||_inf = 3.5e-10`` on the
    rod-leg gait NLP, ``1.3e-10`` on the paper's at N = 60, against ``tol_violation`` =
    1e-10); in units of ``||c||`` the step is found to the QP's relative accuracy and
    Newton's method goes on to the round-off floor of ``c``."""
    cmax = _abs_max(c)
    s = cmax if cmax > 0.0 and math.isfinite(cmax) else 1.0
    ok, _, x, _, z = qp.solve(
        h, g / s, a, None if b is None else b / s, c_in,
        None if lo is None else lo / s, None if up is None else up / s,
        (warm[0] / s, warm[1] / s, warm[2] / s),
    )  # fmt: skip
    return ok, s * x, s * z


class RestorationResult(NamedTuple):
    """Outcome of :func:`_restoration`: ``state`` is ``"feasible"``, ``"infeasible"`` or
    ``"stalled"``; ``point`` the last point (with derivatives), ``qp_time`` [s] the time in
    its QP solves."""

    state: str
    point: dict[str, Any]
    message: str
    qp_time: float


def _restoration(
    problem: NLP,
    ev: _Evaluator,
    pt: dict[str, Any],
    c_in: sp.csc_matrix | None,
    lo: Array,
    up: Array,
    opts: SQPOptions,
    dense: bool,
) -> RestorationResult:
    r"""Newton / Levenberg-Marquardt on ``theta(x) = 1/2 ||c(x)||^2`` under ``lo <= C x <= up``.

    Newton's step (exact Hessian ``J^T J + sum_i c_i grad^2 c_i``, the second term from the
    problem's callback as ``W(x, c) - W(x, 0)``) where ProxQP finishes it within
    :data:`RESTORATION_NEWTON_QP_MAX_ITER` iterations with positive curvature, else the
    Levenberg-Marquardt step of :func:`_restoration_step` (adaptive shift); Armijo
    backtracking on ``theta``.
    Infeasible (a local certificate):
    ``||c||_inf`` above the tolerance at a stationary point of ``theta``, i.e.
    ``r = ||J^T c + C^T z||_inf / (||J||_inf ||c||_2) <= 1e-12``, or ``r <=
    tol_infeasible`` while five Newton steps reduced ``theta`` by less than 1%.
    (Where ``c`` tends to zero, Gauss-Newton converges fast, so a feasible problem does
    not stall.)
    """
    m_in = lo.size
    cur = dict(pt)
    if "J" not in cur:
        ev.derivatives(cur)
    z = np.zeros(m_in)
    t_qp = 0.0
    thetas: list[float] = []
    lm_shift: float | None = None
    rest_opts, newton_opts = _restoration_options(opts)
    for _ in range(opts.restoration_iterations):
        c, jac = cur["c"], cur["J"]
        theta = 0.5 * float(c @ c)
        if float(np.max(np.abs(c), initial=0.0)) <= opts.tol_violation and not np.any(
            cur["ineq"] > opts.tol_violation
        ):
            return RestorationResult("feasible", cur, "restoration reached a feasible point", t_qp)
        grad = jac.T @ c
        jscale = max(1.0, float(spla.norm(jac, np.inf)))
        cnorm = float(np.linalg.norm(c))
        kkt = grad + (c_in.T @ z if c_in is not None else 0.0)
        # c = 0 with a violated linear row: no stationary point of ||c||^2 to certify
        ratio = float(np.max(np.abs(kkt), initial=0.0)) / (jscale * cnorm) if cnorm else math.inf
        thetas.append(theta)
        verdict = _verdict(c, ratio, thetas, theta, opts)
        if verdict is not None:
            return RestorationResult(verdict[0], cur, verdict[1], t_qp)
        cx = c_in @ cur["x"] if c_in is not None else None
        lo_d = lo - cx if cx is not None else None
        up_d = up - cx if cx is not None else None
        # the first Levenberg-Marquardt shift; once a shift was tried, the update below
        shift = lm_shift if lm_shift is not None else 1e-10 * jscale**2
        qp_rows = (c_in, lo_d, up_d)
        d, z, delta, t_qp = _restoration_direction(
            problem, cur, grad, qp_rows, z, shift, dense, (rest_opts, newton_opts), t_qp
        )
        if d is None:
            return RestorationResult("stalled", cur, "restoration QP failed", t_qp)
        new, alpha = _restoration_backtrack(ev, cur, d, float(grad @ d), theta, opts)
        if new is None:
            return RestorationResult(
                "infeasible" if cnorm > 1e3 * opts.tol_violation else "stalled",
                cur,
                f"restoration cannot reduce ||c|| = {cnorm:.3e} further",
                t_qp,
            )
        if opts.verbose:
            _print_step(cnorm, kkt, alpha, delta)
        # the usual Levenberg-Marquardt update: a full step trusts the model more
        if delta > 0.0:
            lm_shift = max(1e-16 * jscale**2, delta / 10.0) if alpha == 1.0 else 10.0 * delta
        ev.derivatives(new)
        cur = new
    return RestorationResult("stalled", cur, "restoration did not converge", t_qp)


def _print_step(cnorm: float, kkt: Array, alpha: float, delta: float) -> None:
    """One line of the verbose log per restoration step."""
    print(
        f"     restoration ||c||={cnorm:.3e} |J^T c|={np.max(np.abs(kkt)):.3e} "
        f"alpha={alpha:.1e} delta={delta:.1e}",
        file=sys.stderr,
    )


def _restoration_options(opts: SQPOptions) -> tuple[SQPOptions, SQPOptions]:
    """The options of the Levenberg-Marquardt QPs and of Newton's step's QP."""
    # the restoration QPs (diagonal Hessian, a fresh QP per step) take ProxQP's own mu_eq
    # schedule and its usual budget: the small one some NLPs give the SQP's QPs (to
    # abandon nonconvex ones early) left these convex QPs unfinished
    rest_opts = replace(
        opts, qp_lift_hessian=False, qp_mu_eq=1e-8, qp_mu_decrease=True, qp_eps_primal_inf=0.0,
        qp_max_iter=max(opts.qp_max_iter, RESTORATION_QP_MAX_ITER), qp_settings=(),
    )  # fmt: skip
    return rest_opts, replace(rest_opts, qp_max_iter=RESTORATION_NEWTON_QP_MAX_ITER)


def _verdict(
    c: Array, ratio: float, thetas: list[float], theta: float, opts: SQPOptions
) -> tuple[str, str] | None:
    """``("stalled" | "infeasible", message)`` where the restoration stops at this point
    (``ratio``: the relative stationarity of ``theta``), None where it goes on."""
    stalled = len(thetas) > 5 and thetas[-6] - theta <= 1e-2 * theta
    cmax = float(np.max(np.abs(c), initial=0.0))
    if (stalled or ratio <= 1e-12) and cmax <= RESTORATION_ROUNDOFF * opts.tol_violation:
        # the round-off floor of c, not a minimum of the violation away from zero
        # (measured on the gait NLP: "infeasible" at ||c|| = 1.5e-9); no certificate
        # either way (continuing the SQP from here re-met the same failing QPs)
        return "stalled", f"restoration stalled at the round-off floor, ||c||_inf = {cmax:.1e}"
    if ratio <= 1e-12 or (stalled and ratio <= opts.tol_infeasible):
        return (
            "infeasible",
            "stationary point of the constraint violation with ||c||_inf = "
            f"{float(np.max(np.abs(c))):.3e}",
        )
    return None


def _restoration_direction(
    problem: NLP,
    cur: dict[str, Any],
    grad: Array,
    qp_rows: tuple[sp.csc_matrix | None, Array | None, Array | None],
    z: Array,
    lm_shift: float,
    dense: bool,
    both_opts: tuple[SQPOptions, SQPOptions],
    t_qp: float,
) -> tuple[Array | None, Array, float, float]:
    """The restoration step from ``cur``: ``(d, z, delta, t_qp)``, ``d`` None when no QP
    gave one (``delta``: the Levenberg-Marquardt shift, 0 for Newton's step)."""
    rest_opts, newton_opts = both_opts
    c_in, lo_d, up_d = qp_rows
    c, jac = cur["c"], cur["J"]
    n, m_in = cur["x"].size, z.size
    d = None
    # Newton's step if ProxQP finishes it within a small budget and it has positive
    # curvature, else Levenberg-Marquardt on the Gauss-Newton model. Measured: on the
    # gait NLP (d >= 0.9 m, |u| <= 5 N m, N = 24) Newton with the exact Hessian
    # shifted until convex crept (||c|| falling 0.1 % per step; 30-5000 ProxQP
    # iterations per QP, 5 s of QPs in 29 steps), LM took 49 QPs, 0.24 s; on the
    # hip-only DMOC (N = 25) Newton certifies in a few steps, LM did not in 60
    w0 = sp.csc_matrix(problem.lagrangian_hessian(cur["x"], np.zeros(c.size)))
    h_exact = jac.T @ jac + sp.csc_matrix(problem.lagrangian_hessian(cur["x"], c)) - w0
    t0 = time.perf_counter()
    qp = _QP(n, 0, m_in, dense, newton_opts)
    ok, dd, zq = _solve_in_units_of_c(qp, c, h_exact.tocsc(), grad, None, None, c_in,
                                      lo_d, up_d, (np.zeros(n), np.zeros(0), z))  # fmt: skip
    t_qp += time.perf_counter() - t0
    delta = 0.0
    if ok and float(dd @ (h_exact @ dd)) >= newton_opts.kappa * float(dd @ dd):
        d, z = dd, zq
    for k in range(RESTORATION_LM_SHIFTS if d is None else 0):
        delta = lm_shift * 100.0**k
        t0 = time.perf_counter()
        found = _restoration_step(jac, c, delta, c_in, lo_d, up_d, z, dense, rest_opts)
        t_qp += time.perf_counter() - t0
        if found is not None:
            d, z = found
            break
    return d, z, delta, t_qp


def _restoration_backtrack(
    ev: _Evaluator, cur: dict[str, Any], d: Array, slope: float, theta: float, opts: SQPOptions
) -> tuple[dict[str, Any] | None, float]:
    """Armijo backtracking on ``theta = 1/2 ||c||^2`` along ``d``: ``(point, alpha)``, the
    point None when no step of ``max_backtracks`` decreases it enough."""
    alpha = 1.0
    for _ in range(opts.max_backtracks):
        trial = ev.point(cur["x"] + alpha * d)
        if _finite(trial["c"]) and (
            0.5 * float(trial["c"] @ trial["c"]) <= theta + 1e-4 * alpha * min(slope, 0.0)
        ):
            return trial, alpha
        alpha *= 0.5
    return None, alpha

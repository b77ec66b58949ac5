"""The DMOC NLP written once more in CasADi, solved by IPOPT with CasADi's compiled AD.

This is what a user would write instead of our SQP: the same midpoint discrete
Lagrangian of the analytic (Table I) model, the same forced DEL equations and discrete
Legendre boundary conditions, the same squared-effort objective on interval averages,
but with CasADi building exact derivatives symbolically. Benchmark peer only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from compass_dmoc.parameters import CompassParameters


def _lagrangian(p: CompassParameters) -> ca.Function:
    q = ca.SX.sym("q", 2)
    v = ca.SX.sym("v", 2)
    m, mh, length, g = p.mass_leg, p.mass_hip, p.leg_length, p.gravity
    c = ca.cos(q[0] - q[1])
    mass = ca.vertcat(
        ca.horzcat((1.25 * m + mh) * length**2, -0.5 * m * length**2 * c),
        ca.horzcat(-0.5 * m * length**2 * c, 0.25 * m * length**2),
    )
    potential = 0.5 * g * length * ((3 * m + 2 * mh) * ca.cos(q[0]) - m * ca.cos(q[1]))
    lag = 0.5 * ca.mtimes([v.T, mass, v]) - potential
    return ca.Function("L", [q, v], [lag, mass])


@dataclass
class CasadiResult:
    """IPOPT's answer through CasADi."""

    status: str
    objective: float
    violation: float
    iterations: int
    build_time_s: float
    solve_time_s: float
    solve_cpu_s: float
    x: np.ndarray


def build_and_solve(
    start: np.ndarray,
    end: np.ndarray,
    step_time: float,
    intervals: int,
    q_guess: np.ndarray,
    u_guess: np.ndarray,
    params: CompassParameters | None = None,
    tol: float = 1e-10,
) -> CasadiResult:
    """Solve ``min sum_k h ||ubar_k||^2`` s.t. DEL + Legendre BCs (``B = I``).

    The unknowns are laid out as in :class:`compass_dmoc.ocp.dmoc.DMOCProblem`: interior
    configurations and interval-average generalized forces ``ubar_k`` [N m].
    ``q_guess`` is (N+1, 2) (the ends are fixed to the boundary states), ``u_guess``
    (N, 2) interval averages.
    """
    t0 = time.perf_counter()
    p = params or CompassParameters()
    n, h = intervals, step_time / intervals
    lag = _lagrangian(p)
    qa, qb = ca.SX.sym("qa", 2), ca.SX.sym("qb", 2)
    ld = h * lag((qa + qb) / 2, (qb - qa) / h)[0]
    d1 = ca.Function("D1", [qa, qb], [ca.gradient(ld, qa)])
    d2 = ca.Function("D2", [qa, qb], [ca.gradient(ld, qb)])
    mass = ca.Function("M", [qa], [lag(qa, ca.DM.zeros(2))[1]])

    q_inner = ca.SX.sym("q", 2, n - 1)
    u = ca.SX.sym("ubar", 2, n)
    q = ca.horzcat(ca.DM(start[:2]), q_inner, ca.DM(end[:2]))
    force = [h / 2 * u[:, k] for k in range(n)]  # u_k^- = u_k^+ = (h/4)(u_k + u_k+1)
    res = [mass(ca.DM(start[:2])) @ ca.DM(start[2:]) + d1(q[:, 0], q[:, 1]) + force[0]]
    for k in range(1, n):
        res.append(d2(q[:, k - 1], q[:, k]) + d1(q[:, k], q[:, k + 1]) + force[k - 1] + force[k])
    res.append(-mass(ca.DM(end[:2])) @ ca.DM(end[2:]) + d2(q[:, n - 1], q[:, n]) + force[n - 1])
    cost = sum(h * ca.sumsqr(u[:, k]) for k in range(n))
    x = ca.vertcat(ca.vec(q_inner), ca.vec(u))
    g = ca.vertcat(*res)
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": 0,
        "ipopt.tol": tol,
        "ipopt.constr_viol_tol": tol,
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("dmoc", "ipopt", {"x": x, "f": cost, "g": g}, opts)
    x0 = np.concatenate([q_guess[1:-1].ravel(), u_guess.ravel()])
    build = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    sol = solver(x0=x0, lbg=0, ubg=0)
    solve, solve_cpu = time.perf_counter() - t1, time.process_time() - c1
    stats = solver.stats()
    gval = np.asarray(sol["g"]).ravel()
    return CasadiResult(
        status=str(stats["return_status"]),
        objective=float(sol["f"]),
        violation=float(np.max(np.abs(gval))),
        iterations=int(stats["iter_count"]),
        build_time_s=build,
        solve_time_s=solve,
        solve_cpu_s=solve_cpu,
        x=np.asarray(sol["x"]).ravel(),
    )

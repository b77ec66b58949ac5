"""Solving the DMOC problem (:class:`compass_dmoc.ocp.dmoc.DMOCProblem`) with our SQP:
:func:`solve_dmoc` (with the continuation in the effort's smoothing), its result
:class:`DMOCSolution`, and the mesh study :func:`mesh_study`."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import discrete as dm
from ..gait_file import Gait, robot_record
from ..ocp.costs import effort_integrals
from ..ocp.dmoc import DMOCProblem, nodal_inputs
from ..paper import PAPER_CS_POST_IMPACT, PAPER_CS_PRE_IMPACT, PAPER_CS_STEP_TIME
from ..parameters import CompassParameters
from ..solvers import SQPOptions, SQPResult, solve_sqp

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DMOCSolution:
    """A solved (or failed) DMOC problem.

    Attributes
    ----------
    status : the SQP status (``"converged"``, ``"infeasible"``, ...)
    time : (N+1,) s; q : (N+1, 2) rad; dq : (N+1, 2) rad/s nodal velocities from the
        discrete Legendre transforms; u : (N+1, n_u) N m nodal inputs (:func:`nodal_inputs`);
    interval_inputs : (N, n_u) N m, ``(u_k + u_{k+1})/2`` (the unique, reported torques)
    int_norm_u : ``sum_k h ||ubar_k||`` [N m s]; int_norm_u_squared : ``sum_k h ||ubar_k||^2``
        [N^2 m^2 s]
    objective : value of the minimized objective; sqp : the full SQP result
    """

    status: str
    actuation: str
    objective_name: str
    time: Array
    q: Array
    dq: Array
    u: Array
    interval_inputs: Array
    int_norm_u: float
    int_norm_u_squared: float
    objective: float
    params: CompassParameters
    sqp: SQPResult = field(repr=False)
    #: the URDF robot's record (:func:`~compass_dmoc.gait_file.robot_record`), or None
    robot: dict[str, Any] | None = None

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def to_gait(self, name: str = "dmoc") -> Gait:
        """The solution as a :class:`~compass_dmoc.gait_file.Gait` (costs in ``meta``)."""
        meta = {
            "producer": "compass_dmoc.dmoc",
            "objective": self.objective_name,
            "status": self.status,
            "iterations": self.sqp.iterations,
            "int_norm_u_Nms": self.int_norm_u,
            "int_norm_u_squared_N2m2s": self.int_norm_u_squared,
            "kkt_stationarity": self.sqp.stationarity,
            "constraint_violation": self.sqp.violation,
        }
        return Gait(
            name, self.time, self.q, self.dq, self.u, self.actuation, self.params, meta, self.robot
        )


def _solution(problem: DMOCProblem, result: SQPResult) -> DMOCSolution:
    q, ubar = problem.split(result.x)
    u = nodal_inputs(ubar)
    dq = dm.nodal_velocities(problem.model, q, u, problem.h, problem.B)
    i1, i2 = effort_integrals(u, problem.h)
    return DMOCSolution(
        status=result.status,
        actuation=problem.actuation.value,
        objective_name=problem.objective_name,
        time=np.linspace(0.0, problem.step_time, problem.intervals + 1),
        q=q,
        dq=dq,
        u=u,
        interval_inputs=ubar,
        int_norm_u=i1,
        int_norm_u_squared=i2,
        objective=result.objective,
        params=problem.params,
        sqp=result,
        robot=robot_record(problem.model),
    )


def solve_dmoc(
    problem: DMOCProblem,
    z0: ArrayLike | None = None,
    options: SQPOptions | None = None,
    verbose: bool = False,
) -> DMOCSolution:
    """Solve ``problem`` with :func:`compass_dmoc.solvers.solve_sqp` from ``z0`` (straight
    line if omitted). The ``"effort"`` objective is reached by continuation in its
    smoothing: first the squared effort from ``z0``, then ``eps`` = 1, 1e-1, ... down to
    ``problem.effort_epsilon`` N m, each stage warm-started from the previous one; the
    reported iterations and times are the sums over the stages. Each stage solves a copy
    (:meth:`DMOCProblem.with_objective`): ``problem`` is not changed."""
    opts = options or SQPOptions(verbose=verbose)
    z = problem.initial_guess_linear() if z0 is None else np.asarray(z0, dtype=float)
    if problem.objective_name != "effort":
        return _solution(problem, solve_sqp(problem, z, options=opts))
    target = problem.effort_epsilon
    # stage 0: the squared effort (a well-conditioned problem) from z0
    first = solve_sqp(problem.with_objective("effort-squared"), z, options=opts)
    stages = [first]
    if first.status in ("converged", "max_iterations"):
        z = first.x
    schedule = [e for e in (1.0, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5) if e > target] + [target]
    lam = None
    for eps in schedule:
        result = solve_sqp(problem.with_objective("effort", eps), z, lam0=lam, options=opts)
        stages.append(result)
        if opts.verbose:
            print(
                f"effort continuation eps = {eps:.0e} N m: {result.status}, "
                f"{result.iterations} it, J = {result.objective:.8f}",
                file=sys.stderr,
            )
        if result.status in ("infeasible", "qp_failed"):
            break
        z, lam = result.x, result.multipliers_eq
    result = result.with_totals(
        sum(r.iterations for r in stages),
        sum(r.time_total for r in stages),
        sum(r.time_qp for r in stages),
        [rec for r in stages for rec in r.history],
    )
    return _solution(problem, result)


# -- mesh study ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeshStudy:
    """Optimum vs number of intervals.

    Attributes
    ----------
    intervals : the N values; objective : minimized objective at each N;
    int_norm_u : [N m s] at each N; status : SQP status at each N;
    observed_order : ``log2(|J_N - J_2N| / |J_2N - J_4N|)`` for each consecutive triple
        (NaN where the N are not doubling)
    """

    intervals: tuple[int, ...]
    objective: tuple[float, ...]
    int_norm_u: tuple[float, ...]
    status: tuple[str, ...]
    observed_order: tuple[float, ...]


def mesh_study(
    intervals: Sequence[int] = (25, 50, 100, 200, 400),
    objective: str = "effort-squared",
    start_state: ArrayLike = PAPER_CS_POST_IMPACT,
    end_state: ArrayLike = PAPER_CS_PRE_IMPACT,
    step_time: float = PAPER_CS_STEP_TIME,
    actuation: str = "generalized",
    guess: Any = None,
    printer: Any = None,
    model: Any = None,
) -> MeshStudy:
    """Solve the DMOC problem on each grid and print the optimum and observed order.

    ``guess(problem) -> z0`` builds each initial guess (straight line by default);
    ``printer`` (default: print to stderr) receives one line per grid; ``model`` is the
    robot (default: the paper's analytic compass).
    """
    out = printer or (lambda s: print(s, file=sys.stderr))
    vals, norms, stats = [], [], []
    for n in intervals:
        prob = DMOCProblem(
            start_state, end_state, step_time, int(n), actuation, objective, model=model
        )
        z0 = guess(prob) if guess is not None else prob.initial_guess_linear()
        sol = solve_dmoc(prob, z0)
        vals.append(sol.objective)
        norms.append(sol.int_norm_u)
        stats.append(sol.status)
        out(
            f"N = {n:4d}  objective = {sol.objective:.10f}  int ||u|| = {sol.int_norm_u:.8f} N m s"
            f"  [{sol.status}, {sol.sqp.iterations} it]"
        )
    orders = []
    for a in range(len(vals) - 2):
        doubling = intervals[a + 1] == 2 * intervals[a] and intervals[a + 2] == 2 * intervals[a + 1]
        d1, d2 = abs(vals[a] - vals[a + 1]), abs(vals[a + 1] - vals[a + 2])
        orders.append(math.log2(d1 / d2) if doubling and d2 > 0 else float("nan"))
    for a, p in enumerate(orders):
        out(
            f"observed order from N = {intervals[a]}, {intervals[a + 1]}, "
            f"{intervals[a + 2]}: {p:.3f}"
        )
    return MeshStudy(
        tuple(int(n) for n in intervals), tuple(vals), tuple(norms), tuple(stats), tuple(orders)
    )


__all__ = ["DMOCSolution", "MeshStudy", "mesh_study", "solve_dmoc"]

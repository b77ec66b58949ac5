r"""A hand-written SQP method whose QP subproblems are solved by ProxSuite's ProxQP.

Problem form (the method sees only these callbacks)::

    min_x f(x)   s.t.   c(x) = 0,   l <= C x <= u (linear),   lb <= x <= ub

``problem`` provides ``n_variables``, ``n_equalities``, ``objective(x)``, ``gradient(x)``,
``constraints(x)``, ``jacobian(x)`` (scipy.sparse, fixed pattern),
``lagrangian_hessian(x, lam)`` (``d^2/dx^2 (f + lam^T c)``, scipy.sparse, fixed pattern
that stores the whole diagonal), ``bounds()`` and optionally ``linear_inequalities()``
returning ``(C, l, u)`` or None. The Lagrangian is ``L = f + lam^T c + z^T (C x)``
(ProxQP's sign convention: ``z > 0`` on an active upper bound, ``z < 0`` on a lower one).

Each iteration solves the QP

.. math::

    \min_d\ \nabla f^T d + \tfrac12 d^T (W + \delta I) d \quad
    \text{s.t.}\ J d = -c,\quad l - Cx \le C d \le u - Cx,

with ``W`` the exact Lagrangian Hessian. ProxQP (sparse backend for large problems,
dense below :attr:`SQPOptions.dense_below` variables) is built once; later iterations
only ``update()`` the values (same pattern) and warm-start from the current
multipliers.

**QP subproblems: what is given to ProxQP, and why** (measured on the DMOC NLP of
:mod:`compass_dmoc.dmoc`, 4 SQP iterations, N = 25 / 100 / 400 intervals, n = 98 / 398 /
1598 variables):

* *Reference without ProxQP* (``qp_direct``, off: the QPs go to ProxQP). A QP without
  inequality rows (the DMOC NLP without torque limits) is one linear system;
  :class:`_BandedKKT` factorizes it by a banded LU in reverse Cuthill-McKee order
  (half-width 9 at every N here): 0.06 / 0.23 / 0.8 ms per QP at N = 25 / 100 / 400
  against 0.33 / 1.1 / 4.3 ms for ProxQP's lifted QP below, the same SQP iterates
  (objective equal to 4e-13). It measures what ProxQP's set-up and iteration cost on
  top of one factorization (``bench/dmoc_solvers.py``, solver ``sqp-direct``).
* *Lifted QP* (``qp_lift_hessian``). ProxQP 0.8's sparse LDL^T of its KKT matrix
  ``[[H + rho I, A^T], [A, -mu I]]`` fills in as if every primal variable were
  eliminated before any multiplier (a single dense column of ``A``, or a tridiagonal
  ``H``, makes each factorization O(n^3)): with the banded DMOC Hessian one QP took
  250-600 ms at N = 400, with a diagonal ``H`` and the same ``A`` 0.9 ms. So the QP is
  handed over lifted (:class:`_Lifting`): the variables are cut into blocks of
  ``qp_lift_block`` consecutive variables along a reverse Cuthill-McKee order of the
  graph of ``W``; couplings inside a block stay, each coupling ``v = W_ij`` between blocks
  becomes an auxiliary variable ``w = d_i - sign(v) d_j`` with curvature ``-|v|`` (and
  ``|v|`` added to ``W_ii``, ``W_jj``), an exact rewriting of ``d^T W d``. The Hessian is
  then block-diagonal, the constraint rows (``J``, then the ``w`` definitions) are
  ordered by reverse Cuthill-McKee on the pattern of the Schur complement, and the
  factor stays banded. The multipliers of ``J d = -c`` are those of the original QP.
  N = 400: 1600 ms -> 62 ms for the whole solve with everything else as before. The
  symbolic part is built once per pattern and reused (repeat solves, continuation).
  Restoration QPs (``J^T J`` Hessian, rare) use the plain QP.
* *Fixed ``mu_eq`` = 1e-10* (``qp_mu_eq``, ``qp_mu_decrease = False``): each ProxQP
  decrease of ``mu_eq`` is, on the sparse backend, a rank-one update of the factor per
  constraint row (100-150 ms each at N = 400); a small fixed ``mu_eq`` makes each QP
  about one regularized KKT solve (1-4 ProxQP iterations).
* *Inexact SQP* (``qp_inexact``): the QP tolerance is ``clip(0.01 min(violation,
  stationarity), qp_eps_abs, 1e-6)``, so early QPs stop after 1-2 ProxQP iterations and
  only the last ones are solved to ``qp_eps_abs``; termination is still tested on the
  NLP's own residuals (below), so the answer is unchanged (N = 400: 62 -> 37 ms).
* *One iterative refinement step* per KKT solve of a lifted QP (ProxQP's default is 10):
  the same ProxQP iteration counts, multipliers equal to 1.1e-10, 20-32 % less ProxQP time;
  and the lifted QP's constraint rows in reverse Cuthill-McKee order of the true Schur
  complement pattern (ProxQP's factorization time depends on the row order, a random one is
  30x slower): one factorization at N = 400 2.1 -> 0.8 ms.
* *Two Ruiz equilibration passes* at ``init`` of a lifted QP (ProxQP's default is 10;
  ``update`` keeps the scaling): the same SQP iterations, objective equal to 1e-13,
  10 / 17 / 23 % less SQP CPU time at N = 25 / 100 / 400 (one pass: ProxQP fails at
  N = 400).
* *Kept as they were, measured*: Ruiz preconditioning on (off: up to 2x slower),
  ``rho`` = 1e-6 (1e-5, 1e-7, 1e-8: no gain or more iterations); dense ProxQP below
  60 variables (at N = 25, n = 98: dense 2.6-3.0 ms for the 4 QPs, lifted sparse
  1.4 ms; N = 100: 58 vs 4.9 ms); plain sparse ProxQP (N = 25: the same time as lifted,
  N = 100: 5x slower); the PDAL merit, ``frequence_infeasibility_check`` 1000, 2
  refinement steps, lifting blocks of 4 or 16: within the noise.
* Result (``bench/dmoc_solvers.py``, one run, solvers taking turns, median of 21, CPU
  time on a loaded 2-core machine): 4.2 / 6.7 / 19.7 ms at N = 25 / 100 / 400, IPOPT
  through CasADi 4.2 / 8.2 / 25.9 ms, IPOPT with our callbacks 27 / 39 / 82 ms; all in 4
  iterations (IPOPT with our callbacks: 7-8) to the same optimum. At N = 25 each SQP solve
  spends about 1.0 ms in ProxQP (``init`` once, then per QP ``update`` ~0.1 ms and
  ``solve`` ~0.2 ms, of which ProxQP's own timers see 0.06 and 0.08 ms), 0.3 ms in this
  layer's Python and 1.3 ms in the problem's callbacks. The lifted QP is also the more
  robust one: on a hanging chain (``tests/test_sqp.py``) the plain sparse QP ends in
  ``line_search_failed`` where the lifted one and dense ProxQP converge.
* *The periodic-gait QPs* (:data:`compass_dmoc.hybrid_dmoc.GAIT_SQP_OPTIONS`, plain sparse
  QP; measured on the 166 QPs of ``compass-dmoc gait --actuation full``, N = 30, n = 309):
  one inner ProxQP iteration costs about 1.2 ms; a solved QP takes 2-55 of them (10-30
  ms), a QP that is not convex enough for ProxQP ends on its budget, which the gait's
  options keep small (``max_iter_in``; with 30 inner iterations per outer one these were
  80-236 iterations, 100-400 ms each, 88 % of the QP time). Three variables couple every
  node: the step time (a dense Jacobian column and Hessian row) and the two end angles
  (dense Hessian rows: eta divides by the step length); even SuperLU's ordering leaves a
  factor 9-16x the KKT's nonzeros. Tried on the same QPs and rejected: dense ProxQP
  (slower, more iterations), its ``box_constraints`` mode for the bounds (diverges to NaN
  on these QPs and then aborts the process), the lifted QP, splitting the three coupling
  variables into chained copies (SuperLU fill 4x worse), the multipliers' active set as
  equality rows (singular: 233 active rows + 427 equalities on 607 variables at N = 60, a
  degenerate vertex). ProxQP stops on primal and dual residuals only: without its
  duality-gap check a QP whose answer is ``x3 = 0`` ends at 3.5e-6, reported solved
  (``tests/test_qp_subproblem.py``).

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
  default gait commands (:data:`compass_dmoc.hybrid_dmoc.GAIT_SQP_OPTIONS`): 21.9 -> 5.9 s
  fully actuated, 13.4 -> 5.4 s hip only, validation included. The test alone, on the
  face of the equality rows only: 10x the SQP iterations (``delta`` never falls: the
  bounds' blocking is missing).
* **Inertia correction** (inertia-free test of Chiang & Zavala, 2016): the step is
  accepted when its curvature ``d^T (W + delta I) d >= kappa d^T d``; otherwise ``delta`` grows
  (x10 from ``delta_min``) and the QP is re-solved. A ``delta`` that was needed is
  reused, divided by 4, at the next iteration. This costs one matrix-vector product
  per iteration instead of an ``LDL^T`` factorization, and ensures a descent direction
  for the merit function below.
* **Globalization**: l1 merit ``phi = f + nu (||c||_1 + sum max(0, viol of l<=Cx<=u))``,
  penalty ``nu >= 1.1 max(|y|_inf, |z|_inf)`` from the QP multipliers, Armijo
  backtracking on the directional derivative ``grad f^T d - nu (||c||_1 + viol)``,
  and a second-order correction (least-norm ``p`` with ``J p = -c(x + d)``) before the
  first backtrack, against the Maratos effect.
* **Infeasibility**: when the QP is infeasible or the line search stalls, a
  Gauss-Newton restoration minimizes ``1/2 ||c||^2`` under the linear inequalities; if
  it reaches a stationary point (``||J^T c + C^T z||`` small relative to ``||J|| ||c||``)
  with ``||c||_inf`` above the tolerance, the status is ``"infeasible"``; if it
  reaches a feasible point the SQP continues from there. Its QPs are posed in units of
  ``||c||_inf`` (ProxQP's tolerances are absolute: near a feasible point ``d = 0`` met them).
* **Regularized steps** (options, off by default; :data:`compass_dmoc.hybrid_dmoc.
  GAIT_SQP_OPTIONS` turns them on). Made for NLPs that are nearly LPs with a nearly
  singular reduced Hessian (the periodic-gait NLP: an l1 cost of interval works, bilinear
  work rows): ``delta`` as a proximal term (started at ``delta_initial``, capped by
  ``delta_kkt`` times the KKT error so the steps become Newton steps near a solution); a
  rejected full step whose constraint violation did not grow is re-solved with a larger
  ``delta`` (a trust-region-like shrink of the step, ``step_regularizations``) before any
  backtrack; the second-order correction re-solves the QP with ``c(x + d) - J d``
  (``soc_qp``, bounds kept); one l1 weight per row (``penalty="powell"``); a nonmonotone
  merit test near the feasible set (``nonmonotone``); least-squares initial multipliers
  (at ``lam = 0`` the Hessian of such an NLP is ~0 and the first QP an unbounded-looking
  LP); a QP solution must satisfy its own linearization (``qp_step_check``: ProxQP
  stopped at its iteration limit can return a divergent iterate, which the plain method
  accepted); a QP stopped by its budget at an iterate that meets its rows with positive
  curvature continues at the same ``delta`` once a raise did not help (``qp_resumes``);
  and, when no QP step exists, the relaxed linearization ``J d = -theta c``
  (``qp_relax``) before the restoration phase.
* **Termination**: scaled stationarity ``||grad L||_inf / s_d <= tol_stationarity``
  (``s_d = max(100, (||lam||_1 + ||z||_1)/(m + m_in))/100``, as in IPOPT) and
  ``max(||c||_inf, bound violation) <= tol_violation``.

Numerical failures never raise: the result carries a status and the best iterate.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import proxsuite
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog
from scipy.sparse.csgraph import reverse_cuthill_mckee

Array = NDArray[np.float64]

STATUSES = ("converged", "max_iterations", "infeasible", "qp_failed", "line_search_failed")


@dataclass(frozen=True)
class SQPOptions:
    """Settings of :func:`solve_sqp` (defaults in brackets).

    tol_stationarity [1e-8], tol_violation [1e-10], max_iterations [100],
    dense_below: use dense ProxQP below this many variables [60],
    qp_eps_abs, qp_eps_rel: ProxQP tolerances [1e-10, 1e-14] (the relative part absorbs
    the round-off floor of ``J^T y``, which grows like 1/h); with ``qp_inexact``,
    ``qp_eps_abs`` is the tolerance of the QPs near the solution, qp_max_iter [1000],
    qp_mu_eq, qp_rho: ProxQP's equality penalty and proximal weight [1e-10, 1e-6]
    (a small ``mu_eq`` makes each QP little more than one regularized KKT solve),
    armijo [1e-4], backtrack [0.5], max_backtracks [30], second_order_correction [True],
    kappa: curvature threshold of the inertia test [1e-10], delta_min [1e-8],
    delta_max [1e10], penalty_margin [1.1], restoration_iterations [60],
    tol_infeasible: relative stationarity of ||c||^2 that, with stalled progress,
    declares infeasibility (see ``_restoration``) [1e-5],
    verbose: print the iteration log to stderr [False],
    qp_lift_hessian: give sparse ProxQP the lifted QP with a block-diagonal Hessian
    (module docstring, "QP subproblems") [True],
    qp_lift_block: largest block of variables whose Hessian couplings are kept [8],
    qp_direct: for comparison only (the QPs of this SQP go to ProxQP): solve a QP without
    inequality rows (and no variable bounds) by a banded LU of its KKT system
    (:class:`_BandedKKT`) instead, ProxQP only where that system is singular or its band
    too wide [False],
    qp_inexact: inexact SQP, QP tolerance ``clip(qp_inexact_factor * min(violation,
    stationarity), qp_eps_abs, qp_eps_max)`` [True, 1e-2, 1e-6],
    qp_mu_decrease: let ProxQP decrease ``mu_eq`` below ``qp_mu_eq`` [False],
    qp_settings: further ProxQP settings as ``(name, value)`` pairs, applied last [()],
    qp_eps_primal_inf: ProxQP's primal infeasibility threshold; a QP it reports infeasible,
    or that hits its iteration limit, is declared infeasible only if an LP on its linearized
    rows agrees (then no retries: the restoration phase follows); 0 turns ProxQP's test
    off [1e-4], qp_probe_iter: ProxQP iterations of a step's first QP before that LP test;
    a feasible QP then continues with the whole ``qp_max_iter`` budget [50],
    qp_resumes: how many times a QP that hit ``qp_max_iter`` at an iterate meeting its
    linearized rows with positive curvature continues for another ``qp_max_iter``
    iterations at the same ``delta`` before ``delta`` is raised [0].

    Globalization for degenerate, nearly LP-like problems (module docstring,
    "Regularized steps"; the defaults keep the plain method):
    qp_retries: QP solves at a larger ``delta`` after ProxQP hits its iteration limit [3],
    qp_step_check: reject a QP solution with ``||J d + c||_inf > qp_step_check *
    max(||c||_inf, tol_violation)`` (0: off) [0],
    delta_initial: ``delta`` of the first QP [0], delta_decrease: divisor of ``delta``
    from one iteration to the next [4], delta_raise: its factor when the curvature test
    or a step fails [10], delta_kkt: cap ``delta <= delta_kkt * max(stationarity,
    violation)`` (proximal SQP; 0: off) [0],
    step_regularizations: how many times a rejected full step (merit up, constraint
    violation not) is replaced by the QP step at ``delta_raise * delta`` before
    backtracking [0], delta_reject_min: smallest ``delta`` of such a re-solve [1e-8],
    delta_keep: after a re-solved or backtracked step the next iteration starts from
    ``delta_keep * delta / (alpha * delta_decrease)`` [2], delta_hold: after a step
    whose first QP needed a larger ``delta`` than the decreased (or KKT-capped) one, this
    many iterations start from the ``delta`` that worked, neither decreased nor capped [0],
    soc_qp: second-order correction by re-solving the QP with ``c(x + d) - J d`` (bounds
    kept) rather than the least-norm equality correction [False],
    penalty: "scalar" (one ``nu``) or "powell" (one weight per row) [scalar],
    penalty_floor: smallest per-row weight [1e-6], penalty_relative: and at least this
    fraction of the largest one [0],
    multipliers_least_squares: without ``lam0``, start from the least-squares multipliers
    of ``J^T lam = -grad f`` rather than zero [False],
    nonmonotone: accept a step against the largest merit of this many previous iterates
    (0: monotone) [0], nonmonotone_below: only where the violation is below this (near
    the feasible set, where the l1 merit's Maratos effect is) [1e-4],
    qp_relax: when no QP step is found, the factors ``theta`` (in order) of the relaxed
    linearization ``J d = -theta c`` to try before the restoration phase [()].

    Convex QPs for ProxQP (module docstring, "Convex QP subproblems"):
    qp_bound_curvature: on each variable predicted to sit on a bound, curvature added to
    ``W`` to make its row diagonally dominant, times this factor (:func:`_bound_curvature`)
    [0: off],
    qp_inertia: raise ``delta`` before the QP until ``[[H, J^T], [J, -eps I]]`` has ``n``
    positive and ``m`` negative eigenvalues (a sparse ``LDL^T``) [False].
    """

    tol_stationarity: float = 1e-8
    tol_violation: float = 1e-10
    max_iterations: int = 100
    dense_below: int = 60
    qp_eps_abs: float = 1e-10
    qp_eps_rel: float = 1e-14
    qp_max_iter: int = 1000
    qp_mu_eq: float = 1e-10
    qp_rho: float = 1e-6
    armijo: float = 1e-4
    backtrack: float = 0.5
    max_backtracks: int = 30
    second_order_correction: bool = True
    kappa: float = 1e-10
    delta_min: float = 1e-8
    delta_max: float = 1e10
    penalty_margin: float = 1.1
    restoration_iterations: int = 60
    tol_infeasible: float = 1e-5
    verbose: bool = False
    qp_lift_hessian: bool = True
    qp_lift_block: int = 8
    qp_direct: bool = False
    qp_inexact: bool = True
    qp_inexact_factor: float = 1e-2
    qp_eps_max: float = 1e-6
    qp_mu_decrease: bool = False
    qp_settings: tuple[tuple[str, Any], ...] = ()
    qp_retries: int = 3
    qp_step_check: float = 0.0
    delta_initial: float = 0.0
    delta_decrease: float = 4.0
    delta_raise: float = 10.0
    delta_kkt: float = 0.0
    step_regularizations: int = 0
    delta_reject_min: float = 1e-8
    delta_keep: float = 2.0
    soc_qp: bool = False
    penalty: str = "scalar"
    penalty_floor: float = 1e-6
    penalty_relative: float = 0.0
    multipliers_least_squares: bool = False
    nonmonotone: int = 0
    qp_relax: tuple[float, ...] = ()
    nonmonotone_below: float = 1e-4
    qp_eps_primal_inf: float = 1e-4
    qp_probe_iter: int = 50
    qp_resumes: int = 0
    delta_hold: int = 0
    qp_bound_curvature: float = 0.0
    qp_inertia: bool = False


@dataclass(frozen=True)
class SQPResult:
    """Outcome of :func:`solve_sqp`.

    Attributes
    ----------
    status : one of :data:`STATUSES`
    x : (n,) the solution, or the best iterate when not converged
    multipliers_eq : (m,) of ``c(x) = 0``
    multipliers_ineq : (m_in,) of ``l <= C x <= u`` (empty without such rows)
    multipliers_bounds : (n,) of ``lb <= x <= ub`` (zero where unbounded)
    objective, violation, stationarity : at ``x``
    iterations : SQP iterations (QP solves that produced a step)
    time_total, time_qp : wall time [s] of the solve and of the QP solves in it
    history : one dict per iteration (iteration, objective, violation, stationarity,
        step, alpha, delta, penalty, qp_time)
    message : human-readable detail of the status
    """

    status: str
    x: Array
    multipliers_eq: Array
    multipliers_ineq: Array
    multipliers_bounds: Array
    objective: float
    violation: float
    stationarity: float
    iterations: int
    time_total: float
    time_qp: float
    history: list[dict[str, float]] = field(default_factory=list, repr=False)
    message: str = ""

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def with_totals(
        self, iterations: int, time_total: float, time_qp: float, history: list[dict[str, float]]
    ) -> SQPResult:
        """A copy with summed statistics (for solves chained by continuation)."""
        return replace(
            self, iterations=iterations, time_total=time_total, time_qp=time_qp, history=history
        )


def _pattern(
    a: sp.csc_matrix | None, n: int
) -> tuple[tuple[bytes, bytes], NDArray[np.int64], NDArray[np.int64]]:
    """The pattern of a CSC matrix with ``n`` columns: its key (``indptr``, ``indices`` as
    bytes, compared in place of the arrays) and its entries' row and column indices
    (empty for ``None``)."""
    if a is None:
        empty = np.zeros(0, dtype=np.int64)
        return (b"", b""), empty, empty
    rows = a.indices.astype(np.int64)
    cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(a.indptr))
    return (a.indptr.tobytes(), a.indices.tobytes()), rows, cols


class _Lifting:
    r"""The QP with a diagonal Hessian that ProxQP's sparse backend factorizes fast.

    ProxQP (0.8) factorizes its KKT matrix ``[[H + rho I, A^T], [A, -mu I]]`` with the
    primal block first; measured, its fill is then that of eliminating all primal
    variables before any multiplier, so a banded (non-diagonal) ``H`` makes the Schur
    complement ``A (H + rho I)^{-1} A^T`` dense and every factorization O(n^3): 250 ms
    at N = 400 here (a diagonal ``H`` with the same ``A``: 0.9 ms). So each off-diagonal
    entry ``v = H_ij`` (``i < j``) is split with an auxiliary ``w_e = d_i - s d_j``
    (``s = sign v``) and the identity ``2 v d_i d_j = -|v| ((d_i - s d_j)^2 - d_i^2 -
    d_j^2)``:

    .. math::

        d^T H d = \sum_i (H_{ii} + \sum_{j \ne i} |H_{ij}|) d_i^2 - \sum_e |v_e| w_e^2,
        \qquad w_e - d_i + s_e d_j = 0,

    the same QP in ``(d, w)`` with a diagonal Hessian (``-|v|`` on ``w`` rather than
    ``+|v|``: measured, fewer ProxQP ``mu`` updates). Its multipliers of ``J d = -c``
    are those of the original QP. The constraint rows are ordered by reverse
    Cuthill-McKee on the pattern of the Schur complement ``A pat(H) A^T`` of the lifted
    (block-diagonal) ``H`` (computed once), so that it stays banded when factorized in
    that order.
    """

    def __init__(
        self, h: sp.csc_matrix, a: sp.csc_matrix | None, n: int, max_block: int = 4
    ) -> None:
        h = sp.csc_matrix(h)
        h.sort_indices()
        self.n = n
        self.h_key = (h.indptr.tobytes(), h.indices.tobytes())
        h_cols = np.repeat(np.arange(n), np.diff(h.indptr))
        off_idx = np.flatnonzero(h.indices < h_cols)  # strict upper triangle in h.data
        ei, ej = h.indices[off_idx].astype(np.int64), h_cols[off_idx].astype(np.int64)
        # blocks: consecutive runs of max_block variables along a reverse Cuthill-McKee
        # order of the graph of H (so that coupled variables tend to share a block); an
        # entry inside a block is kept, one between blocks is lifted. A block-diagonal
        # Hessian keeps the Schur complement as sparse as a diagonal one does.
        graph = sp.csr_matrix((np.ones(ei.size), (ei, ej)), shape=(n, n))
        rcm = reverse_cuthill_mckee((graph + graph.T).tocsr(), symmetric_mode=True)
        block = np.empty(n, dtype=np.int64)
        block[np.asarray(rcm, dtype=np.int64)] = np.arange(n) // max(1, max_block)
        keep = block[ei] == block[ej]
        self.kept_idx, self.lift_idx = off_idx[keep], off_idx[~keep]
        self.rows, self.cols = ei[~keep], ej[~keep]
        kept_rows, kept_cols = ei[keep], ej[keep]
        diag_idx = np.flatnonzero(h.indices == h_cols)
        self.diag_idx = diag_idx if diag_idx.size == n else None
        self.n_aux = e = self.lift_idx.size
        self.m = m = 0 if a is None else a.shape[0]
        ar = np.arange(e)
        # the lifted Hessian (upper triangle, CSC): diagonal, kept entries, -|v| on w
        h_rows = np.concatenate([np.arange(n), kept_rows, n + ar])
        h_cols_l = np.concatenate([np.arange(n), kept_cols, n + ar])
        self.h_perm = np.lexsort((h_rows, h_cols_l))
        self.h_l_indices = h_rows[self.h_perm].astype(np.int32)
        self.h_l_indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(h_cols_l, minlength=n + e))]
        ).astype(np.int32)
        # the lifted A: [A 0; lift], rows reordered by reverse Cuthill-McKee on the
        # pattern of the Schur complement (rows coupled through a shared block)
        if a is not None:
            a = sp.csc_matrix(a)
        self.a_key, a_rows, a_cols = _pattern(a, n)
        rows = np.concatenate([a_rows, m + ar, m + ar, m + ar])
        cols = np.concatenate([a_cols, self.rows, self.cols, n + ar])
        shape = (m + e, n + e)
        # the Schur complement's pattern is that of A_l pat(H_l) A_l^T with the kept
        # (within-block) couplings only: rows sharing a block but no coupled variable
        # (e.g. inputs with a diagonal Hessian) are not coupled. Measured at N = 400:
        # ProxQP's factorization time depends on the order of the rows it is given
        # (randomly permuted: 30x slower), not on that of the columns; RCM on this
        # pattern rather than on "rows touching a common block" halves it.
        a_pat = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=shape)
        n_l = n + e
        h_pat = sp.csr_matrix(
            (
                np.ones(n_l + 2 * kept_rows.size),
                (
                    np.concatenate([np.arange(n_l), kept_rows, kept_cols]),
                    np.concatenate([np.arange(n_l), kept_cols, kept_rows]),
                ),
            ),
            shape=(n_l, n_l),
        )
        schur = (a_pat @ h_pat @ a_pat.T).tocsr()
        self.order = np.asarray(reverse_cuthill_mckee(schur, symmetric_mode=True), dtype=np.int64)
        self.inverse = np.empty_like(self.order)
        self.inverse[self.order] = np.arange(self.order.size)
        new_rows = self.inverse[rows]
        self.a_perm = np.lexsort((new_rows, cols))  # COO -> CSC order of the lifted A
        self.a_l_indices = new_rows[self.a_perm].astype(np.int32)
        counts = np.bincount(cols, minlength=n + e)
        self.a_l_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.a_shape = shape
        self._ones_e, self._zeros_e = np.ones(e), np.zeros(e)
        self._zeros_m = np.zeros(m)
        self._h_l = sp.csc_matrix(
            (np.zeros(self.h_l_indices.size), self.h_l_indices, self.h_l_indptr),
            shape=(n + e, n + e),
        )
        self._a_l = sp.csc_matrix(
            (np.zeros(self.a_l_indices.size), self.a_l_indices, self.a_l_indptr), shape=shape
        )

    def matches(self, h: sp.csc_matrix, a: sp.csc_matrix | None) -> bool:
        """Whether ``h`` and ``a`` have the patterns this lifting was built for."""
        # byte comparisons: np.array_equal costs ~10 us per call at these sizes
        same_h = (
            sp.isspmatrix_csc(h)
            and h.has_sorted_indices
            and h.indices.tobytes() == self.h_key[1]
            and h.indptr.tobytes() == self.h_key[0]
        )
        if a is None:
            return bool(same_h and self.m == 0)
        return bool(
            same_h
            and sp.isspmatrix_csc(a)
            and a.indices.tobytes() == self.a_key[1]
            and a.indptr.tobytes() == self.a_key[0]
        )

    def transform(
        self, h: sp.csc_matrix, g: Array, a: sp.csc_matrix | None, b: Array | None
    ) -> tuple[sp.csc_matrix, Array, sp.csc_matrix, Array]:
        n = self.n
        v = h.data[self.lift_idx]
        av = np.abs(v)
        diag = h.data[self.diag_idx] if self.diag_idx is not None else h.diagonal()
        hd = diag + np.bincount(self.rows, av, n) + np.bincount(self.cols, av, n)
        # built from fixed index arrays: ProxQP's update() needs the same pattern, and a
        # scipy constructor would drop entries that happen to be zero
        # (values written into matrices of a fixed pattern built once: ProxQP copies them)
        h_vals = np.concatenate([hd, h.data[self.kept_idx], -av])
        h_l = self._h_l
        h_l.data = h_vals[self.h_perm]
        a_data = a.data if a is not None else self._zeros_m[:0]
        coo = np.concatenate([a_data, -self._ones_e, np.where(v >= 0.0, 1.0, -1.0), self._ones_e])
        a_l = self._a_l
        a_l.data = coo[self.a_perm]
        b_l = np.concatenate([b if b is not None else self._zeros_m[:0], self._zeros_e])
        return h_l, np.concatenate([g, self._zeros_e]), a_l, b_l[self.order]

    def widen(self, c: sp.csc_matrix | None) -> sp.csc_matrix | None:
        if c is None:
            return None
        return sp.hstack([c, sp.csc_matrix((c.shape[0], self.n_aux))], format="csc")

    def warm(self, y: Array) -> tuple[Array, Array]:
        return np.zeros(self.n + self.n_aux), np.concatenate([y, self._zeros_e])[self.order]

    def multipliers(self, y_lifted: Array) -> Array:
        return np.asarray(y_lifted, dtype=float)[self.inverse][: self.m]


_LIFTING_CACHE: dict[tuple[Any, ...], _Lifting] = {}


def _csc_sorted(mat: Any) -> sp.csc_matrix:
    """``mat`` as CSC with sorted indices; no copy when it already is one."""
    if sp.isspmatrix_csc(mat) and mat.has_sorted_indices:
        return mat
    out = sp.csc_matrix(mat, copy=True)
    out.sort_indices()
    return out


def _lifting_for(h: sp.csc_matrix, a: sp.csc_matrix | None, n: int, max_block: int) -> _Lifting:
    """The lifting of these patterns, built once per pattern (a symbolic analysis: a
    problem solved again, e.g. in a continuation, a mesh study or a benchmark repeat,
    reuses it). At most 8 patterns are kept."""
    h = _csc_sorted(h)
    key: tuple[Any, ...] = (n, max_block, h.indptr.tobytes(), h.indices.tobytes())
    if a is not None:
        a = _csc_sorted(a)
        key += (a.shape, a.indptr.tobytes(), a.indices.tobytes())
    lifting = _LIFTING_CACHE.get(key)
    if lifting is None:
        lifting = _Lifting(h, a, n, max_block)
        if len(_LIFTING_CACHE) >= 8:
            _LIFTING_CACHE.pop(next(iter(_LIFTING_CACHE)))
        _LIFTING_CACHE[key] = lifting
    return lifting


class _BandedKKT:
    r"""Direct solve of a QP without inequality rows (off by default, a reference for
    comparison: :attr:`SQPOptions.qp_direct`): its KKT system

    .. math::

        \begin{bmatrix} H & A^T \\ A & 0 \end{bmatrix}
        \begin{bmatrix} d \\ y \end{bmatrix} = \begin{bmatrix} -g \\ b \end{bmatrix}

    (``H`` read from its upper triangle, as ProxQP does; ``y`` in ProxQP's sign
    convention), permuted once per pattern by reverse Cuthill-McKee into a band and
    factorized by LAPACK's banded LU with partial pivoting (``gbtrf``/``gbtrs``), then one
    step of iterative refinement. Such a QP needs no iterative QP solver: on the DMOC NLP
    (band half-width 9 at every N) one solve takes 0.06 / 0.23 / 0.8 ms at N = 25 / 100 /
    400, against 0.33 / 1.1 / 4.3 ms for ProxQP's lifted sparse QP (same data, measured
    in one run). :meth:`solve` returns None when the system is singular to working
    accuracy (rank-deficient ``A``, or ``H`` singular on its null space): then ProxQP's
    regularized iteration takes the QP.
    """

    def __init__(self, h: sp.csc_matrix, a: sp.csc_matrix | None, n: int) -> None:
        self.n = n
        self.m = m = 0 if a is None else a.shape[0]
        self.h_key = (h.indptr.tobytes(), h.indices.tobytes())
        h_cols = np.repeat(np.arange(n), np.diff(h.indptr))
        self.h_upper = np.flatnonzero(h.indices <= h_cols)
        hi, hj = h.indices[self.h_upper].astype(np.int64), h_cols[self.h_upper]
        off = np.flatnonzero(hi != hj)
        self.a_key, a_rows, a_cols = _pattern(a, n)
        nh, na = self.h_upper.size, a_rows.size
        rows = np.concatenate([hi, hj[off], n + a_rows, a_cols])
        cols = np.concatenate([hj, hi[off], a_cols, n + a_rows])
        # entry k of K takes values[src[k]], values = [H's upper triangle, A's data]
        src = np.concatenate([np.arange(nh), off, nh + np.arange(na), nh + np.arange(na)])
        self.size = nk = n + m
        pattern = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nk, nk))
        self.order = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), np.int64)
        inverse = np.empty_like(self.order)
        inverse[self.order] = np.arange(nk)
        self.y_rows = inverse[n:]  # where the multipliers sit in the permuted solution
        pr, pc = inverse[rows], inverse[cols]
        self.bandwidth = bw = int(np.max(np.abs(pr - pc), initial=0))
        # LAPACK's band storage for gbtrf with kl = ku = bw: K[i, j] at ab[2 bw + i - j, j]
        # (the top bw rows hold the fill of the pivoting); ab is the transpose of a
        # C-ordered buffer, i.e. column-major as LAPACK wants it, filled by flat indices
        self.ldab = 3 * bw + 1
        self._band_t = np.zeros((nk, self.ldab))
        self.band_pos = pc * self.ldab + (2 * bw + pr - pc)
        self.src = src
        perm = np.lexsort((pr, pc))  # COO -> CSC order of the permuted K
        self.k_src = src[perm]
        self._k = sp.csc_matrix(
            (
                np.zeros(perm.size),
                pr[perm],
                np.concatenate([[0], np.cumsum(np.bincount(pc, minlength=nk))]),
            ),
            shape=(nk, nk),
        )
        self._gbtrf, self._gbtrs = sla.get_lapack_funcs(("gbtrf", "gbtrs"), (self._band_t,))

    def matches(self, h: sp.csc_matrix, a: sp.csc_matrix | None) -> bool:
        """Whether ``h`` and ``a`` have the patterns this system was built for (byte
        comparisons: ``np.array_equal`` costs ~10 us per call at these sizes)."""
        if h.indices.tobytes() != self.h_key[1] or h.indptr.tobytes() != self.h_key[0]:
            return False
        if a is None:
            return self.m == 0
        return a.indices.tobytes() == self.a_key[1] and a.indptr.tobytes() == self.a_key[0]

    def solve(
        self, h: sp.csc_matrix, g: Array, a: sp.csc_matrix | None, b: Array | None, eps: float
    ) -> tuple[Array, Array] | None:
        """``(d, y)``, or None when the factorization is singular or the residual exceeds
        ``10 eps + 1e-13 (1 + max|A| max|y|)`` (as :meth:`_QP._outcome` accepts an
        unfinished ProxQP solve, with a bound of ``||A^T y||_inf`` that costs no product)."""
        values = h.data[self.h_upper]
        if a is not None:
            values = np.concatenate([values, a.data])
        band = self._band_t
        band.fill(0.0)
        band.reshape(-1)[self.band_pos] = values[self.src]
        bw = self.bandwidth
        lu, piv, info = self._gbtrf(band.T, bw, bw, overwrite_ab=True)
        if info != 0:
            return None
        rhs = (np.concatenate([-g, b]) if b is not None else -g)[self.order]
        sol, info = self._gbtrs(lu, bw, bw, rhs, piv)
        if info != 0 or not np.isfinite(sol).all():
            return None
        k = self._k
        k.data = values[self.k_src]
        y_max = float(np.abs(sol[self.y_rows]).max(initial=0.0))
        a_max = float(np.abs(a.data).max(initial=0.0)) if a is not None else 0.0
        tol = 10.0 * eps + 1e-13 * (1.0 + a_max * y_max)
        # one step of iterative refinement, always (the LU is at hand): the QP solution to
        # round-off whatever the inexact SQP's tolerance; measured on DMOC at N = 400, the
        # final violation 5e-11 without it (residuals accepted up to that tolerance),
        # 5e-13 with it, as with ProxQP
        corr, info = self._gbtrs(lu, bw, bw, rhs - k @ sol, piv)
        if info != 0 or not np.isfinite(corr).all():
            return None
        sol = sol + corr
        if float(np.abs(rhs - k @ sol).max(initial=0.0)) > tol:
            return None
        full = np.empty(self.size)
        full[self.order] = sol
        return full[: self.n], full[self.n :]


#: QP status of :meth:`_QP.solve` for a QP solved by its KKT system (:class:`_BandedKKT`).
DIRECT_SOLVED = "SOLVED (KKT system, banded LU)"

_KKT_CACHE: dict[tuple[Any, ...], _BandedKKT | None] = {}

#: Largest ``size * bandwidth^2`` (about the flops of the banded LU) of a KKT system that
#: :class:`_QP` solves directly with ``qp_direct``; wider ones go to ProxQP (DMOC at N = 400,
#: 2e5: 0.8 ms per LU, so 4e6 is of the order of 15 ms).
BAND_WORK_MAX = 4e6


def _kkt_for(h: sp.csc_matrix, a: sp.csc_matrix | None, n: int) -> _BandedKKT | None:
    """The banded KKT system of these patterns (built once per pattern, at most 8 kept), or
    None when its band is too wide (:data:`BAND_WORK_MAX`)."""
    key: tuple[Any, ...] = (n, h.indptr.tobytes(), h.indices.tobytes())
    if a is not None:
        key += (a.shape, a.indptr.tobytes(), a.indices.tobytes())
    if key in _KKT_CACHE:
        return _KKT_CACHE[key]
    canonical = h.has_canonical_format and (a is None or a.has_canonical_format)
    kkt = _BandedKKT(h, a, n) if canonical else None  # the band is filled by assignment
    if kkt is not None and kkt.size * kkt.bandwidth**2 > BAND_WORK_MAX:
        kkt = None
    if len(_KKT_CACHE) >= 8:
        _KKT_CACHE.pop(next(iter(_KKT_CACHE)))
    _KKT_CACHE[key] = kkt
    return kkt


class _QP:
    """One ProxQP instance kept across iterations: ``init`` once, ``update`` afterwards."""

    def __init__(self, n: int, m: int, m_in: int, dense: bool, opts: SQPOptions) -> None:
        self.dense = dense
        self.n, self.m, self.m_in = n, m, m_in
        self.opts = opts
        self.lift_wanted = (not dense) and opts.qp_lift_hessian
        self.lifting: _Lifting | None = None
        self.direct_wanted = opts.qp_direct and m_in == 0
        self.kkt: _BandedKKT | None = None
        self.qp: Any = None
        self.ready = False
        self.eps = opts.qp_eps_abs
        self.mu_eq = opts.qp_mu_eq
        self.rho = opts.qp_rho
        self.strict_primal = opts.qp_eps_primal_inf <= 0.0
        self.last_info: dict[str, float] = {}

    def _new_solver(self, n: int, m: int) -> Any:
        opts = self.opts
        mod = proxsuite.proxqp.dense if self.dense else proxsuite.proxqp.sparse
        qp = mod.QP(n, m, self.m_in)
        s = qp.settings
        s.eps_abs = opts.qp_eps_abs
        s.eps_rel = opts.qp_eps_rel
        s.max_iter = opts.qp_max_iter
        s.verbose = False
        # ProxQP's infeasibility certificates are tested against absolute thresholds that
        # misfire at the small curvature/large Jacobian scales of these problems: a dual
        # one is never believed (strict), a primal one only after an LP confirms it
        # (:meth:`solve`), and after one misfire this instance keeps it strict too
        s.eps_dual_inf = 1e-14
        s.eps_primal_inf = 1e-14 if self.strict_primal else opts.qp_eps_primal_inf
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        # no decrease of mu_eq below its start: on the sparse backend each decrease is a
        # rank-one update of the factorization per constraint row, measured 100-150 ms
        # each at N = 400, while a small fixed mu_eq converges in a few iterations
        s.mu_min_eq = min(s.mu_min_eq, opts.qp_mu_eq) if opts.qp_mu_decrease else opts.qp_mu_eq
        if self.lift_wanted:
            # one refinement step per KKT solve (ProxQP's default is 10): measured on the
            # lifted DMOC QPs, the same ProxQP iterations and multipliers (to 1e-10) for
            # 20-25 % less ProxQP time (N = 25 and 400)
            s.nb_iterative_refinement = 1
            # two Ruiz equilibration passes at init rather than 10 (update keeps the
            # scaling): measured on the DMOC QPs, N = 25 / 50 / 100 / 400, 25 / 10 / 20 /
            # 28 % less ProxQP time for the same iteration counts; one pass is not enough
            # (N = 400: ProxQP fails)
            s.preconditioner_max_iter = 2
        for name, value in opts.qp_settings:
            setattr(s, name, value)
        return qp

    def set_tolerance(self, eps_abs: float) -> None:
        """Absolute ProxQP tolerance of the next solves (inexact SQP)."""
        self.eps = eps_abs
        if self.qp is not None:
            self.qp.settings.eps_abs = eps_abs

    def solve(
        self,
        h: sp.csc_matrix,
        g: Array,
        a: sp.csc_matrix | None,
        b: Array | None,
        c: sp.csc_matrix | None,
        lo: Array | None,
        up: Array | None,
        warm: tuple[Array, Array, Array],
        max_iter: int | None = None,
    ) -> tuple[bool, str, Array, Array, Array]:
        """Solve the QP with at most ``max_iter`` ProxQP iterations (default: the options'
        ``qp_max_iter``); ``(accepted, ProxQP status, x, y, z)``."""
        n = g.size
        if self.direct_wanted and c is None:
            direct = self._direct(h, g, a, b)
            if direct is not None:
                return direct
        try:
            if self.lift_wanted and (self.lifting is None or not self.lifting.matches(h, a)):
                self.lifting = _lifting_for(h, a, n, self.opts.qp_lift_block)
                self.qp, self.ready = None, False
            lf = self.lifting if self.lift_wanted else None
            if lf is not None:
                hq, gq, aq, bq = lf.transform(h, g, a, b)
                cq = lf.widen(c)
                x0, y0 = lf.warm(warm[1])
                args: list[Any] = [hq, gq, aq, bq, cq, lo, up]
                start = (x0, y0, warm[2])
            else:
                args = [h, g, a, b, c, lo, up]
                start = warm
            if self.dense:
                args = [x.toarray() if sp.issparse(x) else x for x in args]
            if self.qp is None:
                self.qp = self._new_solver(args[1].size, 0 if args[3] is None else args[3].size)
                self.qp.settings.eps_abs = self.eps
            if self.ready:
                self.qp.update(*args, rho=self.rho, mu_eq=self.mu_eq)
            else:
                self.qp.init(*args, rho=self.rho, mu_eq=self.mu_eq)
                self.ready = True
            self.qp.settings.max_iter = self.opts.qp_max_iter if max_iter is None else max_iter
            self.qp.solve(*start)
        except (RuntimeError, ValueError) as exc:  # ProxSuite reports bad data this way
            return False, f"ProxQP error: {exc}", np.zeros(n), warm[1], warm[2]
        self._last_data = (h, g, a, b, c, lo, up)
        return self._outcome()

    def _direct(
        self, h: sp.csc_matrix, g: Array, a: sp.csc_matrix | None, b: Array | None
    ) -> tuple[bool, str, Array, Array, Array] | None:
        """The QP solved by its banded KKT system, or None (then ProxQP solves it)."""
        if not sp.isspmatrix_csc(h) or (a is not None and not sp.isspmatrix_csc(a)):
            return None
        if self.kkt is None or not self.kkt.matches(h, a):
            self.kkt = _kkt_for(h, a, g.size)
            if self.kkt is None:
                self.direct_wanted = False  # this pattern's band is too wide: ProxQP
                return None
        sol = self.kkt.solve(h, g, a, b, self.eps)
        if sol is None:
            return None
        self.last_info = {"qp_iterations": 0.0, "qp_mu_updates": 0.0, "qp_direct": 1.0}
        return True, DIRECT_SOLVED, sol[0], sol[1], np.zeros(0)

    def resume(self) -> tuple[bool, str, Array, Array, Array]:
        """Continue the last solve (same data) from where it stopped, with the whole
        ``qp_max_iter`` budget."""
        res = self.qp.results
        self.qp.settings.max_iter = self.opts.qp_max_iter
        try:
            self.qp.solve(np.asarray(res.x).copy(), np.asarray(res.y).copy(),
                          np.asarray(res.z).copy())  # fmt: skip
        except (RuntimeError, ValueError) as exc:  # pragma: no cover - same data as before
            return False, f"ProxQP error: {exc}", np.zeros(self._last_data[1].size), *(
                np.zeros(0), np.zeros(0))  # fmt: skip
        return self._outcome()

    def _outcome(self) -> tuple[bool, str, Array, Array, Array]:
        h, g, a, b, c, lo, up = self._last_data
        n = g.size
        res = self.qp.results
        st = res.info.status
        self.last_info = {
            "qp_iterations": float(res.info.iter),
            "qp_mu_updates": float(res.info.mu_updates),
        }
        x = np.asarray(res.x, dtype=float)[:n].copy()
        y = np.asarray(res.y, dtype=float).copy()
        if self.lift_wanted and self.lifting is not None:
            y = self.lifting.multipliers(y)
        z = np.asarray(res.z, dtype=float).copy()
        ok = st == proxsuite.proxqp.PROXQP_SOLVED
        if not ok and st == proxsuite.proxqp.PROXQP_MAX_ITER_REACHED:
            # ProxQP's own test is on preconditioned residuals; accept what is accurate
            # enough for the SQP in the original scaling
            ok = self._residuals(h, g, a, b, c, lo, up, x, y, z) <= 10.0 * self.eps + 1e-13 * (
                1.0 + float(np.max(np.abs(a.T @ y), initial=0.0)) if a is not None else 1.0
            )
        ok = ok and bool(np.all(np.isfinite(x)))
        return ok, str(st), x, y, z

    def make_primal_test_strict(self) -> None:
        """Turn ProxQP's primal infeasibility test off (after it misfired)."""
        self.strict_primal = True
        if self.qp is not None:
            self.qp.settings.eps_primal_inf = 1e-14

    @staticmethod
    def _residuals(
        h: Any, g: Array, a: Any, b: Any, c: Any, lo: Any, up: Any, x: Array, y: Array, z: Array
    ) -> float:
        dual = h @ x + g
        primal = 0.0
        if a is not None:
            dual = dual + a.T @ y
            primal = float(np.max(np.abs(a @ x - b), initial=0.0))
        if c is not None:
            dual = dual + c.T @ z
            cx = c @ x
            primal = max(primal, float(np.max(np.maximum(lo - cx, cx - up), initial=0.0)))
        return max(primal, float(np.max(np.abs(dual), initial=0.0)))


#: QP status of :meth:`_QP.solve` when the linearized rows have no solution (an LP says so).
PRIMAL_INFEASIBLE = "PRIMAL_INFEASIBLE (linearized rows, verified by an LP)"


def _linear_rows_feasible(
    a: Any, b: Array | None, c: Any, lo: Array | None, up: Array | None, n: int
) -> bool:
    r"""Whether ``{d : a d = b, lo <= c d <= up}`` is nonempty, by the elastic LP

    .. math:: r = \min_{d, s^\pm \ge 0} \mathbf{1}^T (s^+ + s^-) \quad
        \text{s.t.}\ a d + s^+ - s^- = b,\ lo \le c d \le up

    (HiGHS; always feasible, so it ends with a number even where a plain feasibility LP
    reports numerical trouble): nonempty when ``r <= 1e-6 (1 + ||b||_1)``. True when the
    LP solver itself fails (then the QP solver's answer stands)."""
    m = 0 if a is None or b is None else b.size
    a_ub, b_ub = None, None
    if c is not None and lo is not None and up is not None:
        cs = sp.csr_matrix(c)
        fin_up, fin_lo = np.isfinite(up), np.isfinite(lo)
        a_ub = sp.hstack(
            [
                sp.vstack([cs[fin_up], -cs[fin_lo]]),
                sp.csr_matrix((int(fin_up.sum() + fin_lo.sum()), 2 * m)),
            ],
            format="csr",
        )
        b_ub = np.concatenate([up[fin_up], -lo[fin_lo]])
    if m == 0:
        a_eq, b_eq = None, None
    else:
        eye = sp.identity(m, format="csr")
        a_eq = sp.hstack([sp.csr_matrix(a), eye, -eye], format="csr")
        b_eq = b
    cost = np.concatenate([np.zeros(n), np.ones(2 * m)])
    bounds = [(None, None)] * n + [(0.0, None)] * (2 * m)
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status == 2:  # the linear inequalities alone are inconsistent
        return False
    if res.status != 0:
        return True
    return bool(res.fun <= 1e-6 * (1.0 + float(np.abs(b).sum() if b is not None else 0.0)))


class _Evaluator:
    """Caches f, grad f, c, J at the current iterate."""

    def __init__(self, problem: Any, c_in: sp.csc_matrix | None, lo: Array, up: Array):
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


def _shifted(w: sp.csc_matrix, delta: float) -> sp.csc_matrix:
    """``W + delta I`` with the pattern of ``W`` (whose diagonal is stored): a sparse sum
    would drop explicit zeros, change the pattern, and force a new QP set-up."""
    out = w.copy()
    out.setdiag(out.diagonal() + delta)
    return out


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
    ``delta`` itself where the test cannot be made (a pivoted or failed factorization)."""
    trial = delta
    while trial <= opts.delta_max:
        neg = _negative_curvature_count(w if trial == 0.0 else _shifted(w, trial), jac)
        if neg is None:
            return delta
        if neg <= 0:
            return trial
        trial = opts.delta_min if trial == 0.0 else opts.delta_raise * trial
    return delta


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


def _l1_infeasibility(pt: dict[str, Any]) -> float:
    """``||c||_1 + sum(ineq)`` of a point, computed once per point (the merit function
    asks for it for every penalty weight and line-search reference)."""
    val = pt.get("l1")
    if val is None:
        val = pt["l1"] = float(np.abs(pt["c"]).sum()) + float(pt["ineq"].sum())
    return val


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


def solve_sqp(
    problem: Any,
    x0: ArrayLike,
    lam0: ArrayLike | None = None,
    options: SQPOptions | None = None,
    callback: Callable[[dict[str, float]], None] | None = None,
) -> SQPResult:
    """Solve ``problem`` from ``x0`` (module docstring). Never raises on numerical failure."""
    opts = options or SQPOptions()
    t_start = time.perf_counter()
    n = int(problem.n_variables)
    m = int(problem.n_equalities)
    x = np.asarray(x0, dtype=float).copy()
    if x.shape != (n,):
        raise ValueError(f"x0 must have shape ({n},), got {x.shape}")
    lam = np.zeros(m) if lam0 is None else np.asarray(lam0, dtype=float).copy()

    # -- linear inequality rows: the problem's own, then finite variable bounds ---------
    lb, ub = (np.asarray(v, dtype=float) for v in problem.bounds())
    # start inside the simple bounds: every QP step keeps an iterate there, and the
    # restoration phase then minimizes the violation of the nonlinear rows alone
    x = np.clip(x, lb, ub)
    bidx = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
    blocks, lows, ups = [], [], []
    lin = problem.linear_inequalities() if hasattr(problem, "linear_inequalities") else None
    n_lin = 0
    if lin is not None:
        blocks.append(sp.csc_matrix(lin[0]))
        lows.append(np.asarray(lin[1], dtype=float))
        ups.append(np.asarray(lin[2], dtype=float))
        n_lin = blocks[0].shape[0]
    if bidx.size:
        blocks.append(
            sp.csc_matrix((np.ones(bidx.size), (np.arange(bidx.size), bidx)), shape=(bidx.size, n))
        )
        lows.append(lb[bidx])
        ups.append(ub[bidx])
    c_in = sp.vstack(blocks, format="csc") if blocks else None
    lo_in = np.concatenate(lows) if lows else np.zeros(0)
    up_in = np.concatenate(ups) if ups else np.zeros(0)
    m_in = lo_in.size
    zin = np.zeros(m_in)

    ev = _Evaluator(problem, c_in, lo_in, up_in)
    dense = n < opts.dense_below
    qp = _QP(n, m, m_in, dense, opts)
    history: list[dict[str, float]] = []
    qp_time = 0.0
    nu = 1.0
    delta_last = opts.delta_initial
    hold = 0
    nu_vec: tuple[Array, Array] | None = None
    recent: list[dict[str, Any]] = []
    best: tuple[tuple[int, float], Array, Array, Array, float, float, float] | None = None
    status, message = "max_iterations", ""

    def log(rec: dict[str, float]) -> None:
        history.append(rec)
        if callback is not None:
            callback(rec)
        if opts.verbose:
            print(
                f"{int(rec['iteration']):4d} f={rec['objective']: .10e} viol={rec['violation']:.2e}"
                f" stat={rec['stationarity']:.2e} step={rec['step']:.2e} alpha={rec['alpha']:.2e}"
                f" delta={rec['delta']:.1e} qp={1e3 * rec['qp_time']:.2f}ms",
                file=sys.stderr,
            )

    c_in_t = c_in.T if c_in is not None else None  # a CSR view, built once

    def measures(pt: dict[str, Any], lam: Array, zin: Array) -> tuple[float, float]:
        viol = max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"]))
        grad_l = pt["g"] + _transpose_product(pt["J"], lam)
        if c_in_t is not None:
            grad_l = grad_l + c_in_t @ zin
        s_d = max(100.0, (np.abs(lam).sum() + np.abs(zin).sum()) / max(1, m + m_in)) / 100.0
        return viol, _abs_max(grad_l) / s_d

    def measures_feas(pt: dict[str, Any]) -> tuple[float, float]:
        return max(_abs_max(pt["c"]), _nonneg_max(pt["ineq"])), math.inf

    def merit(pt: dict[str, Any], nu: Any) -> float:
        if isinstance(nu, tuple):  # one weight per row (penalty="powell")
            return pt["f"] + float(nu[0] @ np.abs(pt["c"])) + float(nu[1] @ pt["ineq"])
        return pt["f"] + nu * _l1_infeasibility(pt)

    try:
        pt = ev.point(x)
        ev.derivatives(pt)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        return _result(
            "qp_failed",
            x,
            lam,
            zin,
            n_lin,
            bidx,
            n,
            math.nan,
            math.inf,
            math.inf,
            0,
            t_start,
            qp_time,
            history,
            f"evaluation failed at x0: {exc}",
        )
    if not _finite(pt["f"], pt["c"], pt["g"]):
        return _result(
            "qp_failed",
            x,
            lam,
            zin,
            n_lin,
            bidx,
            n,
            pt["f"],
            math.inf,
            math.inf,
            0,
            t_start,
            qp_time,
            history,
            "non-finite objective or constraints at x0",
        )

    it = 0
    if lam0 is None and opts.multipliers_least_squares:
        # lam = argmin ||grad f + J^T lam||: with lam = 0 the first QP's Hessian is the
        # objective's alone (here nearly zero: an unbounded LP for ProxQP)
        lam = _least_squares_multipliers(pt["J"], pt["g"])
    viol, stat = measures(pt, lam, zin)
    while True:
        key = (0, pt["f"]) if viol <= 1e-8 else (1, viol)
        if best is None or key < best[0]:
            best = (key, pt["x"].copy(), lam.copy(), zin.copy(), pt["f"], viol, stat)
        if viol <= opts.tol_violation and stat <= opts.tol_stationarity:
            status, message = "converged", "KKT conditions satisfied"
            break
        if it >= opts.max_iterations:
            status, message = "max_iterations", f"no convergence in {it} iterations"
            break
        # -- QP subproblem with inertia correction ------------------------------------------
        w = _csc(problem.lagrangian_hessian(pt["x"], lam))
        cx = c_in @ pt["x"] if c_in is not None else None
        lo_d = lo_in - cx if cx is not None else None
        up_d = up_in - cx if cx is not None else None
        delta = 0.0 if delta_last == 0.0 else max(opts.delta_min, delta_last / opts.delta_decrease)
        if hold > 0:
            # the last decrease of delta gave a QP that had to be regularized again: start
            # from the delta that worked (each failed QP costs its whole ProxQP budget)
            hold -= 1
            delta = delta_last
        elif opts.delta_kkt > 0.0 and it > 0:
            # proximal (stabilized) SQP: the regularization falls with the KKT error, so
            # the steps become Newton steps near a solution even where the reduced Hessian
            # is nearly singular
            delta = max(opts.delta_min, min(delta, opts.delta_kkt * max(stat, viol)))
        if opts.qp_inexact:
            # inexact SQP: far from the solution a QP accurate to a fraction of the current
            # KKT error gives the same progress; near it, the tolerance falls to qp_eps_abs
            qp.set_tolerance(
                min(opts.qp_eps_max, max(opts.qp_eps_abs, opts.qp_inexact_factor * min(viol, stat)))
            )
        t_qp = 0.0
        c_max = _abs_max(pt["c"])
        active_rows = np.zeros(m_in, dtype=bool)
        if c_in is not None and lo_d is not None and up_d is not None and cx is not None:
            active_rows = _predicted_active(zin, lo_d, up_d, cx)
            if opts.qp_bound_curvature > 0.0 and bidx.size:
                w = _bound_curvature(w, bidx, active_rows[n_lin:], opts.qp_bound_curvature)
        if opts.qp_inertia:
            t0 = time.perf_counter()
            face = pt["J"] if c_in is None else sp.vstack([pt["J"], c_in[active_rows]], "csc")
            delta = _inertia_delta(w, face, delta, opts)
            t_qp += time.perf_counter() - t0

        def qp_step(
            delta: float,
            w: sp.csc_matrix = w,
            pt: dict[str, Any] = pt,
            bounds_d: tuple[Any, Any] = (lo_d, up_d),
            warm: tuple[Array, Array, Array] = (np.zeros(n), lam, zin),
            c_max: float = c_max,
            theta: float = 1.0,
        ) -> tuple[tuple[Array, Array, Array] | None, str, float, Any]:
            """The QP step for ``W + delta I``, ``delta`` raised until the curvature test
            ``d^T (W + delta I) d >= kappa d^T d`` holds; ``(step, status, delta, H)``."""
            nonlocal t_qp
            lo_d, up_d = bounds_d
            retries = 0
            rows_feasible: bool | None = None
            while True:
                h_qp = w if delta == 0.0 else _shifted(w, delta)
                t0 = time.perf_counter()
                probe = rows_feasible is None and opts.qp_probe_iter < opts.qp_max_iter
                ok, qst, d, y, zq = qp.solve(
                    h_qp, pt["g"], pt["J"], -theta * pt["c"], c_in, lo_d, up_d, warm,
                    opts.qp_probe_iter if probe else None,
                )  # fmt: skip
                if not ok and ("PRIMAL_INFEASIBLE" in qst or "MAX_ITER" in qst):
                    # an unfinished or "infeasible" QP: its linearized rows decide, by an
                    # LP (exact, milliseconds at these sizes, independent of delta: once
                    # per step). Retries at a larger delta cannot help an infeasible QP,
                    # and ProxQP does not always certify one: on the sparse backend each
                    # attempt would cost its whole budget (measured: 39 s at N = 100).
                    if rows_feasible is None:
                        rows_feasible = _linear_rows_feasible(
                            pt["J"], -theta * pt["c"], c_in, lo_d, up_d, n
                        )
                    if not rows_feasible:
                        t_qp += time.perf_counter() - t0
                        return None, PRIMAL_INFEASIBLE, delta, h_qp
                    if "PRIMAL_INFEASIBLE" in qst and not qp.strict_primal:
                        qp.make_primal_test_strict()  # a misfire: ProxQP's test off, again
                        t_qp += time.perf_counter() - t0
                        continue
                    if probe:  # feasible, only unfinished: the whole budget
                        ok, qst, d, y, zq = qp.resume()
                if not ok and "MAX_ITER" in qst and retries > 0:
                    # only after a raise of delta did not help: the first QP of a step that
                    # stops on its budget is often one that is not convex for this delta,
                    # and raising delta is the cheaper cure
                    ok, qst, d, y, zq = _resume_converging_qp(
                        qp, (ok, qst, d, y, zq), h_qp, pt["J"], theta * pt["c"], c_max, opts
                    )
                t_qp += time.perf_counter() - t0
                if ok and opts.qp_step_check > 0.0:
                    # a QP "solution" must satisfy its own linearization: ProxQP stopped
                    # at its iteration limit can return a divergent iterate
                    lin_res = _abs_max(pt["J"] @ d + theta * pt["c"])
                    ok = lin_res <= opts.qp_step_check * max(c_max, opts.tol_violation)
                if ok and float(d @ (h_qp @ d)) >= opts.kappa * float(d @ d):
                    return (d, y, zq), str(qst), delta, h_qp
                # wrong inertia, or a nonconvex QP ProxQP cannot finish: regularize more
                retries += 0 if ok else 1
                if (
                    ok
                    or "DUAL_INFEASIBLE" in qst
                    or ("MAX_ITER" in qst and retries <= opts.qp_retries)
                ):
                    delta = opts.delta_min if delta == 0.0 else opts.delta_raise * delta
                    if delta <= opts.delta_max:
                        continue
                return None, str(qst), delta, h_qp

        delta0 = delta
        step, qst, delta, h_qp = qp_step(delta)
        if step is not None and delta > delta0:
            hold = opts.delta_hold
        theta = 1.0
        for relax in opts.qp_relax if step is None else ():
            # relaxed linearization J d = -theta c: with theta -> 0 the QP is feasible
            # (d = 0 satisfies the linear rows at an iterate), whereas at theta = 1 the
            # linearized constraints and the bounds may contradict each other
            step, qst, delta, h_qp = qp_step(delta0, theta=relax)
            if step is not None:
                theta = relax
                break
        if step is None:
            qp_time += t_qp
            if "INFEASIBLE" in qst or "MAX_ITER" in qst:
                rest = _restoration(problem, ev, pt, c_in, lo_in, up_in, opts, dense)
                qp_time += rest[3]
                if rest[0] == "feasible":
                    pt = rest[1]
                    lam = np.zeros(m)
                    viol, stat = measures(pt, lam, zin)
                    it += 1
                    continue
                status = "infeasible" if rest[0] == "infeasible" else "qp_failed"
                message = rest[2]
                if status == "infeasible":
                    pt = rest[1]
                    viol, stat = measures_feas(pt)
            else:
                status, message = "qp_failed", f"QP subproblem failed ({qst})"
            break
        if theta == 1.0 and viol <= opts.tol_violation:
            # the QP's multipliers are a fresh estimate at the current point: there
            # grad L = -(W + delta I) d, so a short step certifies a KKT point that the
            # running estimate (blended by the step lengths, zero at the start) cannot
            # see. A solve started at an optimum then stops there instead of stepping on
            # its Hessian model's error.
            _, stat_qp = measures(pt, step[1], step[2])
            if stat_qp <= opts.tol_stationarity:
                qp_time += t_qp
                lam, zin, stat = step[1], step[2], stat_qp
                status, message = "converged", "KKT conditions satisfied (QP multipliers)"
                break
        # -- line search on the l1 merit function --------------------------------------------
        infeas1 = _l1_infeasibility(pt)
        rejections = 0
        accepted = None
        alpha = 1.0
        while True:
            d, y, zq = step
            if opts.penalty == "powell":
                nu_vec = _powell_penalties(nu_vec, y, zq, opts, rejections == 0)
                weights: Any = nu_vec
            else:
                nu = max(
                    nu,
                    opts.penalty_margin * max(_abs_max(y), _abs_max(zq)),
                )
                weights = nu
            phi0 = merit(pt, weights)
            # nonmonotone (watchdog-like) reference: the largest merit of the last iterates
            phi_ref = phi0
            if recent and viol <= opts.nonmonotone_below:
                phi_ref = max([phi0] + [merit(p_, weights) for p_ in recent])
            penalty1 = theta * (phi0 - pt["f"] if isinstance(weights, tuple) else nu * infeas1)
            dphi = float(pt["g"] @ d) - penalty1
            noise = 1e-14 * (1.0 + abs(phi0))
            trial = ev.point(pt["x"] + d)
            phi_t = merit(trial, weights) if _finite(trial["f"], trial["c"]) else math.inf
            if phi_t <= phi_ref + opts.armijo * min(dphi, 0.0) + noise:
                accepted = trial
                break
            if opts.second_order_correction and math.isfinite(phi_t):
                corr = None
                if opts.soc_qp:
                    # Fletcher's correction: the same QP with the constraints shifted by
                    # their second-order error, c(x) -> c(x + d) - J d, bounds kept
                    t0 = time.perf_counter()
                    ok2, _, d2, _, _ = qp.solve(
                        h_qp, pt["g"], pt["J"], pt["J"] @ d - trial["c"], c_in, lo_d, up_d,
                        (d, y, zq),
                    )  # fmt: skip
                    t_qp += time.perf_counter() - t0
                    corr = d2 - d if ok2 and _finite(d2) else None
                else:
                    corr = _least_norm_correction(pt["J"], trial["c"])
                if corr is not None:
                    soc = ev.point(pt["x"] + d + corr)
                    if _finite(soc["f"], soc["c"]) and (
                        merit(soc, weights) <= phi_ref + opts.armijo * min(dphi, 0.0) + noise
                    ):
                        accepted = soc
                        break
            infeas_t = _l1_infeasibility(trial)
            if rejections < opts.step_regularizations and infeas_t <= max(
                infeas1, opts.tol_violation
            ):
                # the objective's model, not the constraints', was wrong: a shorter step
                # in a better direction (W + delta I with a larger delta, as a trust
                # region would shrink) rather than a backtrack along this one
                rejections += 1
                new_step, _, new_delta, new_h = qp_step(
                    max(opts.delta_raise * delta, opts.delta_reject_min), theta=theta
                )
                if new_step is not None:
                    step, delta, h_qp = new_step, new_delta, new_h
                    continue
            break
        if accepted is None:
            alpha = opts.backtrack
            for _nb in range(1, opts.max_backtracks):
                trial = ev.point(pt["x"] + alpha * d)
                phi_t = merit(trial, weights) if _finite(trial["f"], trial["c"]) else math.inf
                if phi_t <= phi_ref + opts.armijo * alpha * min(dphi, 0.0) + noise:
                    accepted = trial
                    break
                alpha *= opts.backtrack
        qp_time += t_qp
        if accepted is None:
            rest = _restoration(problem, ev, pt, c_in, lo_in, up_in, opts, dense)
            qp_time += rest[3]
            if rest[0] == "infeasible":
                status, message = "infeasible", rest[2]
                pt = rest[1]
                viol, stat = measures_feas(pt)
            else:
                status, message = "line_search_failed", "no sufficient decrease of the l1 merit"
            break
        delta_last = delta
        if opts.step_regularizations > 0 and (rejections > 0 or alpha < 1.0):
            # the step was too long for the model: keep the regularization up
            delta_last = max(delta, opts.delta_reject_min) * opts.delta_keep / alpha
        if opts.nonmonotone:
            recent.append(pt)
            del recent[: -opts.nonmonotone]
        ev.derivatives(accepted)
        step_norm = _abs_max(accepted["x"] - pt["x"])
        pt = accepted
        lam = lam + alpha * (y - lam)
        zin = zin + alpha * (zq - zin) if m_in else zin
        it += 1
        viol, stat = measures(pt, lam, zin)
        log(
            {
                "iteration": float(it),
                "objective": pt["f"],
                "violation": viol,
                "stationarity": stat,
                "step": step_norm,
                "alpha": alpha,
                "delta": delta,
                "penalty": nu,
                "qp_time": t_qp,
                "qp_tolerance": qp.eps,
                "qp_iterations": qp.last_info.get("qp_iterations", math.nan),
            }
        )

    assert best is not None
    if status in ("converged", "infeasible"):  # infeasible: the minimizer of the violation
        xs, ls, zs, fs, vs, ss = pt["x"], lam, zin, pt["f"], viol, stat
    else:
        _, xs, ls, zs, fs, vs, ss = best
    return _result(
        status, xs, ls, zs, n_lin, bidx, n, fs, vs, ss, it, t_start, qp_time, history, message
    )


def _resume_converging_qp(
    qp: _QP,
    outcome: tuple[bool, str, Array, Array, Array],
    h_qp: sp.csc_matrix,
    jac: sp.csc_matrix,
    c: Array,
    c_max: float,
    opts: SQPOptions,
) -> tuple[bool, str, Array, Array, Array]:
    """Continue a QP that ProxQP stopped on its budget (``outcome``, from
    :meth:`_QP.solve`), at most ``opts.qp_resumes`` times, while its iterate meets the
    linearized rows with positive curvature (:func:`_qp_iterate_converging`) and contracts.

    Such a QP converges slowly; it is not the divergent iterate of one that is not convex
    for this ``delta``, and a larger ``delta`` would only shorten the step (measured on the
    rod-leg gait NLP: delta raised 0.2 -> 3e6 over such QPs, steps of 5e-5, a stall). A QP
    whose iterates stop contracting drifts away instead: the resumes end there."""
    ok, qst, d, y, zq = outcome
    resumes, moved = 0, math.inf
    while (
        not ok
        and "MAX_ITER" in qst
        and resumes < opts.qp_resumes
        and _qp_iterate_converging(d, h_qp, jac, c, c_max, opts)
    ):
        resumes += 1
        d_prev = d
        ok, qst, d, y, zq = qp.resume()
        change = _abs_max(d - d_prev)
        if not ok and change >= moved:
            break
        moved = change
    return ok, qst, d, y, zq


def _qp_iterate_converging(
    d: Array, h_qp: sp.csc_matrix, jac: sp.csc_matrix, c: Array, c_max: float, opts: SQPOptions
) -> bool:
    """Whether an unfinished QP iterate ``d`` is worth more ProxQP iterations: finite, of
    curvature ``d^T H d >= kappa d^T d`` and meeting ``J d = -c`` to the step check
    (``qp_step_check * max(||c||_inf, tol_violation)``, or ``||c||_inf`` if it is off)."""
    if not _finite(d):
        return False
    if float(d @ (h_qp @ d)) < opts.kappa * float(d @ d):
        return False
    allowed = (opts.qp_step_check if opts.qp_step_check > 0.0 else 1.0) * max(
        c_max, opts.tol_violation
    )
    return _abs_max(jac @ d + c) <= allowed


def _result(
    status: str,
    x: Array,
    lam: Array,
    zin: Array,
    n_lin: int,
    bidx: NDArray[np.int64],
    n: int,
    f: float,
    viol: float,
    stat: float,
    it: int,
    t_start: float,
    qp_time: float,
    history: list[dict[str, float]],
    message: str,
) -> SQPResult:
    zb = np.zeros(n)
    zb[bidx] = zin[n_lin:]
    return SQPResult(
        status,
        np.asarray(x, dtype=float).copy(),
        lam.copy(),
        zin[:n_lin].copy(),
        zb,
        float(f),
        float(viol),
        float(stat),
        it,
        time.perf_counter() - t_start,
        qp_time,
        history,
        message,
    )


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


def _restoration(
    problem: Any,
    ev: _Evaluator,
    pt: dict[str, Any],
    c_in: sp.csc_matrix | None,
    lo: Array,
    up: Array,
    opts: SQPOptions,
    dense: bool,
) -> tuple[str, dict[str, Any], str, float]:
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

    Returns ``("feasible" | "infeasible" | "stalled", point, message, qp_time)``.
    """
    m_in = lo.size
    cur = dict(pt)
    if "J" not in cur:
        ev.derivatives(cur)
    z = np.zeros(m_in)
    t_qp = 0.0
    thetas: list[float] = []
    lm_shift: float | None = None
    # the restoration QPs (diagonal Hessian, a fresh QP per step) take ProxQP's own mu_eq
    # schedule and its usual budget: the small one some NLPs give the SQP's QPs (to
    # abandon nonconvex ones early) left these convex QPs unfinished
    rest_opts = replace(
        opts, qp_lift_hessian=False, qp_mu_eq=1e-8, qp_mu_decrease=True, qp_eps_primal_inf=0.0,
        qp_max_iter=max(opts.qp_max_iter, RESTORATION_QP_MAX_ITER), qp_settings=(),
    )  # fmt: skip
    newton_opts = replace(rest_opts, qp_max_iter=RESTORATION_NEWTON_QP_MAX_ITER)
    n = pt["x"].size
    for _ in range(opts.restoration_iterations):
        c, jac = cur["c"], cur["J"]
        theta = 0.5 * float(c @ c)
        if float(np.max(np.abs(c), initial=0.0)) <= opts.tol_violation and not np.any(
            cur["ineq"] > opts.tol_violation
        ):
            return "feasible", cur, "restoration reached a feasible point", t_qp
        grad = jac.T @ c
        jscale = max(1.0, float(spla.norm(jac, np.inf)))
        cnorm = float(np.linalg.norm(c))
        kkt = grad + (c_in.T @ z if c_in is not None else 0.0)
        # c = 0 with a violated linear row: no stationary point of ||c||^2 to certify
        ratio = float(np.max(np.abs(kkt), initial=0.0)) / (jscale * cnorm) if cnorm else math.inf
        thetas.append(theta)
        stalled = len(thetas) > 5 and thetas[-6] - theta <= 1e-2 * theta
        cmax = float(np.max(np.abs(c), initial=0.0))
        if (stalled or ratio <= 1e-12) and cmax <= RESTORATION_ROUNDOFF * opts.tol_violation:
            # the round-off floor of c, not a minimum of the violation away from zero
            # (measured on the gait NLP: "infeasible" at ||c|| = 1.5e-9); no certificate
            # either way (continuing the SQP from here re-met the same failing QPs)
            return (
                "stalled",
                cur,
                f"restoration stalled at the round-off floor, ||c||_inf = {cmax:.1e}",
                t_qp,
            )
        if ratio <= 1e-12 or (stalled and ratio <= opts.tol_infeasible):
            return (
                "infeasible",
                cur,
                "stationary point of the constraint violation with ||c||_inf = "
                f"{float(np.max(np.abs(c))):.3e}",
                t_qp,
            )
        cx = c_in @ cur["x"] if c_in is not None else None
        lo_d = lo - cx if cx is not None else None
        up_d = up - cx if cx is not None else None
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
        if ok and float(dd @ (h_exact @ dd)) >= opts.kappa * float(dd @ dd):
            d, z = dd, zq
        if d is None and lm_shift is None:
            lm_shift = 1e-10 * jscale**2
        for k in range(RESTORATION_LM_SHIFTS if d is None else 0):
            assert lm_shift is not None
            delta = lm_shift * 100.0**k
            t0 = time.perf_counter()
            found = _restoration_step(jac, c, delta, c_in, lo_d, up_d, z, dense, rest_opts)
            t_qp += time.perf_counter() - t0
            if found is not None:
                d, z = found
                break
        if d is None:
            return "stalled", cur, "restoration QP failed", t_qp
        alpha = 1.0
        slope = float(grad @ d)
        new = None
        for _ in range(opts.max_backtracks):
            trial = ev.point(cur["x"] + alpha * d)
            if _finite(trial["c"]) and (
                0.5 * float(trial["c"] @ trial["c"]) <= theta + 1e-4 * alpha * min(slope, 0.0)
            ):
                new = trial
                break
            alpha *= 0.5
        if new is None:
            return (
                "infeasible" if cnorm > 1e3 * opts.tol_violation else "stalled",
                cur,
                f"restoration cannot reduce ||c|| = {cnorm:.3e} further",
                t_qp,
            )
        if opts.verbose:
            print(
                f"     restoration ||c||={cnorm:.3e} |J^T c|={np.max(np.abs(kkt)):.3e} "
                f"alpha={alpha:.1e} delta={delta:.1e}",
                file=sys.stderr,
            )
        # the usual Levenberg-Marquardt update: a full step trusts the model more
        if delta > 0.0:
            lm_shift = max(1e-16 * jscale**2, delta / 10.0) if alpha == 1.0 else 10.0 * delta
        ev.derivatives(new)
        cur = new
    return "stalled", cur, "restoration did not converge", t_qp

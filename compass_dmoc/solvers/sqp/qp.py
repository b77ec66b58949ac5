"""One ProxQP instance per SQP solve (:class:`_QP`), and the LP that decides whether a
QP's linearized rows are feasible.

**QP subproblems: what is given to ProxQP, and why** (continued from
:mod:`compass_dmoc.solvers.sqp.lifting`; measured on the DMOC NLP of
:mod:`compass_dmoc.ocp.dmoc`, 4 SQP iterations, N = 25 / 100 / 400 intervals, n = 98 / 398 /
1598 variables):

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
* *The periodic-gait QPs* (:data:`compass_dmoc.design.GAIT_SQP_OPTIONS`, plain sparse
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
"""

from __future__ import annotations

from typing import Any

import numpy as np
import proxsuite
import scipy.sparse as sp
from scipy.optimize import linprog

from ..nlp import Array
from .lifting import _BandedKKT, _kkt_for, _Lifting, _lifting_for
from .options import SQPOptions

#: QP status of :meth:`_QP.solve` for a QP solved by its KKT system (:class:`_BandedKKT`).
DIRECT_SOLVED = "SOLVED (KKT system, banded LU)"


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

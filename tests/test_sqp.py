"""The hand-written SQP on small problems with known answers."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import minimize

from compass_dmoc.design import GAIT_SQP_OPTIONS
from compass_dmoc.solvers import SQPOptions, solve_sqp
from compass_dmoc.solvers.sqp.evaluator import _Evaluator
from compass_dmoc.solvers.sqp.restoration import _restoration


class SmallProblem:
    """``min f(x) s.t. c(x) = 0, lb <= x <= ub`` from plain callables (dense derivatives)."""

    def __init__(self, n, f, g, hf, c, jc, hc, lb=None, ub=None, lin=None):
        self.n_variables = n
        self.n_equalities = len(c(np.zeros(n)))
        self.f, self.g, self.hf, self.c, self.jc, self.hc = f, g, hf, c, jc, hc
        self.lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, dtype=float)
        self.ub = np.full(n, np.inf) if ub is None else np.asarray(ub, dtype=float)
        self.lin = lin

    def objective(self, x):
        return float(self.f(x))

    def gradient(self, x):
        return np.asarray(self.g(x), dtype=float)

    def constraints(self, x):
        return np.asarray(self.c(x), dtype=float)

    def jacobian(self, x):
        return sp.csc_matrix(np.asarray(self.jc(x), dtype=float))

    def lagrangian_hessian(self, x, lam):
        h = np.asarray(self.hf(x), dtype=float) + self.hc(x, lam)
        return sp.csc_matrix(h + 0.0 * np.eye(self.n_variables))

    def bounds(self):
        return self.lb, self.ub

    def linear_inequalities(self):
        return self.lin


def _equality_qp(q, c0, e, b, lb) -> SmallProblem:
    """``min 1/2 x^T q x + c0^T x s.t. e x = b, x >= lb`` as a :class:`SmallProblem`."""
    n = c0.size
    return SmallProblem(
        n,
        lambda x: 0.5 * x @ q @ x + c0 @ x,
        lambda x: q @ x + c0,
        lambda x: q,
        lambda x: e @ x - b,
        lambda x: e,
        lambda x, lam: np.zeros((n, n)),
        lb=lb,
    )


def _kkt_residual(prob: SmallProblem, res) -> float:
    """Stationarity of the Lagrangian from the returned multipliers, independently."""
    grad = prob.gradient(res.x) + prob.jacobian(res.x).T @ res.multipliers_eq
    grad = grad + res.multipliers_bounds
    if prob.lin is not None:
        grad = grad + prob.lin[0].T @ res.multipliers_ineq
    return float(np.max(np.abs(grad)))


def test_convex_qp_with_bounds_matches_its_kkt_solution() -> None:
    rng = np.random.default_rng(0)
    n = 6
    a = rng.normal(size=(n, n))
    q = a @ a.T + np.eye(n)
    c0 = rng.normal(size=n)
    e = rng.normal(size=(2, n))
    b = e @ rng.uniform(-0.2, 0.5, size=n)  # feasible within the bounds by construction
    lb = np.full(n, -0.3)
    prob = _equality_qp(q, c0, e, b, lb)
    res = solve_sqp(prob, np.zeros(n))
    assert res.status == "converged"
    assert res.iterations <= 3  # a QP: one step, plus at most a polishing step
    ref = minimize(
        prob.objective,
        np.zeros(n),
        jac=prob.gradient,
        bounds=[(-0.3, None)] * n,
        constraints=[{"type": "eq", "fun": prob.constraints, "jac": lambda x: e}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    np.testing.assert_allclose(res.x, ref.x, atol=1e-6)
    assert np.any(res.x < -0.3 + 1e-9), "the test should have an active bound"
    assert _kkt_residual(prob, res) < 1e-8
    # bound multipliers: nonpositive at active lower bounds, zero where inactive
    inactive = res.x > -0.3 + 1e-6
    assert np.all(res.multipliers_bounds[inactive] == pytest.approx(0.0, abs=1e-8))
    assert np.all(res.multipliers_bounds[~inactive] <= 1e-10)


def _rosenbrock_on_circle() -> SmallProblem:
    def f(x):
        return (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2

    def g(x):
        return np.array(
            [-2 * (1 - x[0]) - 400 * x[0] * (x[1] - x[0] ** 2), 200 * (x[1] - x[0] ** 2)]
        )

    def hf(x):
        return np.array([[2 - 400 * x[1] + 1200 * x[0] ** 2, -400 * x[0]], [-400 * x[0], 200.0]])

    return SmallProblem(
        2,
        f,
        g,
        hf,
        lambda x: np.array([x[0] ** 2 + x[1] ** 2 - 1.5]),
        lambda x: np.array([[2 * x[0], 2 * x[1]]]),
        lambda x, lam: 2 * lam[0] * np.eye(2),
    )


# three local minima on the circle x^2 + y^2 = 1.5 (found by a 1-D search in the angle)
LOCAL_MINIMA = {(0.9, 0.7): 0.907234, (-1.2, 1.0): -0.904873, (2.0, -2.0): 0.006852}


def _local_min_on_circle(x0: tuple[float, float]) -> np.ndarray:
    prob = _rosenbrock_on_circle()
    r = np.sqrt(1.5)
    res = minimize(
        lambda a: prob.objective(r * np.array([np.cos(a[0]), np.sin(a[0])])),
        [np.arctan2(x0[1], x0[0])],
        method="BFGS",
        options={"gtol": 1e-12},
    )
    return r * np.array([np.cos(res.x[0]), np.sin(res.x[0])])


@pytest.mark.parametrize("x0", sorted(LOCAL_MINIMA))
def test_rosenbrock_with_an_equality_converges_to_the_local_minimum(x0) -> None:
    prob = _rosenbrock_on_circle()
    records: list[dict[str, float]] = []
    res = solve_sqp(prob, np.array(x0, dtype=float), callback=records.append)
    assert res.status == "converged", res.message
    ref = _local_min_on_circle(x0)
    assert ref[0] == pytest.approx(LOCAL_MINIMA[x0], abs=1e-6)
    np.testing.assert_allclose(res.x, ref, atol=1e-7)
    assert abs(prob.constraints(res.x)[0]) <= 1e-10
    assert _kkt_residual(prob, res) <= 1e-8
    # the log reaches the callback, one record per iteration with the documented fields
    assert len(records) == res.iterations == len(res.history)
    assert {"iteration", "objective", "violation", "stationarity", "step", "qp_time"} <= set(
        records[-1]
    )


def test_degenerate_start_with_negative_curvature_is_escaped() -> None:
    """At (0, 0.5) the Lagrangian Hessian is indefinite: the inertia correction acts."""
    res = solve_sqp(_rosenbrock_on_circle(), np.array([0.0, 0.5]))
    assert res.status == "converged", res.message
    assert max(rec["delta"] for rec in res.history) > 0.0
    assert _kkt_residual(_rosenbrock_on_circle(), res) <= 1e-8


def test_infeasible_equality_is_reported_infeasible() -> None:
    """``x1^2 + x2^2 + 1 = 0`` has no real solution; ``||c||`` is stationary at 0."""
    prob = SmallProblem(
        2,
        lambda x: x @ x,
        lambda x: 2 * x,
        lambda x: 2 * np.eye(2),
        lambda x: np.array([x @ x + 1.0]),
        lambda x: (2 * x)[None, :],
        lambda x, lam: 2 * lam[0] * np.eye(2),
    )
    res = solve_sqp(prob, np.array([0.5, -0.3]))
    assert res.status == "infeasible", res.message
    # the returned point is the minimizer of the violation, x = 0 with c = 1
    assert res.violation == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(res.x, 0.0, atol=1e-3)


def test_linear_equality_incompatible_with_bounds_is_infeasible() -> None:
    prob = SmallProblem(
        2,
        lambda x: x @ x,
        lambda x: 2 * x,
        lambda x: 2 * np.eye(2),
        lambda x: np.array([x[0] + x[1] - 3.0]),
        lambda x: np.array([[1.0, 1.0]]),
        lambda x, lam: np.zeros((2, 2)),
        lb=[0.0, 0.0],
        ub=[1.0, 1.0],
    )
    res = solve_sqp(prob, np.array([0.5, 0.5]))
    assert res.status == "infeasible", res.message
    assert res.violation == pytest.approx(1.0, abs=1e-6)


def test_general_linear_inequalities_are_respected() -> None:
    """min (x-2)^2 + (y-2)^2 s.t. x - y = 0, x + y <= 2  ->  (1, 1)."""
    lin = (sp.csc_matrix([[1.0, 1.0]]), np.array([-np.inf]), np.array([2.0]))
    prob = SmallProblem(
        2,
        lambda x: np.sum((x - 2) ** 2),
        lambda x: 2 * (x - 2),
        lambda x: 2 * np.eye(2),
        lambda x: np.array([x[0] - x[1]]),
        lambda x: np.array([[1.0, -1.0]]),
        lambda x, lam: np.zeros((2, 2)),
        lin=lin,
    )
    res = solve_sqp(prob, np.array([0.0, 3.0]))
    assert res.status == "converged"
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-9)
    assert res.multipliers_ineq[0] == pytest.approx(2.0, abs=1e-8)  # upper bound active: z > 0


def test_numerical_failure_returns_a_status_instead_of_raising() -> None:
    prob = _rosenbrock_on_circle()
    prob.f = lambda x: np.nan  # type: ignore[method-assign]
    res = solve_sqp(prob, np.array([0.5, 0.5]))
    assert res.status != "converged"
    assert res.x.shape == (2,)


def test_max_iterations_status_and_best_iterate() -> None:
    prob = _rosenbrock_on_circle()
    res = solve_sqp(prob, np.array([-1.2, 1.0]), options=SQPOptions(max_iterations=2))
    assert res.status == "max_iterations"
    assert res.iterations == 2
    assert np.all(np.isfinite(res.x))


class HangingChain:
    """A chain of ``k`` links of length ``ell`` between (0, 0) and (span, 0): minimize the
    potential energy ``sum_i y_i`` plus springs ``(kappa/2) |p_i|^2`` tying each node to
    the origin (so the first QP, at zero multipliers, is convex) under
    ``|p_{i+1} - p_i|^2 = ell^2``. The Lagrangian Hessian is banded (each link couples two
    consecutive nodes), the case the lifted QP formulation exists for."""

    def __init__(self, k: int = 30, ell: float = 0.05, span: float = 1.0) -> None:
        self.k, self.ell, self.span, self.kappa = k, ell, span, 0.1
        self.lin = None  # no general linear inequalities
        self.n_variables = 2 * (k - 1)
        self.n_equalities = k

    def _nodes(self, x):
        p = np.zeros((self.k + 1, 2))
        p[1:-1] = np.asarray(x).reshape(-1, 2)
        p[-1] = (self.span, 0.0)
        return p

    def objective(self, x):
        xa = np.asarray(x)
        return float(np.sum(xa[1::2]) + 0.5 * self.kappa * xa @ xa)

    def gradient(self, x):
        g = self.kappa * np.asarray(x, dtype=float)
        g[1::2] += 1.0
        return g

    def constraints(self, x):
        d = np.diff(self._nodes(x), axis=0)
        return np.sum(d * d, axis=1) - self.ell**2

    def jacobian(self, x):
        d = np.diff(self._nodes(x), axis=0)  # link j joins node j and j+1
        rows, cols, vals = [], [], []
        for j in range(self.k):
            for node, sign in ((j, -1.0), (j + 1, 1.0)):
                if 1 <= node <= self.k - 1:
                    for c in range(2):
                        rows.append(j)
                        cols.append(2 * (node - 1) + c)
                        vals.append(2.0 * sign * d[j, c])
        return sp.csc_matrix((vals, (rows, cols)), shape=(self.k, self.n_variables))

    def lagrangian_hessian(self, x, lam):
        h = sp.lil_matrix((self.n_variables, self.n_variables))
        for j in range(self.k):
            idx = [(node, c) for node in (j, j + 1) if 1 <= node <= self.k - 1 for c in range(2)]
            for a_node, a_c in idx:
                for b_node, b_c in idx:
                    if a_c == b_c:
                        s = 1.0 if a_node == b_node else -1.0
                        h[2 * (a_node - 1) + a_c, 2 * (b_node - 1) + b_c] += 2.0 * lam[j] * s
        h.setdiag(h.diagonal() + self.kappa)  # the whole diagonal stored
        return h.tocsc()

    def bounds(self):
        return np.full(self.n_variables, -np.inf), np.full(self.n_variables, np.inf)

    def guess(self):
        s = np.linspace(0.0, 1.0, self.k + 1)[1:-1]
        return np.column_stack([self.span * s, -0.4 * np.sin(np.pi * s)]).ravel()


@pytest.mark.parametrize(
    "options",
    [SQPOptions(dense_below=0, qp_lift_hessian=True), SQPOptions(dense_below=10_000)],
    ids=["sparse-lifted", "dense"],
)
def test_banded_problem_on_the_lifted_sparse_qp_and_on_dense_proxqp(options) -> None:
    """The lifted QP (diagonal Hessian, auxiliary variables, sparse ProxQP) and dense
    ProxQP on the original QP reach the same KKT point, SLSQP's; the multipliers returned
    through the lifting are those of the original constraints (KKT re-check)."""
    prob = HangingChain()
    res = solve_sqp(prob, prob.guess(), options=options)
    assert res.status == "converged", res.message
    assert np.max(np.abs(prob.constraints(res.x))) <= 1e-10
    assert _kkt_residual(prob, res) <= 1e-8
    ref = minimize(
        prob.objective,
        prob.guess(),
        jac=prob.gradient,
        constraints=[
            {"type": "eq", "fun": prob.constraints, "jac": lambda x: prob.jacobian(x).toarray()}
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    np.testing.assert_allclose(res.x, ref.x, atol=1e-6)
    # the chain hangs below the supports
    assert np.all(res.x[1::2] < 0.0)


def test_inexact_qp_tolerance_tightens_and_reaches_the_same_point() -> None:
    """The inexact SQP solves early QPs loosely (tolerance tied to the KKT error) and the
    last ones at qp_eps_abs; it ends at the exact SQP's point, tested on the NLP's own
    residuals."""
    prob = HangingChain()
    opts = SQPOptions(dense_below=0)
    inexact = solve_sqp(prob, prob.guess(), options=opts)
    exact = solve_sqp(prob, prob.guess(), options=SQPOptions(dense_below=0, qp_inexact=False))
    assert inexact.status == exact.status == "converged"
    np.testing.assert_allclose(inexact.x, exact.x, atol=1e-9)
    assert inexact.objective == pytest.approx(exact.objective, rel=1e-12)
    eps = [rec["qp_tolerance"] for rec in inexact.history]
    assert eps[0] == pytest.approx(opts.qp_eps_max)
    assert eps[-1] == pytest.approx(opts.qp_eps_abs)
    assert all(b <= a for a, b in zip(eps, eps[1:], strict=False))
    assert all(rec["qp_tolerance"] == opts.qp_eps_abs for rec in exact.history)
    assert _kkt_residual(prob, inexact) <= 1e-8


def _nonconvex_on_a_line() -> tuple[np.ndarray, SmallProblem]:
    """``min -x0^2 + x1^2 s.t. x1 = 0.1 x0, |x| <= 1``: its Hessian ``W`` and the problem."""
    w = np.diag([-2.0, 2.0])
    prob = SmallProblem(
        2,
        lambda x: -(x[0] ** 2) + x[1] ** 2,
        lambda x: np.array([-2.0 * x[0], 2.0 * x[1]]),
        lambda x: w,
        lambda x: np.array([x[1] - 0.1 * x[0]]),
        lambda x: np.array([[-0.1, 1.0]]),
        lambda x, lam: np.zeros((2, 2)),
        lb=[-1.0, -1.0],
        ub=[1.0, 1.0],
    )
    return w, prob


def test_curvature_test_uses_the_regularized_hessian() -> None:
    """min -x0^2 + x1^2 s.t. x1 = 0.1 x0, |x| <= 1: the reduced Hessian along the
    constraint is -0.99 (nonconvex), the minimizers are the bound points +-(1, 0.1). Every
    step to a bound has ``d^T W d < 0``: a curvature test on the unregularized ``W`` (what
    the SQP did before) rejects it for every ``delta``; the test on ``W + delta I``
    accepts it once ``delta`` exceeds 1."""
    w, prob = _nonconvex_on_a_line()
    x0 = np.array([0.3, 0.03])
    records: list[dict[str, float]] = []
    res = solve_sqp(prob, x0, callback=records.append)
    assert res.status == "converged", res.message
    np.testing.assert_allclose(res.x, [1.0, 0.1], atol=1e-10)
    # x0 satisfies the linear constraint, so every step is along v = (1, 0.1), where the
    # unregularized curvature is negative: each accepted step would fail the old test
    v = np.array([1.0, 0.1])
    assert v @ w @ v < 0.0
    moving = [r for r in records if r["step"] > 1e-6]
    assert moving and all(r["delta"] > 1.0 for r in moving)  # W + delta I is convex
    assert _kkt_residual(prob, res) <= 1e-8


def test_a_start_at_the_optimum_is_recognized_with_the_qp_multipliers() -> None:
    # min x0^2 + x1^2 s.t. x0 + x1 = 1, x1 <= 0.4: the optimum (0.6, 0.4) has the equality
    # multiplier -1.2 and the bound's 0.4 (2 x - lam = 0 per coordinate, by hand); started
    # there with zero multipliers, the first QP's multipliers certify it without a step
    prob = SmallProblem(
        2,
        lambda x: x @ x,
        lambda x: 2.0 * x,
        lambda x: 2.0 * np.eye(2),
        lambda x: np.array([x[0] + x[1] - 1.0]),
        lambda x: np.array([[1.0, 1.0]]),
        lambda x, lam: np.zeros((2, 2)),
        ub=[np.inf, 0.4],
    )
    res = solve_sqp(prob, np.array([0.6, 0.4]), options=SQPOptions(tol_stationarity=1e-9))
    assert res.status == "converged"
    assert res.iterations == 0
    np.testing.assert_allclose(res.x, [0.6, 0.4], atol=1e-14)
    np.testing.assert_allclose(res.multipliers_eq, [-1.2], atol=1e-8)
    np.testing.assert_allclose(res.multipliers_bounds, [0.0, 0.4], atol=1e-8)
    assert _kkt_residual(prob, res) <= 1e-8


def _qp_with_active_bounds() -> tuple[SmallProblem, np.ndarray, np.ndarray, np.ndarray]:
    """A strictly convex QP ``min 1/2 x^T Q x + c^T x s.t. E x = b, x >= 0`` built around a
    chosen KKT point: ``x*`` with two components on their bound, ``lam*`` and bound
    multipliers ``z* = (1, 2, 0, ...)``; ``c = z* - Q x* - E^T lam*`` and ``b = E x*`` make
    ``Q x* + c + E^T lam* - z* = 0`` hold, with strict complementarity, so ``x*`` is the
    unique minimizer. Returns ``(problem, x*, lam*, -z*)`` (the SQP's sign: negative on an
    active lower bound)."""
    rng = np.random.default_rng(3)
    n = 8
    a = rng.normal(size=(n, n))
    q = a @ a.T + np.eye(n)
    e = rng.normal(size=(2, n))
    x_star = np.concatenate([[0.0, 0.0], rng.uniform(0.5, 1.5, size=n - 2)])
    lam_star = rng.normal(size=2)
    z_star = np.concatenate([[1.0, 2.0], np.zeros(n - 2)])
    c0 = z_star - q @ x_star - e.T @ lam_star
    b = e @ x_star
    prob = _equality_qp(q, c0, e, b, np.zeros(n))
    return prob, x_star, lam_star, -z_star


@pytest.mark.parametrize("dense_below", [0, 60])
def test_a_qp_stopped_by_its_budget_is_resumed_not_regularized(dense_below: int) -> None:
    """ProxQP limited to 2 iterations per call: a convex QP that is merely unfinished is
    continued (``qp_resumes``) at the same ``delta`` and the SQP reaches the KKT point of
    the linear solve; without resumes every QP ends on its budget and the SQP never
    converges (so the first half of the test can fail)."""
    prob, x_ref, lam_ref, z_ref = _qp_with_active_bounds()
    base = SQPOptions(
        dense_below=dense_below,
        qp_lift_hessian=False,
        qp_max_iter=2,
        qp_retries=3,
        qp_probe_iter=1000,
        qp_step_check=0.5,
        max_iterations=30,
    )
    x0 = np.ones(8)
    res = solve_sqp(prob, x0, options=replace(base, qp_resumes=20))
    assert res.converged
    np.testing.assert_allclose(res.x, x_ref, atol=1e-8)
    np.testing.assert_allclose(res.multipliers_eq, lam_ref, atol=1e-7)
    np.testing.assert_allclose(res.multipliers_bounds, z_ref, atol=1e-7)
    assert max(h["delta"] for h in res.history) <= 1e-6  # never raised beyond delta_min x 10^2
    assert not solve_sqp(prob, x0, options=base).converged


def test_restoration_goes_below_the_tolerance_from_the_round_off_floor() -> None:
    """``c(x) = 0.05 (x0 + x1^2 - 1)`` from a point with ``c = 5e-10`` (5x tol_violation),
    where ``||J^T c|| = 3e-11`` is below ProxQP's absolute tolerance 1e-10: the restoration
    QPs are posed in units of ``||c||``, so Newton's step is not the ``d = 0`` that meets that
    tolerance, and one step reaches ``||c|| <= 1e-10`` (by hand: the Newton step of a
    function linear in x0 zeroes it up to the x1^2 term, ~1e-19)."""
    s = 0.05
    prob = SmallProblem(
        2,
        lambda x: x[0] ** 2 + x[1] ** 2,
        lambda x: 2.0 * x,
        lambda x: 2.0 * np.eye(2),
        lambda x: np.array([s * (x[0] + x[1] ** 2 - 1.0)]),
        lambda x: np.array([[s, 2.0 * s * x[1]]]),
        lambda x, lam: np.diag([0.0, 2.0 * s * lam[0]]),
    )
    x1 = 0.5
    x = np.array([1.0 - x1**2 + 5e-10 / s, x1])
    opts = SQPOptions()
    ev = _Evaluator(prob, None, np.zeros(0), np.zeros(0))
    pt = ev.point(x)
    ev.derivatives(pt)
    assert 1e-10 < abs(pt["c"][0]) < 1e-9
    assert np.max(np.abs(pt["J"].T @ pt["c"])) < 1e-10
    state, new, message, _ = _restoration(prob, ev, pt, None, np.zeros(0), np.zeros(0), opts, True)
    assert state == "feasible", message
    assert abs(prob.constraints(new["x"])[0]) <= opts.tol_violation
    np.testing.assert_allclose(new["x"], x, atol=1e-8)  # a step of the size of c / J


def test_gait_qp_budget_ends_nonconvex_qps_and_raises_delta_until_convex() -> None:
    """The periodic gait's SQP settings (sparse ProxQP, at most ``qp_max_iter`` outer and
    ``max_iter_in`` inner iterations per QP) on ``min -x0^2 + x1^2 s.t. x1 = 0.1 x0,
    |x| <= 1``: the reduced Hessian along the constraint, ``Z^T W Z``, is negative (an
    eigenvalue computation), so each QP is nonconvex until ``delta > -lambda_min``. ProxQP
    must give up on those within its budget and the SQP must raise ``delta`` past that
    eigenvalue for every step it takes, then reach the bound point (1, 0.1). (Without the
    options' convex-QP measures, which would choose ``delta`` before the QP:
    ``tests/test_sqp_convex_qp.py``.)"""
    w, prob = _nonconvex_on_a_line()
    z = np.array([1.0, 0.1]) / np.hypot(1.0, 0.1)  # null space of the Jacobian row
    lam_min = float(np.linalg.eigvalsh(np.atleast_2d(z @ w @ z))[0])
    assert lam_min < 0.0
    opts = replace(GAIT_SQP_OPTIONS, qp_bound_curvature=0.0, qp_inertia=False)
    inner = dict(opts.qp_settings)["max_iter_in"]
    records: list[dict[str, float]] = []
    res = solve_sqp(prob, np.array([0.3, 0.03]), options=opts, callback=records.append)
    assert res.status == "converged", res.message
    np.testing.assert_allclose(res.x, [1.0, 0.1], atol=1e-6)
    moving = [r for r in records if r["step"] > 1e-6]
    assert moving and all(r["delta"] > -lam_min for r in moving)
    assert all(r["qp_iterations"] <= opts.qp_max_iter * inner for r in records)


def test_cpu_time_budget_stops_with_the_best_iterate() -> None:
    """``max_cpu_seconds = 0``: no iteration runs; the status says the budget ended the
    solve and the start (clipped into the bounds) is the best iterate."""
    _, prob = _nonconvex_on_a_line()
    x0 = np.array([0.3, 0.03])
    res = solve_sqp(prob, x0, options=SQPOptions(max_cpu_seconds=0.0))
    assert res.status == "max_iterations"
    assert res.iterations == 0
    assert "CPU-time limit" in res.message
    np.testing.assert_array_equal(res.x, x0)

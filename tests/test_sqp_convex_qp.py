"""Convex QP subproblems for ProxQP: the inertia test and the curvature on active bounds.

References: the eigenvalues of the reduced Hessian ``Z^T H Z`` on the null space ``Z`` of
the constraint rows (dense linear algebra), and a QP whose minimizer is known in closed form.
"""

from __future__ import annotations

import numpy as np
import proxsuite
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from compass_dmoc.design import GAIT_SQP_OPTIONS
from compass_dmoc.solvers import SQPOptions, solve_sqp
from compass_dmoc.solvers.sqp.convexity import (
    _bound_curvature,
    _inertia_delta,
    _negative_curvature_count,
    _shifted,
)


def _indefinite_problem(seed: int, n: int = 12, m: int = 5) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """A symmetric indefinite ``H`` (stored diagonal) and a full-rank ``J`` (m x n)."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    h = 0.5 * (a + a.T)
    jac = rng.standard_normal((m, n))
    return sp.csc_matrix(h), sp.csc_matrix(jac)


def _reduced_eigenvalues(h: sp.csc_matrix, jac: sp.csc_matrix) -> np.ndarray:
    z = sla.null_space(jac.toarray())
    return np.linalg.eigvalsh(z.T @ h.toarray() @ z)


@pytest.mark.parametrize("seed", range(6))
def test_negative_curvature_count_is_that_of_the_reduced_hessian(seed: int) -> None:
    """Sylvester's law on ``[[H, J^T], [J, -eps I]]``: its negative eigenvalues beyond ``m``
    are those of ``Z^T H Z`` (for ``eps`` small against the reduced Hessian's gap)."""
    h, jac = _indefinite_problem(seed)
    count = _negative_curvature_count(h, jac)
    expected = int(np.count_nonzero(_reduced_eigenvalues(h, jac) < 0.0))
    assert count == expected


@pytest.mark.parametrize("seed", range(4))
def test_inertia_delta_is_the_first_of_its_sequence_that_convexifies(seed: int) -> None:
    """The returned ``delta`` makes ``Z^T (H + delta I) Z`` positive definite (dense
    eigenvalues), and the previous member of the sequence ``delta_raise^k delta_min`` does
    not."""
    h, jac = _indefinite_problem(seed)
    opts = SQPOptions(delta_min=1e-4, delta_raise=4.0)
    lam_min = float(_reduced_eigenvalues(h, jac)[0])
    assert lam_min < 0.0
    delta = _inertia_delta(h, jac, 0.0, opts)
    assert float(_reduced_eigenvalues(_shifted(h, delta), jac)[0]) > 0.0
    assert delta > -lam_min
    assert delta / opts.delta_raise <= -lam_min


def test_a_convex_reduced_hessian_keeps_delta() -> None:
    """No raise where ``Z^T H Z`` is already positive definite."""
    h = sp.csc_matrix(np.diag([-1.0, 3.0, 2.0]))
    jac = sp.csc_matrix(np.array([[1.0, 0.0, 0.0]]))  # fixes the negative direction
    assert _inertia_delta(h, jac, 0.0, SQPOptions()) == 0.0
    assert _inertia_delta(h, jac, 0.25, SQPOptions()) == 0.25


def test_curvature_on_a_bound_held_by_the_qp_keeps_its_minimizer() -> None:
    """The QP in the step ``d`` from a point on the upper bound of x0: ``min -d0^2 + d1^2 -
    2 d0 - 2 d1 s.t. d1 - 2 d0 = 1, -1 <= d0 <= 0``. Nonconvex in d0; on the row,
    ``f = -d0^2 + (1 + 2 d0)^2 - 2 d0 - 2 (1 + 2 d0) = 3 d0^2 - 2 d0 - 1`` on [-1, 0] is
    minimal at d0 = 0 (f(-1) = 4 > f(0) = -1): the bound holds, d = (0, 1). With the
    curvature of factor 10 on x0 (row 0 of W made diagonally dominant: -2 + 10 * 2) the QP
    is convex and ProxQP's minimizer is that closed form."""
    h = sp.csc_matrix(np.diag([-2.0, 2.0]))
    g = np.array([-2.0, -2.0])
    a = np.array([[-2.0, 1.0]])
    b = np.array([1.0])
    c = np.array([[1.0, 0.0]])
    lo, up = np.array([-1.0]), np.array([0.0])
    convex = _bound_curvature(h, np.array([0]), np.array([True]), 10.0)
    np.testing.assert_allclose(convex.toarray(), np.diag([18.0, 2.0]))
    assert np.all(np.linalg.eigvalsh(convex.toarray()) > 0.0)
    qp = proxsuite.proxqp.dense.QP(2, 1, 1)
    qp.settings.eps_abs = 1e-12
    qp.init(convex.toarray(), g, a, b, c, lo, up)
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.PROXQP_SOLVED
    np.testing.assert_allclose(qp.results.x, [0.0, 1.0], atol=1e-9)


@pytest.mark.parametrize("factor", [1.0, 2.0])
def test_bound_curvature_makes_the_active_rows_diagonally_dominant(factor: float) -> None:
    """Gershgorin: the rows of the predicted active variables get ``W_ii + rho_i >= factor
    sum_{j != i} |W_ij|`` (equality where ``W_ii`` was below that sum); the others and every
    off-diagonal entry are unchanged."""
    h, _ = _indefinite_problem(3)
    active = np.zeros(12, dtype=bool)
    active[[1, 4, 7]] = True
    out = _bound_curvature(h, np.arange(12), active, factor).toarray()
    ref = h.toarray()
    off = np.abs(ref).sum(axis=1) - np.abs(np.diag(ref))
    for i in range(12):
        if active[i]:
            expected = ref[i, i] + factor * max(0.0, off[i] - ref[i, i])
            assert out[i, i] == pytest.approx(expected)
            assert out[i, i] >= off[i] - 1e-12  # diagonally dominant (factor >= 1)
        else:
            assert out[i, i] == ref[i, i]
    np.testing.assert_array_equal(out - np.diag(np.diag(out)), ref - np.diag(np.diag(ref)))


def test_no_active_bound_leaves_the_hessian_unchanged() -> None:
    h = sp.csc_matrix(np.diag([1.0, 2.0]))
    assert _bound_curvature(h, np.arange(2), np.array([False, False]), 10.0) is h


class _NonconvexOnALine:
    """``min -x0^2 + x1^2 s.t. x1 = 0.1 x0, |x| <= 1``: reduced Hessian -0.99 along the row,
    minimizers at the bound points +-(1, 0.1)."""

    n_variables = 2
    n_equalities = 1

    def objective(self, x: np.ndarray) -> float:
        return float(-(x[0] ** 2) + x[1] ** 2)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return np.array([-2.0 * x[0], 2.0 * x[1]])

    def constraints(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[1] - 0.1 * x[0]])

    def jacobian(self, x: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix(np.array([[-0.1, 1.0]]))

    def lagrangian_hessian(self, x: np.ndarray, lam: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix(np.diag([-2.0, 2.0]))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return -np.ones(2), np.ones(2)


def test_gait_options_step_on_convex_qps_to_the_bound_minimizer() -> None:
    """With the gait's convex-QP measures every step from inside the box (no bound active
    at its start, so the face is the equality row alone) has ``delta`` above the reduced
    curvature 0.99, chosen by the inertia test before its QP; the SQP reaches (1, 0.1)."""
    records: list[dict[str, float]] = []
    res = solve_sqp(
        _NonconvexOnALine(), np.array([0.3, 0.03]), options=GAIT_SQP_OPTIONS,
        callback=records.append,
    )  # fmt: skip
    assert res.status == "converged", res.message
    np.testing.assert_allclose(res.x, [1.0, 0.1], atol=1e-6)
    first = records[0]
    assert first["step"] > 1e-6 and first["delta"] > 0.99

"""The QP layer of the SQP (:class:`compass_dmoc.solvers.sqp.qp._QP`): each route (banded KKT solve,
sparse ProxQP plain and lifted, dense ProxQP) against hand-computed KKT points and against
each other."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from compass_dmoc.solvers import SQPOptions
from compass_dmoc.solvers.sqp.lifting import _BandedKKT, _kkt_for
from compass_dmoc.solvers.sqp.qp import _QP, DIRECT_SOLVED

# ProxQP stops on primal and dual residuals alone; complementarity is tested only with its
# duality-gap check (without it the QP below ends 3.5e-6 off its KKT point, reported SOLVED)
GAP = (("check_duality_gap", True), ("eps_duality_gap_abs", 1e-10))
ROUTES = {
    "direct": (False, SQPOptions(qp_direct=True)),
    "sparse": (False, SQPOptions(qp_direct=False, qp_lift_hessian=False, qp_settings=GAP)),
    "lifted": (False, SQPOptions(qp_direct=False, qp_lift_hessian=True, qp_settings=GAP)),
    "dense": (True, SQPOptions(qp_direct=False, qp_settings=GAP)),
}


def _solve(route: str, h, g, a, b, c=None, lo=None, up=None):
    dense, opts = ROUTES[route]
    n, m = g.size, 0 if b is None else b.size
    m_in = 0 if lo is None else lo.size
    qp = _QP(n, m, m_in, dense, opts)
    warm = (np.zeros(n), np.zeros(m), np.zeros(m_in))
    return qp.solve(h, g, a, b, c, lo, up, warm)


def _banded_spd(n: int, seed: int) -> sp.csc_matrix:
    """A symmetric positive definite tridiagonal H (full storage, diagonal stored)."""
    rng = np.random.default_rng(seed)
    off = rng.uniform(-0.5, 0.5, n - 1)
    return sp.diags([off, 2.0 + rng.uniform(0, 1, n), off], [-1, 0, 1], format="csc")


@pytest.mark.parametrize("route", list(ROUTES))
def test_equality_qp_hand_computed(route: str) -> None:
    # min 1/2 |x|^2 s.t. x1 + x2 + x3 = 3: x = (1, 1, 1); H x + A^T y = 0 gives y = -1
    h = sp.identity(3, format="csc")
    a = sp.csc_matrix(np.ones((1, 3)))
    ok, status, x, y, _ = _solve(route, h, np.zeros(3), a, np.array([3.0]))
    assert ok
    assert (status == DIRECT_SOLVED) == (route == "direct")
    np.testing.assert_allclose(x, [1.0, 1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(y, [-1.0], atol=1e-9)


@pytest.mark.parametrize("route", ["sparse", "lifted", "dense"])
def test_qp_with_active_row_and_bound_hand_computed(route: str) -> None:
    # min 1/2 |x - p|^2, p = (3, 1, -1), s.t. x1 - x2 = 0, x1 + x2 <= 2, x3 >= 0.
    # KKT point: x = (1, 1, 0); x - p + A^T y + C^T z = 0 gives y = 1, z = (1, -1)
    # (ProxQP's convention: z > 0 on an active upper side, z < 0 on an active lower one)
    p = np.array([3.0, 1.0, -1.0])
    h = sp.identity(3, format="csc")
    a = sp.csc_matrix(np.array([[1.0, -1.0, 0.0]]))
    c = sp.csc_matrix(np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    lo, up = np.array([-np.inf, 0.0]), np.array([2.0, np.inf])
    ok, _, x, y, z = _solve(route, h, -p, a, np.zeros(1), c, lo, up)
    assert ok
    np.testing.assert_allclose(x, [1.0, 1.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(y, [1.0], atol=1e-8)
    np.testing.assert_allclose(z, [1.0, -1.0], atol=1e-8)


def _random_equality_qp(n: int, m: int, seed: int):
    rng = np.random.default_rng(seed)
    h = _banded_spd(n, seed)
    # banded rows, each coupling three neighbouring variables (like discrete dynamics)
    rows = np.repeat(np.arange(m), 3)
    cols = (np.arange(m)[:, None] * (n - 3) // max(m - 1, 1) + np.arange(3)).ravel()
    a = sp.csc_matrix((rng.uniform(0.5, 1.5, rows.size), (rows, cols)), shape=(m, n))
    return h, rng.normal(size=n), a, rng.normal(size=m)


def test_direct_route_matches_proxqp_and_dense_kkt() -> None:
    h, g, a, b = _random_equality_qp(40, 15, 3)
    ok, status, x, y, _ = _solve("direct", h, g, a, b)
    assert ok and status == DIRECT_SOLVED
    kkt = sp.bmat([[h, a.T], [a, None]]).toarray()
    ref = np.linalg.solve(kkt, np.concatenate([-g, b]))
    np.testing.assert_allclose(x, ref[:40], atol=1e-10)
    np.testing.assert_allclose(y, ref[40:], atol=1e-10)
    for route in ("sparse", "lifted", "dense"):
        ok_r, _, x_r, y_r, _ = _solve(route, h, g, a, b)
        assert ok_r
        np.testing.assert_allclose(x_r, x, atol=1e-7)
        np.testing.assert_allclose(y_r, y, atol=1e-7)


def test_direct_route_reads_the_upper_triangle_only() -> None:
    # ProxQP reads H's upper triangle; so must the KKT system (an upper-only H is the same QP)
    h, g, a, b = _random_equality_qp(12, 4, 5)
    full = _solve("direct", h, g, a, b)
    upper = sp.triu(h, format="csc")
    upper.sort_indices()
    half = _solve("direct", upper, g, a, b)
    np.testing.assert_allclose(half[2], full[2], atol=1e-12)
    np.testing.assert_allclose(half[3], full[3], atol=1e-12)


def test_singular_kkt_falls_back_to_proxqp() -> None:
    # a repeated row: A is rank-deficient, the KKT matrix singular; ProxQP's regularized
    # iteration still solves the (consistent) QP
    h, g, a, b = _random_equality_qp(10, 3, 7)
    a2 = sp.vstack([a, a[0]], format="csc")
    a2.sort_indices()
    b2 = np.concatenate([b, b[:1]])
    kkt = _BandedKKT(h, a2, 10)
    assert kkt.solve(h, g, a2, b2, 1e-10) is None
    ok, status, x, _, _ = _solve("direct", h, g, a2, b2)
    assert ok and status != DIRECT_SOLVED
    ok_ref, _, x_ref, _, _ = _solve("direct", h, g, a, b)
    np.testing.assert_allclose(x, x_ref, atol=1e-7)


def test_wide_band_is_left_to_proxqp() -> None:
    # one dense row couples every variable: the band is the whole matrix
    n = 400
    h = sp.identity(n, format="csc")
    a = sp.csc_matrix(np.ones((1, n)))
    assert _kkt_for(h, a, n) is None
    ok, status, x, _, _ = _solve("direct", h, np.zeros(n), a, np.array([1.0]))
    assert ok and status != DIRECT_SOLVED
    np.testing.assert_allclose(x, np.full(n, 1.0 / n), atol=1e-9)

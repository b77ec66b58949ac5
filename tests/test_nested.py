"""The nested (two-layer) formulation: exact derivatives of the inner optimal value, and its
optimum against the one-shot NLP's."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.hybrid_dmoc import GaitBounds, GaitSettings, solve_one_shot
from compass_dmoc.hybrid_dmoc.nested import OuterGaitProblem
from compass_dmoc.hybrid_dmoc.problem import PeriodicGaitProblem


@pytest.fixture(scope="module")
def full_optimum() -> tuple[PeriodicGaitProblem, np.ndarray]:
    settings = GaitSettings(actuation="full", intervals=8, bounds=GaitBounds(max_step_time=0.8))
    prob, z, rep = solve_one_shot(settings)
    assert rep.status == "converged", rep.message
    return prob, z


def test_envelope_gradient_and_value_hessian_match_finite_differences(
    full_optimum: tuple[PeriodicGaitProblem, np.ndarray],
) -> None:
    # J*(p) is the inner optimal value; its gradient (envelope theorem) and Hessian (inner
    # KKT sensitivity) against central differences of J* and of the gradient along random
    # directions of the boundary data, at boundary data off the optimum (there an inner
    # bound is weakly active: J* has a kink and the inner active set changes)
    prob, z = full_optimum
    outer = OuterGaitProblem(prob, z)
    rng = np.random.default_rng(3)
    p = outer.initial_point()[:9] + 3e-3 * rng.standard_normal(9)
    sol = outer.solve_inner(p)
    assert sol.report.status == "converged", sol.report.message
    inner = outer.inner
    inner.set_parameters(p)
    grad = inner.envelope_gradient(sol.x, sol.lam)
    hess = inner.value_hessian(sol.x, sol.lam)
    eps = 1e-5
    for _ in range(3):
        d = rng.standard_normal(9)
        d /= np.linalg.norm(d)
        plus = outer.solve_inner(p + eps * d, start=sol.x)
        minus = outer.solve_inner(p - eps * d, start=sol.x)
        assert plus.report.status == minus.report.status == "converged"
        fd_value = (plus.value - minus.value) / (2 * eps)
        assert grad @ d == pytest.approx(fd_value, rel=1e-6, abs=1e-9)
        inner.set_parameters(p + eps * d)
        g_plus = inner.envelope_gradient(plus.x, plus.lam)
        inner.set_parameters(p - eps * d)
        g_minus = inner.envelope_gradient(minus.x, minus.lam)
        fd_grad = (g_plus - g_minus) / (2 * eps)
        np.testing.assert_allclose(hess @ d, fd_grad, rtol=1e-3, atol=1e-3 * np.abs(fd_grad).max())

"""The nested (two-layer) formulation: exact derivatives of the inner optimal value, and its
optimum against the one-shot NLP's."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from compass_dmoc.design import solve_nested, solve_one_shot
from compass_dmoc.design.kkt import one_shot_kkt_residual
from compass_dmoc.design.nested import NESTED_OUTER_OPTIONS, OuterGaitProblem
from compass_dmoc.design.nlp import solve_nlp, total_violation
from compass_dmoc.design.seeds import controlled_symmetries_guess
from compass_dmoc.ocp import BoundaryFeasibilityProblem, GaitBounds, GaitSettings
from compass_dmoc.ocp.periodic_gait import PeriodicGaitProblem, crossing_node, resample_path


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


@pytest.fixture(scope="module")
def under_optimum() -> tuple[PeriodicGaitProblem, np.ndarray]:
    settings = GaitSettings(actuation="under", intervals=8, bounds=GaitBounds(max_step_time=0.8))
    prob, z, rep = solve_one_shot(settings)
    assert rep.status == "converged" and rep.method == "sqp", rep.message
    return prob, z


def test_one_shot_kkt_residual_vanishes_at_the_optimum_only(
    under_optimum: tuple[PeriodicGaitProblem, np.ndarray],
) -> None:
    # our SQP's own KKT test passed at z (another route to the same conditions); 1 ms off
    # in T with the inner path re-optimized the conditions fail by orders of magnitude
    prob, z = under_optimum
    assert one_shot_kkt_residual(prob, z) < 1e-8
    outer = OuterGaitProblem(prob, z)
    y = outer.initial_point()
    y[8] -= 1e-3
    sol = outer.solve_inner(y[:9])
    assert sol.report.status == "converged", sol.report.message
    zo = outer.full(y)
    zo[outer.inner.fcols] = sol.x
    assert total_violation(prob, zo) < 1e-8
    assert one_shot_kkt_residual(prob, zo) > 1e-5


def test_phase_1_finds_boundary_data_with_a_hip_only_path() -> None:
    # the controlled-symmetries step needs ankle torque: no hip-only DMOC path joins its
    # boundary data (the inner solve fails); phase 1 moves them to where one does, with the
    # outer rows (guard, reset, step length) holding
    settings = GaitSettings(actuation="under", intervals=8)
    guess = controlled_symmetries_guess(settings.params)
    core = PeriodicGaitProblem(settings, crossing_node=crossing_node(resample_path(guess, 8)))
    z0 = core.initial_guess(guess)
    seed = OuterGaitProblem(core, z0)
    assert seed.solve_inner(seed.initial_point()[:9]).report.status != "converged"
    z1, _, rep = solve_nlp(BoundaryFeasibilityProblem(core, z0), z0, method="sqp")
    assert rep.status == "converged", rep.message
    assert total_violation(core, z1) < 1e-8
    moved = OuterGaitProblem(core, z1)
    sol = moved.solve_inner(moved.initial_point()[:9])
    assert sol.report.status == "converged", sol.report.message
    assert np.isfinite(sol.value) and sol.value > 0.0


def test_nested_started_at_the_one_shot_optimum_stays_there() -> None:
    # the one-shot optimum, the independent reference, is a nested optimum; trust-constr's
    # interior-point optimum keeps the inner clearance rows off their bounds (no kink of
    # J*(p) there)
    settings = GaitSettings(actuation="full", intervals=10, bounds=GaitBounds(max_step_time=1.0))
    prob, z, rep = solve_one_shot(settings, method="trust-constr")
    assert rep.status == "converged", rep.message
    core, zn, nrep = solve_nested(prob.settings, prob.to_gait(z), hessian_init="identity")
    assert nrep.status == "converged", nrep.message
    assert core.objective(zn) == pytest.approx(prob.objective(z), rel=1e-6)
    np.testing.assert_allclose(
        core.unpack(zn)["end_velocity"], prob.unpack(z)["end_velocity"], atol=1e-5
    )
    assert core.unpack(zn)["step_time"] == pytest.approx(prob.unpack(z)["step_time"], abs=1e-6)


def test_nested_outer_budgets_end_with_the_best_feasible_iterate(
    full_optimum: tuple[PeriodicGaitProblem, np.ndarray],
) -> None:
    # a spent budget (CPU seconds, outer iterations) ends the solve with status
    # "max_iterations", says which in the message and returns a point of the one-shot
    # feasible set no better than the one-shot optimum (the independent reference)
    prob, z = full_optimum
    for kwargs, says in (
        ({"max_cpu_seconds": 1e-3}, "CPU budget"),
        ({"sqp_options": replace(NESTED_OUTER_OPTIONS, max_iterations=2)}, "2 iterations"),
    ):
        core, zn, rep = solve_nested(prob.settings, **kwargs)  # type: ignore[arg-type]
        assert rep.status == "max_iterations", rep.message
        assert says in rep.message
        assert total_violation(core, zn) < 1e-8
        assert core.objective(zn) >= prob.objective(z) * (1 - 1e-6)
    with pytest.raises(ValueError, match="max_cpu_seconds"):
        solve_nested(prob.settings, max_cpu_seconds=0.0)

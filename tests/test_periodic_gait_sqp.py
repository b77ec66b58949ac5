"""Our SQP (compass_dmoc.solvers.sqp) on the one-shot periodic-gait NLP: the default of solve_nlp,
agreement with SciPy's trust-constr, guard/reset at its solution, and the globalization
options it needs on a planted LP-like, badly scaled problem."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from compass_dmoc.conventions import LEG_SWAP
from compass_dmoc.design import (
    GAIT_SQP_OPTIONS,
    controlled_symmetries_guess,
    solve_nlp,
    variable_scales,
)
from compass_dmoc.hybrid import closed_form_impact_map
from compass_dmoc.ocp import GaitSettings, PeriodicGaitProblem, crossing_node, resample_path
from compass_dmoc.solvers import SQPOptions, solve_sqp

N_SMALL = 8


@pytest.fixture(scope="module")
def full_problem() -> tuple[PeriodicGaitProblem, np.ndarray]:
    # the solver comparison runs on the paper's interval-work cost: with the endpoint-power
    # cost, N = 8 has two nearby local optima (eta 0.00876 and 0.00822, measured) and the two
    # solvers pick different ones from this start (each is a fixed point of the other)
    settings = GaitSettings(actuation="full", intervals=N_SMALL, cost_quadrature="interval-work")
    guess = controlled_symmetries_guess(settings.params)
    prob = PeriodicGaitProblem(settings, crossing_node=crossing_node(resample_path(guess, N_SMALL)))
    return prob, prob.initial_guess(guess)


@pytest.fixture(scope="module")
def both_solutions(full_problem):  # type: ignore[no-untyped-def]
    prob, z0 = full_problem
    return solve_nlp(prob, z0), solve_nlp(prob, z0, method="trust-constr")


def test_sqp_is_the_default_and_agrees_with_trust_constr(full_problem, both_solutions) -> None:  # type: ignore[no-untyped-def]
    prob, _ = full_problem
    (z_s, lam_s, rep_s), (z_t, _, rep_t) = both_solutions
    assert rep_s.method == "sqp" and rep_t.method == "trust-constr"
    assert rep_s.status == "converged", rep_s.message
    assert rep_t.status == "converged", rep_t.message
    eta_s, eta_t = prob.objective(z_s), prob.objective(z_t)
    # same local optimum: eta to 1e-6 relative (trust-constr's own accuracy is ~3e-7 here),
    # step time on its upper bound, step length within 1e-6 m
    assert abs(eta_s - eta_t) / eta_t <= 1e-6
    assert prob.unpack(z_s)["step_time"] == pytest.approx(1.0, abs=1e-9)
    assert prob.unpack(z_s)["step_length"] == pytest.approx(
        prob.unpack(z_t)["step_length"], abs=1e-6
    )
    # the SQP's KKT test: stationarity of the scaled Lagrangian and violation, re-checked
    assert rep_s.violation <= 1e-10 and rep_s.stationarity <= 1e-8
    assert lam_s.shape == (prob.n_equalities,) and np.all(np.isfinite(lam_s))
    assert rep_s.iterations < rep_t.iterations


def test_guard_and_reset_hold_at_the_sqp_solution(full_problem, both_solutions) -> None:  # type: ignore[no-untyped-def]
    prob, _ = full_problem
    z, _, _ = both_solutions[0]
    v = prob.unpack(z)
    q, p = v["q"], prob.params
    # re-checked from the returned point, not from the solver's report
    assert abs(q[-1, 0] + q[-1, 1] + 2 * p.slope) <= 1e-8  # guard at the last node
    assert q[-1, 1] > q[-1, 0]  # swing foot ahead
    np.testing.assert_allclose(q[0], LEG_SWAP @ q[-1], atol=1e-8)  # reset of positions
    x_plus = closed_form_impact_map(p, np.concatenate([q[-1], v["end_velocity"]]))
    np.testing.assert_allclose(np.concatenate([q[0], v["start_velocity"]]), x_plus, atol=1e-8)
    c = prob.constraints(z)
    assert np.max(np.abs(c[prob.row_slices["dynamics"]])) <= 1e-8


def test_variable_scales_put_torques_in_units_of_the_limit(full_problem) -> None:  # type: ignore[no-untyped-def]
    prob, _ = full_problem
    s = variable_scales(prob)
    assert np.all(s[prob.slices["u"]] == 100.0)
    mask = np.ones(prob.n_variables, dtype=bool)
    mask[prob.slices["u"]] = False
    assert np.all(s[mask] == 1.0)


class _PlantedLP:
    r"""``min x1/s1 + x2/s2`` s.t. ``(x1/s1)^2 + (x2/s2)^2 = 2``, ``|x_i| <= 1e6``, with
    ``s = (1e3, 1e-2)``: optimum ``x = -(s1, s2)``. At ``lam = 0`` the Lagrangian Hessian is
    zero, so the first QP is an LP whose box is 1e6 wide and whose variables differ by 1e5
    in scale: feasible (``d = 0`` after a Newton step on the circle), but ProxQP cannot
    finish it at a tiny ``delta`` -- the default SQP's situation on the gait NLP."""

    n_variables = 2
    n_equalities = 1
    s = np.array([1e3, 1e-2])

    def objective(self, x: np.ndarray) -> float:
        return float(np.sum(x / self.s))

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return 1.0 / self.s

    def constraints(self, x: np.ndarray) -> np.ndarray:
        return np.array([float(np.sum((x / self.s) ** 2)) - 2.0])

    def jacobian(self, x: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((2.0 * x / self.s**2)[None, :])

    def lagrangian_hessian(self, x: np.ndarray, lam: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix(np.diag(2.0 * lam[0] / self.s**2))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(2, -1e6), np.full(2, 1e6)


def test_planted_badly_scaled_lp_like_problem_converges_with_the_gait_options() -> None:
    prob = _PlantedLP()
    x0 = np.array([0.5e3, 1.2e-2])
    plain = solve_sqp(prob, x0, options=SQPOptions(max_iterations=100))
    assert plain.status != "converged"  # what the periodic-gait NLP met (issue 4)
    res = solve_sqp(prob, x0, options=replace(GAIT_SQP_OPTIONS, dense_below=60))
    assert res.status == "converged", res.message
    np.testing.assert_allclose(res.x, -prob.s, rtol=1e-6)
    assert res.multipliers_eq[0] == pytest.approx(0.5, rel=1e-6)  # 1 + 2 lam x/s^2 = 0


def test_bad_method_is_a_clear_error(full_problem) -> None:  # type: ignore[no-untyped-def]
    prob, z0 = full_problem
    with pytest.raises(ValueError, match="method must be one of"):
        solve_nlp(prob, z0, method="ipopt")


def test_auto_finishes_with_trust_constr_when_the_sqp_stops_short(full_problem) -> None:  # type: ignore[no-untyped-def]
    # the SQP capped at 2 iterations cannot converge; "auto" must hand its iterate to
    # trust-constr, say so in the report, and reach the same optimum as the SQP alone
    prob, z0 = full_problem
    capped = replace(GAIT_SQP_OPTIONS, max_iterations=2)
    z_a, _, rep_a = solve_nlp(prob, z0, sqp_options=capped)
    z_s, _, rep_s = solve_nlp(prob, z0, method="sqp", sqp_options=capped)
    assert rep_s.status != "converged" and rep_s.method == "sqp"
    assert rep_a.status == "converged" and rep_a.method == "sqp+trust-constr"
    assert rep_a.message.startswith("SQP ") and rep_a.iterations > rep_s.iterations
    z_ref, _, _ = solve_nlp(prob, z0, method="sqp")
    assert prob.objective(z_a) == pytest.approx(prob.objective(z_ref), rel=1e-6)
    assert rep_a.violation <= 1e-8

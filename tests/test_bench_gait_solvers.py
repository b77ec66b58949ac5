"""The benchmark's CasADi gait NLP (bench/casadi_gait.py, built from the bodies' kinematics
with CasADi's AD) is our PeriodicGaitProblem: an independent route to every row, the
Jacobian and the Lagrangian Hessian; and IPOPT through our callbacks sees the scaled NLP
that solve_nlp gives our SQP."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("casadi")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from casadi_gait import EQUALITY_GROUPS, build_gait_nlp, compare_with  # noqa: E402
from ipopt_adapter import IpoptCallbacks  # noqa: E402

from compass_dmoc.design import OBJECTIVE_SCALE, controlled_symmetries_guess, variable_scales
from compass_dmoc.ocp import (
    GaitBounds,
    GaitSettings,
    PeriodicGaitProblem,
    crossing_node,
    resample_path,
)
from compass_dmoc.parameters import CompassParameters  # noqa: E402

N = 6


def _case(
    d_min: float = 0.35, scuff: float = 0.0, ankle: float | None = None, **settings_kw: Any
) -> tuple[PeriodicGaitProblem, np.ndarray]:
    bounds = GaitBounds(min_step_length=d_min, scuff_depth=scuff, ankle_torque_limit=ankle)
    settings = GaitSettings(intervals=N, bounds=bounds, **settings_kw)
    seed = controlled_symmetries_guess(settings.params)
    problem = PeriodicGaitProblem(settings, crossing_node(resample_path(seed, N)))
    return problem, problem.initial_guess(seed)


def _random_point(problem: PeriodicGaitProblem, z0: np.ndarray, seed: int) -> np.ndarray:
    """A generic point near the start: every variable moved (torques by ~N m), inside the
    bounds, so that no row, Jacobian or Hessian entry vanishes by accident."""
    rng = np.random.default_rng(seed)
    s = variable_scales(problem)
    lb, ub = problem.bounds()
    return np.clip(z0 + 0.1 * s * rng.standard_normal(z0.size), lb, ub)


CASES: dict[str, dict[str, Any]] = {
    "full": {},
    "under": {"actuation": "under", "d_min": 0.5},
    "full-scuff-ankle-limit": {"scuff": 0.01, "ankle": 5.0},
    "under-interval-work": {"actuation": "under", "cost_quadrature": "interval-work"},
    "full-per-actuator": {"work_per_actuator": True},
    "rod-legs-on-a-slope": {
        "params": CompassParameters(leg_com=0.4, leg_inertia=0.2, slope=0.05, mass_hip=8.0)
    },
}


@pytest.mark.parametrize("name", list(CASES))
def test_casadi_gait_nlp_equals_ours_at_random_points(name: str) -> None:
    problem, z0 = _case(**CASES[name])
    nlp = build_gait_nlp(problem.settings, problem.crossing_node)
    points = [_random_point(problem, z0, k) for k in range(2)]
    diffs = compare_with(problem, nlp, points)
    # every row group, the linear rows and both derivative matrices were compared
    expected = {"eta", "jacobian", "hessian", "lower_bounds", "upper_bounds", *EQUALITY_GROUPS}
    assert expected <= set(diffs)
    assert {"linear_rows", "linear_lower", "linear_upper"} <= set(diffs)
    assert max(diffs.values()) <= 1e-10, diffs


def test_compare_with_sees_a_changed_row() -> None:
    """The comparison can fail: a CasADi NLP of another step-length floor differs in the
    bounds, one on another crossing node in the clearance half-planes."""
    problem, z0 = _case()
    other = build_gait_nlp(problem.settings.with_(bounds=GaitBounds(min_step_length=0.4)),
                           problem.crossing_node)  # fmt: skip
    assert compare_with(problem, other, [z0])["lower_bounds"] > 1e-3
    shifted = build_gait_nlp(problem.settings, problem.crossing_node + 1)
    assert compare_with(problem, shifted, [z0])["linear_lower"] > 0.5


def test_ipopt_callbacks_are_the_scaled_nlp_of_solve_nlp() -> None:
    """cyipopt's view: objective x OBJECTIVE_SCALE in y = z / s, rows then linear rows, the
    Jacobian and lower-triangle Hessian those of the CasADi NLP built on the same scaling."""
    import casadi as ca

    problem, z0 = _case(actuation="under")
    s = variable_scales(problem)
    cb = IpoptCallbacks(problem, z0, s, OBJECTIVE_SCALE)
    nlp = build_gait_nlp(problem.settings, problem.crossing_node, s, OBJECTIVE_SCALE)
    y = _random_point(problem, z0, 7) / s
    lam = np.random.default_rng(3).standard_normal(cb.n_rows)
    sigma = 0.6
    g = nlp.g
    f_g = ca.Function("fg", [nlp.y], [nlp.objective, ca.gradient(nlp.objective, nlp.y), g])
    lam_sym, sig_sym = ca.SX.sym("lam", g.numel()), ca.SX.sym("sigma")
    lag = sig_sym * nlp.objective + ca.dot(lam_sym, g)
    f_d = ca.Function("dd", [nlp.y, lam_sym, sig_sym],
                      [ca.jacobian(g, nlp.y), ca.hessian(lag, nlp.y)[0]])  # fmt: skip
    f, grad, gv = (np.asarray(v, dtype=float).squeeze() for v in f_g(y))
    jac, hess = (np.asarray(v, dtype=float) for v in f_d(y, lam, sigma))
    assert abs(cb.objective(y) - float(f)) <= 1e-12 * abs(float(f))
    np.testing.assert_allclose(cb.gradient(y), grad.ravel(), rtol=0, atol=1e-10)
    np.testing.assert_allclose(cb.constraints(y), gv.ravel(), rtol=0, atol=1e-10)
    r, c = cb.jacobianstructure()
    ours_j = np.zeros_like(jac)
    np.add.at(ours_j, (r, c), cb.jacobian(y))
    np.testing.assert_allclose(ours_j, jac, rtol=0, atol=1e-9 * max(1.0, np.abs(jac).max()))
    r, c = cb.hessianstructure()
    assert np.all(r >= c)
    ours_h = np.zeros_like(hess)
    np.add.at(ours_h, (r, c), cb.hessian(y, lam, sigma))
    np.testing.assert_allclose(ours_h, np.tril(hess), rtol=0,
                               atol=1e-9 * max(1.0, np.abs(hess).max()))  # fmt: skip
    lo, up = cb.row_bounds()
    assert lo.size == cb.n_rows == problem.n_equalities + nlp.lbg_in.size
    np.testing.assert_array_equal(np.clip(nlp.lbg_in, -1e20, 1e20), lo[problem.n_equalities :])
    np.testing.assert_array_equal(np.clip(nlp.ubg_in, -1e20, 1e20), up[problem.n_equalities :])


def test_call_with_timeout_returns_the_row_or_stops_the_child() -> None:
    """A solve in a child process: its row and times come back; one past its CPU limit is
    stopped (None, CPU = the limit); one that sleeps, by the wall limit (None, CPU unknown);
    an exception is re-raised. The spinning child gets a wall limit far above its CPU
    limit, so that its CPU limit stops it first however loaded the machine is."""

    from ipopt_adapter import call_with_timeout

    def spin() -> dict[str, Any]:
        while True:
            pass

    row, wall, cpu = call_with_timeout(lambda: {"x": 1, "solve_time_s": 0.25}, 30.0)
    assert row == {"x": 1} and wall == 0.25 and cpu >= 0.0
    row, _, cpu = call_with_timeout(spin, 1.0, wall_factor=600.0)
    assert row is None and cpu == 1.0
    row, _, cpu = call_with_timeout(lambda: {"x": time.sleep(30.0)}, 0.2, wall_factor=2.0)
    assert row is None and np.isnan(cpu)
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        call_with_timeout(lambda: {"x": 1 / 0}, 30.0)

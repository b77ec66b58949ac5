"""Foot clearance with a scuff allowance: ``H(q_k) >= -scuff_depth`` as nonlinear rows.

Why it exists: a rigid compass keeps ``H >= 0`` at every instant only by passing both legs
through the vertical together; with hip-only actuation that timing is costly and its cost
grows as the node-wise constraint tightens with N (no mesh convergence). A few mm of
scuff, the mid-stance scuff every compass-gait study ignores, restores a converged gait.
"""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.analysis.cost_of_transport import impact_loss_lower_bound
from compass_dmoc.design import solve_one_shot
from compass_dmoc.ocp import GaitBounds, GaitRequestError, GaitSettings, PeriodicGaitProblem

DEPTH = 0.01  # m


def _fd(fun, x, eps=1e-6):  # type: ignore[no-untyped-def]
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((np.asarray(fun(x + e)) - np.asarray(fun(x - e))) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("actuation", ["full", "under"])
def test_clearance_rows_derivatives_match_finite_differences(actuation: str) -> None:
    settings = GaitSettings(actuation=actuation, intervals=6, bounds=GaitBounds(scuff_depth=DEPTH))
    prob = PeriodicGaitProblem(settings, crossing_node=3)
    assert prob.row_slices["clearance"].stop - prob.row_slices["clearance"].start == 5
    assert prob.linear_inequalities() is not None  # torque limits stay linear
    rng = np.random.default_rng(4)
    z = prob.default_point() + 0.05 * rng.standard_normal(prob.n_variables)
    np.testing.assert_allclose(prob.jacobian(z).toarray(), _fd(prob.constraints, z), atol=1e-6)
    lam = rng.standard_normal(prob.n_equalities)
    hess = prob.lagrangian_hessian(z, lam).toarray()
    grad_l = lambda x: prob.gradient(x) + prob.jacobian(x).T @ lam  # noqa: E731
    np.testing.assert_allclose(hess, _fd(grad_l, z), atol=2e-5 * max(1.0, abs(hess).max()))
    lb, _ = prob.bounds()
    assert np.all(lb[prob.slices["clearance"]] == -DEPTH)


def test_zero_depth_keeps_the_exact_half_plane_form() -> None:
    prob = PeriodicGaitProblem(GaitSettings(intervals=6), crossing_node=3)
    assert prob.slices["clearance"].stop == prob.slices["clearance"].start
    lin = prob.linear_inequalities()
    assert lin is not None and lin[0].shape[0] == 6 * 2 + 2 * 5  # torques, then half-planes


@pytest.mark.parametrize("depth", [-0.001, 0.6, float("nan")])
def test_bad_scuff_depth_is_a_clear_error(depth: float) -> None:
    with pytest.raises(GaitRequestError, match="scuff_depth"):
        GaitSettings(bounds=GaitBounds(scuff_depth=depth)).check()


@pytest.mark.parametrize("quadrature", ["endpoint-power", "interval-work"])
def test_underactuated_gait_with_scuff_allowance_against_the_impact_loss_bound(
    quadrature: str,
) -> None:
    # hip only, d >= 0.37 m (the paper's case), N = 20, 1 cm scuff. The paper's interval-work
    # cost sits on the impact-loss bound (no negative work it can see); the endpoint-power
    # cost sees the braking hip torque near the heel strike (0.51 J of negative work,
    # measured) and pays for it (eta 0.0278 at N = 20, 0.0184 at N = 60). Both keep the foot
    # within the allowed depth.
    settings = GaitSettings(
        actuation="under",
        intervals=20,
        bounds=GaitBounds(min_step_length=0.37, scuff_depth=DEPTH),
        cost_quadrature=quadrature,
    )
    prob, z, report = solve_one_shot(settings)
    assert report.status == "converged", report
    v = prob.unpack(z)
    gait = prob.to_gait(z)
    eta = prob.objective(z)
    bound = impact_loss_lower_bound(gait.end_state, settings.params)
    if quadrature == "interval-work":
        assert float(np.sum(v["work_negative"])) < 1e-6  # J of negative work
        assert eta == pytest.approx(bound, rel=0.02)
        assert eta < 0.027  # the paper's underactuated optimum
    else:
        assert float(np.sum(v["work_negative"])) > 0.1  # J: braking near the heel strike
        assert bound * 1.5 < eta < 0.035
    height = np.cos(gait.q[1:-1, 0]) - np.cos(gait.q[1:-1, 1])
    assert height.min() >= -DEPTH - 1e-8
    assert gait.u.shape[1] == 1  # hip only

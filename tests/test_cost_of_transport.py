"""Specific cost of transport and its impact-loss lower bound."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.analysis.cost_of_transport import (
    cost_of_transport,
    endpoint_power_work,
    impact_loss_lower_bound,
    interval_work,
)
from compass_dmoc.conventions import input_map
from compass_dmoc.hybrid import closed_form_impact_map
from compass_dmoc.model import AnalyticCompassModel
from compass_dmoc.parameters import CompassParameters

PARAMS = CompassParameters()


def test_interval_work_is_the_midpoint_rule_on_interval_averages() -> None:
    q = np.array([[0.3, -0.3], [0.1, -0.1], [-0.2, 0.25]])
    u = np.array([[2.0, 1.0], [4.0, -3.0], [0.0, 5.0]])
    b = input_map("full")
    expected = [(q[k + 1] - q[k]) @ b @ (0.5 * (u[k] + u[k + 1])) for k in range(2)]
    np.testing.assert_allclose(interval_work(q, u, "full"), expected, rtol=0, atol=1e-15)


def test_eta_counts_negative_work_and_divides_by_weight_times_step() -> None:
    q = np.array([[0.3, -0.3], [0.1, -0.1], [-0.3, 0.3]])
    u = np.array([[0.0, 10.0], [0.0, -30.0], [0.0, 10.0]])
    e = interval_work(q, u, "full")
    assert np.all(e < 0)  # the hip brakes the swing leg: negative work, which costs too
    cot = cost_of_transport(q, u, "full", PARAMS)
    d = 2.0 * np.sin(0.3)
    assert cot.step_length == pytest.approx(d, abs=1e-15)
    assert cot.eta == pytest.approx(np.sum(np.abs(e)) / (PARAMS.weight * d), rel=1e-14)
    assert cot.positive_work - cot.negative_work == pytest.approx(np.sum(e), abs=1e-14)
    assert np.isnan(cot.lower_bound)


def test_impact_loss_bound_is_kinetic_energy_lost_over_weight_times_step() -> None:
    x = np.array([-0.2884, 0.2884, -1.6009, -1.9762])  # the paper's CS pre-impact state
    model = AnalyticCompassModel(PARAMS)
    xp = closed_form_impact_map(PARAMS, x)
    loss = model.kinetic_energy(x[:2], x[2:]) - model.kinetic_energy(xp[:2], xp[2:])
    assert loss > 0
    bound = impact_loss_lower_bound(x, PARAMS)
    assert bound == pytest.approx(loss / (PARAMS.weight * 2 * np.sin(0.2884)), rel=1e-12)
    # the controlled-symmetries step does positive work only: eta equals its bound
    # (docs/paper.rst, "Impact-loss bound")
    assert 0.06 < bound < 0.066


def test_bad_inputs_are_refused() -> None:
    q = np.array([[0.3, -0.3], [0.3, 0.3]])  # ends with the legs parallel: no heel strike
    with pytest.raises(ValueError, match="step length"):
        cost_of_transport(q, np.zeros((2, 2)), "full", PARAMS)
    with pytest.raises(ValueError, match="shape"):
        interval_work(q, np.zeros((2, 2)), "under")


def test_endpoint_power_sees_a_sign_change_the_interval_work_hides() -> None:
    # one interval, h = 0.5 s, hip torque 10 N m; the relative hip velocity goes from +1 to
    # -1 rad/s while the path returns to its start: interval work 0, power +10 W then -10 W
    q = np.array([[0.3, -0.3], [0.3, -0.3]])
    dq = np.array([[0.0, 1.0], [0.0, -1.0]])
    u = np.array([[10.0], [10.0]])
    assert interval_work(q, u, "under")[0] == 0.0
    halves = endpoint_power_work(dq, u, "under", 0.5)
    np.testing.assert_allclose(halves, [[2.5, -2.5]], rtol=0, atol=1e-15)  # (h/2) P, J
    q_end = np.array([[0.3, -0.3], [-0.3, 0.3]])
    cot = cost_of_transport(
        q_end, u, "under", PARAMS, quadrature="endpoint-power", dq=dq, step_time=0.5
    )
    assert cot.positive_work == pytest.approx(2.5) and cot.negative_work == pytest.approx(2.5)
    assert cot.eta == pytest.approx(5.0 / (PARAMS.weight * 2 * np.sin(0.3)), rel=1e-14)


def test_endpoint_power_is_the_trapezoid_of_the_power_on_a_smooth_step() -> None:
    # controlled-symmetries step, N = 200: power of one sign almost everywhere, so both
    # quadratures give the same eta to O(h^2)
    from compass_dmoc.gaits.registry import named_gait

    g = named_gait("controlled-symmetries", 200)
    a = cost_of_transport(g.q, g.u, g.actuation, g.params).eta
    b = cost_of_transport(
        g.q, g.u, g.actuation, g.params, quadrature="endpoint-power", dq=g.dq, step_time=g.step_time
    ).eta
    assert b == pytest.approx(a, rel=1e-3)


def test_endpoint_power_bad_inputs_are_refused() -> None:
    q = np.array([[0.3, -0.3], [-0.3, 0.3]])
    u = np.zeros((2, 2))
    with pytest.raises(ValueError, match="needs dq"):
        cost_of_transport(q, u, "full", PARAMS, quadrature="endpoint-power")
    with pytest.raises(ValueError, match="quadrature must be"):
        cost_of_transport(q, u, "full", PARAMS, quadrature="simpson")
    with pytest.raises(ValueError, match="step_time"):
        endpoint_power_work(np.zeros((2, 2)), u, "full", 0.0)
    with pytest.raises(ValueError, match="shape"):
        endpoint_power_work(np.zeros((3, 2)), u, "full", 1.0)


def test_per_actuator_shares_sum_to_the_power_and_see_motors_cancelling() -> None:
    # full actuation; node velocities (0.5, 1.0) rad/s: joint rates ankle 0.5, hip 0.5; the
    # ankle pushes (+4 N m) while the hip brakes (-4 N m): net power 0, each motor 2 W
    dq = np.array([[0.5, 1.0], [0.5, 1.0]])
    u = np.array([[4.0, -4.0], [4.0, -4.0]])
    share = endpoint_power_work(dq, u, "full", 1.0, per_actuator=True)
    assert share.shape == (1, 2, 2)
    np.testing.assert_allclose(share.sum(axis=2), endpoint_power_work(dq, u, "full", 1.0))
    np.testing.assert_allclose(share[0], [[1.0, -1.0], [1.0, -1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(endpoint_power_work(dq, u, "full", 1.0), 0.0, atol=1e-15)

"""Hybrid flow simulation: event location, quadratures, energy balance, resets, statuses.

Reference solutions are computed here independently: ``scipy.integrate.solve_ivp`` at
``rtol = 1e-13`` on ``forward_dynamics`` of the model, and ``brentq`` on its dense output.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from compass_dmoc.control.symmetries import ControlledSymmetries
from compass_dmoc.conventions import input_map
from compass_dmoc.hybrid import (
    LinearSection,
    SimpleHybridSystem,
    compass_gait_system,
    impact_map,
    swing_foot_height,
)
from compass_dmoc.hybrid.simulation import closed_loop_jacobian, integrate_interval, simulate_hybrid
from compass_dmoc.hybrid.system import Controller, Passive
from compass_dmoc.model import (
    AnalyticCompassModel,
    PinocchioCompassModel,
    forward_dynamics,
    total_energy,
)
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters

PAPER_POST = np.array([0.2884, -0.2884, -1.1235, -0.2830])


class WavyTorques:
    """A time-indexed test controller: ankle and hip torques ``a sin(w t)`` plus state feedback."""

    name = "wavy"
    actuation = "full"

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.array([3.0 * np.sin(7.0 * t) - 2.0 * x[2], 1.5 * np.cos(4.0 * t) + x[1]])

    def jacobian(self, t: float, x: np.ndarray) -> None:
        return None  # exercises the finite-difference fallback


def reference_solution(model, controller, x0, t_end, b):
    def rhs(t, x):
        tau = b @ controller(t, x)
        return np.concatenate([x[2:], forward_dynamics(model, x[:2], x[2:], tau)])

    return solve_ivp(
        rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True
    )


def test_event_time_located_to_1e_10() -> None:
    params = CompassParameters()
    system = compass_gait_system(params)
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    flow = simulate_hybrid(system, controller, PAPER_POST)
    assert flow.status == "completed" and flow.impacts == 1
    iv = flow.intervals[0]
    ref = reference_solution(system.model, controller, PAPER_POST, 0.9, np.eye(2))
    t_ref = brentq(
        lambda t: swing_foot_height(params, ref.sol(t)[:2]), iv.t1 - 0.02, iv.t1 + 0.02, xtol=1e-15
    )
    print(f"impact time: ours {iv.t1:.13f} s, reference {t_ref:.13f} s")
    assert abs(iv.t1 - t_ref) < 1e-10
    np.testing.assert_allclose(iv.pre_impact, ref.sol(t_ref), atol=1e-9)
    assert abs(system.unilateral_constraint(iv.pre_impact)) < 1e-12
    assert system.in_guard(iv.pre_impact)


def test_mid_stance_scuff_is_not_an_impact() -> None:
    """The rigid compass dips its swing foot below the ground near mid-stance; no reset there."""
    system = compass_gait_system()
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    iv = simulate_hybrid(system, controller, PAPER_POST).intervals[0]
    t = np.linspace(iv.t0, iv.t1, 3001)
    h = swing_foot_height(system.params, iv.state(t)[:, :2])
    assert h.min() < -1e-3  # the scuff happens...
    assert iv.t1 > 0.7  # ...and the step goes on to heel strike
    assert iv.pre_impact[1] > iv.pre_impact[0]  # swing foot ahead


def test_costs_are_the_integrals_of_the_generalized_forces() -> None:
    system = compass_gait_system()
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    iv = simulate_hybrid(system, controller, PAPER_POST).intervals[0]

    def tau(t: float) -> np.ndarray:
        return controller(t, iv.state(t))

    j1 = quad(
        lambda t: np.linalg.norm(tau(t)), iv.t0, iv.t1, epsabs=1e-12, epsrel=1e-12, limit=200
    )[0]
    j2 = quad(lambda t: tau(t) @ tau(t), iv.t0, iv.t1, epsabs=1e-12, epsrel=1e-12, limit=200)[0]
    assert iv.cost["int_norm_u"] == pytest.approx(j1, rel=1e-9)
    assert iv.cost["int_norm_u_squared"] == pytest.approx(j2, rel=1e-9)
    np.testing.assert_allclose(iv.quadratures(iv.t1)[:2], [j1, j2], rtol=1e-9)


@pytest.mark.parametrize("model_cls", [AnalyticCompassModel, PinocchioCompassModel])
def test_energy_balance_along_a_forced_trajectory(model_cls) -> None:
    """dE/dt = dtheta^T B u: E(t) - E(0) equals the integrated input power, at every node."""
    params = CompassParameters(mass_leg=3.0, mass_hip=8.0, gravity=9.81)
    model = model_cls(params)
    system = compass_gait_system(model=model, actuation="full")
    controller = WavyTorques()
    flow = simulate_hybrid(system, controller, np.array([0.25, -0.25, -1.2, -0.5]), t_max=0.4)
    assert flow.status == "no_impact"  # stopped by t_max within the first step
    iv = flow.intervals[0]
    assert iv.t1 == pytest.approx(0.4, abs=1e-15)
    t = np.linspace(0.0, iv.t1, 41)
    x = iv.state(t)
    energy = np.array([total_energy(model, xi[:2], xi[2:]) for xi in x])
    work = iv.quadratures(t)[:, 2]
    np.testing.assert_allclose(energy - energy[0], work, atol=1e-9)
    b = input_map("full")
    w_ref = quad(
        lambda s: iv.state(s)[2:] @ b @ controller(s, iv.state(s)), 0.0, iv.t1, epsrel=1e-12
    )[0]
    assert iv.cost["work"] == pytest.approx(w_ref, rel=1e-9)
    assert abs(iv.cost["work"]) > 0.1  # the test forces the biped noticeably


def test_resets_are_applied_and_intervals_chain() -> None:
    system = compass_gait_system()
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    flow = simulate_hybrid(system, controller, PAPER_POST, n_steps=4)
    assert flow.status == "completed" and flow.impacts == 4
    for a, b in zip(flow.intervals[:-1], flow.intervals[1:], strict=True):
        np.testing.assert_array_equal(a.post_impact, impact_map(system.model, a.pre_impact))
        assert b.t0 == a.t1
        np.testing.assert_array_equal(b.x[0], a.post_impact)
        assert a.impact_energy_loss > 0
    np.testing.assert_array_equal(flow.final_state, flow.intervals[-1].post_impact)
    totals = flow.total_cost()
    assert totals["int_norm_u"] == pytest.approx(
        sum(iv.cost["int_norm_u"] for iv in flow.intervals)
    )
    # the intervals record the controller's inputs at their nodes
    last = flow.intervals[-1]
    np.testing.assert_allclose(last.u[3], controller(last.t[3] - last.t0, last.x[3]), atol=0)


def test_step_clock_restarts_at_every_impact() -> None:
    """Time-indexed controllers see the time since the last reset."""
    seen: list[float] = []
    system = compass_gait_system()
    cs = ControlledSymmetries(system.model, PAPER_GAMMA)

    class Recorder:
        name, actuation = "recorder", "generalized"

        def __call__(self, t, x):
            seen.append(t)
            return cs(t, x)

        def jacobian(self, t, x):
            return cs.jacobian(t, x)

    flow = simulate_hybrid(system, Recorder(), PAPER_POST, n_steps=2)
    assert flow.impacts == 2
    # the solver may evaluate a little past the impact inside its last step, never a whole step
    assert flow.t_final > 1.4
    assert min(seen) >= 0.0 and max(seen) < 1.0


def test_fall_and_missing_impact_are_statuses_not_exceptions() -> None:
    system = compass_gait_system()
    flow = simulate_hybrid(
        system, Passive(), np.array([0.3, -0.3, 0.0, 0.0]), n_steps=1, t_max=20.0
    )
    assert flow.status == "fell" and "fell" in flow.message and not flow.success
    assert abs(flow.intervals[-1].x[-1, 0]) >= np.pi / 2
    short = simulate_hybrid(system, Passive(), PAPER_POST, t_max=0.1)
    assert short.status == "no_impact" and "t_max" in short.message
    assert short.intervals[0].pre_impact is None and short.impacts == 0
    with pytest.raises(ValueError, match="n_steps"):
        simulate_hybrid(system, Passive(), PAPER_POST, n_steps=0)
    with pytest.raises(ValueError, match="ODE method"):
        simulate_hybrid(system, Passive(), PAPER_POST, method="Euler")


def test_radau_gives_the_same_step() -> None:
    system = compass_gait_system()
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    a = simulate_hybrid(system, controller, PAPER_POST).intervals[0]
    b = simulate_hybrid(system, controller, PAPER_POST, method="Radau").intervals[0]
    assert abs(a.t1 - b.t1) < 1e-8
    np.testing.assert_allclose(a.pre_impact, b.pre_impact, atol=1e-7)


def test_state_transition_matrix_matches_finite_differences() -> None:
    """Phi(t) = dx(t)/dx(0) at a fixed time from the variational equations (exact du/dx)."""
    system = compass_gait_system()
    controller = ControlledSymmetries(system.model, PAPER_GAMMA)
    iv, status, _ = integrate_interval(system, controller, PAPER_POST, 0.0, 0.5, variational=True)
    assert status == "no_impact" and iv.state_transition is not None
    h = 1e-6
    cols = []
    for e in np.eye(4):
        plus, _, _ = integrate_interval(system, controller, PAPER_POST + h * e, 0.0, 0.5)
        minus, _, _ = integrate_interval(system, controller, PAPER_POST - h * e, 0.0, 0.5)
        cols.append((plus.x[-1] - minus.x[-1]) / (2 * h))
    np.testing.assert_allclose(iv.state_transition, np.column_stack(cols), rtol=1e-6, atol=1e-7)


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model_cls", [AnalyticCompassModel, PinocchioCompassModel])
def test_controlled_symmetries_force_and_jacobian(model_cls) -> None:
    model = model_cls(CompassParameters(mass_leg=2.0, gravity=9.81))
    gen = ControlledSymmetries(model, 0.07)
    full = ControlledSymmetries(model, 0.07, actuation="full")
    assert isinstance(gen, Controller) and isinstance(Passive(), Controller)
    rng = np.random.default_rng(3)
    for x in rng.uniform(-1, 1, (10, 4)):
        tau = model.gravity(x[:2]) - model.gravity(x[:2] - 0.07)
        np.testing.assert_allclose(gen(0.0, x), tau, atol=1e-12)
        np.testing.assert_allclose(input_map("full") @ full(0.0, x), tau, atol=1e-12)
        # B u = dV/dtheta(theta) - dV/dtheta(theta - gamma), by differences of V itself
        h = 1e-6
        dv = [
            (model.potential_energy(x[:2] + h * e) - model.potential_energy(x[:2] - h * e))
            / (2 * h)
            - (
                model.potential_energy(x[:2] - 0.07 + h * e)
                - model.potential_energy(x[:2] - 0.07 - h * e)
            )
            / (2 * h)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose(tau, dv, atol=1e-7)
        for ctrl in (gen, full):
            fd = np.column_stack(
                [(ctrl(0.0, x + h * e) - ctrl(0.0, x - h * e)) / (2 * h) for e in np.eye(4)]
            )
            np.testing.assert_allclose(ctrl.jacobian(0.0, x), fd, atol=1e-7)


def test_controlled_symmetries_refuses_hip_only_actuation() -> None:
    with pytest.raises(ValueError, match="hip torque alone"):
        ControlledSymmetries(AnalyticCompassModel(), PAPER_GAMMA, actuation="under")
    with pytest.raises(ValueError, match="gamma"):
        ControlledSymmetries(AnalyticCompassModel(), float("nan"))


def test_passive_and_closed_loop_jacobian() -> None:
    system = compass_gait_system(actuation="under")
    passive = Passive("under")
    x = np.array([0.2, -0.1, -1.0, 0.5])
    assert passive(0.0, x).shape == (1,) and not passive(0.0, x).any()
    np.testing.assert_allclose(
        closed_loop_jacobian(system, passive, 0.0, x),
        system.vector_field_jacobian(x, np.zeros(1))[0],
    )
    # a controller without an exact Jacobian gets central differences
    sys_full = compass_gait_system(actuation="full")
    wavy = WavyTorques()
    a = closed_loop_jacobian(sys_full, wavy, 0.3, x)
    h = 1e-6
    fd = np.column_stack(
        [
            (
                sys_full.vector_field(x + h * e, wavy(0.3, x + h * e))
                - sys_full.vector_field(x - h * e, wavy(0.3, x - h * e))
            )
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    np.testing.assert_allclose(a, fd, rtol=1e-6, atol=1e-6)


# --------------------------------------------------------------------------------------------
# the general system: a bouncing ball
# --------------------------------------------------------------------------------------------
class Zero:
    name, actuation = "zero", "under"

    def __call__(self, t, x):
        return np.zeros(1)

    def jacobian(self, t, x):
        return np.zeros((1, 2))


def bouncing_ball(g: float, e: float) -> SimpleHybridSystem:
    """x = (height, velocity); H = height; R(h, v) = (h, -e v)."""
    return SimpleHybridSystem(
        n_state=2,
        input_map=np.ones((1, 1)),
        actuation="under",
        vector_field=lambda x, u: np.array([x[1], -g + u[0]]),
        vector_field_jacobian=lambda x, u: (
            np.array([[0.0, 1.0], [0.0, 0.0]]),
            np.array([[0.0], [1.0]]),
        ),
        unilateral_constraint=lambda x: float(x[0]),
        unilateral_constraint_gradient=lambda x: np.array([1.0, 0.0]),
        reset=lambda x: np.array([x[0], -e * x[1]]),
        reset_jacobian=lambda x: np.diag([1.0, -e]),
        section=LinearSection(np.array([1.0, 0.0]), 0.0, names=("height", "velocity")),
        name="bouncing ball",
    )


def test_general_system_bouncing_ball_impact_times() -> None:
    g, e, h0 = 9.81, 0.8, 1.3
    flow = simulate_hybrid(bouncing_ball(g, e), Zero(), np.array([h0, 0.0]), n_steps=4)
    assert flow.status == "completed" and flow.impacts == 4
    v = np.sqrt(2 * g * h0)
    expected = [v / g]
    for k in range(1, 4):
        expected.append(expected[-1] + 2 * e**k * v / g)
    np.testing.assert_allclose([iv.t1 for iv in flow.intervals], expected, rtol=0, atol=1e-10)
    np.testing.assert_allclose(flow.final_state, [0.0, e**4 * v], atol=1e-9)

"""The Pinocchio model of the URDF against the closed form of Table I.

Tolerances: 1e-10 relative on M, C dq, N, V, T (the point masses carry a rotational
inertia of 1e-12 kg m^2, which moves M by ~2e-12 kg m^2 out of ~11 kg m^2).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from compass_dmoc.conventions import ABSOLUTE_FROM_JOINT, JOINT_FROM_ABSOLUTE, input_map
from compass_dmoc.model import (
    AnalyticCompassModel,
    PinocchioCompassModel,
    coriolis_force,
    forward_dynamics,
    total_energy,
)
from compass_dmoc.model.urdf import DEFAULT_URDF_PATH, POINT_MASS_INERTIA, compass_urdf
from compass_dmoc.parameters import CompassParameters, ParameterError

REL = 1e-10

angles = st.floats(-np.pi, np.pi, allow_nan=False)
rates = st.floats(-8.0, 8.0, allow_nan=False)


@st.composite
def params_st(draw: st.DrawFn) -> CompassParameters:
    """Goswami's general compass: any masses, lengths, centre of mass and leg inertia."""
    length = draw(st.floats(0.3, 2.0))
    mass_leg = draw(st.floats(0.5, 20.0))
    return CompassParameters(
        mass_leg=mass_leg,
        mass_hip=draw(st.floats(0.5, 40.0)),
        leg_length=length,
        gravity=draw(st.floats(1.0, 20.0)),
        leg_com=draw(st.one_of(st.none(), st.floats(0.0, 0.9).map(lambda f: f * length))),
        leg_inertia=draw(st.one_of(st.just(0.0), st.floats(0.0, 0.2))) * mass_leg * length**2,
    )


GENERAL = CompassParameters(
    mass_leg=4.0, mass_hip=8.0, leg_length=0.9, leg_com=0.36, leg_inertia=0.27
)

_MODELS: dict[CompassParameters, tuple[AnalyticCompassModel, PinocchioCompassModel]] = {}


def models(p: CompassParameters) -> tuple[AnalyticCompassModel, PinocchioCompassModel]:
    if p not in _MODELS:
        _MODELS[p] = (AnalyticCompassModel(p), PinocchioCompassModel(p))
    return _MODELS[p]


def close(a: np.ndarray, b: np.ndarray, scale: float) -> None:
    np.testing.assert_allclose(a, b, rtol=0, atol=REL * scale)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    ts=angles,
    tns=angles,
    dts=rates,
    dtns=rates,
    p=st.one_of(st.just(CompassParameters()), params_st()),
)
def test_pinocchio_matches_table_one(
    ts: float, tns: float, dts: float, dtns: float, p: CompassParameters
) -> None:
    ana, pin = models(p)
    q, dq = np.array([ts, tns]), np.array([dts, dtns])
    m_scale = (p.mass_hip + 2 * p.mass_leg) * p.leg_length**2
    close(pin.mass_matrix(q), ana.mass_matrix(q), m_scale)
    v_scale = p.weight * p.leg_length
    close(pin.gravity(q), ana.gravity(q), v_scale)
    close(pin.potential_energy(q), ana.potential_energy(q), v_scale)
    t_scale = m_scale * max(1.0, float(dq @ dq))
    close(coriolis_force(pin, q, dq), coriolis_force(ana, q, dq), t_scale)
    close(pin.kinetic_energy(q, dq), ana.kinetic_energy(q, dq), t_scale)
    # first derivatives from Pinocchio's derivative algorithms
    close(pin.mass_matrix_jacobian(q), ana.mass_matrix_derivatives(q, 1), m_scale)
    close(pin.gravity_jacobian(q), ana.gravity_jacobian(q), v_scale)


def test_joint_absolute_map_round_trips() -> None:
    rng = np.random.default_rng(0)
    theta = rng.uniform(-3, 3, size=(200, 2))
    np.testing.assert_allclose(
        theta @ JOINT_FROM_ABSOLUTE.T @ ABSOLUTE_FROM_JOINT.T, theta, atol=1e-15
    )
    np.testing.assert_allclose(JOINT_FROM_ABSOLUTE @ ABSOLUTE_FROM_JOINT, np.eye(2), atol=0)
    # the map is the geometry of the URDF: stance ankle = theta_s, hip = theta_ns - theta_s
    pin = PinocchioCompassModel()
    for ts, tns in theta[:20]:
        x, z = pin.swing_foot_position([ts, tns])
        # hip at l(-sin ts, cos ts); swing foot = hip + l(sin tns, -cos tns)
        np.testing.assert_allclose(
            [x, z], [np.sin(tns) - np.sin(ts), np.cos(ts) - np.cos(tns)], atol=1e-14
        )


def test_point_mass_inertia_is_negligible() -> None:
    """Legs carry 1e-12 kg m^2 of rotational inertia; M(q) moves by < 1e-9."""
    ana, pin = models(CompassParameters())
    rng = np.random.default_rng(1)
    for q in rng.uniform(-1, 1, size=(50, 2)):
        assert np.max(np.abs(pin.mass_matrix(q) - ana.mass_matrix(q))) < 1e-9
    assert POINT_MASS_INERTIA <= 1e-12


def test_checked_in_urdf_is_the_generated_default() -> None:
    assert DEFAULT_URDF_PATH.read_text() == compass_urdf()


def test_parameters_change_the_urdf_not_hand_edits() -> None:
    p = CompassParameters(mass_leg=2.0, mass_hip=7.0, leg_length=0.8, gravity=9.81)
    ana, pin = AnalyticCompassModel(p), PinocchioCompassModel(p)
    q = np.array([0.2, -0.3])
    np.testing.assert_allclose(pin.mass_matrix(q), ana.mass_matrix(q), atol=1e-10)
    np.testing.assert_allclose(pin.gravity(q), ana.gravity(q), atol=1e-10)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass_leg": 0.0},
        {"mass_hip": -1.0},
        {"leg_length": float("nan")},
        {"gravity": 0},
        {"slope": 1.0},
        {"leg_com": 1.5},
        {"leg_com": -0.1},
        {"leg_inertia": -1e-3},
        {"leg_com": 1.0, "leg_inertia": 0.0},
    ],
)
def test_bad_parameters_are_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(ParameterError, match=next(iter(kwargs))):
        CompassParameters(**kwargs)


def test_batched_evaluation_matches_single() -> None:
    ana, pin = models(CompassParameters())
    rng = np.random.default_rng(2)
    q, dq = rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 4, 2))
    np.testing.assert_allclose(pin.mass_matrix(q), ana.mass_matrix(q), atol=1e-10)
    np.testing.assert_allclose(pin.kinetic_energy(q, dq), ana.kinetic_energy(q, dq), atol=1e-10)
    assert ana.mass_matrix(q).shape == (3, 4, 2, 2)
    np.testing.assert_allclose(ana.mass_matrix(q)[1, 2], ana.mass_matrix(q[1, 2]))


@pytest.mark.parametrize("params", [CompassParameters(), GENERAL], ids=["paper", "general"])
@pytest.mark.parametrize("order", [1, 2, 3])
def test_mass_matrix_derivatives_match_finite_differences(
    order: int, params: CompassParameters
) -> None:
    ana = AnalyticCompassModel(params)
    q = np.array([0.31, -0.47])
    eps = 1e-6
    lower = ana.mass_matrix(q) if order == 1 else ana.mass_matrix_derivatives(q, order - 1)
    exact = ana.mass_matrix_derivatives(q, order)
    for a in range(2):
        e = np.zeros(2)
        e[a] = eps
        if order == 1:
            fd = (ana.mass_matrix(q + e) - ana.mass_matrix(q - e)) / (2 * eps)
        else:
            fd = (
                ana.mass_matrix_derivatives(q + e, order - 1)
                - ana.mass_matrix_derivatives(q - e, order - 1)
            ) / (2 * eps)
        np.testing.assert_allclose(exact[..., a], fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(lower)))


@pytest.mark.parametrize("params", [CompassParameters(), GENERAL], ids=["paper", "general"])
def test_gravity_derivatives_match_finite_differences(params: CompassParameters) -> None:
    ana = AnalyticCompassModel(params)
    q = np.array([-0.2, 0.6])
    eps = 1e-6
    for a in range(2):
        e = np.zeros(2)
        e[a] = eps
        np.testing.assert_allclose(
            ana.gravity_jacobian(q)[:, a],
            (ana.gravity(q + e) - ana.gravity(q - e)) / (2 * eps),
            rtol=1e-7,
        )
        np.testing.assert_allclose(
            ana.gravity_hessian(q)[..., a],
            (ana.gravity_jacobian(q + e) - ana.gravity_jacobian(q - e)) / (2 * eps),
            rtol=1e-6,
            atol=1e-8,
        )
        # N = dV/dq
        np.testing.assert_allclose(
            ana.gravity(q)[a],
            (ana.potential_energy(q + e) - ana.potential_energy(q - e)) / (2 * eps),
            rtol=1e-7,
        )


@pytest.mark.parametrize("model_cls", [AnalyticCompassModel, PinocchioCompassModel])
def test_energy_balance_along_forced_trajectory(model_cls: type) -> None:
    """dE/dt = dtheta^T B u: the work of the inputs equals the change of energy."""
    model = model_cls(CompassParameters())
    b = input_map("full")

    def u_of(t: float) -> np.ndarray:
        return np.array([3.0 * np.sin(2.0 * t), -5.0 * np.cos(3.0 * t)])

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, dq = y[:2], y[2:4]
        tau = b @ u_of(t)
        return np.concatenate([dq, forward_dynamics(model, q, dq, tau), [dq @ tau]])

    y0 = np.array([0.25, -0.25, -1.0, -0.5, 0.0])
    sol = solve_ivp(rhs, (0.0, 1.5), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    q1, dq1, work = sol.y[:2, -1], sol.y[2:4, -1], sol.y[4, -1]
    d_energy = total_energy(model, q1, dq1) - total_energy(model, y0[:2], y0[2:4])
    assert abs(work) > 1.0  # the inputs do real work on this trajectory
    assert abs(d_energy - work) < 1e-8 * max(1.0, abs(work))

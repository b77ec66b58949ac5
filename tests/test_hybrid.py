"""The compass-gait hybrid system: geometry, guard, reset and exact Jacobians.

Tolerances: impact maps (Pinocchio impulse dynamics vs the closed form) and momentum
conservation to 1e-10 (relative to the momentum scale); Jacobians vs central differences
(h = 1e-6) to 1e-7 relative.
"""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.conventions import LEG_SWAP, input_map
from compass_dmoc.hybrid import (
    SCUFF_TOLERANCE,
    LinearSection,
    closed_form_impact_jacobian,
    closed_form_impact_map,
    compass_gait_system,
    ground_distance,
    hip_height,
    impact_energy_loss,
    impact_map,
    mechanical_vector_field,
    step_length,
    swing_foot_height,
    swing_foot_height_gradient,
    table_one_vector_field,
)
from compass_dmoc.model import AnalyticCompassModel, PinocchioCompassModel
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters

PARAM_SETS = [
    CompassParameters(),
    CompassParameters(mass_leg=1.3, mass_hip=17.0, leg_length=0.7, gravity=3.7, slope=0.05),
    CompassParameters(mass_leg=9.0, mass_hip=2.5, leg_length=1.6, gravity=9.81, slope=-0.03),
    # Goswami's general compass: centre of mass off mid-leg, rod-like inertia
    CompassParameters(
        mass_leg=4.0, mass_hip=8.0, leg_length=0.9, slope=0.02, leg_com=0.36, leg_inertia=0.27
    ),
]
PARAM_IDS = ["paper", "light", "heavy", "general"]

RNG = np.random.default_rng(20070101)


def random_pre_impact(params: CompassParameters, n: int) -> np.ndarray:
    """Heel-strike states: th_s + th_ns = -2 slope, swing foot ahead, rates of either sign."""
    alpha = RNG.uniform(0.05, 0.7, n)
    ts = -params.slope - alpha
    tns = -params.slope + alpha
    rates = RNG.uniform(-4.0, 4.0, (n, 2))
    return np.column_stack([ts, tns, rates])


def cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def point_masses(
    params: CompassParameters, x: np.ndarray, foot: np.ndarray
) -> dict[str, tuple[float, np.ndarray, np.ndarray, float]]:
    """(mass, centre of mass, its velocity, spin I_c omega) of each body, the stance foot
    at rest at ``foot``.

    Written out independently of the library: hip = foot + l e(th_s), e(th) = (-sin, cos),
    each leg's centre of mass at ``a`` from its foot (``b = l - a`` from the hip).
    """
    m, mh, l = params.mass_leg, params.mass_hip, params.leg_length
    a = 0.5 * l if params.leg_com is None else params.leg_com
    i_c = params.leg_inertia
    ts, tns, dts, dtns = x

    def e(t: float) -> np.ndarray:
        return np.array([-np.sin(t), np.cos(t)])

    def de(t: float) -> np.ndarray:
        return np.array([-np.cos(t), -np.sin(t)])

    hip = foot + l * e(ts)
    v_hip = l * de(ts) * dts
    b = l - a
    return {
        "stance_leg": (m, foot + a * e(ts), a * de(ts) * dts, i_c * dts),
        "hip": (mh, hip, v_hip, 0.0),
        "swing_leg": (m, hip - b * e(tns), v_hip - b * de(tns) * dtns, i_c * dtns),
        "swing_foot": (0.0, hip - l * e(tns), v_hip - l * de(tns) * dtns, 0.0),
    }


def angular_momentum(
    bodies: list[tuple[float, np.ndarray, np.ndarray, float]], about: np.ndarray
) -> float:
    return sum(mass * cross(r - about, v) + spin for mass, r, v, spin in bodies)


@pytest.fixture(scope="module", params=range(len(PARAM_SETS)), ids=PARAM_IDS)
def models(request: pytest.FixtureRequest) -> tuple[AnalyticCompassModel, PinocchioCompassModel]:
    p = PARAM_SETS[request.param]
    return AnalyticCompassModel(p), PinocchioCompassModel(p)


# --------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------
def test_swing_foot_height_and_distance_match_the_urdf_kinematics(models) -> None:
    """H and d are the swing-foot position (Pinocchio) projected on the slope's normal/tangent."""
    _, pin_model = models
    p = pin_model.params
    normal = np.array([np.sin(p.slope), np.cos(p.slope)])
    tangent = np.array([np.cos(p.slope), -np.sin(p.slope)])
    for q in RNG.uniform(-1.2, 1.2, (50, 2)):
        foot = pin_model.swing_foot_position(q)
        assert swing_foot_height(p, q) == pytest.approx(foot @ normal, abs=1e-12)
        assert ground_distance(p, q) == pytest.approx(foot @ tangent, abs=1e-12)
        hip = np.array([-np.sin(q[0]), np.cos(q[0])]) * p.leg_length
        assert hip_height(p, q) == pytest.approx(hip @ normal, abs=1e-12)
        h = 1e-6
        fd = [
            (swing_foot_height(p, q + h * e) - swing_foot_height(p, q - h * e)) / (2 * h)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose(swing_foot_height_gradient(p, q), fd, atol=1e-8)


def test_step_length_is_the_paper_formula_on_flat_ground() -> None:
    p = CompassParameters()
    for alpha in (0.1, 0.2884, 0.6):
        x = np.array([-alpha, alpha, -1.0, -2.0])
        assert step_length(p, x) == pytest.approx(
            p.leg_length * (abs(np.sin(x[0])) + abs(np.sin(x[1]))), rel=1e-14
        )


def test_step_length_on_a_slope_is_the_distance_between_the_feet() -> None:
    p = CompassParameters(slope=0.1, leg_length=1.3)
    for x in random_pre_impact(p, 20):
        foot = PinocchioCompassModel(p).swing_foot_position(x[:2])
        assert abs(swing_foot_height(p, x[:2])) < 1e-14
        assert step_length(p, x) == pytest.approx(np.linalg.norm(foot), rel=1e-12)


# --------------------------------------------------------------------------------------------
# guard
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("params", PARAM_SETS, ids=PARAM_IDS)
def test_guard_is_heel_strike_not_mid_stance_scuffing(params: CompassParameters) -> None:
    system = compass_gait_system(params)
    for x in random_pre_impact(params, 30):
        x = x.copy()
        # heel strike needs the foot moving down: dH/dt = l(-sin(ts+g) dts + sin(tns+g) dtns)
        x[2:] = [-1.5, -2.0]
        assert system.constraint_rate(x) < 0
        assert system.in_guard(x)
        # the same configuration moving up is not an impact
        assert not system.in_guard(np.concatenate([x[:2], -x[2:]]))
    # legs parallel: the foot touches the ground level with the stance foot, dH/dt < 0
    for th in (-0.3, -0.12, 0.2, 0.4):
        scuff = np.array([th, th, 0.5, 2.0])
        assert abs(system.unilateral_constraint(scuff)) < 1e-15
        if system.constraint_rate(scuff) >= 0:
            scuff[2:] = [2.0, 0.5]
        assert system.constraint_rate(scuff) < 0
        assert not system.guard_condition(scuff)
        assert not system.in_guard(scuff)
    # the foot behind the stance foot is not a heel strike either
    behind = np.array([0.3 - params.slope, -0.3 - params.slope, -1.0, 1.0])
    assert abs(system.unilateral_constraint(behind)) < 1e-14
    assert ground_distance(params, behind[:2]) < -SCUFF_TOLERANCE
    assert not system.guard_condition(behind)


def test_section_holds_the_post_impact_states() -> None:
    p = PARAM_SETS[1]
    system = compass_gait_system(p)
    section = system.section
    assert section is not None
    assert section.coordinate_names == ("theta_s", "dtheta_s", "dtheta_ns")
    for x in random_pre_impact(p, 20):
        xp = system.reset(x)
        assert abs(section.residual(xp)) < 1e-14
        assert abs(system.unilateral_constraint(xp)) < 1e-14
        np.testing.assert_allclose(section.chart(section.coordinates(xp)), xp, atol=1e-15)
    t, c = section.chart_jacobian(), section.coordinates_jacobian()
    np.testing.assert_allclose(c @ t, np.eye(3), atol=0)
    np.testing.assert_allclose(section.normal @ t, 0.0, atol=0)


def test_linear_section_chart_for_a_general_hyperplane() -> None:
    section = LinearSection(np.array([0.5, -2.0, 1.0]), 0.7, names=("a", "b", "c"))
    assert section.eliminated == 1 and section.coordinate_names == ("a", "c")
    z = np.array([0.3, -1.1])
    x = section.chart(z)
    assert section.residual(x) == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(section.coordinates(x), z)
    h = 1e-7
    fd = np.column_stack(
        [(section.chart(z + h * e) - section.chart(z - h * e)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(section.chart_jacobian(), fd, atol=1e-8)
    with pytest.raises(ValueError, match="non-zero"):
        LinearSection(np.zeros(3), 0.0)


# --------------------------------------------------------------------------------------------
# reset
# --------------------------------------------------------------------------------------------
def test_pinocchio_impact_equals_closed_form(models) -> None:
    analytic, pin_model = models
    p = pin_model.params
    states = np.vstack([random_pre_impact(p, 60), RNG.uniform(-1.0, 1.0, (20, 4)) * [1, 1, 4, 4]])
    for x in states:
        xp_pin = impact_map(pin_model, x)
        xp_cf = closed_form_impact_map(p, x)
        scale = 1.0 + np.max(np.abs(x[2:]))
        np.testing.assert_allclose(xp_pin, xp_cf, rtol=0, atol=1e-10 * scale)
        # the analytic model's reset is the closed form
        np.testing.assert_array_equal(impact_map(analytic, x), xp_cf)
        np.testing.assert_array_equal(xp_pin[:2], LEG_SWAP @ x[:2])


def test_impact_conserves_both_angular_momenta(models) -> None:
    """Whole biped about the impacting foot; trailing leg about the hip (Pinocchio reset)."""
    _, pin_model = models
    p = pin_model.params
    for x in random_pre_impact(p, 60):
        pre = point_masses(p, x, np.zeros(2))
        foot_new = pre["swing_foot"][1]
        xp = impact_map(pin_model, x)
        post = point_masses(p, xp, foot_new)
        # positions do not jump; the new stance leg is the old swing leg
        np.testing.assert_allclose(post["hip"][1], pre["hip"][1], atol=1e-14)
        np.testing.assert_allclose(post["stance_leg"][1], pre["swing_leg"][1], atol=1e-14)
        np.testing.assert_allclose(post["swing_leg"][1], pre["stance_leg"][1], atol=1e-14)
        scale = p.total_mass * p.leg_length**2 * (1.0 + np.max(np.abs(x[2:])))
        body = ("stance_leg", "hip", "swing_leg")
        l_body_pre = angular_momentum([pre[k] for k in body], foot_new)
        l_body_post = angular_momentum([post[k] for k in body], foot_new)
        assert abs(l_body_post - l_body_pre) < 1e-10 * scale
        hip = pre["hip"][1]
        l_trail_pre = angular_momentum([pre["stance_leg"]], hip)
        l_trail_post = angular_momentum([post["swing_leg"]], hip)
        assert abs(l_trail_post - l_trail_pre) < 1e-10 * scale


def test_impact_never_increases_kinetic_energy(models) -> None:
    analytic, pin_model = models
    p = pin_model.params
    for x in np.vstack([random_pre_impact(p, 100), RNG.uniform(-1, 1, (50, 4)) * [1, 1, 5, 5]]):
        loss = impact_energy_loss(pin_model, x)
        assert loss >= -1e-12 * (1.0 + analytic.kinetic_energy(x[:2], x[2:]))
        assert impact_energy_loss(analytic, x) == pytest.approx(loss, rel=1e-9, abs=1e-11)


def test_old_stance_foot_lifts_off_at_the_paper_heel_strike() -> None:
    pin_model = PinocchioCompassModel()
    x = np.array([-0.2884, 0.2884, -1.6009, -1.9762])
    v = pin_model.plastic_impact_velocity(x[:2], x[2:])
    assert v[1] > 0.0  # the trailing foot leaves the ground (no impulse needed to hold it)
    np.testing.assert_allclose(impact_map(pin_model, x)[2:], [-1.1235, -0.2830], atol=2e-3)


@pytest.mark.parametrize("params", PARAM_SETS, ids=PARAM_IDS)
def test_reset_jacobian_matches_finite_differences(params: CompassParameters) -> None:
    for x in np.vstack([random_pre_impact(params, 10), RNG.uniform(-1, 1, (5, 4)) * [1, 1, 3, 3]]):
        h = 1e-6
        fd = np.column_stack(
            [
                (
                    closed_form_impact_map(params, x + h * e)
                    - closed_form_impact_map(params, x - h * e)
                )
                / (2 * h)
                for e in np.eye(4)
            ]
        )
        jac = closed_form_impact_jacobian(params, x)
        np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7 * np.max(np.abs(fd)))


# --------------------------------------------------------------------------------------------
# continuous dynamics
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("actuation", ["generalized", "full", "under"])
def test_vector_field_jacobian_matches_finite_differences_and_pinocchio(actuation: str) -> None:
    p = PARAM_SETS[3]
    sys_a = compass_gait_system(p, actuation=actuation)
    sys_p = compass_gait_system(model=PinocchioCompassModel(p), actuation=actuation)
    for _ in range(10):
        x = RNG.uniform(-1.0, 1.0, 4) * [1, 1, 3, 3]
        u = RNG.uniform(-5, 5, sys_a.n_input)
        f = sys_a.vector_field(x, u)
        np.testing.assert_allclose(sys_p.vector_field(x, u), f, rtol=1e-10, atol=1e-10)
        fx, fu = sys_a.vector_field_jacobian(x, u)
        h = 1e-6
        fd_x = np.column_stack(
            [
                (sys_a.vector_field(x + h * e, u) - sys_a.vector_field(x - h * e, u)) / (2 * h)
                for e in np.eye(4)
            ]
        )
        fd_u = np.column_stack(
            [
                (sys_a.vector_field(x, u + h * e) - sys_a.vector_field(x, u - h * e)) / (2 * h)
                for e in np.eye(sys_a.n_input)
            ]
        )
        np.testing.assert_allclose(fx, fd_x, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(fu, fd_u, rtol=1e-7, atol=1e-9)
        fx_p, fu_p = sys_p.vector_field_jacobian(x, u)
        np.testing.assert_allclose(fx_p, fx, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fu_p, fu, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sys_a.drift(x) + sys_a.control_matrix(x) @ u, f, atol=1e-12)


@pytest.mark.parametrize("actuation", ["generalized", "full", "under"])
def test_scalar_fast_path_equals_the_generic_model_path(actuation: str) -> None:
    p = PARAM_SETS[3]
    b = input_map(actuation)
    fast_f, fast_j = table_one_vector_field(p, b)
    gen_f, gen_j = mechanical_vector_field(AnalyticCompassModel(p), b)
    for _ in range(20):
        x = RNG.uniform(-2.0, 2.0, 4)
        u = RNG.uniform(-5, 5, b.shape[1])
        np.testing.assert_allclose(fast_f(x, u), gen_f(x, u), rtol=1e-12, atol=1e-12)
        for a, c in zip(fast_j(x, u), gen_j(x, u), strict=True):
            np.testing.assert_allclose(a, c, rtol=1e-11, atol=1e-11)


def test_system_refuses_mismatched_parameters() -> None:
    with pytest.raises(ValueError, match="differ"):
        compass_gait_system(CompassParameters(slope=PAPER_GAMMA), model=AnalyticCompassModel())

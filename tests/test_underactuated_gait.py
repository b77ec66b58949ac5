"""Hip-only (underactuated) periodic gaits: seeds, continuation, the shipped optimum."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.conventions import input_map
from compass_dmoc.design import (
    hip_only,
    inside_step_time,
    on_slope,
    passive_seed,
    solve_one_shot,
    underactuated_by_slope_continuation,
)
from compass_dmoc.hybrid import closed_form_impact_map, ground_distance, swing_foot_height
from compass_dmoc.ocp import GaitBounds, GaitRequestError, GaitSettings
from compass_dmoc.parameters import CompassParameters

SLOPE = 0.02


def test_passive_seed_is_a_hip_only_periodic_orbit_on_flat_ground_geometry() -> None:
    """The passive cycle moved onto flat ground keeps its guard, reset and step length."""
    seed = passive_seed(CompassParameters(), SLOPE, intervals=50)
    on_its_slope = passive_seed(CompassParameters(slope=SLOPE), SLOPE, intervals=50)
    assert seed.actuation == "under" and seed.u.shape == (51, 1)
    np.testing.assert_array_equal(seed.u, 0.0)
    assert seed.params.slope == 0.0
    assert abs(float(swing_foot_height(seed.params, seed.q[-1]))) < 1e-9
    np.testing.assert_allclose(
        closed_form_impact_map(seed.params, seed.end_state), seed.start_state, atol=1e-9
    )
    d_flat = float(ground_distance(seed.params, seed.q[-1]))
    d_slope = float(ground_distance(on_its_slope.params, on_its_slope.q[-1]))
    assert d_flat == pytest.approx(d_slope, abs=1e-12)
    assert d_flat > 0.37  # longer than the paper's underactuated step
    # angles shifted by exactly the slope, velocities untouched
    np.testing.assert_allclose(seed.q - on_its_slope.q, SLOPE, atol=1e-15)
    np.testing.assert_array_equal(seed.dq, on_its_slope.dq)
    back = on_slope(seed, SLOPE)
    np.testing.assert_allclose(back.q, on_its_slope.q, atol=1e-15)


def test_inside_step_time_moves_a_gait_off_the_bound() -> None:
    seed = passive_seed(CompassParameters(), SLOPE, intervals=20)
    b = GaitBounds(max_step_time=0.5)
    g = inside_step_time(seed, b, margin=1e-3)
    assert g.step_time == pytest.approx(0.5 * (1 - 1e-3), rel=1e-12)
    f = g.step_time / seed.step_time
    np.testing.assert_allclose(g.dq, seed.dq / f)
    assert inside_step_time(seed, GaitBounds()) is seed  # already inside [0.3, 1] s


def test_hip_only_maps_full_and_generalized_gaits() -> None:
    seed = passive_seed(CompassParameters(), SLOPE, intervals=10)
    u = np.linspace(-3.0, 5.0, 11)[:, None]
    from compass_dmoc.gait_file import Gait

    full = Gait("f", seed.time, seed.q, seed.dq, np.hstack([2 * u, u]), "full", seed.params)
    np.testing.assert_array_equal(hip_only(full).u, u)
    tau = np.hstack([-u, u])  # pure hip torque as generalized forces: (-u, u)
    gen = Gait("g", seed.time, seed.q, seed.dq, tau, "generalized", seed.params)
    np.testing.assert_allclose(hip_only(gen).u, u, atol=1e-14)
    np.testing.assert_allclose(hip_only(gen).u @ input_map("under").T, tau, atol=1e-14)


def test_hip_only_solve_from_the_passive_seed_converges_on_its_slope() -> None:
    """On the seed's own slope gravity powers the gait: a feasible optimum with eta ~ 0."""
    params = CompassParameters(slope=SLOPE)
    b = GaitBounds(min_step_length=0.37, max_step_time=1.6)
    st = GaitSettings(actuation="under", intervals=12, bounds=b, params=params)
    prob, z, rep = solve_one_shot(st, passive_seed(params, SLOPE))
    assert rep.status == "converged", rep.message
    assert rep.violation <= 1e-8
    assert prob.objective(z) < 2e-3  # flat ground would need >= 0.0199 (impact loss)
    v = prob.unpack(z)
    assert float(ground_distance(params, v["q"][-1])) >= 0.37 - 1e-9


def test_slope_continuation_reaches_flat_ground() -> None:
    """Passive walker on 0.02 rad -> 0.01 -> flat: a converged hip-only flat-ground gait
    whose guard and reset hold to 1e-8."""
    b = GaitBounds(min_step_length=0.37, max_step_time=1.6)
    st = GaitSettings(actuation="under", intervals=12, bounds=b)
    prob, z, rep = underactuated_by_slope_continuation(st, schedule=(0.02, 0.01, 0.0))
    assert rep.status == "converged", rep.message
    assert "slope continuation" in rep.message
    assert prob.params.slope == 0.0 and prob.actuation.value == "under"
    g = prob.to_gait(z)
    assert abs(float(swing_foot_height(g.params, g.q[-1]))) < 1e-8
    np.testing.assert_allclose(
        closed_form_impact_map(g.params, g.end_state), g.start_state, atol=1e-8
    )
    # on flat ground the hip must pay at least the impact loss
    assert prob.objective(z) > 0.01


def test_slope_schedule_must_end_at_zero() -> None:
    with pytest.raises(GaitRequestError, match="decrease strictly to 0"):
        underactuated_by_slope_continuation(GaitSettings(actuation="under"), schedule=(0.02, 0.01))


@pytest.mark.parametrize("name", ["optimal-under", "optimal-under-strict"])
def test_shipped_underactuated_gait_is_a_hip_only_periodic_orbit(name: str) -> None:
    """Guard and reset to 1e-8, step >= 0.37 m, ankle torque exactly 0, foot clearance as its
    bounds say, and eta no lower than the impact-loss bound allows (to the O(h^2) energy
    error of the discretization)."""
    from compass_dmoc.analysis.cost_of_transport import impact_loss_lower_bound
    from compass_dmoc.control.reference import with_actuation
    from compass_dmoc.design import UNDER_BOUNDS, UNDER_SCUFF_BOUNDS
    from compass_dmoc.gaits.registry import named_gait

    gait = named_gait(name)
    bounds = UNDER_SCUFF_BOUNDS if name == "optimal-under" else UNDER_BOUNDS
    assert gait.actuation == "under" and gait.u.shape == (gait.intervals + 1, 1)
    assert gait.intervals >= 20
    assert abs(float(swing_foot_height(gait.params, gait.q[-1]))) < 1e-8
    np.testing.assert_allclose(
        closed_form_impact_map(gait.params, gait.end_state), gait.start_state, atol=1e-8
    )
    assert float(ground_distance(gait.params, gait.q[-1])) >= 0.37 - 1e-8
    # generalized forces of a hip torque only: tau_theta = (-u_hip, u_hip), no ankle part
    tau = gait.u @ gait.input_map.T
    np.testing.assert_array_equal(tau[:, 0], -tau[:, 1])
    full = with_actuation(gait, "full")
    np.testing.assert_allclose(full.u[:, 0], 0.0, atol=1e-12)
    assert gait.meta["status"] == "converged"
    assert gait.meta["cost_quadrature"] == "endpoint-power"
    assert bounds.torque_limit is not None
    assert np.max(np.abs(gait.interval_inputs())) <= bounds.torque_limit + 1e-6
    height = np.array([float(swing_foot_height(gait.params, q)) for q in gait.q[1:-1]])
    assert height.min() >= -bounds.scuff_depth - 1e-8
    eta = float(gait.meta["eta"])
    assert eta >= 0.98 * impact_loss_lower_bound(gait.end_state, gait.params)
    if name == "optimal-under":
        assert eta <= 0.027  # the paper's underactuated optimum


@pytest.mark.slow
@pytest.mark.parametrize("name", ["optimal-under", "optimal-under-strict"])
def test_underactuated_optimum_reproduces_the_shipped_gait(name: str) -> None:
    """The production path of the shipped file (~5-15 s): same gait, validated."""
    from compass_dmoc.design import underactuated_optimum, underactuated_optimum_strict
    from compass_dmoc.gaits.registry import named_gait

    shipped = named_gait(name)
    opt = underactuated_optimum() if name == "optimal-under" else underactuated_optimum_strict()
    # the file's validation figures are the production path's
    v = opt.validation
    assert v is not None
    assert opt.valid == shipped.meta["valid"]
    assert v.eta_2N == pytest.approx(shipped.meta["eta_2N"], rel=1e-4)
    if name == "optimal-under":
        assert opt.valid, v
        # endpoint power: the replayed torques cost what the discrete eta says
        assert v.eta_replay == pytest.approx(opt.eta, rel=0.02)
    # meta["eta"] is the NLP objective (sum of the +/- slacks), opt.eta the cost of the
    # path itself: they differ by the slacks' complementarity gap (5e-6 relative here)
    assert opt.gait.meta["eta"] == pytest.approx(shipped.meta["eta"], rel=1e-6)
    np.testing.assert_allclose(opt.gait.q, shipped.q, atol=1e-6)
    np.testing.assert_allclose(opt.gait.u, shipped.u, atol=1e-4)
    assert opt.eta >= opt.impact_loss_bound * (1 - 0.05)  # discrete eta ~ above the bound


@pytest.mark.parametrize("name", ["optimal-full", "optimal-under", "optimal-under-strict"])
def test_shipped_gait_validity_is_what_its_recorded_figures_give(name: str) -> None:
    """meta["valid"] is validate_gait's verdict on the file's own path and torques (replay,
    guard check, replayed eta) with the recorded 2N eta."""
    from compass_dmoc.analysis import validate_gait
    from compass_dmoc.gaits.registry import named_gait

    gait = named_gait(name)
    v = validate_gait(gait, float(gait.meta["eta_2N"]), float(gait.meta["eta"]))
    assert v.valid == gait.meta["valid"], v.reasons
    assert v.eta_replay == pytest.approx(float(gait.meta["eta_replay"]), rel=1e-6)


@pytest.mark.parametrize("name", ["optimal-under", "optimal-under-strict"])
def test_shipped_underactuated_gait_replays_open_loop(name: str) -> None:
    """Its torques, replayed piecewise constant in the continuous hybrid simulation, end the
    step within the validation tolerance (0.05) with no premature heel strike."""
    from compass_dmoc.analysis import validate_gait
    from compass_dmoc.gaits.registry import named_gait

    gait = named_gait(name)
    v = validate_gait(gait)
    assert v.premature_guard_node is None
    assert v.replay_status == "completed"
    assert v.replay_state_error < 0.05
    assert abs(v.replay_time_error) < 0.05 * gait.step_time

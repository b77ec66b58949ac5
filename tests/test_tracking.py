"""Tracking controllers over a reference gait: references, exact Jacobians, closed loops."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.analysis.floquet import floquet_analysis, run_steps
from compass_dmoc.control.factory import CONTROLLER_NAMES, make_controller
from compass_dmoc.control.feedback import TimePD
from compass_dmoc.control.gains import PDGains, PhaseGains
from compass_dmoc.control.reference import (
    GaitReference,
    GaitReferenceError,
    reference_system,
    with_actuation,
)
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.control.tuning import tune_gains
from compass_dmoc.conventions import JOINT_FROM_ABSOLUTE, input_map
from compass_dmoc.hybrid.limit_cycle import passive_limit_cycle
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters


@pytest.fixture(scope="module")
def cs_full():
    """The controlled-symmetries limit cycle written as a fully actuated gait (200 intervals)."""
    lc = controlled_symmetries_limit_cycle(CompassParameters(), actuation="full")
    return lc.to_gait(200, "controlled-symmetries")


@pytest.fixture(scope="module")
def passive_under():
    """The passive gait (slope pi/50) as a hip-only gait: its inputs are zero."""
    lc = passive_limit_cycle(CompassParameters(slope=PAPER_GAMMA))
    return with_actuation(lc.to_gait(120, "passive"), "under")


def test_reference_preserves_interval_impulses_and_nodes(cs_full):
    ref = GaitReference(cs_full)
    gl_x, gl_w = np.polynomial.legendre.leggauss(8)
    ubar = cs_full.interval_inputs()
    for k in (0, 57, 199):
        a, b = cs_full.time[k], cs_full.time[k + 1]
        ts = 0.5 * (a + b) + 0.5 * (b - a) * gl_x
        integral = 0.5 * (b - a) * sum(w * ref.input(t) for w, t in zip(gl_w, ts, strict=True))
        # the area-preserving spline applies each interval's impulse exactly
        np.testing.assert_allclose(integral, (b - a) * ubar[k], rtol=1e-9, atol=1e-12)
    for k in (0, 80, 200):
        q, dq = ref.state(cs_full.time[k])
        np.testing.assert_allclose(q, cs_full.q[k], atol=1e-12)
        np.testing.assert_allclose(dq, cs_full.dq[k], atol=1e-12)
        tau, _, _ = ref.phase_time(cs_full.q[k, 0])
        assert tau == pytest.approx(cs_full.time[k], abs=1e-10)


def test_with_actuation_keeps_generalized_forces_and_refuses_ankle_torque():
    lc = controlled_symmetries_limit_cycle(CompassParameters())  # B = I
    gen = lc.to_gait(50)
    full = with_actuation(gen, "full")
    np.testing.assert_allclose(full.u @ input_map("full").T, gen.u, atol=1e-12)
    with pytest.raises(GaitReferenceError, match="ankle"):
        with_actuation(gen, "under")


def test_phase_reference_refuses_non_monotone_stance_angle(cs_full):
    q = cs_full.q.copy()
    q[100:103, 0] = q[100, 0]  # theta_s stalls: not a phase variable
    bad = type(cs_full)(
        "stall", cs_full.time, q, cs_full.dq, cs_full.u, cs_full.actuation, cs_full.params
    )
    with pytest.raises(GaitReferenceError, match="phase variable"):
        make_controller("phase", GaitReference(bad, phase="stance"))
    make_controller("pd-time", bad)  # time indexing does not need it
    # the default phase="auto" falls back to the linear phase theta_s - kappa theta_ns
    assert GaitReference(bad).phase_variable == "linear"


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("which", ["full", "under"])
def test_controller_jacobians_match_finite_differences(name, which, cs_full, passive_under):
    gait = cs_full if which == "full" else passive_under
    ctrl = make_controller(name, gait)
    rng = np.random.default_rng(3)
    for _ in range(5):
        k = int(rng.integers(5, gait.intervals - 5))
        t = float(gait.time[k] + 0.3 * (gait.time[k + 1] - gait.time[k]))
        x = np.concatenate([gait.q[k], gait.dq[k]]) + 0.05 * rng.standard_normal(4)
        jac = ctrl.jacobian(t, x)
        fd = np.empty_like(jac)
        for j in range(4):
            e = np.zeros(4)
            e[j] = 1e-6
            fd[:, j] = (ctrl(t, x + e) - ctrl(t, x - e)) / 2e-6
        np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-5, err_msg=f"{name} at t={t}")


def test_replay_of_the_reference_reproduces_its_step(cs_full):
    """Open-loop replay from the gait's start ends at the gait's end state (to 1e-5)."""
    from compass_dmoc.hybrid.simulation import simulate_hybrid

    system = reference_system(cs_full)
    for name in ("feedforward", "feedforward-phase"):
        flow = simulate_hybrid(system, make_controller(name, cs_full), cs_full.start_state)
        iv = flow.intervals[0]
        assert flow.success
        np.testing.assert_allclose(iv.pre_impact, cs_full.end_state, atol=1e-5)
        assert iv.duration == pytest.approx(cs_full.step_time, abs=1e-5)


@pytest.mark.parametrize("name", ["pd-time", "phase"])
def test_tracking_the_fully_actuated_gait_is_stable_and_converges(name, cs_full):
    system = reference_system(cs_full)
    ctrl = make_controller(name, cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    print(name, "gains", ctrl.gains, "|multipliers|", np.abs(fl.multipliers))
    assert fl.status == "ok" and fl.stable
    assert np.all(np.abs(fl.multipliers) < 1.0)
    # the closed-loop fixed point is the reference up to its interpolation error
    assert np.max(np.abs(fl.fixed_point - cs_full.start_state)) < 1e-5
    for j, sign in ((0, 1.0), (0, -1.0), (1, 1.0)):
        z = system.section.coordinates(fl.fixed_point)
        z[j] += sign * 0.05  # 0.05 rad on theta_s, 0.05 rad/s on dtheta_s
        run = run_steps(system, ctrl, system.section.chart(z), fl.fixed_point, n_steps=25)
        assert run.converged, (name, j, sign, run.status, run.deviations)


def test_under_actuated_tracking_of_the_passive_gait_is_stable(passive_under):
    system = reference_system(passive_under)
    for name in ("pd-time", "phase"):
        fl = floquet_analysis(
            system, make_controller(name, passive_under), passive_under.start_state
        )
        assert fl.stable, (name, fl.spectral_radius)


def test_planted_unstable_pd_is_reported_unstable(cs_full):
    """Negative joint gains push the legs away from the reference: rho > 1."""
    system = reference_system(cs_full)
    ctrl = TimePD(GaitReference(cs_full), PDGains(kp=(-20.0, -20.0), kd=(0.0, 0.0)))
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    assert fl.status == "ok"
    assert fl.spectral_radius > 1.2 and not fl.stable


def test_pd_gain_count_is_checked(cs_full):
    with pytest.raises(ValueError, match="2 entries"):
        TimePD(GaitReference(cs_full), PDGains(kp=(1.0,), kd=(1.0,)))
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("lqr", cs_full)


def test_tune_gains_does_not_increase_the_spectral_radius(passive_under):
    res = tune_gains(passive_under, "phase", PhaseGains(kp=30.0, kd=9.0), max_evaluations=5)
    assert res.evaluations <= 6
    assert res.spectral_radius <= res.initial_spectral_radius
    assert res.spectral_radius < 1.0


@pytest.mark.parametrize("name", ["pd-time", "phase"])
def test_torque_limit_saturates_and_keeps_the_jacobian_exact(name, cs_full):
    ctrl = make_controller(name, cs_full, torque_limit=5.0)
    free = make_controller(name, cs_full)
    x = np.concatenate([cs_full.q[60], cs_full.dq[60]]) + np.array([0.05, -0.04, 0.3, -0.2])
    t = float(cs_full.time[60])
    u, u_free = ctrl(t, x), free(t, x)
    assert np.all(np.abs(u) <= 5.0) and np.any(np.abs(u_free) > 5.0)
    np.testing.assert_allclose(u, np.clip(u_free, -5.0, 5.0))
    fd = np.column_stack([(ctrl(t, x + e) - ctrl(t, x - e)) / 2e-7 for e in np.eye(4) * 1e-7])
    np.testing.assert_allclose(ctrl.jacobian(t, x), fd, atol=1e-5)
    with pytest.raises(ValueError, match="torque_limit"):
        make_controller(name, cs_full, torque_limit=-1.0)


class _HideBreakpoints:
    """The same controller without ``breakpoints``: the simulation integrates across jumps."""

    def __init__(self, ctrl):
        self.ctrl, self.name, self.actuation = ctrl, ctrl.name, ctrl.actuation

    def __call__(self, t, x):
        return self.ctrl(t, x)

    def jacobian(self, t, x):
        return self.ctrl.jacobian(t, x)


def test_piecewise_constant_replay_is_gait_sample_and_integrates_knot_to_knot():
    from compass_dmoc.analysis.floquet import finite_difference_poincare_jacobian
    from compass_dmoc.hybrid.simulation import simulate_hybrid

    gait = controlled_symmetries_limit_cycle(CompassParameters(), actuation="full").to_gait(40)
    ctrl = make_controller("feedforward", gait, interpolation="piecewise-constant")
    rng = np.random.default_rng(0)
    x = np.concatenate([gait.q[3], gait.dq[3]])
    for t in [*gait.time, *rng.uniform(0.0, gait.step_time, 30)]:
        np.testing.assert_array_equal(ctrl(t, x), gait.sample(t)[2])  # DMOC's ubar_k, exactly
    np.testing.assert_array_equal(ctrl(gait.step_time + 0.1, x), gait.interval_inputs()[-1])
    np.testing.assert_array_equal(ctrl.breakpoints, gait.time[1:-1])
    system = reference_system(gait)
    fast = simulate_hybrid(system, ctrl, gait.start_state).intervals[0]
    slow = simulate_hybrid(system, _HideBreakpoints(ctrl), gait.start_state).intervals[0]
    # the same flow; knot to knot the solver needs a fraction of the steps
    np.testing.assert_allclose(fast.pre_impact, slow.pre_impact, atol=1e-8)
    assert fast.duration == pytest.approx(slow.duration, abs=1e-9)
    assert fast.t.size < 0.25 * slow.t.size, (fast.t.size, slow.t.size)
    # time-triggered jumps add no saltation: the exact Poincare Jacobian stays exact
    fl = floquet_analysis(system, ctrl, gait.start_state)
    fd = finite_difference_poincare_jacobian(system, ctrl, fl.fixed_point, step=1e-5)
    np.testing.assert_allclose(fl.cycle.poincare_jacobian, fd, atol=1e-6)
    # the spline replay of the same 40-interval gait has nearly the same multipliers
    spline = floquet_analysis(system, make_controller("feedforward", gait), gait.start_state)
    assert fl.spectral_radius == pytest.approx(spline.spectral_radius, abs=0.02)


def test_piecewise_constant_is_time_indexed_only(cs_full):
    with pytest.raises(ValueError, match="index='time'"):
        make_controller("phase", cs_full, interpolation="piecewise-constant")
    with pytest.raises(ValueError, match="interpolation must be"):
        make_controller("feedforward", cs_full, interpolation="linear")
    pd = make_controller("pd-time", cs_full, interpolation="piecewise-constant")
    t = float(cs_full.time[7] + 1e-4)
    x = np.concatenate(cs_full.sample(t)[:2])
    q_ref, dq_ref = pd.reference.state(t)
    g = pd.pd_gains
    err = JOINT_FROM_ABSOLUTE @ np.concatenate([q_ref - x[:2], dq_ref - x[2:]]).reshape(2, 2).T
    expected = cs_full.sample(t)[2] + np.array(g.kp) * err[:, 0] + np.array(g.kd) * err[:, 1]
    np.testing.assert_allclose(pd(t, x), expected, atol=1e-12)


def test_lqr_gains_stabilize_the_optimal_gait_and_predict_its_multipliers():
    """Periodic discrete-time LQR on the lifted step-to-step map of the fully actuated
    optimum of the paper's interval-work cost (test data; its open-loop replay is unstable,
    rho 1.19): the closed loop is stable, converges from 0.05 rad, walks the replay's own
    cycle at its cost, and the design's linear step-to-step map predicts the simulated
    Floquet multipliers."""
    from pathlib import Path

    from compass_dmoc.analysis.cost_of_transport import tracking_cost
    from compass_dmoc.control.lqr import TimeVaryingLQR, lqr_design
    from compass_dmoc.gait_file import Gait

    gait = Gait.load(Path(__file__).parent / "data" / "optimal_full_interval_work.npz")
    system = reference_system(gait)
    design = lqr_design(gait)
    assert design.converged and design.orbit == "cycle"
    assert design.interpolation == "piecewise-constant"
    print("LQR gains used:", design.to_dict())
    ctrl = TimeVaryingLQR(gait, design)
    fl = floquet_analysis(system, ctrl, gait.start_state)
    assert fl.status == "ok" and np.all(np.abs(fl.multipliers) < 1.0)
    assert fl.spectral_radius < 0.2
    # the open-loop replay of this gait is unstable; the linearization predicts both loops
    ff = make_controller("feedforward", gait)
    open_loop = floquet_analysis(system, ff, gait.start_state)
    assert open_loop.spectral_radius > 1.0
    assert np.max(np.abs(design.open_loop_multipliers)) == pytest.approx(
        open_loop.spectral_radius, abs=1e-3
    )
    assert np.max(np.abs(design.predicted_multipliers)) == pytest.approx(
        fl.spectral_radius, abs=0.01
    )
    # the feedback vanishes on the replay's cycle: same fixed point, same cost of transport
    np.testing.assert_allclose(fl.fixed_point, open_loop.fixed_point, atol=1e-7)
    eta_lqr = tracking_cost(system, ctrl, fl.fixed_point, 2).eta
    eta_ff = tracking_cost(system, ff, open_loop.fixed_point, 2).eta
    assert eta_lqr == pytest.approx(eta_ff, rel=1e-6)
    for sign in (1.0, -1.0):
        z = system.section.coordinates(fl.fixed_point)
        z[0] += sign * 0.05  # 0.05 rad on theta_s (theta_ns moves with it on the section)
        run = run_steps(system, ctrl, system.section.chart(z), fl.fixed_point, n_steps=25)
        assert run.converged, (sign, run.status, run.deviations)
    with pytest.raises(TypeError, match="LQRWeights"):
        make_controller("lqr-time", gait, PDGains(kp=(1.0, 1.0), kd=(1.0, 1.0)))

"""The cheaper numerics of the stability analysis against their full-cost counterparts:
walks without dense output, variational equations on the state's steps, the stacked
reference signals of the controllers, Newton's line-search trials without variational
equations, and the early verdict of a walk from the Floquet linearization."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import PPoly

from compass_dmoc.analysis.floquet import (
    GEOMETRIC_RATIO,
    _linear_verdict,
    finite_difference_poincare_jacobian,
    floquet_analysis,
    run_steps,
)
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.reference import GaitReference, ScalarPPoly, _stacked, reference_system
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.gaits.registry import load_gait
from compass_dmoc.hybrid import compass_gait_system, limit_cycle
from compass_dmoc.hybrid.poincare import poincare_map
from compass_dmoc.hybrid.simulation import simulate_hybrid


@pytest.fixture(scope="module")
def cs_gait():
    return controlled_symmetries_limit_cycle(actuation="full").to_gait(60, "controlled-symmetries")


@pytest.mark.parametrize(
    "kick",
    [
        np.zeros(4),
        np.array([0.0, 0.0, 0.3, -0.5]),  # a few steps from the cycle
        np.array([0.0, 0.0, 2.5, 0.0]),  # falls
    ],
)
def test_walk_without_dense_output_finds_the_same_impacts(cs_gait, kick):
    system = reference_system(cs_gait)
    ctrl = make_controller("pd-time", cs_gait)
    x0 = cs_gait.start_state + kick
    dense = simulate_hybrid(system, ctrl, x0, n_steps=3, t_max=6.0, rtol=1e-8, atol=1e-9)
    lean = simulate_hybrid(
        system, ctrl, x0, n_steps=3, t_max=6.0, rtol=1e-8, atol=1e-9, dense_output=False
    )
    assert lean.status == dense.status
    assert len(lean.intervals) == len(dense.intervals)
    for a, b in zip(lean.intervals, dense.intervals, strict=True):
        # the same solver steps; only the dense output is skipped
        np.testing.assert_array_equal(a.t[:-1], b.t[:-1])
        assert a.t1 == pytest.approx(b.t1, abs=1e-13)
        np.testing.assert_allclose(a.x[-1], b.x[-1], atol=1e-12)
        assert a.dense is None
    with pytest.raises(ValueError, match="without dense output"):
        lean.intervals[0].state(lean.intervals[0].t0)


@pytest.mark.parametrize("name", ["pd-time", "phase"])  # phase: u and du/dx in one lookup
def test_jacobian_on_the_state_steps_matches_finite_differences(cs_gait, name):
    system = reference_system(cs_gait)
    ctrl = make_controller(name, cs_gait)
    fl = floquet_analysis(system, ctrl, cs_gait.start_state)
    assert fl.status == "ok" and fl.cycle is not None
    x = fl.fixed_point
    sec = system.section
    fd = finite_difference_poincare_jacobian(system, ctrl, x, step=1e-5)
    for control in (True, False):
        ev = poincare_map(system, ctrl, x, jacobian_error_control=control)
        jz = sec.coordinates_jacobian() @ ev.jacobian @ sec.chart_jacobian()
        np.testing.assert_allclose(jz, fd, atol=1e-6)
    moduli = np.sort(np.abs(np.linalg.eigvals(fd)))[::-1]
    np.testing.assert_allclose(np.abs(fl.multipliers), moduli, atol=1e-6)


def test_stacked_signals_evaluate_as_scipy_does():
    x = np.linspace(0.0, 1.0, 9)
    rng = np.random.default_rng(3)
    quintic = PPoly(rng.standard_normal((6, 8, 2)), x)
    quartic = PPoly(rng.standard_normal((5, 8, 1)), x)
    both = ScalarPPoly(_stacked(quartic, quintic))
    for s in (0.0, 0.13, 0.5, 0.999, 1.0):
        v, d1, d2 = both.eval(s, 2)
        for order, got in enumerate((v, d1, d2)):
            want = np.concatenate([quartic.derivative(order)(s), quintic.derivative(order)(s)])
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    assert _stacked(quintic, PPoly(quintic.c, x + 1.0)) is None


def test_flat_float_values_are_scipys_and_the_taylor_continuation():
    x = np.linspace(0.0, 1.0, 9)
    pp = PPoly(np.random.default_rng(5).standard_normal((6, 8, 3)), x)
    fast = ScalarPPoly(pp)
    d = [pp.derivative(r) for r in range(3)]
    for s in (0.0, 0.37, 1.0):  # inside: scipy's values and derivatives
        want = np.concatenate([d[r](s) for r in range(3)])
        np.testing.assert_allclose(fast.values(s, 2), want, rtol=1e-13, atol=1e-13)
        assert fast.values(s, 1) == fast.values(s, 2)[:6]
    for s in (-0.04, 1.07):  # within the margin (0.1): second-order Taylor at the end
        end = 0.0 if s < 0 else 1.0
        h = s - end
        v, v1, v2 = (d[r](end) for r in range(3))
        want = np.concatenate([v + v1 * h + 0.5 * v2 * h * h, v1 + v2 * h, v2])
        np.testing.assert_allclose(fast.values(s, 2), want, rtol=1e-13, atol=1e-13)
    v, v1, v2 = (d[r](1.0) for r in range(3))  # beyond: held at the margin, no slope
    held = fast.values(1.5, 2)
    np.testing.assert_allclose(held[:3], v + 0.1 * v1 + 0.005 * v2, rtol=1e-13, atol=1e-13)
    assert held[3:] == [0.0] * 6


def test_reference_signals_in_one_lookup_equal_the_separate_splines(cs_gait):
    ref = GaitReference(cs_gait)
    for t in np.linspace(-0.05, cs_gait.step_time + 0.05, 11):
        u, q, dq = ref.input_and_state(float(t))
        np.testing.assert_allclose(u, ref._u.eval(float(t))[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(q, ref._q.eval(float(t))[0], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dq, ref._dq.eval(float(t))[0], rtol=1e-13, atol=1e-13)


def test_newton_line_search_without_variational_trials_finds_a_true_fixed_point(
    cs_gait, monkeypatch
):
    # from this guess Newton shortens its steps (the walker settles on another cycle
    # of the replay); the shortened trials skip the variational equations
    system = reference_system(cs_gait)
    ctrl = make_controller("feedforward", cs_gait)
    calls: list[bool] = []

    def counted(*args, **kwargs):
        calls.append(kwargs.get("jacobian", True))
        return poincare_map(*args, **kwargs)

    monkeypatch.setattr(limit_cycle, "poincare_map", counted)
    guess = cs_gait.start_state + np.array([-0.03, 0.03, 0.0, 0.0])
    lc = limit_cycle.newton_limit_cycle(
        system, ctrl, guess, tol=1e-9, t_max=5.0, jacobian_error_control=False
    )
    monkeypatch.undo()
    assert calls.count(False) > 0
    # a fixed point of the plain map, with the multipliers of its finite-difference Jacobian
    x_next = poincare_map(system, ctrl, lc.post_impact, jacobian=False).x_next
    np.testing.assert_allclose(x_next, lc.post_impact, atol=1e-8)
    fd = finite_difference_poincare_jacobian(system, ctrl, lc.post_impact, step=1e-5)
    moduli = np.sort(np.abs(np.linalg.eigvals(fd)))[::-1]
    np.testing.assert_allclose(np.abs(lc.floquet_multipliers), moduli, rtol=1e-5, atol=1e-6)


def _full_walk_verdict(devs: np.ndarray, tol: float) -> bool:
    """The convergence test of the module docstring on a whole walk's deviations."""
    if np.any(devs < tol):
        return True
    ratio = (devs[-1] / devs[-6]) ** 0.2
    return bool(ratio < GEOMETRIC_RATIO and devs[-1] < 0.1 * devs[0])


def test_linear_verdict_never_predicts_a_success_the_full_walk_refuses():
    # walks that follow a linear map exactly: the whole walk is known, and the early
    # verdict (from its first step) must agree with the test applied to all of it
    system = compass_gait_system(actuation="full")
    sec = system.section
    zs = np.array([0.3, -1.1, -0.4])
    xs = sec.chart(zs)
    tmat = sec.chart_jacobian()
    rng = np.random.default_rng(7)
    predicted = 0
    for rho in (0.2, 0.5, 0.8, 0.9, 0.93, 0.97, 1.0, 1.3):
        for _ in range(6):
            # contracting and expanding maps, some with non-normal transients
            q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            jz = q @ np.diag(rho * rng.uniform(0.3, 1.0, 3)) @ q.T
            jz += np.triu(rng.standard_normal((3, 3)), 1) * rng.uniform(0.0, 0.5)
            e0 = rng.standard_normal(3) * 1e-3
            es = [e0]
            for _ in range(25):
                es.append(jz @ es[-1])
            devs = np.array([float(np.max(np.abs(tmat @ e))) for e in es])
            full = _full_walk_verdict(devs, 1e-6)
            x0, x1 = sec.chart(zs + es[0]), sec.chart(zs + es[1])
            early = _linear_verdict(system, jz, x0, x1, xs, list(devs[:2]), 25, 1e-6)
            if early is not None:
                predicted += 1
                assert full, (rho, early)
    assert predicted > 10  # the contracting maps are decided early


def test_linear_verdict_refuses_a_step_off_the_linearization():
    system = compass_gait_system(actuation="full")
    sec = system.section
    zs = np.array([0.3, -1.1, -0.4])
    xs = sec.chart(zs)
    jz = 0.5 * np.eye(3)
    e0 = np.array([1e-3, 0.0, 0.0])
    on = _linear_verdict(system, jz, sec.chart(zs + e0), sec.chart(zs + jz @ e0), xs,
                         [1e-3, 5e-4], 25, 1e-6)  # fmt: skip
    assert on == "converged"
    # the same deviations, but the step went elsewhere than the linear map says
    off = sec.chart(zs + np.array([0.0, 5e-4, 0.0]))
    assert _linear_verdict(system, jz, sec.chart(zs + e0), off, xs, [1e-3, 5e-4], 25, 1e-6) is None
    # too far from the cycle to trust the linearization
    big = np.array([0.05, 0.0, 0.0])
    assert (
        _linear_verdict(
            system, jz, sec.chart(zs + big), sec.chart(zs + jz @ big), xs, [0.05, 0.025], 25, 1e-6
        )  # fmt: skip
        is None
    )


@pytest.fixture(scope="module")
def optimal_feedforward():
    gait = load_gait("optimal-full")
    system = reference_system(gait)
    ctrl = make_controller("feedforward", gait)
    fl = floquet_analysis(system, ctrl, gait.start_state)
    assert fl.cycle is not None
    return system, ctrl, fl


@pytest.mark.parametrize(
    ("coordinate", "offset"),
    [
        ("theta_s", 0.003),  # converges slowly (rho = 0.73): geometric after 25 steps
        ("theta_s", 0.0059),  # falls
        ("dtheta_ns", -0.03),  # converges
    ],
)
def test_early_verdict_of_a_walk_equals_the_full_walk(optimal_feedforward, coordinate, offset):
    system, ctrl, fl = optimal_feedforward
    sec = system.section
    z = sec.coordinates(fl.fixed_point)
    z[sec.coordinate_names.index(coordinate)] += offset
    full = run_steps(system, ctrl, sec.chart(z), fl.fixed_point)
    early = run_steps(
        system, ctrl, sec.chart(z), fl.fixed_point, linearization=fl.cycle.poincare_jacobian
    )
    assert early.converged == full.converged
    if full.converged:
        assert early.steps < full.steps
    else:
        assert early.status == full.status and early.steps == full.steps

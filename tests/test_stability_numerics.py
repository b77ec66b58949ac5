"""The cheaper numerics of the stability analysis against their full-cost counterparts:
walks without dense output, variational equations on the state's steps, and the stacked
reference signals of the controllers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import PPoly

from compass_dmoc.periodic import controlled_symmetries_limit_cycle, poincare_map
from compass_dmoc.simulation import simulate_hybrid
from compass_dmoc.stability import finite_difference_poincare_jacobian, floquet_analysis
from compass_dmoc.tracking import (
    GaitReference,
    _ScalarPPoly,
    _stacked,
    make_controller,
    reference_system,
)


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


def test_jacobian_on_the_state_steps_matches_finite_differences(cs_gait):
    system = reference_system(cs_gait)
    ctrl = make_controller("pd-time", cs_gait)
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
    both = _ScalarPPoly(_stacked(quartic, quintic))
    for s in (0.0, 0.13, 0.5, 0.999, 1.0):
        v, d1, d2 = both.eval(s, 2)
        for order, got in enumerate((v, d1, d2)):
            want = np.concatenate([quartic.derivative(order)(s), quintic.derivative(order)(s)])
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    assert _stacked(quintic, PPoly(quintic.c, x + 1.0)) is None


def test_reference_signals_in_one_lookup_equal_the_separate_splines(cs_gait):
    ref = GaitReference(cs_gait)
    for t in np.linspace(-0.05, cs_gait.step_time + 0.05, 11):
        u, q, dq = ref.input_and_state(float(t))
        np.testing.assert_allclose(u, ref._u.eval(float(t))[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(q, ref._q.eval(float(t))[0], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dq, ref._dq.eval(float(t))[0], rtol=1e-13, atol=1e-13)

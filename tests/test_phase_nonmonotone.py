"""Phase-indexed tracking of a gait whose stance angle is not monotone (linear phase).

The gait is the session-2 fully actuated DMOC optimum (N = 24, interval-work cost,
``tests/data/optimal_full_interval_work.npz``): its ``theta_s`` rises from 0.0295 to
0.0326 rad between nodes 9 and 10, so ``theta_s`` is no phase variable; the linear phase
``phi = theta_s - kappa theta_ns`` of :class:`compass_dmoc.control.reference.GaitReference` is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from compass_dmoc.analysis.cost_of_transport import tracking_cost
from compass_dmoc.analysis.floquet import (
    finite_difference_poincare_jacobian,
    floquet_analysis,
    run_steps,
)
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.feedback import PhaseTracking
from compass_dmoc.control.gains import DEFAULT_LINEAR_PHASE_GAINS, PhaseGains
from compass_dmoc.control.reference import GaitReference, GaitReferenceError, reference_system
from compass_dmoc.gait_file import Gait

DATA = Path(__file__).parent / "data" / "optimal_full_interval_work.npz"


@pytest.fixture(scope="module")
def gait() -> Gait:
    return Gait.load(DATA)


@pytest.fixture(scope="module")
def closed_loop(gait):
    """The default phase controller on the gait and its closed-loop fixed point."""
    system = reference_system(gait)
    ctrl = make_controller("phase", gait)
    return system, ctrl, floquet_analysis(system, ctrl, gait.start_state)


def test_the_gait_needs_a_linear_phase(gait):
    assert not np.all(np.diff(gait.q[:, 0]) < 0.0)  # theta_s is not monotone
    stance = GaitReference(gait, phase="stance")  # a time-indexed reference still
    assert not stance.phase_indexable
    with pytest.raises(GaitReferenceError, match="does not decrease strictly"):
        make_controller("phase", stance)
    ref = GaitReference(gait)
    assert ref.phase_variable == "linear" and ref.phase_indexable
    phi = gait.q @ ref.phase_direction
    assert np.all(np.diff(phi) < 0.0)
    # every chord and spline tangent lies strictly within 90 degrees of -c
    w = -ref.phase_direction / np.linalg.norm(ref.phase_direction)
    ang = ref.tangent_angles()
    cosines = np.cos(ang) * w[0] + np.sin(ang) * w[1]
    assert cosines.min() == pytest.approx(np.sin(np.radians(ref.phase_margin)), abs=1e-9)
    # interior nodes (outside the 1 % end clamps) map back to their times
    for k in (3, 9, 10, 12, 20):
        tau, _, _ = ref.phase_time(float(phi[k]))
        assert tau == pytest.approx(gait.time[k], abs=1e-10)


def _brute_force_max_margin(directions: np.ndarray) -> tuple[float, float]:
    """``(kappa, margin [deg])`` maximizing ``min_j asin(w . v_j)`` over unit vectors ``w``,
    ``w`` = -c / |c|, c = (1, -kappa): a scan of 0.1 degree steps, then a bounded 1-D search
    around the best (the minimum of cosines is concave where it is positive)."""
    v = directions / np.linalg.norm(directions, axis=1)[:, None]

    def margin(angle: float) -> float:
        return float(np.degrees(np.arcsin(np.min(v @ [np.cos(angle), np.sin(angle)]))))

    grid = np.linspace(-np.pi, np.pi, 3601)
    scan = np.degrees(np.arcsin(np.min(np.stack([np.cos(grid), np.sin(grid)], 1) @ v.T, 1)))
    i = int(np.argmax(scan))
    best = minimize_scalar(
        lambda a: -margin(a),
        bounds=(grid[i - 1], grid[i + 1]),
        method="bounded",
        options={"xatol": 1e-10},
    )
    assert np.cos(best.x) < 0.0  # theta_s falls along w: c = (1, -kappa) exists
    return float(-np.tan(best.x)), -float(best.fun)


def test_phase_slope_is_the_brute_force_max_margin_direction(gait):
    """kappa and its margin, recomputed by a search over directions: the reference's velocity
    by central differences of its positions on a grid 5x finer than the one the code uses."""
    ref = GaitReference(gait)
    ts = np.linspace(0.0, gait.step_time, 100 * gait.intervals + 1)
    h = 1e-6
    tangents = np.array(
        [ref.state(min(t + h, gait.step_time))[0] - ref.state(max(t - h, 0.0))[0] for t in ts]
    )
    kappa, margin = _brute_force_max_margin(np.vstack([np.diff(gait.q, axis=0), tangents]))
    # the finer grid finds the continuous tangent field's margin, a little smaller
    assert ref.phase_slope == pytest.approx(kappa, abs=1e-3)
    assert ref.phase_margin == pytest.approx(margin, abs=0.02)
    assert margin > 10.0  # the linear phase is well defined, not marginal
    # on the code's own directions the search and the closed form (bisector of the smallest
    # arc) are the same optimum
    kappa_same, margin_same = _brute_force_max_margin(
        np.stack([np.cos(ref.tangent_angles()), np.sin(ref.tangent_angles())], 1)
    )
    assert ref.phase_slope == pytest.approx(kappa_same, abs=1e-6)
    assert ref.phase_margin == pytest.approx(margin_same, abs=1e-6)


def test_reversed_phase_is_refused(gait):
    """The mirrored slope theta_s + kappa theta_ns rises between nodes 9 and 10."""
    kappa = GaitReference(gait).phase_slope
    with pytest.raises(GaitReferenceError, match="does not decrease strictly"):
        make_controller("phase", GaitReference(gait, phase_slope=-kappa))


@pytest.mark.parametrize("name", ["phase", "feedforward-phase"])
def test_linear_phase_jacobians_match_finite_differences(name, gait):
    ctrl = make_controller(name, gait)
    ref = ctrl.reference
    lo, hi = ref._phi_range
    rng = np.random.default_rng(5)
    states = [np.concatenate([gait.q[k], gait.dq[k]]) for k in (0, 4, 9, 10, 17, 24)]
    states += [s + 0.03 * rng.standard_normal(4) for s in states]
    # inside the end clamps and past the ends (the feed-forward fade), both sides
    for phi in (hi - 0.004, hi + 0.003, hi + 0.05, lo + 0.002, lo - 0.004):
        q_ns = 0.1 * np.sign(phi)
        states.append(np.array([phi + ref.phase_slope * q_ns, q_ns, -0.6, 0.4]))
    for x in states:
        jac = ctrl.jacobian(0.3, x)
        fd = np.empty_like(jac)
        for j in range(4):
            e = np.zeros(4)
            e[j] = 1e-7
            fd[:, j] = (ctrl(0.3, x + e) - ctrl(0.3, x - e)) / 2e-7
        scale = max(1.0, float(np.max(np.abs(jac))))
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-5 * scale, err_msg=f"x={x}")


def test_phase_tracking_is_stable_and_converges_from_5_centiradians(gait, closed_loop):
    system, ctrl, fl = closed_loop
    print("gains", ctrl.gains, "|multipliers|", np.abs(fl.multipliers))
    assert ctrl.gains["phase_variable"] == "linear"
    assert ctrl.phase_gains == DEFAULT_LINEAR_PHASE_GAINS["full"]
    assert fl.status == "ok" and fl.stable and np.all(np.abs(fl.multipliers) < 1.0)
    assert fl.spectral_radius < 0.1  # 0.043 measured
    # the closed loop walks the reference's step (0.35 m) near its start state
    assert fl.cycle.step_length == pytest.approx(0.35, abs=2e-3)
    assert np.max(np.abs(fl.fixed_point - gait.start_state)) < 0.01
    # the exact Poincare Jacobian agrees with central differences of simulated steps
    dp = fl.cycle.poincare_jacobian
    fd = finite_difference_poincare_jacobian(system, ctrl, fl.fixed_point, step=1e-5)
    np.testing.assert_allclose(dp, fd, atol=2e-4)
    for sign in (1.0, -1.0):
        z = system.section.coordinates(fl.fixed_point)
        z[0] += sign * 0.05  # 0.05 rad on theta_s (theta_ns moves with it on the section)
        run = run_steps(system, ctrl, system.section.chart(z), fl.fixed_point, n_steps=25)
        assert run.converged, (sign, run.status, run.deviations)
    cost = tracking_cost(system, ctrl, fl.fixed_point, 2)
    print("eta over 2 steps", cost.eta)
    assert cost.status == "completed" and cost.steps == 2
    assert 0.05 < cost.eta < 0.1  # 0.0756 over 20 steps (the gait's discrete eta: 0.0085)


def test_planted_reversed_phase_rate_feedback_is_reported_unstable(gait):
    """kv < 0 pushes the phase rate away from the reference's: no stable cycle."""
    system = reference_system(gait)
    ctrl = PhaseTracking(gait, PhaseGains(kp=60.0, kd=18.0, kv=-60.0))
    fl = floquet_analysis(system, ctrl, gait.start_state)
    print(fl.status, fl.spectral_radius)
    assert not fl.stable and fl.spectral_radius > 1.0


def test_cli_phase_controller_on_the_gait(tmp_path, capsys):
    import json

    from compass_dmoc.cli import main

    out = tmp_path / "phase.json"
    args = ["stability", str(DATA), "--controller", "phase", "--quick", "--steps", "1"]
    assert main([*args, "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["gains"]["phase_variable"] == "linear"
    assert report["floquet"]["stable"] and report["floquet"]["spectral_radius"] < 0.1
    assert "stable (rho = 0.04" in capsys.readouterr().out
    assert main([*args, "--phase", "stance"]) == 2
    assert "does not decrease strictly" in capsys.readouterr().err

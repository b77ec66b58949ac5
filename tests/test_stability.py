"""Stability analysis: Floquet multipliers, basin slices, pushes, model errors, cost of tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compass_dmoc.analysis.basins import basin_radii
from compass_dmoc.analysis.cost_of_transport import (
    absolute_work,
    flow_cost,
    gait_eta,
    tracking_cost,
)
from compass_dmoc.analysis.floquet import (
    finite_difference_poincare_jacobian,
    floquet_analysis,
    run_steps,
)
from compass_dmoc.analysis.pushes import hip_impulse_velocity_change, push_response
from compass_dmoc.analysis.robustness import robustness
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.reference import reference_system
from compass_dmoc.control.symmetries import ControlledSymmetries, controlled_symmetries_limit_cycle
from compass_dmoc.hybrid import compass_gait_system, step_length
from compass_dmoc.hybrid.simulation import simulate_hybrid
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters


@pytest.fixture(scope="module")
def cs_cycle():
    return controlled_symmetries_limit_cycle(CompassParameters(), actuation="full")


@pytest.fixture(scope="module")
def cs_full(cs_cycle):
    return cs_cycle.to_gait(200, "controlled-symmetries")


def test_cs_multipliers_agree_with_periodic_module_and_finite_differences(cs_cycle, cs_full):
    system = compass_gait_system(CompassParameters(), actuation="full")
    ctrl = ControlledSymmetries(system.model, PAPER_GAMMA, "full")
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    ref = np.sort_complex(cs_cycle.floquet_multipliers)
    np.testing.assert_allclose(np.sort_complex(fl.multipliers), ref, atol=1e-8)
    fd = finite_difference_poincare_jacobian(system, ctrl, fl.fixed_point)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(fd)), ref, atol=1e-5)
    print("CS |multipliers|:", np.abs(fl.multipliers))


def test_tracking_poincare_jacobian_is_exact(cs_full):
    """The exact Jacobian (variational + saltation with the controller's du/dx) equals
    central differences of simulated steps for the phase controller."""
    system = reference_system(cs_full)
    ctrl = make_controller("phase", cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    assert fl.cycle is not None
    # step 1e-4: the stiff closed loop's simulated map carries ~1e-10 of integration noise,
    # which a 1e-6 step would amplify to 1e-4 (measured: 1e-4 -> 4e-7, 1e-6 -> 9e-5)
    fd = finite_difference_poincare_jacobian(system, ctrl, fl.fixed_point, step=1e-4)
    np.testing.assert_allclose(fl.cycle.poincare_jacobian, fd, atol=2e-6)


def _independent_abs_work(system, ctrl, iv, n=4001):
    t = np.linspace(iv.t0, iv.t1, n)
    x = iv.state(t)
    u = np.array([ctrl(tk - iv.t0, xk) for tk, xk in zip(t, x, strict=True)])
    p = np.einsum("ki,ij,kj->k", x[:, 2:], system.input_map, u)
    return float(np.trapezoid(np.abs(p), t))


def test_cost_of_tracking_is_computed_from_the_simulated_steps(cs_full):
    system = reference_system(cs_full)
    ctrl = make_controller("pd-time", cs_full)
    x0 = cs_full.start_state.copy()
    x0[2] += 0.05  # a transient: the steps differ from one another
    flow = simulate_hybrid(system, ctrl, x0, n_steps=20, t_max=100.0)
    cost = flow_cost(system, ctrl, flow)
    assert cost.steps == 20
    # signed work of our |p| quadrature = the simulator's own work quadrature
    np.testing.assert_allclose(
        cost.step_net_work, [iv.cost["work"] for iv in flow.intervals], rtol=1e-7, atol=1e-9
    )
    abs_work = [_independent_abs_work(system, ctrl, iv) for iv in flow.intervals]
    dist = sum(step_length(system.params, iv.pre_impact) for iv in flow.intervals)
    eta = sum(abs_work) / (system.params.weight * dist)
    assert cost.distance == pytest.approx(dist, rel=1e-12)
    assert cost.eta == pytest.approx(eta, rel=1e-5)
    assert np.all(cost.step_absolute_work >= np.abs(cost.step_net_work) - 1e-12)


def test_per_actuator_absolute_work_against_a_dense_trapezoid(cs_full):
    # the controlled-symmetries step tracked with ankle and hip: sum_i int |p_i| dt by our
    # sign-split Gauss quadrature against a 4001-point trapezoid; never below int |p| dt
    system = reference_system(cs_full)
    ctrl = make_controller("pd-time", cs_full)
    flow = simulate_hybrid(system, ctrl, cs_full.start_state, n_steps=1, t_max=5.0)
    iv = flow.intervals[0]
    total, net = absolute_work(system, ctrl, iv)
    per, net_per = absolute_work(system, ctrl, iv, per_actuator=True)
    t = np.linspace(iv.t0, iv.t1, 4001)
    x = iv.state(t)
    u = np.array([ctrl(tk - iv.t0, xk) for tk, xk in zip(t, x, strict=True)])
    p_i = (x[:, 2:] @ system.input_map) * u
    assert per == pytest.approx(float(np.trapezoid(np.abs(p_i), t, axis=0).sum()), rel=1e-5)
    assert net_per == pytest.approx(net, rel=1e-9)
    assert per >= total - 1e-12


def test_nominal_tracking_reproduces_the_gait_eta(cs_full):
    system = reference_system(cs_full)
    for name, steps in (("pd-time", 20), ("phase", 8)):
        cost = tracking_cost(system, make_controller(name, cs_full), cs_full.start_state, steps)
        assert cost.steps == steps
        print(name, "eta 20 steps", cost.eta, "gait eta", gait_eta(cs_full))
        assert cost.eta == pytest.approx(gait_eta(cs_full), rel=2e-4)


def test_basin_bisection_brackets_the_boundary(cs_full):
    system = reference_system(cs_full)
    ctrl = make_controller("feedforward", cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    (slice_,) = [
        s
        for s in basin_radii(
            system, ctrl, fl.fixed_point, coordinates=["dtheta_ns"], r_max=3.0, iterations=4
        )
        if s.sign == 1
    ]
    assert not slice_.at_limit and 0.0 < slice_.radius < slice_.first_failure <= 3.0
    z = system.section.coordinates(fl.fixed_point)
    inside, outside = z.copy(), z.copy()
    inside[2] += slice_.radius
    outside[2] += slice_.first_failure
    assert run_steps(system, ctrl, system.section.chart(inside), fl.fixed_point).converged
    assert not run_steps(system, ctrl, system.section.chart(outside), fl.fixed_point).converged


def test_hip_impulse_is_the_model_velocity_change(cs_full):
    system = reference_system(cs_full)
    q = np.array([0.1, -0.2])
    p = np.array([3.0, 0.0])
    dv = hip_impulse_velocity_change(system, q, p)

    # generalized impulse = J^T P with J the derivative of the hip position
    def hip(th):
        return np.array([-np.sin(th[0]), np.cos(th[0])])

    jac = np.column_stack([(hip(q + e) - hip(q - e)) / 2e-7 for e in np.eye(2) * 1e-7])
    np.testing.assert_allclose(system.model.mass_matrix(q) @ dv, jac.T @ p, atol=1e-7)
    # the swing leg gets no direct impulse, but moves through the coupling
    assert abs(dv[0]) > 0 and abs(dv[1]) > 0


def test_push_recovery_small_recovers_large_fails(cs_full):
    system = reference_system(cs_full)
    ctrl = make_controller("phase", cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    assert fl.cycle is not None
    small = push_response(system, ctrl, fl.cycle, 2.0)
    assert small.converged and small.deviations[0] > 0.05
    huge = push_response(system, ctrl, fl.cycle, 60.0)
    assert not huge.converged


def test_model_error_leg_length(cs_full):
    system = reference_system(cs_full)
    ctrl = make_controller("pd-time", cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    (case,) = robustness(system, ctrl, fl.fixed_point, cases=[("leg_length", 0.1)], n_steps=10)
    assert case.walks and case.settled.stable
    assert case.shift > 1e-3  # the walker settles elsewhere on the longer-legged plant
    nominal = gait_eta(cs_full)
    assert math.isfinite(case.cost.eta) and abs(case.cost.eta - nominal) > 1e-3 * nominal
    assert case.cost.weight == pytest.approx(system.params.weight)


def test_cli_quick_run_and_user_errors(tmp_path, capsys):
    import json

    from compass_dmoc.cli import main

    out = tmp_path / "s.json"
    code = main(
        ["stability", "controlled-symmetries", "--controller", "pd-time", "--quick",
         "--steps", "3", "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    data = json.loads(out.read_text())
    assert data["floquet"]["stable"] and data["floquet"]["spectral_radius"] < 1.0
    assert data["gains"]["kp_N_m_per_rad"] == [800.0, 120.0]
    assert "stable (rho =" in capsys.readouterr().out
    assert main(["stability", "no-such-gait"]) == 2
    assert main(["stability", "passive", "--controller", "pd-time", "--kp", "1,2"]) == 2
    assert "--kp and --kd" in capsys.readouterr().err


def test_figures_have_labelled_axes(cs_full):
    from compass_dmoc.analysis.basins import BasinGrid, BasinSlice
    from compass_dmoc.analysis.floquet import ConvergenceRun
    from compass_dmoc.plots.figure import new_figure
    from compass_dmoc.plots.stability import (
        plot_basin_grid,
        plot_basin_radii,
        plot_multipliers,
        plot_push_recovery,
        plot_stability_tradeoff,
    )

    fig = new_figure()
    axes = [fig.add_subplot(2, 3, i + 1) for i in range(5)]
    plot_multipliers(axes[0], {"a": np.array([0.5 + 0.2j, 0.5 - 0.2j, 0.1])})
    plot_basin_radii(axes[1], {"a": [BasinSlice("theta_s", 1, 0.1, "rad", False, 0.2, "fell")]})
    grid = BasinGrid(
        ("theta_s", "dtheta_ns"), np.linspace(-1, 1, 3), np.linspace(-1, 1, 3),
        np.eye(3, dtype=bool), np.zeros((3, 3), int),
    )  # fmt: skip
    plot_basin_grid(axes[2], grid)
    plot_push_recovery(axes[3], {1.0: ConvergenceRun(True, "converged", 2, np.array([1, 0.1]), "")})
    plot_stability_tradeoff(axes[4], [(0.5, 0.03), (0.9, 0.05)], [(0.5, 0.03)])
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_legend() is not None
    assert "(rad)" in axes[2].get_xlabel() and "rad/s" in axes[2].get_ylabel()


def test_pareto_front_and_constrained_choice(cs_full):
    from compass_dmoc.design.tradeoff import (
        TradeoffPoint,
        pareto_front,
        stability_constrained_choice,
    )

    pts = [
        TradeoffPoint(label, cs_full, eta, rho, "feedforward")
        for label, eta, rho in [
            ("a", 0.02, 0.9),
            ("b", 0.03, 0.5),
            ("c", 0.04, 0.6),
            ("d", 0.01, math.inf),
        ]
    ]
    assert [p.label for p in pareto_front(pts)] == ["b", "a"]  # c is dominated by b
    assert stability_constrained_choice(pts, 0.95).label == "a"
    assert stability_constrained_choice(pts, 0.55).label == "b"
    assert stability_constrained_choice(pts, 0.1) is None


def test_stability_tradeoff_over_controlled_symmetries_family():
    from compass_dmoc.design.tradeoff import controlled_symmetries_family, stability_tradeoff

    pts = stability_tradeoff(controlled_symmetries_family([0.04, 0.1]), "feedforward")
    # controlled symmetries mimics a slope gamma: eta = gamma to 1e-3 relative ...
    assert pts[0].eta == pytest.approx(0.04, rel=2e-3) and pts[1].eta == pytest.approx(
        0.1, rel=2e-3
    )
    # ... and its open-loop replay loses stability on the steeper equivalent slope
    assert pts[0].spectral_radius < 1.0 < pts[1].spectral_radius


def test_stability_aware_gait_is_periodic_and_respects_the_bound(cs_full):
    from compass_dmoc.design.stable_gait import stability_aware_gait
    from compass_dmoc.hybrid import impact_map

    res = stability_aware_gait(cs_full, 0.9, knots=4, max_iterations=1)
    print(res.to_dict())
    assert res.gait is not None and res.iterations == 1
    assert res.spectral_radius <= 0.9 and res.step_length >= 0.35
    assert res.eta < gait_eta(cs_full)  # the bound is not active at the start: eta falls
    system = reference_system(res.gait)
    np.testing.assert_allclose(
        impact_map(system.model, res.gait.end_state), res.gait.start_state, atol=1e-9
    )
    # independent re-check: replaying the returned gait file gives the same cycle and rho
    fl = floquet_analysis(system, make_controller("feedforward", res.gait), res.gait.start_state)
    assert fl.spectral_radius == pytest.approx(res.spectral_radius, abs=2e-3)
    cost = tracking_cost(system, make_controller("feedforward", res.gait), fl.fixed_point, 3)
    assert cost.eta == pytest.approx(res.eta, rel=2e-3)


def test_cli_stability_aware_option(tmp_path):
    import json

    from compass_dmoc.cli import main

    out = tmp_path / "sa.json"
    args = ["stability", "controlled-symmetries", "--rho-max", "0.9", "--knots", "4"]
    assert main([*args, "--iterations", "1", "--json", str(out), "--npz-dir", str(tmp_path)]) == 0
    (res,) = json.loads(out.read_text())["stability_aware"]
    assert res["spectral_radius"] <= 0.9 and res["eta"] < 0.0628
    assert (tmp_path / "stability_aware_rho_0.9.npz").is_file()
    assert main(["stability", "controlled-symmetries", "--rho-max", "0,1"]) == 2


def test_basin_grid_marks_the_fixed_point_and_a_far_state(cs_full):
    from compass_dmoc.analysis.basins import basin_grid

    system = reference_system(cs_full)
    ctrl = make_controller("feedforward", cs_full)
    fl = floquet_analysis(system, ctrl, cs_full.start_state)
    grid = basin_grid(system, ctrl, fl.fixed_point, extent=(0.3, 1.5), n=3)
    assert grid.converged.shape == (3, 3)
    assert grid.converged[1, 1]  # zero perturbation: the fixed point itself
    assert not grid.converged[0, 2]  # 0.3 rad, -1.5 rad/s: far outside (basin ~0.02 rad)


def test_cli_all_controllers_on_the_optimal_gait_writes_the_table(tmp_path, capsys):
    """``--controller all --json``: the gait x controller table of the closing note. The
    DMOC optimum (endpoint-power cost) is replayed with its piecewise-constant torques and
    is open-loop stable (rho 0.73, measured); every tracker keeps it stable."""
    import json

    from compass_dmoc.cli import main

    out = tmp_path / "all.json"
    args = ["stability", "optimal-full", "--controller", "all", "--quick", "--steps", "1"]
    assert main([*args, "--json", str(out)]) == 0
    captured = capsys.readouterr()
    assert "| max_abs_multiplier |" in captured.out
    table = {row["controller"]: row for row in json.loads(out.read_text())["table"]}
    assert set(table) == {"feedforward", "feedforward-phase", "pd-time", "phase", "lqr-time"}
    assert table["feedforward"]["interpolation"] == "piecewise-constant"
    assert 0.5 < table["feedforward"]["max_abs_multiplier"] < 0.9
    for name in ("lqr-time", "pd-time", "phase"):
        assert table[name]["max_abs_multiplier"] < 0.2, name
    # the LQR feedback vanishes on the replay's own cycle: the same cost of transport
    assert table["lqr-time"]["eta_nominal"] == pytest.approx(
        table["feedforward"]["eta_nominal"], rel=1e-6
    )
    bad = ["stability", "optimal-full", "--controller", "lqr-time"]
    assert main([*bad, "--lqr-q", "1,2"]) == 2
    assert "--lqr-q needs 4" in capsys.readouterr().err
    assert main([*bad, "--kp", "1,2", "--kd", "1,2"]) == 2
    assert main(["stability", "optimal-full", "--controller", "pd-time", "--lqr-r", "1"]) == 2

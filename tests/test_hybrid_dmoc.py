"""Simple Hybrid DMOC, one-shot formulation: derivatives, guard/reset at the optimum,
validation and bad requests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compass_dmoc import discrete as dm
from compass_dmoc.analysis import guard_check, validate_gait
from compass_dmoc.cli import main
from compass_dmoc.conventions import LEG_SWAP
from compass_dmoc.design import optimize_gait, solve_one_shot
from compass_dmoc.discrete import nodal_from_averages, slot_time_step_derivatives
from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid import (
    closed_form_impact_map,
    ground_distance,
    ground_distance_gradient,
    ground_distance_hessian_diagonal,
    impact_map,
    impact_velocity_matrix_derivatives,
    swing_foot_height,
    swing_foot_height_gradient,
    swing_foot_height_hessian_diagonal,
    swing_foot_height_third_diagonal,
)
from compass_dmoc.model import AnalyticCompassModel, PinocchioCompassModel
from compass_dmoc.ocp import (
    GaitBounds,
    GaitRequestError,
    GaitSettings,
    PeriodicGaitProblem,
)
from compass_dmoc.parameters import CompassParameters

PARAMS = CompassParameters()
MODEL = AnalyticCompassModel(PARAMS)


def _fd(fun, x, eps=1e-6):  # central differences, columns = d/dx_i
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = eps
        cols.append((np.asarray(fun(x + e)) - np.asarray(fun(x - e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_foot_height_and_step_length_derivatives_match_finite_differences() -> None:
    p = PARAMS.with_(slope=0.05)
    q = np.array([[0.3, -0.2], [-0.25, 0.4], [0.1, 0.1]])
    eps = 1e-6
    pairs = [
        (swing_foot_height, swing_foot_height_gradient),
        (ground_distance, ground_distance_gradient),
    ]
    diagonals = [
        (swing_foot_height_gradient, swing_foot_height_hessian_diagonal),
        (swing_foot_height_hessian_diagonal, swing_foot_height_third_diagonal),
        (ground_distance_gradient, ground_distance_hessian_diagonal),
    ]
    for i in range(2):
        e = np.zeros(2)
        e[i] = eps
        for f, grad in pairs:
            fd = (f(p, q + e) - f(p, q - e)) / (2 * eps)
            np.testing.assert_allclose(grad(p, q)[:, i], fd, rtol=0, atol=1e-8)
        for grad, diag in diagonals:
            # each component depends on its own angle only: the derivative is diagonal
            fd = (grad(p, q + e) - grad(p, q - e)) / (2 * eps)
            np.testing.assert_allclose(diag(p, q)[:, i], fd[:, i], rtol=0, atol=1e-8)
            np.testing.assert_allclose(fd[:, 1 - i], 0.0, atol=1e-8)


def test_time_step_derivatives_match_finite_differences() -> None:
    rng = np.random.default_rng(1)
    q0, q1, h = rng.uniform(-0.4, 0.4, 2), rng.uniform(-0.4, 0.4, 2), 0.04
    d1h, d2h, d1hx, d2hx, d1hh, d2hh = slot_time_step_derivatives(MODEL, q0, q1, h)
    x = np.concatenate([q0, q1])

    def slots(t: float) -> np.ndarray:
        return np.concatenate(
            [
                dm.D1_discrete_lagrangian(MODEL, q0, q1, t),
                dm.D2_discrete_lagrangian(MODEL, q0, q1, t),
            ]
        )

    def dh_of_t(t: float) -> np.ndarray:
        out = slot_time_step_derivatives(MODEL, q0, q1, t)
        return np.concatenate([out[0], out[1]])

    def dh_of_x(xx: np.ndarray) -> np.ndarray:
        out = slot_time_step_derivatives(MODEL, xx[:2], xx[2:], h)
        return np.concatenate([out[0], out[1]])

    eps = 1e-7
    np.testing.assert_allclose(
        np.concatenate([d1h, d2h]), (slots(h + eps) - slots(h - eps)) / (2 * eps), atol=1e-6
    )
    np.testing.assert_allclose(
        np.concatenate([d1hh, d2hh]),
        (dh_of_t(h + eps) - dh_of_t(h - eps)) / (2 * eps),
        rtol=1e-5,
        atol=1e-3,
    )
    np.testing.assert_allclose(np.concatenate([d1hx, d2hx]), _fd(dh_of_x, x), atol=1e-5)


def test_impact_matrix_derivatives_match_finite_differences() -> None:
    q = np.array([-0.25, 0.3])
    p, dp, d2p = impact_velocity_matrix_derivatives(PARAMS, q)

    # P as a function of c = cos(th_s - th_ns): vary the angle difference
    def p_of_c(c: float) -> np.ndarray:
        delta = np.arccos(c)
        return impact_velocity_matrix_derivatives(PARAMS, np.array([delta, 0.0]))[0]

    c = np.cos(q[0] - q[1])
    np.testing.assert_allclose(p, p_of_c(c), atol=1e-13)
    np.testing.assert_allclose(dp, (p_of_c(c + 1e-6) - p_of_c(c - 1e-6)) / 2e-6, atol=1e-7)
    d1 = lambda cc: impact_velocity_matrix_derivatives(PARAMS, np.array([np.arccos(cc), 0.0]))[1]  # noqa: E731
    np.testing.assert_allclose(d2p, (d1(c + 1e-6) - d1(c - 1e-6)) / 2e-6, atol=1e-6)


@pytest.mark.parametrize(
    "quadrature", ["endpoint-power", "interval-work", "endpoint-power-per-actuator"]
)
@pytest.mark.parametrize("actuation", ["full", "under"])
def test_jacobian_gradient_and_hessian_match_finite_differences(
    actuation: str, quadrature: str
) -> None:
    per = quadrature.endswith("-per-actuator")
    settings = GaitSettings(
        actuation=actuation,
        intervals=6,
        cost_quadrature=quadrature.removesuffix("-per-actuator"),
        work_per_actuator=per,
    )
    prob = PeriodicGaitProblem(settings, crossing_node=3)
    rng = np.random.default_rng(2)
    z = prob.default_point() + 0.05 * rng.standard_normal(prob.n_variables)
    jac = prob.jacobian(z).toarray()
    np.testing.assert_allclose(jac, _fd(prob.constraints, z), rtol=0, atol=1e-6)
    np.testing.assert_allclose(prob.gradient(z), _fd(prob.objective, z), rtol=0, atol=1e-9)
    lam = rng.standard_normal(prob.n_equalities)
    hess = prob.lagrangian_hessian(z, lam).toarray()
    np.testing.assert_allclose(hess, hess.T, atol=1e-12)
    grad_l = lambda x: prob.gradient(x) + prob.jacobian(x).T @ lam  # noqa: E731
    np.testing.assert_allclose(hess, _fd(grad_l, z), rtol=0, atol=2e-5 * max(1, abs(hess).max()))


def test_nodal_inputs_from_averages_keep_the_averages_and_the_gauge() -> None:
    ubar = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 0.0]])
    u = nodal_from_averages(ubar)
    np.testing.assert_allclose(0.5 * (u[:-1] + u[1:]), ubar, atol=1e-14)
    np.testing.assert_allclose(((-1.0) ** np.arange(4)) @ u, 0.0, atol=1e-14)


@pytest.fixture(scope="module")
def small_full_solution() -> tuple[PeriodicGaitProblem, np.ndarray, object]:
    settings = GaitSettings(actuation="full", intervals=10, bounds=GaitBounds(max_step_time=1.0))
    return solve_one_shot(settings)


def test_one_shot_optimum_satisfies_guard_reset_and_dynamics(small_full_solution) -> None:  # type: ignore[no-untyped-def]
    prob, z, report = small_full_solution
    assert report.status == "converged", report.message
    v = prob.unpack(z)
    q, u, t = v["q"], v["u"], v["step_time"]
    # guard: heel strike at the last node, foot ahead, coming down
    assert abs(float(swing_foot_height(PARAMS, q[-1]))) <= 1e-8
    assert v["step_length"] >= 0.35 - 1e-9
    assert float(swing_foot_height_gradient(PARAMS, q[-1]) @ v["end_velocity"]) <= -0.01 + 1e-9
    # reset: leg swap and the plastic impact (closed form and Pinocchio's impulse balance)
    np.testing.assert_allclose(q[0], LEG_SWAP @ q[-1], atol=1e-8)
    x_minus = np.concatenate([q[-1], v["end_velocity"]])
    np.testing.assert_allclose(
        v["start_velocity"], closed_form_impact_map(PARAMS, x_minus)[2:], atol=1e-8
    )
    pin_reset = impact_map(PinocchioCompassModel(PARAMS), x_minus)
    np.testing.assert_allclose(v["start_velocity"], pin_reset[2:], atol=1e-8)
    # dynamics re-checked with the discrete-mechanics layer
    h = t / prob.intervals
    assert np.abs(dm.discrete_euler_lagrange_residuals(MODEL, q, u, h, prob.B)).max() <= 1e-8
    start, end = dm.boundary_residuals(
        MODEL, q, u, h, np.concatenate([q[0], v["start_velocity"]]), x_minus, prob.B
    )
    assert max(np.abs(start).max(), np.abs(end).max()) <= 1e-8
    # bounds: time range, torque limit on interval averages, exact |.| split
    assert 0.3 - 1e-9 <= t <= 1.0 + 1e-9
    assert np.abs(0.5 * (u[:-1] + u[1:])).max() <= 100.0 + 1e-6
    assert np.abs(np.minimum(v["work_positive"], v["work_negative"])).max() <= 1e-6
    assert 0.0 < prob.objective(z) < 0.0628  # cheaper than the controlled-symmetries step


def test_validation_catches_a_planted_premature_guard_crossing(small_full_solution) -> None:  # type: ignore[no-untyped-def]
    prob, z, _ = small_full_solution
    gait = prob.to_gait(z)
    node, _, hmin = guard_check(gait)
    assert node is None and hmin >= -1e-9
    q = gait.q.copy()
    k = prob.intervals - 2  # after the legs cross: lower the swing foot through the ground
    q[k, 1] = -q[k, 0] - 0.02  # th_s + th_ns < 0 with the swing leg ahead
    planted = Gait("planted", gait.time, q, gait.dq, gait.u, gait.actuation, gait.params)
    node, _, _ = guard_check(planted)
    assert node == k
    val = validate_gait(planted, 0.1, 0.1)
    assert not val.valid
    assert any("premature guard crossing at node" in r for r in val.reasons)


@pytest.mark.parametrize(
    "bounds, match",
    [
        (dict(min_step_time=1.0, max_step_time=0.5), "step-time range"),
        (dict(torque_limit=0.0), "torque_limit"),
        (dict(torque_limit=-5.0), "torque_limit"),
        (dict(min_step_length=1.95, max_step_length=2.0), "infeasible"),
        (dict(min_step_length=0.5, max_step_length=0.4), "step-length range"),
    ],
)
def test_bad_requests_raise_a_clear_error(bounds: dict, match: str) -> None:
    with pytest.raises(GaitRequestError, match=match):
        PeriodicGaitProblem(GaitSettings(bounds=GaitBounds(**bounds)))


def test_cli_bad_requests_exit_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gait", "--min-step-time", "2", "--max-step-time", "1"]) == 2
    assert main(["gait", "--torque-limit", "0"]) == 2
    assert main(["gait", "--intervals", "2"]) == 2
    err = capsys.readouterr().err
    assert "step-time range" in err and "--torque-limit" in err and "intervals" in err
    assert "Traceback" not in err


def test_optimize_gait_validates_and_serializes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = GaitSettings(actuation="full", intervals=8, bounds=GaitBounds(max_step_time=0.8))
    res = optimize_gait(settings)
    assert res.converged
    v = res.validation
    assert v is not None
    assert v.premature_guard_node is None
    assert v.replay_status == "completed"
    assert np.isfinite(v.replay_state_error) and np.isfinite(v.eta_2N)
    assert res.valid == (not v.reasons)
    d = json.loads(json.dumps(res.to_dict()))
    assert set(d["start_state"]) == {"theta_s", "theta_ns", "dtheta_s", "dtheta_ns"}
    assert set(d["peak_torque_Nm"]) == {"ankle", "hip"}
    assert d["speed_mps"] == pytest.approx(d["step_length_m"] / d["step_time_s"])
    path = res.gait.save(tmp_path / "g.npz")
    back = Gait.load(path)
    np.testing.assert_allclose(back.q, res.gait.q)
    np.testing.assert_allclose(back.end_state, res.end_state)


# -- nested (two-layer) formulation --------------------------------------------------------
def _outer_at_cs(n: int):  # type: ignore[no-untyped-def]
    from compass_dmoc.design import OuterGaitProblem, controlled_symmetries_guess
    from compass_dmoc.ocp import crossing_node, resample_path

    settings = GaitSettings(actuation="full", intervals=n, bounds=GaitBounds(max_step_time=0.8))
    g = controlled_symmetries_guess()
    core = PeriodicGaitProblem(settings, crossing_node=crossing_node(resample_path(g, n)))
    return OuterGaitProblem(core, core.initial_guess(g), hessian_init="identity")


def test_envelope_gradient_matches_finite_differences_of_inner_optima() -> None:
    outer = _outer_at_cs(8)
    p0 = outer.initial_point()[:9]
    sol = outer.solve_inner(p0)
    assert sol.report.status == "converged"
    grad = outer.envelope_gradient(p0)
    eps = 1e-5
    for i in (2, 6, 8):  # theta_s(T), dtheta_s(T), T
        e = np.zeros(9)
        e[i] = eps
        fp = outer.solve_inner(p0 + e, start=sol.x)
        fm = outer.solve_inner(p0 - e, start=sol.x)
        assert fp.report.status == fm.report.status == "converged"
        fd = (fp.value - fm.value) / (2 * eps)
        assert grad[i] == pytest.approx(fd, rel=2e-3, abs=1e-6), i


def test_nested_started_at_the_one_shot_optimum_stays_there(small_full_solution) -> None:  # type: ignore[no-untyped-def]
    from compass_dmoc.design import solve_nested
    from compass_dmoc.solvers import SQPOptions

    # start from trust-constr's (interior-point) one-shot optimum: our active-set SQP's lands
    # exactly on a grazing clearance row, where the inner value function J*(p) has a kink
    # and the envelope gradient is not unique
    prob, z, _ = solve_one_shot(small_full_solution[0].settings, method="trust-constr")
    opts = SQPOptions(max_iterations=3, tol_stationarity=1e-6, qp_eps_abs=1e-10)
    core, zn, rep = solve_nested(prob.settings, prob.to_gait(z), opts, hessian_init="identity")
    assert rep.status == "converged", rep.message
    assert core.objective(zn) == pytest.approx(prob.objective(z), rel=1e-6)
    np.testing.assert_allclose(
        core.unpack(zn)["end_velocity"], prob.unpack(z)["end_velocity"], atol=1e-5
    )
    assert rep.inner_solves >= 1


@pytest.mark.slow
@pytest.mark.timeout(1800)  # the nested solve takes ~9 min with the endpoint-power cost
def test_one_shot_and_nested_reach_the_same_optimum_from_the_same_start() -> None:
    from compass_dmoc.design import solve_nested

    settings = GaitSettings(actuation="full", intervals=8, bounds=GaitBounds(max_step_time=0.8))
    p1, z1, r1 = solve_one_shot(settings)
    p2, z2, r2 = solve_nested(settings)
    # with the endpoint-power cost the nested outer SQP reaches the one-shot optimum (eta
    # equal to 1e-9, measured) but may stop on its iteration limit short of the KKT
    # tolerance; the optimum itself is what must agree
    assert r1.status == "converged"
    assert r2.status in ("converged", "max_iterations"), r2.message
    assert p2.objective(z2) == pytest.approx(p1.objective(z1), rel=1e-6)
    np.testing.assert_allclose(
        p2.unpack(z2)["end_velocity"], p1.unpack(z1)["end_velocity"], atol=1e-5
    )
    assert p2.unpack(z2)["step_time"] == pytest.approx(p1.unpack(z1)["step_time"], abs=1e-6)


# -- multi-start ---------------------------------------------------------------------------
def test_multi_start_is_reproducible_and_executor_independent() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from dask.distributed import Client, LocalCluster

    from compass_dmoc.design import initial_guesses, multi_start

    settings = GaitSettings(actuation="full", intervals=8, bounds=GaitBounds(max_step_time=0.8))
    a = initial_guesses(settings, 4, seed=7)
    b = initial_guesses(settings, 4, seed=7)
    assert [x[0] for x in a] == [x[0] for x in b]
    for (_, ga), (_, gb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ga.q, gb.q)
        np.testing.assert_array_equal(ga.u, gb.u)
    with ProcessPoolExecutor(max_workers=2) as pool:
        res_pool = multi_start(settings, starts=2, seed=7, executor=pool, validate=False)
    with LocalCluster(processes=False, n_workers=1, threads_per_worker=1) as cluster:
        with Client(cluster) as client:
            res_dask = multi_start(
                settings, starts=2, seed=7, executor=client.get_executor(), validate=False
            )
    assert len(res_pool.optima) >= 1
    assert [o.eta for o in res_pool.optima] == pytest.approx([o.eta for o in res_dask.optima],
                                                             rel=1e-9)  # fmt: skip
    etas = [o.eta for o in res_pool.optima]
    assert etas == sorted(etas)
    for x, y in zip(res_pool.optima, res_dask.optima, strict=True):
        np.testing.assert_allclose(x.end_state, y.end_state, atol=1e-8)


def test_sweep_bad_specification_is_a_user_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gait", "--sweep-step-length", "0.1:0.6"]) == 2
    assert main(["gait", "--sweep-step-length", "0.6:0.1:3"]) == 2
    assert main(["gait", "--starts", "0"]) == 2
    err = capsys.readouterr().err
    assert "A:B:K" in err and "--starts" in err and "Traceback" not in err


def test_sweep_point_and_plot(small_full_solution, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from compass_dmoc.design import SweepPoint
    from compass_dmoc.design.optimize import optimal_gait_result
    from compass_dmoc.plots import plot_eta_sweep

    prob, z, rep = small_full_solution
    og = optimal_gait_result(prob, z, rep, "one-shot", "controlled-symmetries", None)
    pts = [SweepPoint(0.35, og, 1), SweepPoint(0.5, None, 0)]
    d = pts[0].to_dict()
    assert d["eta"] == pytest.approx(prob.objective(z), rel=1e-6)  # |e| vs e+ + e-
    assert d["speed_mps"] == pytest.approx(d["step_length_m"] / d["step_time_s"])
    assert not pts[1].to_dict()["valid_found"]
    fig, ax = plt.subplots()
    plot_eta_sweep(ax, {"full": pts})
    # discrete eta, its (validated?) marker, the replayed eta, the impact-loss bound
    assert len(ax.lines) == 4
    fig.savefig(tmp_path / "sweep.png")
    plt.close(fig)


@pytest.mark.timeout(120)  # a hang guard only: the run takes seconds
def test_cli_gait_no_gait_meets_the_bounds_ends_infeasible(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out, npz = tmp_path / "gait.json", tmp_path / "gait.npz"
    # a 0.9 m step (0.35 m is the paper's) on 5 N m of torque
    args = ["gait", "--intervals", "12", "--min-step-length", "0.9", "--torque-limit", "5",
            "--json", str(out), "--npz", str(npz)]  # fmt: skip
    assert main(args) == 1
    text = capsys.readouterr().out
    assert "NO optimal gait" in text and "solver infeasible" in text
    assert not text.startswith("optimal gait") and "VALID" not in text
    summary = json.loads(out.read_text())
    solver = summary["solver"]
    assert solver["status"] == "infeasible" and solver["method"] == "sqp"
    assert solver["iterations"] <= 2  # the restoration phase decides, not SQP steps
    assert solver["violation"] > 1e-3
    # no validation (2N re-solve, replay) is spent on a point that is no gait
    assert summary["valid"] is False and summary["validation"] is None
    gait = Gait.load(npz)
    assert np.max(np.abs(gait.interval_inputs())) <= 5.0 + 1e-9  # the bounds still hold

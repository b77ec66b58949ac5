"""The DMOC problem: exact derivatives, the paper's comparison re-checked through
Pinocchio, infeasible cases and input validation."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.design import solve_dmoc
from compass_dmoc.gait_file import Gait
from compass_dmoc.model import PinocchioCompassModel
from compass_dmoc.ocp import DMOCProblem, effort_integrals, nodal_inputs
from compass_dmoc.paper import PAPER_CS_POST_IMPACT, PAPER_CS_PRE_IMPACT, PAPER_CS_STEP_TIME

N = 25  # enough for the comparison (the mesh study converges at second order)
FD_STEP = 1e-6
REL_TOL = 1e-6
RESIDUAL_TOL = 1e-9  # N m s


@pytest.fixture(scope="module")
def cs_gait() -> Gait:
    return controlled_symmetries_limit_cycle().to_gait(N, name="controlled symmetries")


@pytest.fixture(scope="module")
def problem(cs_gait) -> DMOCProblem:
    return DMOCProblem(cs_gait.start_state, cs_gait.end_state, cs_gait.step_time, N)


@pytest.fixture(scope="module")
def solution_from_cs(problem, cs_gait):
    return solve_dmoc(problem, problem.initial_guess_from(cs_gait.time, cs_gait.q, cs_gait.u))


def _fd_check(prob: DMOCProblem, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    z = prob.initial_guess_linear() + 0.05 * rng.normal(size=prob.n_variables)
    lam = rng.normal(size=prob.n_equalities)
    eye = np.eye(prob.n_variables)
    jac = prob.jacobian(z).toarray()
    jac_fd = np.stack(
        [
            (prob.constraints(z + FD_STEP * e) - prob.constraints(z - FD_STEP * e)) / (2 * FD_STEP)
            for e in eye
        ],
        axis=1,
    )
    grad_fd = np.array(
        [
            (prob.objective(z + FD_STEP * e) - prob.objective(z - FD_STEP * e)) / (2 * FD_STEP)
            for e in eye
        ]
    )

    def grad_l(x: np.ndarray) -> np.ndarray:
        return prob.gradient(x) + prob.jacobian(x).T @ lam

    hess = prob.lagrangian_hessian(z, lam).toarray()
    hess_fd = np.stack(
        [(grad_l(z + FD_STEP * e) - grad_l(z - FD_STEP * e)) / (2 * FD_STEP) for e in eye], 1
    )
    for name, exact, fd in (
        ("jacobian", jac, jac_fd),
        ("gradient", prob.gradient(z), grad_fd),
        ("hessian", hess, hess_fd),
    ):
        err = np.max(np.abs(exact - fd)) / max(1.0, np.max(np.abs(exact)))
        assert err < REL_TOL, f"{name}: relative error {err:.2e}"
    np.testing.assert_allclose(hess, hess.T, atol=1e-12)


@pytest.mark.parametrize(
    ("actuation", "objective"),
    [("generalized", "effort-squared"), ("full", "effort"), ("under", "effort-squared")],
)
def test_exact_derivatives_match_finite_differences(actuation: str, objective: str) -> None:
    prob = DMOCProblem(
        PAPER_CS_POST_IMPACT,
        PAPER_CS_PRE_IMPACT,
        PAPER_CS_STEP_TIME,
        6,
        actuation,
        objective,
        effort_epsilon=0.5,  # FD of the smoothed norm needs eps >> FD step
    )
    _fd_check(prob)


def test_with_objective_is_a_copy_with_the_other_cost() -> None:
    prob = DMOCProblem(PAPER_CS_POST_IMPACT, PAPER_CS_PRE_IMPACT, PAPER_CS_STEP_TIME, 6, "full")
    rng = np.random.default_rng(4)
    z = prob.initial_guess_linear() + 0.3 * rng.normal(size=prob.n_variables)
    _, ubar = prob.split(z)
    squared = prob.h * np.sum(ubar * ubar)
    other = prob.with_objective("effort", 0.25)
    # the smoothed norm sum_k h sqrt(||ubar_k||^2 + eps^2), written out here
    smoothed = prob.h * np.sum(np.sqrt(np.sum(ubar * ubar, axis=1) + 0.25**2))
    assert other.objective(z) == pytest.approx(smoothed, rel=1e-14)
    assert prob.objective(z) == pytest.approx(squared, rel=1e-14)
    assert (prob.objective_name, prob.effort_epsilon) == ("effort-squared", 1e-6)
    np.testing.assert_array_equal(other.constraints(z), prob.constraints(z))
    _fd_check(other)
    with pytest.raises(ValueError, match="objective must be one of"):
        prob.with_objective("speed")
    with pytest.raises(ValueError, match="effort_epsilon"):
        prob.with_objective("effort", 0.0)


def test_sparsity_pattern_is_fixed_and_banded(problem) -> None:
    z0 = problem.initial_guess_linear()
    z1 = z0 + 0.01
    j0, j1 = problem.jacobian(z0), problem.jacobian(z1)
    h0 = problem.lagrangian_hessian(z0, np.zeros(problem.n_equalities))
    h1 = problem.lagrangian_hessian(z1, np.ones(problem.n_equalities))
    for a, b in ((j0, j1), (h0, h1)):
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_array_equal(a.indptr, b.indptr)
    assert j0.nnz < 20 * problem.n_equalities  # O(N) non-zeros, not O(N^2)
    assert h1.nnz < 20 * problem.n_variables


def test_sparsity_pattern_sums_duplicates_and_drops_negative_coordinates() -> None:
    from compass_dmoc.sparsity import SparsityPattern

    rng = np.random.default_rng(2)
    rows, cols = rng.integers(-1, 12, 300), rng.integers(-1, 9, 300)
    vals = rng.normal(size=300)
    pattern = SparsityPattern(rows, cols, (12, 9))
    expected = np.zeros((12, 9))
    keep = (rows >= 0) & (cols >= 0)
    np.add.at(expected, (rows[keep], cols[keep]), vals[keep])
    mat = pattern.matrix(vals)
    np.testing.assert_allclose(mat.toarray(), expected, atol=1e-14)
    assert mat.has_sorted_indices and mat.nnz == pattern.nnz
    other = pattern.matrix(2.0 * vals)  # a new matrix: the first one is unchanged
    np.testing.assert_allclose(mat.toarray(), expected, atol=1e-14)
    np.testing.assert_allclose(other.toarray(), 2.0 * expected, atol=1e-14)
    base = pattern.data(vals[:100])
    np.testing.assert_allclose(pattern.data(vals[100:], first=100, base=base), mat.data)


def test_nodal_inputs_have_the_averages_and_no_null_component() -> None:
    rng = np.random.default_rng(2)
    ubar = rng.normal(size=(9, 2))
    u = nodal_inputs(ubar)
    np.testing.assert_allclose(0.5 * (u[:-1] + u[1:]), ubar, atol=1e-13)
    sign = (-1.0) ** np.arange(10)
    np.testing.assert_allclose(sign @ u, 0.0, atol=1e-12)
    # adding the null direction c (-1)^k keeps the averages and only increases the norm
    for c in (0.3, -1.0):
        other = u + c * sign[:, None]
        np.testing.assert_allclose(0.5 * (other[:-1] + other[1:]), ubar, atol=1e-13)
        assert np.sum(other**2) > np.sum(u**2)


def test_dmoc_beats_controlled_symmetries_and_satisfies_every_residual_in_pinocchio(
    problem, cs_gait, solution_from_cs
) -> None:
    sol = solution_from_cs
    assert sol.status == "converged", sol.sqp.message
    cs_norm, cs_sq = effort_integrals(cs_gait.u, cs_gait.step_time / N)
    assert cs_norm == pytest.approx(8.0032, rel=2e-3)  # the paper's controlled-symmetries J_d
    assert sol.int_norm_u < cs_norm and sol.int_norm_u_squared < cs_sq
    assert sol.int_norm_u == pytest.approx(6.5192, rel=1e-2)  # the paper's DMOC optimum
    # re-check from the returned path and nodal torques, through Pinocchio
    res = problem.residuals(sol.q, sol.u, model=PinocchioCompassModel(problem.params))
    for name, r in (("start", res["start"]), ("end", res["end"])):
        assert np.max(np.abs(r)) <= RESIDUAL_TOL, f"{name} boundary residual {r}"
    worst = np.argmax(np.max(np.abs(res["del"]), axis=1))
    assert np.max(np.abs(res["del"])) <= RESIDUAL_TOL, f"DEL residual at node {worst + 1}"
    np.testing.assert_allclose(sol.q[[0, -1]], [cs_gait.q[0], cs_gait.q[-1]], atol=0.0)
    # nodal velocities (discrete Legendre transforms) meet the boundary velocities
    np.testing.assert_allclose(sol.dq[0], cs_gait.start_state[2:], atol=1e-8)
    np.testing.assert_allclose(sol.dq[-1], cs_gait.end_state[2:], atol=1e-8)
    np.testing.assert_allclose(sol.interval_inputs, 0.5 * (sol.u[:-1] + sol.u[1:]), atol=1e-12)


def test_straight_line_and_cs_guesses_reach_the_same_optimum(problem, solution_from_cs) -> None:
    line = solve_dmoc(problem, problem.initial_guess_linear())
    assert line.status == "converged"
    assert line.objective == pytest.approx(solution_from_cs.objective, rel=1e-9)
    np.testing.assert_allclose(line.interval_inputs, solution_from_cs.interval_inputs, atol=1e-6)
    assert solution_from_cs.sqp.iterations <= line.sqp.iterations


def test_effort_objective_reaches_the_near_impulsive_optimum(problem) -> None:
    prob = DMOCProblem(
        problem.start_state, problem.end_state, problem.step_time, N, objective="effort"
    )
    sol = solve_dmoc(prob)
    assert sol.status == "converged", sol.sqp.message
    assert sol.int_norm_u == pytest.approx(4.3, abs=0.1)  # docs/paper.rst: about 4.3 N m s
    # smoothing bias is at most T eps
    assert 0.0 <= sol.objective - sol.int_norm_u <= prob.step_time * prob.effort_epsilon + 1e-12
    # nearly bang-bang: the effort concentrates in few intervals
    norms = np.linalg.norm(sol.interval_inputs, axis=1)
    assert np.sum(norms > 1e-3) <= N // 4


def test_gait_export_round_trip(solution_from_cs, tmp_path) -> None:
    gait = solution_from_cs.to_gait("dmoc optimum")
    path = tmp_path / "dmoc.npz"
    gait.save(path)
    back = Gait.load(path)
    np.testing.assert_allclose(back.interval_inputs(), solution_from_cs.interval_inputs, atol=1e-12)
    assert back.meta["status"] == "converged"
    assert back.meta["int_norm_u_Nms"] == pytest.approx(solution_from_cs.int_norm_u)


def test_infeasible_torque_limit_is_reported(problem) -> None:
    prob = DMOCProblem(
        problem.start_state, problem.end_state, problem.step_time, N, torque_limit=1.0
    )
    sol = solve_dmoc(prob)
    assert sol.status == "infeasible", sol.sqp.message
    assert sol.sqp.violation > 1e-3
    assert np.max(np.abs(sol.interval_inputs)) <= 1.0 + 1e-9  # the bounds still hold


def test_active_torque_limit_is_respected(problem, solution_from_cs) -> None:
    limit = 0.9 * float(np.max(np.abs(solution_from_cs.interval_inputs)))
    prob = DMOCProblem(
        problem.start_state, problem.end_state, problem.step_time, N, torque_limit=limit
    )
    sol = solve_dmoc(prob, solution_from_cs.sqp.x)
    assert sol.status == "converged", sol.sqp.message
    assert np.max(np.abs(sol.interval_inputs)) <= limit + 1e-9
    assert sol.objective > solution_from_cs.objective
    assert np.any(np.abs(sol.sqp.multipliers_bounds) > 1e-6)


@pytest.mark.parametrize("guess", ["straight-line", "controlled-symmetries"])
def test_underactuated_on_the_cs_boundary_states_is_infeasible(problem, cs_gait, guess) -> None:
    # hip only, |u| <= 50 N m (5x the controlled-symmetries step's peak torque): no path
    # joins the controlled-symmetries boundary states in T. Without a torque limit one does
    # (the restoration phase finds it: the swing leg spins through 4.7 rad under ~1000 N m;
    # DEL residuals 9e-11 through Pinocchio), so the bound is part of the claim.
    prob = DMOCProblem(
        problem.start_state, problem.end_state, problem.step_time, N, actuation="under",
        torque_limit=50.0,
    )  # fmt: skip
    z0 = (
        prob.initial_guess_linear()
        if guess == "straight-line"
        else prob.initial_guess_from(cs_gait.time, cs_gait.q, cs_gait.u, generalized=True)
    )
    sol = solve_dmoc(prob, z0)
    assert sol.status == "infeasible", sol.sqp.message
    assert sol.sqp.violation > 1e-3
    assert np.max(np.abs(sol.interval_inputs)) <= 50.0 + 1e-9


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"intervals": 1}, "N >= 2"),
        ({"intervals": 2.5}, "integer"),
        ({"step_time": 0.0}, "T > 0"),
        ({"step_time": float("nan")}, "T > 0"),
        ({"start_state": np.array([0.1, 0.2, np.inf, 0.0])}, "finite"),
        ({"end_state": np.zeros(3)}, r"shape \(4,\)"),
        ({"torque_limit": 0.0}, "torque_limit must be > 0"),
        ({"torque_limit": -5.0}, "torque_limit must be > 0"),
        ({"objective": "time"}, "objective must be one of"),
        ({"actuation": "hip"}, "actuation must be one of"),
    ],
)
def test_bad_inputs_raise_clear_errors(kwargs, match) -> None:
    args = {
        "start_state": PAPER_CS_POST_IMPACT,
        "end_state": PAPER_CS_PRE_IMPACT,
        "step_time": PAPER_CS_STEP_TIME,
        "intervals": 10,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        DMOCProblem(**args)


def test_cli_writes_the_comparison(tmp_path) -> None:
    from compass_dmoc.cli import main

    out = tmp_path / "dmoc.json"
    gait = tmp_path / "dmoc.npz"
    assert main(["dmoc", "--intervals", str(N), "--json", str(out), "--npz", str(gait)]) == 0
    import json

    summary = json.loads(out.read_text())
    for key in (
        "intervals",
        "step_time",
        "objective",
        "status",
        "iterations",
        "kkt_stationarity",
        "constraint_violation",
        "solve_time_s",
    ):
        assert key in summary
    assert summary["status"] == "converged" and summary["intervals"] == N
    for side in ("dmoc", "controlled_symmetries"):
        assert set(summary[side]) == {"int_norm_u", "int_norm_u_squared"}
    assert summary["dmoc"]["int_norm_u"] < summary["controlled_symmetries"]["int_norm_u"]
    assert Gait.load(gait).intervals == N
    assert main(["dmoc", "--intervals", "1"]) == 2
    assert main(["dmoc", "--intervals", str(N), "--torque-limit", "0"]) == 2


@pytest.mark.timeout(120)  # a hang guard only: the run takes seconds
def test_cli_infeasible_torque_limit_ends_infeasible_with_its_least_violation_point(
    tmp_path, capsys
) -> None:
    import json

    from compass_dmoc.cli import main

    out, npz = tmp_path / "dmoc.json", tmp_path / "dmoc.npz"
    # 0.5 N m cannot carry the step (the controlled-symmetries torques reach 10 N m)
    code = main(["dmoc", "--intervals", str(N), "--torque-limit", "0.5", "--json", str(out),
                 "--npz", str(npz)])  # fmt: skip
    assert code == 1
    text = capsys.readouterr().out
    assert "DMOC optimum" not in text and "NOT an optimum" in text
    summary = json.loads(out.read_text())
    assert summary["status"] == "infeasible" and summary["dmoc_point"] == "best iterate"
    # found by the restoration phase, not by SQP steps on an infeasible linearization
    assert summary["iterations"] <= 2
    # the reported violation is that of the returned point, re-checked through Pinocchio
    gait = Gait.load(npz)
    cs = controlled_symmetries_limit_cycle().to_gait(N)
    prob = DMOCProblem(cs.start_state, cs.end_state, cs.step_time, N, torque_limit=0.5)
    res = prob.residuals(gait.q, gait.u, PinocchioCompassModel(cs.params))
    recheck = max(float(np.max(np.abs(r))) for r in res.values())
    assert summary["constraint_violation"] == pytest.approx(recheck, rel=1e-6)
    assert summary["constraint_violation"] > 1e-3
    assert np.max(np.abs(gait.interval_inputs())) <= 0.5 + 1e-9

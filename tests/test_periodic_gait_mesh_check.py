"""The 2N mesh check as a continuation: the N optimum's multipliers prolonged to the finer
grid (PeriodicGaitProblem.prolong_multipliers) against the fine problem's own, and the
mesh check's eta against another solver on the same 2N NLP from the same start."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from compass_dmoc.design import (
    controlled_symmetries_guess,
    inside_step_time,
    mesh_check_eta,
    solve_nlp,
)
from compass_dmoc.design.nlp import GAIT_SQP_CONTINUATION_OPTIONS
from compass_dmoc.ocp import GaitSettings, PeriodicGaitProblem, crossing_node, resample_path

Array = NDArray[np.float64]
N = 12


@pytest.fixture(scope="module")
def coarse_optimum() -> tuple[PeriodicGaitProblem, Array, Array]:
    """The fully actuated default on N = 12 intervals, solved by our SQP: (problem, z, lam)."""
    settings = GaitSettings(actuation="full", intervals=N)
    guess = controlled_symmetries_guess(settings.params)
    prob = PeriodicGaitProblem(settings, crossing_node=crossing_node(resample_path(guess, N)))
    z, lam, rep = solve_nlp(prob, prob.initial_guess(guess), method="sqp")
    assert rep.status == "converged"
    return prob, z, lam


@pytest.fixture(scope="module")
def fine_start(
    coarse_optimum: tuple[PeriodicGaitProblem, Array, Array],
) -> tuple[PeriodicGaitProblem, Array]:
    """The 2N problem and the N optimum prolonged onto it, as the mesh check builds them."""
    prob, z, _ = coarse_optimum
    start = inside_step_time(prob.to_gait(z), prob.settings.bounds)
    fine = PeriodicGaitProblem(
        prob.settings.with_(intervals=2 * N),
        crossing_node=crossing_node(resample_path(start, 2 * N)),
    )
    return fine, fine.initial_guess(start)


def test_prolongation_onto_the_same_grid_returns_the_multipliers(
    coarse_optimum: tuple[PeriodicGaitProblem, Array, Array],
) -> None:
    # r = 1: the spline through the nodal costates, the side interpolation of the work
    # multipliers and the Legendre multipliers solved from the dq_k columns of grad L = 0
    # must give back the solver's multipliers at its KKT point
    prob, z, lam = coarse_optimum
    same = PeriodicGaitProblem(prob.settings).prolong_multipliers(prob, lam, z)
    assert np.max(np.abs(same - lam)) <= 1e-8 * np.max(np.abs(lam))
    legendre = prob.row_slices["legendre"]
    assert np.max(np.abs(lam[legendre])) > 1e-3  # the solved block is not trivially zero


def test_prolonged_multipliers_are_close_to_the_fine_optimum_multipliers(
    coarse_optimum: tuple[PeriodicGaitProblem, Array, Array],
    fine_start: tuple[PeriodicGaitProblem, Array],
) -> None:
    # the reference: the 2N problem solved from the prolonged point with the SQP's own dual
    # start (no prolongation involved). The Lagrangian gradient at the prolonged point is no
    # test of a dual start here: its q entries are M (lam_k+1 - 2 lam_k + lam_k-1) / h, so
    # even the fine optimum's own multipliers leave a residual as large as grad f's (the
    # prolonged point is no KKT point of the fine NLP; measured: 0.029 against 0.026)
    prob, _, lam = coarse_optimum
    fine, z0 = fine_start
    z_ref, lam_ref, rep = solve_nlp(
        fine, z0, method="sqp", sqp_options=GAIT_SQP_CONTINUATION_OPTIONS
    )
    assert rep.status == "converged"
    lam0 = fine.prolong_multipliers(prob, lam, z0)
    # measured: 0.036 (a zero start is 1 away)
    assert np.linalg.norm(lam0 - lam_ref) <= 0.1 * np.linalg.norm(lam_ref)
    # the work multipliers are d eta / d e^+- of the fine grid, in [-1, 1] / (W d)
    d = fine.settings.params.weight * float(fine.unpack(z_ref)["step_length"])
    work = lam0[fine.row_slices["work"]]
    assert np.max(np.abs(work)) <= (1.0 + 1e-6) / d


def test_prolongation_rejects_another_layout(
    coarse_optimum: tuple[PeriodicGaitProblem, Array, Array],
) -> None:
    prob, z, lam = coarse_optimum
    odd = PeriodicGaitProblem(prob.settings.with_(intervals=N + 1))
    with pytest.raises(ValueError, match="N / r intervals"):
        odd.prolong_multipliers(prob, lam, odd.default_point())
    other = PeriodicGaitProblem(prob.settings.with_(intervals=2 * N, actuation="under"))
    with pytest.raises(ValueError, match="actuation"):
        other.prolong_multipliers(prob, lam, other.default_point())
    with pytest.raises(ValueError, match="lam must have shape"):
        prob.prolong_multipliers(prob, lam[:-1], z)


def test_mesh_check_eta_matches_trust_constr_on_the_same_fine_problem(
    coarse_optimum: tuple[PeriodicGaitProblem, Array, Array],
    fine_start: tuple[PeriodicGaitProblem, Array],
) -> None:
    # another solver (SciPy's trust-constr, its own interior-point path and multipliers) on
    # the same 2N NLP from the same prolonged start (the mesh check with its default dual
    # start, the SQP's own). The fine NLP has several local minima
    # within 3e-4 of each other (measured, eta 0.0090485..0.0090511: which one a solve ends
    # in depends on round-off), so they agree to 1e-3, not to the solver tolerance
    prob, z, lam = coarse_optimum
    fine, z0 = fine_start
    eta_mesh = mesh_check_eta(prob.settings, prob.to_gait(z), method="sqp")
    assert eta_mesh is not None
    z_tc, _, rep = solve_nlp(fine, z0, method="trust-constr")
    assert rep.status == "converged"
    eta_tc = fine.objective(z_tc)
    assert abs(eta_mesh - eta_tc) <= 1e-3 * eta_tc
    # and it is a discretization change of this optimum, not another gait: on this coarse
    # grid (N = 12 -> 24) eta changes by ~5 % (measured 5.2 %, the O(h^2) error of the
    # quadrature: at the CLI's N = 30 -> 60 it is 2.6 %), within 10 %
    assert abs(eta_mesh - prob.objective(z)) <= 0.10 * prob.objective(z)

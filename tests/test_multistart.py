"""Multi-start search: the returned optimum is the lowest validated eta among the starts it
reports, the distribution of local optima accounts for every converged start, a returned
optimum satisfies the NLP's KKT conditions re-checked from its gait file, and the
continuation starts walk their path."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from compass_dmoc.cli import main
from compass_dmoc.design import (
    Continuation,
    continued_guess,
    controlled_symmetries_guess,
    multi_start,
    same_optimum,
    search_starts,
    total_violation,
)
from compass_dmoc.design.kkt import one_shot_kkt_residual
from compass_dmoc.gait_file import Gait
from compass_dmoc.ocp import (
    GaitBounds,
    GaitRequestError,
    GaitSettings,
    PeriodicGaitProblem,
    crossing_node,
    resample_path,
)
from compass_dmoc.parallel import InlineExecutor

SMALL = GaitSettings(actuation="full", intervals=8, bounds=GaitBounds(max_step_time=0.8))


def _problem_of(gait: Gait, settings: GaitSettings) -> tuple[PeriodicGaitProblem, np.ndarray]:
    """The one-shot NLP of ``settings`` and the point of ``gait`` in it, rebuilt from the
    gait's path, torques, boundary velocities and step time alone (the slacks and interior
    velocities from their rows)."""
    prob = PeriodicGaitProblem(settings, crossing_node=crossing_node(gait.q))
    z = prob.pack(gait.q, gait.u, gait.dq[0], gait.dq[-1], gait.step_time)
    return prob, z


@pytest.fixture(scope="module")
def search():  # type: ignore[no-untyped-def]
    return multi_start(SMALL, starts=3, seed=5, executor=InlineExecutor())


def test_returned_optimum_is_the_lowest_valid_eta_of_the_reported_starts(search) -> None:  # type: ignore[no-untyped-def]
    runs = search.runs
    assert len(runs) == 3 and len(search.cpu_times) == 3
    assert all(c > 0.0 for c in search.cpu_times)
    table = search.to_dict()["runs"]
    assert sum(row["returned"] for row in table) == 1
    valid = [r for r in runs if r.valid]
    converged = [r for r in runs if r.converged]
    assert converged, [r.solver.message for r in runs]
    ret = search.returned
    if valid:
        assert ret.valid and ret.eta == min(r.eta for r in valid)
    else:
        assert ret.eta == min(r.eta for r in converged)
    (row,) = [row for row in table if row["returned"]]
    assert row["eta"] == ret.eta and row["start"] == ret.start_label


def test_distribution_accounts_for_every_converged_start(search) -> None:  # type: ignore[no-untyped-def]
    dist = search.to_dict()["distribution"]
    runs = search.runs
    assert dist["starts"] == len(runs)
    assert dist["converged_starts"] == sum(r.converged for r in runs)
    assert dist["valid_starts"] == sum(r.valid for r in runs)
    optima = dist["distinct_optima"]
    etas = [o["eta"] for o in optima]
    assert etas == sorted(etas) and len(optima) == len(search.optima)
    members = [label for o in optima for label in o["starts"]]
    assert sorted(members) == sorted(r.start_label for r in runs if r.converged)
    by_label = {r.start_label: r for r in runs}
    for o in optima:
        first = by_label[o["starts"][0]]
        assert all(same_optimum(by_label[s], first) for s in o["starts"])
        assert o["eta_over_bound"] == pytest.approx(o["eta"] / o["impact_loss_bound"])
    # distinct optima really are distinct
    for a, b in zip(search.optima, search.optima[1:], strict=False):
        assert not same_optimum(a, b)
    assert dist["eta_min"] == min(etas)


def test_returned_optimum_satisfies_the_kkt_conditions_rebuilt_from_its_gait(search) -> None:  # type: ignore[no-untyped-def]
    # not the solver's report: the NLP's rows, gradient, bounds and active half-planes at the
    # point rebuilt from the returned gait file, with a bounded least-squares multiplier fit
    ret = search.returned
    assert ret.converged
    prob, z = _problem_of(ret.gait, SMALL)
    assert total_violation(prob, z) < 1e-7
    assert prob.objective(z) == pytest.approx(ret.eta, rel=1e-7)
    assert one_shot_kkt_residual(prob, z, active_tol=1e-7) < 1e-6
    # the test can fail: the starting guess of the search, made feasible in T only, is far
    # from stationary
    cs = controlled_symmetries_guess(SMALL.params)
    prob0 = PeriodicGaitProblem(SMALL, crossing_node=crossing_node(resample_path(cs, 8)))
    assert one_shot_kkt_residual(prob0, prob0.initial_guess(cs), active_tol=1e-7) > 1e-3


def test_continuation_walks_its_path_and_ends_at_an_optimum_of_its_last_problem() -> None:
    cont = Continuation("intervals", (6,))
    gait, iterations, rows = continued_guess(SMALL, controlled_symmetries_guess(), cont)
    assert [r["intervals"] for r in rows] == [6] and rows[0]["status"] == "converged"
    assert iterations == rows[0]["iterations"] > 0
    assert gait.q.shape == (7, 2)
    at6 = SMALL.with_(intervals=6)
    prob, z = _problem_of(gait, at6)
    assert total_violation(prob, z) < 1e-7
    assert one_shot_kkt_residual(prob, z, active_tol=1e-7) < 1e-6
    floor = Continuation("min_step_length", (1.2,))
    assert floor.settings_at(SMALL, 1.2).bounds.max_step_length == 1.2


def test_bad_continuation_is_a_clear_error() -> None:
    with pytest.raises(GaitRequestError, match="varies one of"):
        Continuation("torque_limit", (30.0,))
    with pytest.raises(GaitRequestError, match="finite values"):
        Continuation("scuff_depth", ())


def test_strict_hip_only_search_tries_its_continuations_right_after_the_first_guess() -> None:
    strict = GaitSettings(actuation="under", intervals=30)
    starts = search_starts(strict, 6, seed=1)
    assert len(starts) == 6 and starts[0].label == "controlled-symmetries"
    assert starts[0].continuation is None
    cont = [s for s in starts if s.continuation is not None]
    assert cont and starts[1].continuation is not None
    scuffed = strict.with_(bounds=replace(strict.bounds, scuff_depth=0.01))
    assert search_starts(scuffed, 1)[0].label == "controlled-symmetries"


def test_cli_json_reports_the_distribution_of_the_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "gait.json"
    argv = ["gait", "--intervals", "8", "--max-step-time", "0.8", "--json", str(out)]
    code = main(argv)
    capsys.readouterr()
    summary = json.loads(out.read_text())
    search = summary["search"]
    (row,) = search["starts"]
    assert row["cpu_s"] > 0.0 and row["iterations"] == summary["solver"]["iterations"]
    dist = search["optima"]
    assert dist["starts"] == 1 and dist["valid_starts"] == int(summary["valid"])
    assert code == (0 if summary["valid"] else 1)
    if summary["solver"]["status"] == "converged":
        (opt,) = dist["distinct_optima"]
        assert opt["eta"] == summary["eta"] and opt["starts"] == [summary["start"]]
        assert opt["step_time_s"] == summary["step_time_s"]

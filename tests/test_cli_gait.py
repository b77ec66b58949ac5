"""``compass-dmoc gait``: the per-actuation defaults it prints and uses, the strict-clearance
flag, and the search table of its JSON (every start, the one returned) checked against the
written gait file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from compass_dmoc.analysis.cost_of_transport import gait_cost_of_transport, impact_loss_lower_bound
from compass_dmoc.cli import build_parser, main
from compass_dmoc.cli.gait import request_settings
from compass_dmoc.conventions import LEG_SWAP
from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid import closed_form_impact_map, swing_foot_height
from compass_dmoc.ocp import GaitBounds

#: The smallest gait request that solves in a second or two (fully actuated, N = 8).
TINY = ["gait", "--intervals", "8", "--max-step-time", "0.8", "--cost-quadrature", "interval-work"]


def _settings(*argv: str):  # type: ignore[no-untyped-def]
    return request_settings(build_parser().parse_args(["gait", *argv]))


def test_hip_only_default_allows_a_scuff_and_strict_clearance_is_one_flag_away() -> None:
    full_limit = GaitBounds().torque_limit
    under = _settings("--actuation", "under")
    assert under.actuation == "under"
    assert under.bounds.scuff_depth > 0.0
    strict = _settings("--actuation", "under", "--strict-clearance")
    assert strict.bounds.scuff_depth == 0.0
    # the strict request is the default hip-only request with the fully actuated torque bound
    assert strict.with_(bounds=under.bounds) == under
    assert strict.bounds == replace(under.bounds, scuff_depth=0.0, torque_limit=full_limit)
    assert _settings("--actuation", "under", "--scuff-depth", "0").bounds == strict.bounds
    assert _settings("--actuation", "under", "--scuff-depth", "0.004").bounds.scuff_depth == 0.004
    # the fully actuated default keeps the foot at or above the ground at every node
    full = _settings()
    assert full.bounds.scuff_depth == 0.0
    assert full.bounds == GaitBounds()
    assert full.intervals == 30


def test_contradicting_clearance_options_exit_2_with_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["gait", "--strict-clearance", "--scuff-depth", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("compass-dmoc gait: error: --strict-clearance")


@pytest.mark.timeout(120)  # a hang guard only: the run takes seconds
def test_json_search_table_names_the_returned_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, npz = tmp_path / "gait.json", tmp_path / "gait.npz"
    code = main([*TINY, "--json", str(out), "--npz", str(npz)])
    text = capsys.readouterr().out
    summary = json.loads(out.read_text())
    assert code == (0 if summary["valid"] else 1)
    # the settings line says what was optimized and which values were defaults
    first = text.splitlines()[0]
    assert first.startswith("settings: full actuation, N = 8, step length >= 0.35 m (default)")
    assert "strict clearance" in first
    search = summary["search"]
    assert "--min-step-length" in search["defaults"] and "--intervals" not in search["defaults"]
    (row,) = search["starts"]
    assert row["returned"] and row["start"] == search["returned"] == summary["start"]
    assert row["eta"] == summary["eta"] and row["valid"] == summary["valid"]
    # the row describes the written step: its eta recomputed from the gait file's path and
    # torques, its impact-loss bound from the file's end state
    gait = Gait.load(npz)
    assert row["eta"] == pytest.approx(gait_cost_of_transport(gait).eta, rel=1e-9)
    bound = impact_loss_lower_bound(gait.end_state, gait.params)
    assert row["impact_loss_bound"] == pytest.approx(bound, rel=1e-9)


@pytest.mark.timeout(300)  # a hang guard only
def test_multi_start_returns_the_best_validated_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "gait.json"
    code = main([*TINY, "--starts", "3", "--json", str(out)])
    capsys.readouterr()
    summary = json.loads(out.read_text())
    rows = summary["search"]["starts"]
    assert len(rows) == 3 and sum(r["returned"] for r in rows) == 1
    (ret,) = [r for r in rows if r["returned"]]
    valid = [r for r in rows if r["valid"]]
    if valid:
        assert code == 0 and ret["valid"]
        assert ret["eta"] == min(r["eta"] for r in valid)
    assert ret["eta"] == summary["eta"] and ret["start"] == summary["start"]
    assert [r["start"] for r in rows][:2] == ["controlled-symmetries", "linear"]


@pytest.mark.slow  # ~35 s of CPU; test_json_search_table_names_the_returned_start covers the path
@pytest.mark.timeout(900)
def test_default_hip_only_command_returns_a_valid_periodic_gait(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, npz = tmp_path / "gait.json", tmp_path / "gait.npz"
    assert main(["gait", "--actuation", "under", "--json", str(out), "--npz", str(npz)]) == 0
    assert "VALID" in capsys.readouterr().out
    summary = json.loads(out.read_text())
    assert summary["valid"] and summary["solver"]["status"] == "converged"
    settings = _settings("--actuation", "under")
    gait = Gait.load(npz)
    p = gait.params
    # checked on the written step, against the physics rather than the optimizer: a
    # period-one gait (leg swap and plastic impact map its end state to its start state),
    # the heel strike at the last node with the step floor, the clearance allowance and the
    # torque bound at every node / interval, hip torque only
    np.testing.assert_allclose(gait.start_state[:2], LEG_SWAP @ gait.end_state[:2], atol=1e-8)
    reset = closed_form_impact_map(p, gait.end_state)
    np.testing.assert_allclose(gait.start_state, reset, atol=1e-7)
    assert abs(float(swing_foot_height(p, gait.q[-1]))) <= 1e-8
    assert summary["step_length_m"] >= settings.bounds.min_step_length - 1e-9
    assert swing_foot_height(p, gait.q[1:-1]).min() >= -settings.bounds.scuff_depth - 1e-8
    assert gait.u.shape[1] == 1
    assert np.abs(gait.interval_inputs()).max() <= settings.bounds.torque_limit + 1e-6
    assert summary["eta"] == pytest.approx(gait_cost_of_transport(gait).eta, rel=1e-9)
    # a flat-ground periodic step pays at least its heel strike's kinetic-energy loss
    assert summary["validation"]["eta_replay"] >= impact_loss_lower_bound(gait.end_state, p)

"""Validation compares the discrete eta with the continuous-time eta of the replayed torques.

The DMOC cost sees the power only through the interval works ``dq_k^T B ubar_k``; a smooth
gait's replay costs what the discrete sum says, an optimum that hides power sign changes
inside its intervals does not, and validation must say so.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from compass_dmoc.analysis import ValidationTolerances, validate_gait
from compass_dmoc.analysis.cost_of_transport import cost_of_transport
from compass_dmoc.gait_file import Gait
from compass_dmoc.gaits.registry import named_gait

DATA = Path(__file__).parent / "data"


def test_smooth_gait_replays_at_its_discrete_eta() -> None:
    # the controlled-symmetries step on 200 intervals: power changes sign only at a few
    # instants, so the midpoint works and int |p| dt agree to the O(h^2) discretization
    gait = named_gait("controlled-symmetries", 200)
    eta = cost_of_transport(gait.q, gait.u, gait.actuation, gait.params).eta
    v = validate_gait(gait)
    assert math.isfinite(v.eta_replay)
    assert v.eta_replay == pytest.approx(eta, rel=0.02)
    assert not any("replayed step costs" in r for r in v.reasons)


def test_hidden_power_sign_changes_are_caught() -> None:
    # the fully actuated N = 24 optimum of the paper's interval-work cost (the shipped
    # optimal-full of an earlier release, kept as test data): zero interval works while large
    # torques act
    gait = Gait.load(DATA / "optimal_full_interval_work.npz")
    eta = cost_of_transport(gait.q, gait.u, gait.actuation, gait.params).eta
    v = validate_gait(gait)
    assert v.replay_state_error < 0.05  # the step itself replays
    assert v.eta_replay > 5.0 * eta
    assert not v.valid and any("replayed step costs" in r for r in v.reasons)
    relaxed = validate_gait(gait, tolerances=ValidationTolerances(replay_eta=math.inf))
    assert not any("replayed step costs" in r for r in relaxed.reasons)
    assert relaxed.eta_replay == pytest.approx(v.eta_replay, rel=1e-12)


def test_endpoint_power_optimum_replays_at_its_discrete_eta() -> None:
    # the shipped optimal-full minimizes the endpoint-power cost on the same problem: the
    # power's sign changes inside an interval now cost, and the replay agrees
    gait = named_gait("optimal-full")
    assert gait.meta["cost_quadrature"] == "endpoint-power"
    eta = cost_of_transport(
        gait.q,
        gait.u,
        gait.actuation,
        gait.params,
        quadrature="endpoint-power",
        dq=gait.dq,
        step_time=gait.step_time,
    ).eta
    assert eta == pytest.approx(float(gait.meta["eta"]), rel=1e-9)
    v = validate_gait(gait, float(gait.meta["eta_2N"]), eta)
    assert v.eta_replay == pytest.approx(eta, rel=0.03)
    assert v.valid, v.reasons
    assert eta <= 0.013  # the paper's fully actuated optimum

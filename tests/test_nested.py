"""The nested (two-layer) formulation with its default outer options."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.hybrid_dmoc import GaitBounds, GaitSettings, solve_nested, solve_one_shot
from compass_dmoc.hybrid_dmoc.solver import total_violation


def test_nested_default_options_started_at_the_one_shot_optimum_stay_there() -> None:
    # the proximal outer steps (NESTED_OUTER_OPTIONS) must not leave the one-shot optimum,
    # the independent reference; trust-constr's interior-point optimum keeps the inner
    # clearance rows off their bounds (no kink of J*(p) there)
    settings = GaitSettings(actuation="full", intervals=10, bounds=GaitBounds(max_step_time=1.0))
    prob, z, rep = solve_one_shot(settings, method="trust-constr")
    assert rep.status == "converged", rep.message
    core, zn, nrep = solve_nested(prob.settings, prob.to_gait(z), hessian_init="identity")
    assert nrep.status == "converged", nrep.message
    assert core.objective(zn) == pytest.approx(prob.objective(z), rel=1e-6)
    np.testing.assert_allclose(core.unpack(zn)["vT"], prob.unpack(z)["vT"], atol=1e-5)
    assert core.unpack(zn)["T"] == pytest.approx(prob.unpack(z)["T"], abs=1e-6)


def test_nested_from_boundary_data_without_an_inner_path_fails_at_once() -> None:
    # the controlled-symmetries step needs ankle impulse: under hip-only actuation no DMOC
    # path joins its boundary data, so J*(p) is undefined at the start
    settings = GaitSettings(actuation="under", intervals=6)
    core, z, rep = solve_nested(settings, hessian_init="identity")
    assert rep.status == "failed"
    assert "at the starting boundary data" in rep.message, rep.message
    assert rep.inner_solves == 1 and rep.iterations == 0
    assert total_violation(core, z) > 1e-6  # the returned path breaks the DMOC rows

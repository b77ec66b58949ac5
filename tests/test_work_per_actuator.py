"""Work per actuator: each input pays for its own positive and negative work."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.analysis.cost_of_transport import cost_of_transport
from compass_dmoc.design import solve_one_shot
from compass_dmoc.ocp import GaitRequestError, GaitSettings


def test_per_actuator_optimum_costs_at_least_the_shared_power_optimum() -> None:
    # sum_i |p_i| >= |sum_i p_i| at every point, so the per-actuator optimum of the same
    # problem cannot be cheaper; the shared-power optimum, charged per actuator, costs more
    # than its own eta (its ankle and hip powers cancel in part)
    base = GaitSettings(actuation="full", intervals=8)
    p_tot, z_tot, r_tot = solve_one_shot(base)
    p_per, z_per, r_per = solve_one_shot(base.with_(work_per_actuator=True))
    assert r_tot.status == "converged" and r_per.status == "converged"
    eta_tot, eta_per = p_tot.objective(z_tot), p_per.objective(z_per)
    assert eta_per >= eta_tot * (1 - 1e-6)
    g = p_tot.to_gait(z_tot)
    charged = cost_of_transport(
        g.q, g.u, g.actuation, g.params, quadrature="endpoint-power", dq=g.dq,
        step_time=g.step_time, per_actuator=True,
    ).eta  # fmt: skip
    assert charged > eta_tot
    # the per-actuator problem's own objective is the per-actuator eta of its gait
    gp = p_per.to_gait(z_per)
    assert gp.meta["work_per_actuator"] is True
    again = cost_of_transport(
        gp.q, gp.u, gp.actuation, gp.params, quadrature="endpoint-power", dq=gp.dq,
        step_time=gp.step_time, per_actuator=True,
    ).eta  # fmt: skip
    assert again == pytest.approx(eta_per, rel=1e-6)
    # slacks: one +/- pair per interval end and input
    v = p_per.unpack(z_per)
    assert v["work_positive"].shape == (2 * 8 * 2,)
    assert np.min(np.minimum(v["work_positive"], v["work_negative"])) <= 1e-6


def test_hip_only_is_the_same_either_way() -> None:
    base = GaitSettings(actuation="under", intervals=8)
    a = solve_one_shot(base)
    b = solve_one_shot(base.with_(work_per_actuator=True))
    assert a[0].objective(a[1]) == pytest.approx(b[0].objective(b[1]), rel=1e-6)


def test_per_actuator_needs_the_endpoint_power_quadrature() -> None:
    with pytest.raises(GaitRequestError, match="endpoint-power"):
        GaitSettings(cost_quadrature="interval-work", work_per_actuator=True).check()
    with pytest.raises(ValueError, match="endpoint-power"):
        cost_of_transport(
            np.array([[0.3, -0.3], [-0.3, 0.3]]), np.zeros((2, 2)), "full",
            GaitSettings().params, per_actuator=True,
        )  # fmt: skip

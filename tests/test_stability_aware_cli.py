"""``compass-dmoc gait --max-spectral-radius RHO`` and its library call.

The optimizer's gait is re-optimized by shooting (:func:`compass_dmoc.analysis.
stability_aware_gait`) under ``rho <= RHO`` on the open-loop Poincare map; a tiny
configuration (N = 8, 3 torque knots, 1 iteration) keeps the test fast.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from compass_dmoc.analysis.floquet import finite_difference_poincare_jacobian, floquet_analysis
from compass_dmoc.cli import main
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.reference import reference_system
from compass_dmoc.design.stable_gait import stability_aware_optimum
from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid.poincare import poincare_map

TINY = ["gait", "--intervals", "8", "--stability-knots", "3", "--stability-iterations", "1"]


def test_cli_writes_a_gait_that_meets_the_bound(tmp_path, capsys):
    out, npz = tmp_path / "sa.json", tmp_path / "sa.npz"
    code = main([*TINY, "--max-spectral-radius", "0.9", "--json", str(out), "--npz", str(npz)])
    captured = capsys.readouterr()
    summary = json.loads(out.read_text())
    sa = summary["stability_aware"]
    print(captured.out)
    # the exit code says whether the returned gait meets the bound
    assert code == (0 if sa["meets_bound"] else 1)
    assert sa["rho_max"] == 0.9 and summary["rho"] == sa["spectral_radius"]
    assert "iteration 1:" in captured.err  # progress on stderr
    assert f"rho {summary['rho']:.4f}" in captured.out
    assert f"eta {summary['eta']:.6f}" in captured.out
    assert summary["optimizer"]["settings"]["intervals"] == 8
    gait = Gait.load(npz)
    assert gait.meta["spectral_radius"] == pytest.approx(summary["rho"], rel=1e-12)
    # independent re-check of the written gait: its open-loop replay's multipliers
    fl = floquet_analysis(
        reference_system(gait), make_controller("feedforward", gait), gait.start_state
    )
    assert fl.status == "ok"
    assert fl.spectral_radius == pytest.approx(summary["rho"], abs=2e-3)
    if sa["meets_bound"]:
        assert fl.spectral_radius <= 0.9 + 2e-3
    else:
        assert sa["status"] in ("infeasible", "failed")


@pytest.mark.parametrize("rho", ["0", "-0.5", "nan", "inf"])
def test_cli_refuses_a_bad_bound_before_optimizing(rho, capsys):
    assert main([*TINY, "--max-spectral-radius", rho]) == 2
    err = capsys.readouterr().err
    assert "--max-spectral-radius must be a finite number > 0" in err
    assert "optimizing" not in err  # refused before the optimizer ran


def test_cli_refuses_bad_knots_and_a_sweep(capsys):
    assert main(["gait", "--max-spectral-radius", "0.5", "--stability-knots", "1"]) == 2
    assert "--stability-knots must be >= 2" in capsys.readouterr().err
    sweep = ["gait", "--max-spectral-radius", "0.5", "--sweep-step-length", "0.3:0.4:2"]
    assert main(sweep) == 2
    assert "not --sweep-step-length" in capsys.readouterr().err


def test_library_call_reports_an_unmet_bound_and_refuses_bad_ones():
    from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
    from compass_dmoc.parameters import CompassParameters

    lc = controlled_symmetries_limit_cycle(CompassParameters(), actuation="full")
    gait = lc.to_gait(60, "controlled-symmetries")
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="finite number > 0"):
            stability_aware_optimum(gait, bad)
    # no iteration: the 3-knot profile of the gait (rho ~ 0.6) cannot meet rho <= 0.05
    res = stability_aware_optimum(gait, 0.05, knots=3, max_iterations=0)
    print(res.to_dict())
    # the starting gait's radius by another route: central differences of simulated steps
    # about the replay's fixed point (no variational equations, no saltation matrix)
    system, ctrl = reference_system(gait), make_controller("feedforward", gait)
    x_star = floquet_analysis(system, ctrl, gait.start_state).fixed_point
    np.testing.assert_allclose(
        poincare_map(system, ctrl, x_star, jacobian=False).x_next, x_star, atol=1e-8
    )
    jac = finite_difference_poincare_jacobian(system, ctrl, x_star)
    rho_fd = float(np.max(np.abs(np.linalg.eigvals(jac))))
    assert res.initial_spectral_radius == pytest.approx(rho_fd, abs=1e-4)
    assert 0.05 < rho_fd < 1.0  # open-loop stable, far above the requested bound
    assert not res.meets_bound and res.result.status == "infeasible"
    assert res.result.spectral_radius > 0.05

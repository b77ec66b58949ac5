"""The stability analysis's walks: reduced ODE accuracy and jobs on an executor.

Independent references: the walks at the reference accuracy (rtol 1e-11) for the reduced
one, the same jobs run in this process for the process pool.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from compass_dmoc.analysis.basins import basin_radii
from compass_dmoc.analysis.cost_of_transport import SETTLED_TOL, tracking_cost
from compass_dmoc.analysis.floquet import WALK_RTOL, floquet_analysis, run_steps
from compass_dmoc.analysis.pushes import max_push
from compass_dmoc.analysis.report import analyze
from compass_dmoc.analysis.robustness import robustness
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.reference import reference_system
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.hybrid.simulation import REFERENCE_RTOL
from compass_dmoc.parallel import InlineExecutor, default_executor, run_jobs
from compass_dmoc.parameters import CompassParameters


@pytest.fixture(scope="module")
def open_loop():
    """The controlled-symmetries gait replayed open loop (rho 0.60; ~0.02 s per step)."""
    gait = controlled_symmetries_limit_cycle(CompassParameters(), actuation="full").to_gait(
        200, "controlled-symmetries"
    )
    system = reference_system(gait)
    ctrl = make_controller("feedforward", gait)
    fl = floquet_analysis(system, ctrl, gait.start_state)
    assert fl.cycle is not None
    return gait, system, ctrl, fl


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(max_workers=2) as executor:
        yield executor


@pytest.mark.parametrize(
    ("offset", "verdict"),
    [(-0.5, "converged"), (1.0, "fell"), (2.5, "diverged")],
)
def test_walk_accuracy_gives_the_reference_verdicts(open_loop, offset, verdict):
    # clear cases on both sides of the dtheta_ns basin boundaries (+0.75..0.94, -1.31..-1.5)
    _, system, ctrl, fl = open_loop
    z = system.section.coordinates(fl.fixed_point)
    z[2] += offset
    x0 = system.section.chart(z)
    walk = run_steps(system, ctrl, x0, fl.fixed_point, rtol=WALK_RTOL)
    ref = run_steps(system, ctrl, x0, fl.fixed_point, rtol=REFERENCE_RTOL)
    assert (walk.status, walk.steps) == (ref.status, ref.steps)
    assert ref.status == verdict
    # the deviations agree far below the convergence tolerance (1e-6)
    np.testing.assert_allclose(walk.deviations, ref.deviations, rtol=0.0, atol=1e-7)


def test_parallel_and_serial_basin_slices_are_equal(open_loop, pool):
    _, system, ctrl, fl = open_loop
    kwargs = {"coordinates": ["dtheta_ns"], "r_max": 3.0, "iterations": 2}
    serial = basin_radii(system, ctrl, fl.fixed_point, executor=InlineExecutor(), **kwargs)
    parallel = basin_radii(system, ctrl, fl.fixed_point, executor=pool, **kwargs)
    assert parallel == serial
    # the brackets of the boundaries (+0.75..0.94, -1.31..-1.5 rad/s at 4 halvings)
    assert [(s.sign, s.radius, s.first_failure) for s in serial] == [
        (1, 0.75, 1.5),
        (-1, 0.75, 1.5),
    ]


def test_parallel_and_serial_push_and_model_error_runs_are_equal(open_loop, pool):
    _, system, ctrl, fl = open_loop
    kwargs = {"iterations": 2, "n_steps": 8}
    serial = max_push(system, ctrl, fl.cycle, **kwargs)
    assert max_push(system, ctrl, fl.cycle, executor=pool, **kwargs) == serial
    cases = [("leg_length", 0.1)]
    (one,) = robustness(system, ctrl, fl.fixed_point, cases=cases, n_steps=3)
    (two,) = robustness(system, ctrl, fl.fixed_point, cases=cases, n_steps=3, executor=pool)
    assert (two.walks, two.cost.eta, two.shift) == (one.walks, one.cost.eta, one.shift)
    np.testing.assert_array_equal(two.settled.multipliers, one.settled.multipliers)


def test_analyze_report_is_the_same_on_any_executor(open_loop, pool):
    gait, system, ctrl, _ = open_loop
    kwargs = {"basin": False, "model_errors": False, "n_steps": 2, "basin_iterations": 1}
    serial = analyze(system, ctrl, gait, executor=InlineExecutor(), **kwargs)
    messages: list[str] = []
    parallel = analyze(system, ctrl, gait, executor=pool, progress=messages.append, **kwargs)
    assert parallel.push == serial.push and parallel.push is not None
    assert parallel.nominal is not None and serial.nominal is not None
    assert parallel.nominal.eta == serial.nominal.eta
    assert any(m.startswith("push: forward") for m in messages)


def test_inline_executor_and_job_errors():
    assert run_jobs(InlineExecutor(), [(divmod, (7, 2)), (pow, (2, 5))]) == [(3, 1), 32]
    with pytest.raises(ZeroDivisionError):
        run_jobs(None, [(divmod, (1, 0))])
    assert isinstance(default_executor(1), InlineExecutor)
    with pytest.raises(ValueError, match="max_workers"):
        default_executor(0)


def test_settled_walk_counts_its_remaining_steps_as_copies(open_loop):
    # 1e-6 off the fixed point (rho 0.6) the walk settles within a few steps; the 8-step eta
    # with the settled steps copied equals the 8 simulated steps
    _, system, ctrl, fl = open_loop
    z = system.section.coordinates(fl.fixed_point)
    z[2] += 1e-6
    x0 = system.section.chart(z)
    quick = tracking_cost(system, ctrl, x0, 8, settled_tol=SETTLED_TOL)
    full = tracking_cost(system, ctrl, x0, 8)
    assert quick.steps == full.simulated_steps == 8
    assert 1 < quick.simulated_steps < 8
    assert quick.status == full.status == "completed"
    assert quick.eta == pytest.approx(full.eta, rel=1e-6)
    assert quick.distance == pytest.approx(full.distance, rel=1e-6)


def test_reproduce_tradeoff_chain_on_a_fork_server_pool_equals_the_serial_one():
    # the stability stage's trade-off searches with their gradients on a second pool whose
    # workers come from a fork server (the stage's gait x controller pool runs meanwhile)
    from compass_dmoc.reproduce.stages.stability import _tradeoff_searches

    settings = {
        "tradeoff_start": "controlled-symmetries",
        "tradeoff_rho_max": [0.9],
        "tradeoff_knots": 3,
        "tradeoff_iterations": 1,
        "tradeoff_min_step_length_m": 0.35,
    }
    (serial,) = _tradeoff_searches(settings, InlineExecutor())
    with default_executor(2, start_method="forkserver") as pool:
        (parallel,) = _tradeoff_searches(settings, pool)
    np.testing.assert_array_equal(parallel.torques, serial.torques)
    assert (parallel.status, parallel.eta) == (serial.status, serial.eta)

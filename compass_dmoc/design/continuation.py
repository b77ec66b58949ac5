"""Hip-only optima: the continuations from full to hip-only actuation (ankle-torque
limit, slope) and the shipped hip-only optima (:func:`underactuated_optimum`,
:func:`underactuated_optimum_strict`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from numpy.typing import NDArray

from ..analysis.validation import ValidationTolerances, validate_gait
from ..gait_file import Gait
from ..ocp.periodic_gait import PeriodicGaitProblem
from ..ocp.settings import GaitBounds, GaitRequestError, GaitSettings
from ..parameters import CompassParameters
from .nlp import SolverReport
from .optimize import (
    OptimalGait,
    mesh_check_eta,
    optimal_gait_result,
    optimize_gait,
    solve_one_shot,
)
from .seeds import (
    PASSIVE_SEED_SLOPE,
    controlled_symmetries_guess,
    hip_only,
    inside_step_time,
    on_slope,
    passive_seed,
)

Array = NDArray[Any]


#: Ankle-torque limits [N m] of the homotopy from full to hip-only actuation.
ANKLE_SCHEDULE: tuple[float, ...] = (30.0, 10.0, 3.0, 1.0, 0.3, 0.0)


def _continuation_report(rep: SolverReport, iters: int, wall: float, what: str) -> SolverReport:
    return replace(rep, iterations=rep.iterations + iters, wall_time=rep.wall_time + wall,
                   message=rep.message + f" (after {what})")  # fmt: skip


def underactuated_by_continuation(
    settings: GaitSettings,
    guess: Gait | None = None,
    schedule: Sequence[float] = ANKLE_SCHEDULE,
    max_iterations: int = 3000,
    method: str = "auto",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Hip-only optimum by homotopy: the full-actuation problem with the ankle torque bounded
    by each limit of ``schedule`` in turn (each solve warm-started from the last converged
    gait, its step time moved off a bound by :func:`inside_step_time`), then the hip-only
    problem from the last gait (``method``: :func:`solve_nlp`'s). The controlled-symmetries
    step needs ~7 N m s of ankle impulse (:doc:`/paper`), so a hip-only solve started from it is
    far from feasible. (Experimental: with trust-constr the intermediate solves often end
    infeasible.)"""
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    iters, wall = 0, 0.0
    full = settings.with_(actuation="full")
    for lim in schedule:
        bnd = replace(settings.bounds, ankle_torque_limit=float(lim))
        prob, z, rep = solve_one_shot(full.with_(bounds=bnd), inside_step_time(g, bnd),
                                      max_iterations=max_iterations, method=method)  # fmt: skip
        iters += rep.iterations
        wall += rep.wall_time
        if rep.status == "converged":
            g = prob.to_gait(z)
    under = settings.with_(actuation="under")
    prob, z, rep = solve_one_shot(under, inside_step_time(hip_only(g), settings.bounds),
                                  max_iterations=max_iterations, method=method)  # fmt: skip
    what = f"the ankle homotopy {tuple(schedule)} N m"
    return prob, z, _continuation_report(rep, iters, wall, what)


#: Ground slopes [rad] above the target slope of :func:`underactuated_by_slope_continuation`.
SLOPE_SCHEDULE: tuple[float, ...] = (0.02, 0.016, 0.012, 0.008, 0.005, 0.003, 0.0015, 0.0)


def underactuated_by_slope_continuation(
    settings: GaitSettings,
    guess: Gait | None = None,
    schedule: Sequence[float] = SLOPE_SCHEDULE,
    max_iterations: int = 3000,
    method: str = "auto",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Hip-only optimum by continuation in the ground slope, from the passive walker.

    On a downhill slope ``s`` gravity supplies ``W d sin s`` per step, and the passive limit
    cycle (:func:`passive_seed`, slope ``settings.params.slope + schedule[0]``) is an
    exactly periodic hip-only gait with zero torque. The hip-only problem is solved on
    slopes ``settings.params.slope + s`` for ``s`` in ``schedule`` (decreasing to 0), each
    warm-started from the last converged gait moved onto the new ground (:func:`on_slope`,
    :func:`inside_step_time`); the last solve is the requested problem. Returns
    ``(problem, z, report)`` of the last solve (its status says whether it converged), with
    the iterations and wall time of the whole path. ``guess`` replaces the passive seed;
    ``method`` is :func:`solve_nlp`'s. Measured (N = 20, ``d >= 0.37`` m, trust-constr): with
    ``T <= 3`` s it reaches flat ground (eta 0.051 at T = 1.9 s, not validated: the open-loop
    replay falls); with ``T <= 1`` s the solves below 0.01 rad end infeasible.
    """
    settings.check()
    base = settings.params
    steps = [float(s) for s in schedule]
    if not steps or steps[-1] != 0.0 or any(b >= a for a, b in zip(steps, steps[1:], strict=False)):
        raise GaitRequestError(
            f"slope schedule must decrease strictly to 0 rad, got {tuple(schedule)}"
        )
    g = guess if guess is not None else passive_seed(base, base.slope + steps[0])
    iters, wall = 0, 0.0
    under = settings.with_(actuation="under")
    prob, z, rep = None, None, None
    for s in steps:
        st = under.with_(params=base.with_(slope=base.slope + s))
        guess_s = inside_step_time(on_slope(hip_only(g), st.params.slope), st.bounds)
        prob, z, rep = solve_one_shot(st, guess_s, max_iterations=max_iterations, method=method)
        if s != steps[-1]:
            iters += rep.iterations
            wall += rep.wall_time
        if rep.status == "converged":
            g = prob.to_gait(z)
    assert prob is not None and z is not None and rep is not None
    what = f"the slope continuation {tuple(steps)} rad"
    return prob, z, _continuation_report(rep, iters, wall, what)


#: Bounds of the shipped hip-only optimum with the foot kept at or above the ground at every
#: node (:func:`underactuated_optimum_strict`, gait ``optimal-under-strict``): the paper's step
#: floor 0.37 m, ``T <= 1.5`` s, ``|ubar_hip| <= 50`` N m (the paper's ``u_2(0)`` is
#: 38.44 N m) and a heel strike at ``dH/dt <= -0.1`` m/s. Why these (measured, N = 40,
#: trust-constr, passive seed; /work/notes/B-under): with ``|u| <= 100`` N m every hip-only
#: optimum found is bang-bang at the limit and fails validation (eta changes 20-180 % from N
#: to 2N, replay 0.2-1.2 away); 30-50 N m makes it mesh-converged (1-2 %). With the default
#: impact-rate floor (0.01 m/s) the optimum strikes the ground grazing, at exactly
#: -0.01 m/s, so a millimetre of replay error shifts or misses the heel strike (open-loop
#: |Phi(T)| = 189 at N = 40, 1288 at N = 80, whose replay falls); 0.1 m/s makes the strike
#: transversal and lets ``T`` grow to 1.5 s (lower impact loss) with the replay 0.0085 away.
UNDER_BOUNDS: GaitBounds = GaitBounds(
    min_step_length=0.37, max_step_time=1.5, torque_limit=50.0, min_impact_rate=0.1
)

#: Bounds of the shipped hip-only optimum (:func:`underactuated_optimum`, gait
#: ``optimal-under``): the defaults with the paper's step floor 0.37 m and the swing foot
#: allowed 1 cm below the ground at a node (``scuff_depth``). Measured (endpoint-power cost,
#: our SQP with the trust-constr finish, from the controlled-symmetries seed): eta 0.0278 /
#: 0.0200 / 0.0184 / 0.0175 at N = 20 / 40 / 60 / 120, so N = 60 is the first grid within
#: the 5 % mesh tolerance; at N = 60 the replayed torques cost 0.0183 and the replay ends
#: 0.009 from the end state. (The interval-work cost put it on its impact-loss bound, 0.0142
#: at N = 40, by hiding the braking power near the heel strike: replayed 0.0194.)
UNDER_SCUFF_BOUNDS: GaitBounds = GaitBounds(min_step_length=0.37, scuff_depth=0.01)


def underactuated_optimum(
    intervals: int = 60,
    params: CompassParameters | None = None,
    bounds: GaitBounds = UNDER_SCUFF_BOUNDS,
    method: str = "auto",
    tolerances: ValidationTolerances | None = None,
) -> OptimalGait:
    """The hip-only optimal gait as shipped (``compass_dmoc/data/optimal_under.npz``).

    :func:`optimize_gait` on the hip-only problem (``intervals`` N, ``bounds``: by default
    :data:`UNDER_SCUFF_BOUNDS`) from the controlled-symmetries gait, validated. Never raises
    for a failing solve (``valid = False``).
    """
    settings = GaitSettings(actuation="under", intervals=intervals, bounds=bounds,
                            params=params or CompassParameters())  # fmt: skip
    return optimize_gait(settings, tolerances=tolerances, method=method)


def underactuated_optimum_strict(
    intervals: int = 60,
    params: CompassParameters | None = None,
    bounds: GaitBounds = UNDER_BOUNDS,
    seed_slope: float = PASSIVE_SEED_SLOPE,
    method: str = "trust-constr",
    tolerances: ValidationTolerances | None = None,
) -> OptimalGait:
    """The hip-only optimum with ``H >= 0`` at every node, as shipped
    (``compass_dmoc/data/optimal_under_strict.npz``).

    The hip-only one-shot problem (``intervals`` N, ``bounds``) solved from the passive
    walker of the slope ``seed_slope`` placed on the target ground (:func:`passive_seed`),
    then validated like :func:`optimize_gait`: the 2N problem from the same seed (else from
    the N optimum) for the mesh check, and the replay of :func:`validate_gait`. ``method``
    is :func:`solve_nlp`'s (the shipped gait was made with "trust-constr"). Never raises for
    a failing solve (``valid = False``).
    """
    settings = GaitSettings(actuation="under", intervals=intervals, bounds=bounds,
                            params=params or CompassParameters())  # fmt: skip
    settings.check()
    seed = inside_step_time(passive_seed(settings.params, settings.params.slope + seed_slope),
                            bounds)  # fmt: skip
    label = f"passive (slope {seed_slope:g} rad)"
    problem, z, report = solve_one_shot(settings, seed, label, method=method)
    validation = None
    if report.status == "converged":
        gait = problem.to_gait(z)
        eta_f = mesh_check_eta(settings, gait, seed, method)
        validation = validate_gait(gait, eta_f, problem.objective(z), tolerances)
    return optimal_gait_result(problem, z, report, "one-shot", label, validation)

r"""Simple Hybrid DMOC: optimal periodic gaits by specific cost of transport (paper, IV-V).

A period-one gait is one step ``[0, T]`` whose pre-impact state ``x^- = (q_N, dq(T))`` is on
the guard and whose start is its reset, ``(q_0, dq(0)) = R(x^-)``. It is found as a
nonlinear program solved by :func:`compass_dmoc.sqp.solve_sqp`, in two formulations:

* **one-shot** (the fast default, beyond the paper): :class:`PeriodicGaitProblem`, the
  discrete path, inputs, boundary velocities, ``T`` and all constraints in one NLP;
* **nested** (the paper's two layers): :class:`InnerGaitProblem` (DMOC between given
  boundary states and ``T``) inside :class:`OuterGaitProblem` (boundary states and ``T``
  under the guard, reset, step-length and impact-rate constraints, solved by our
  :func:`compass_dmoc.sqp.solve_sqp`), whose gradient comes from the inner multipliers by
  the envelope theorem (:func:`solve_nested`).

Both restrict one set of variables, residuals and exact derivatives
(:class:`PeriodicGaitProblem`). Multi-start (:func:`multi_start`) runs seeded guesses
through any ``concurrent.futures.Executor``; :func:`sweep_step_length` tabulates the lowest
validated eta against the step-length floor.

Variables (``N`` intervals, ``n_u`` inputs, ``h = T/N``)
--------------------------------------------------------
``q_0..q_N`` (rad), ``u_0..u_N`` (N m, nodal inputs), ``dq(0)``, ``dq(T)`` (rad/s),
``T`` (s), work slacks ``e_i^+, e_i^- >= 0`` (J; 2N of each, or N with the interval-work
quadrature), clearance slacks ``s_k >= -scuff_depth`` (m, k = 1..N-1, with a scuff
allowance), step-length slack ``s_d in [d_min, d_max]`` (m), impact-rate slack
``s_r <= -r_min`` (m/s) and, with the endpoint-power quadrature, the interior nodal
velocities ``dq_1..dq_{N-1}`` (rad/s).

Objective
---------
``eta = sum_i (e_i^+ + e_i^-) / (W d(q_N))`` (:mod:`compass_dmoc.analysis.cost_of_transport`), the
exact split of ``|e_i|`` (at an optimum one of each pair is zero), with
``GaitSettings.cost_quadrature``:

* "endpoint-power" (default): ``e_{2k+s} = (h/2) dq_{k+s}^T B ubar_k``, ``s = 0, 1``, the
  trapezoid of ``|power|`` at both ends of interval ``k`` with the nodal velocities of the
  discrete Legendre transforms. It sees the power change sign inside an interval, and the
  optima's replayed torques cost what the discrete eta says (fully actuated, N = 24:
  discrete 0.00905, 2N 0.00923, replayed 0.00920);
* "interval-work" (the paper's): ``e_k = (q_{k+1} - q_k)^T B ubar_k``. Its optimizer drives
  ``e_k`` to zero while large torques act and the power swings sign inside the interval:
  the same problem's optimum has discrete eta 0.00846 but costs 0.0509 when replayed.

Constraints (rows in this order)
--------------------------------
1. start Legendre ``M(q_0) dq(0) + D1 L_d(q_0, q_1) + u_0^- = 0``; forced DEL at
   ``k = 1..N-1``; end Legendre ``-M(q_N) dq(T) + D2 L_d(q_{N-1}, q_N) + u_{N-1}^+ = 0``
   (:mod:`compass_dmoc.discrete.mechanics`; ``h`` is a variable here, its derivatives are
   :func:`slot_time_step_derivatives`);
2. gauge ``sum_k (-1)^k u_k = 0`` (one row per input): the nodal inputs enter only
   through the interval averages, this removes the one null direction (see
   :mod:`compass_dmoc.dmoc`);
3. work split ``e_i - e_i^+ + e_i^- = 0`` (``e_i`` of the quadrature above);
4. guard ``th_s + th_ns + 2 gamma = 0`` at the last node (with the swing foot ahead,
   item 6, this is ``H(q_N) = 0``: ``H = -2 l sin((th_s + th_ns)/2 + gamma) sin((th_s -
   th_ns)/2)``);
5. foot clearance (optional, default on) as LINEAR inequalities: with ``k_c`` the node
   after which the swing leg passes the stance leg (from the initial guess),
   ``th_s - th_ns >= 0`` and ``th_s + th_ns <= -2 gamma`` at nodes ``1..k_c``, the reverse
   at ``k_c+1..N-1``. Given ``k_c`` this is exactly ``H(q_k) >= 0`` (``|theta| < pi/2``);
   the nonlinear form is degenerate (``grad H = 0`` where the legs are parallel and
   vertical) and breaks the QP subproblems;
6. reset ``q_0 - S q_N = 0`` (leg swap) and ``dq(0) - P(q_N) dq(T) = 0`` (plastic impact,
   :func:`compass_dmoc.hybrid.impact.closed_form_impact_map`, equal to Pinocchio's impulse
   balance);
7. step length ``d(q_N) - s_d = 0`` with ``d_min <= s_d <= d_max``: the swing foot strikes
   ahead, at least ``d_min`` from the stance foot;
8. impact rate ``dH/dq(q_N) dq(T) - s_r = 0`` with ``s_r <= -r_min``: the foot comes down;
9. with a scuff allowance, clearance ``H(q_k) - s_k = 0`` (instead of the half-planes of 5);
10. with the endpoint-power quadrature, interior Legendre rows ``M(q_k) dq_k + D1 L_d(q_k,
    q_{k+1}) + u_k^- = 0`` (``k = 1..N-1``; the forced DEL rows make ``dq_k`` also the
    velocity of ``p_k^-``).

Bounds that exclude degenerate optima (:class:`GaitBounds`)
-----------------------------------------------------------
Without a step-length floor the cost of transport is minimized by ever shorter, faster
steps (:doc:`/paper`; the paper's ``||u||^2`` runs collapsed to a zero step in zero time);
``d_min`` (default 0.35 m, the paper's fully actuated optimum) and ``T_min`` (0.3 s)
exclude that explicitly. ``T_max`` (1 s: slower steps are cheaper still, but their
open-loop replay diverges), ``|ubar_k,i| <= torque_limit`` (100 N m, on
the interval averages that are actually applied), ``|theta| <= 1.2 rad`` and
``|dq| <= 15 rad/s`` at the boundaries keep the search in a physical region.

Solver: our :func:`compass_dmoc.sqp.solve_sqp` with the options :data:`GAIT_SQP_OPTIONS`
on scaled variables (:func:`solve_nlp`, :func:`variable_scales`); SciPy's ``trust-constr``
on the same exact derivatives stays available as ``solve_nlp(..., method="trust-constr")``
for comparison (fully actuated, N = 24, same run: 91 vs 482 iterations, 5.0 vs 22 s on a
loaded machine, eta equal to 3e-8 relative).

Every returned gait is validated (:func:`validate_gait`): no guard crossing before the
last node, replay of its torques in the continuous hybrid simulation (end state, step time,
and the continuous-time eta of the replayed torques against the discrete one), and ``eta``
at ``N`` and ``2N`` intervals.

Modules
-------
* :mod:`~compass_dmoc.hybrid_dmoc.settings`: :class:`GaitSettings`, :class:`GaitBounds`,
  :class:`GaitRequestError`;
* :mod:`~compass_dmoc.hybrid_dmoc.problem`: the one-shot NLP :class:`PeriodicGaitProblem`
  and its derivative helpers;
* :mod:`~compass_dmoc.hybrid_dmoc.solver`: :func:`solve_nlp`, :class:`SolverReport`,
  :data:`GAIT_SQP_OPTIONS`;
* :mod:`~compass_dmoc.hybrid_dmoc.validation`: :func:`validate_gait`;
* :mod:`~compass_dmoc.hybrid_dmoc.seeds`: initial guesses;
* :mod:`~compass_dmoc.hybrid_dmoc.nested`: the two-layer formulation, :func:`solve_nested`;
* :mod:`~compass_dmoc.hybrid_dmoc.optimize`: :func:`optimize_gait`, :class:`OptimalGait`,
  the hip-only continuations and optima;
* :mod:`~compass_dmoc.hybrid_dmoc.multistart`: :func:`multi_start`,
  :func:`sweep_step_length`, :func:`plot_eta_sweep`.

Every public name of these modules is importable from :mod:`compass_dmoc.hybrid_dmoc`.
"""

from .multistart import (
    CONTINUATION_PARAMETERS,
    START_ITERATIONS,
    Continuation,
    MultiStartResult,
    SearchStart,
    SweepPoint,
    continuation_starts,
    continued_guess,
    initial_guesses,
    multi_start,
    optima_distribution,
    plot_eta_sweep,
    same_optimum,
    search_starts,
    start_table,
    sweep_step_length,
)
from .nested import (
    PARAMETER_NAMES,
    InnerGaitProblem,
    InnerSolution,
    OuterGaitProblem,
    outer_kkt_residual,
    solve_nested,
)
from .optimize import (
    ANKLE_SCHEDULE,
    SLOPE_SCHEDULE,
    UNDER_BOUNDS,
    UNDER_SCUFF_BOUNDS,
    OptimalGait,
    mesh_check_eta,
    optimize_gait,
    solve_one_shot,
    underactuated_by_continuation,
    underactuated_by_slope_continuation,
    underactuated_optimum,
    underactuated_optimum_strict,
)
from .problem import (
    PeriodicGaitProblem,
    crossing_node,
    impact_velocity_matrix_derivatives,
    nodal_from_averages,
    resample_path,
    slot_time_step_derivatives,
)
from .seeds import (
    PASSIVE_SEED_SLOPE,
    controlled_symmetries_guess,
    crossing_fraction,
    crossing_shifted,
    hip_only,
    inside_step_time,
    linear_guess,
    on_slope,
    passive_seed,
)
from .settings import COST_QUADRATURES, FORMULATIONS, GaitBounds, GaitRequestError, GaitSettings
from .solver import (
    GAIT_SQP_OPTIONS,
    NLP_METHODS,
    OBJECTIVE_SCALE,
    ConvexifiedProblem,
    SolverReport,
    solve_nlp,
    total_violation,
    variable_scales,
)
from .validation import GaitValidation, ValidationTolerances, guard_check, validate_gait

__all__ = [
    "search_starts",
    "optima_distribution",
    "continued_guess",
    "continuation_starts",
    "SearchStart",
    "Continuation",
    "CONTINUATION_PARAMETERS",
    "ANKLE_SCHEDULE",
    "COST_QUADRATURES",
    "ConvexifiedProblem",
    "FORMULATIONS",
    "GAIT_SQP_OPTIONS",
    "GaitBounds",
    "GaitRequestError",
    "GaitSettings",
    "GaitValidation",
    "InnerGaitProblem",
    "InnerSolution",
    "MultiStartResult",
    "NLP_METHODS",
    "OBJECTIVE_SCALE",
    "OptimalGait",
    "OuterGaitProblem",
    "PARAMETER_NAMES",
    "PASSIVE_SEED_SLOPE",
    "PeriodicGaitProblem",
    "SLOPE_SCHEDULE",
    "START_ITERATIONS",
    "SolverReport",
    "SweepPoint",
    "UNDER_BOUNDS",
    "UNDER_SCUFF_BOUNDS",
    "ValidationTolerances",
    "controlled_symmetries_guess",
    "crossing_fraction",
    "crossing_node",
    "crossing_shifted",
    "guard_check",
    "hip_only",
    "impact_velocity_matrix_derivatives",
    "initial_guesses",
    "inside_step_time",
    "linear_guess",
    "mesh_check_eta",
    "multi_start",
    "nodal_from_averages",
    "on_slope",
    "optimize_gait",
    "outer_kkt_residual",
    "passive_seed",
    "plot_eta_sweep",
    "resample_path",
    "same_optimum",
    "slot_time_step_derivatives",
    "solve_nested",
    "solve_nlp",
    "solve_one_shot",
    "start_table",
    "sweep_step_length",
    "total_violation",
    "underactuated_by_continuation",
    "underactuated_by_slope_continuation",
    "underactuated_optimum",
    "underactuated_optimum_strict",
    "validate_gait",
    "variable_scales",
]

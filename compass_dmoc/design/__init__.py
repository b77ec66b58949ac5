"""Solving and designing gaits: what couples a problem (:mod:`compass_dmoc.ocp`) to our SQP.

* :mod:`.dmoc`: :func:`solve_dmoc` (with the effort continuation), :class:`DMOCSolution`,
  :func:`mesh_study`;
* :mod:`.nlp`: :func:`solve_nlp` (scaled variables, :data:`GAIT_SQP_OPTIONS`),
  :class:`SolverReport`;
* :mod:`.optimize`: :func:`optimize_gait` (solve, 2N mesh check, validation),
  :class:`OptimalGait`, :func:`solve_one_shot`;
* :mod:`.continuation`: the continuations to hip-only actuation and the shipped hip-only
  optima;
* :mod:`.nested`: the paper's two-layer formulation, :func:`solve_nested`, and its KKT
  certificates (:mod:`.kkt`);
* :mod:`.multistart`: :func:`multi_start`, :func:`sweep_step_length`;
* :mod:`.seeds`: initial guesses;
* gaits chosen (:mod:`.tradeoff`) or optimized (:mod:`.stable_gait`) for cost of transport
  and stability.
"""

from __future__ import annotations

from .continuation import (
    ANKLE_SCHEDULE,
    SLOPE_SCHEDULE,
    UNDER_BOUNDS,
    UNDER_SCUFF_BOUNDS,
    underactuated_by_continuation,
    underactuated_by_slope_continuation,
    underactuated_optimum,
    underactuated_optimum_strict,
)
from .dmoc import DMOCSolution, MeshStudy, mesh_study, solve_dmoc
from .kkt import kkt_fit_residual, one_shot_kkt_residual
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
    same_optimum,
    search_starts,
    start_table,
    sweep_step_length,
)
from .nested import (
    NESTED_CPU_BUDGET_S,
    NESTED_OUTER_OPTIONS,
    ONE_SHOT_KKT_TOLERANCE,
    InnerSolution,
    OuterGaitProblem,
    outer_kkt_residual,
    solve_nested,
)
from .nlp import (
    GAIT_SQP_CONTINUATION_OPTIONS,
    GAIT_SQP_OPTIONS,
    NLP_METHODS,
    OBJECTIVE_SCALE,
    SolverReport,
    solve_nlp,
    total_violation,
    variable_scales,
)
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
    crossing_fraction,
    crossing_shifted,
    hip_only,
    inside_step_time,
    linear_guess,
    on_slope,
    passive_seed,
)
from .stable_gait import (
    StabilityAwareOptimum,
    StableGaitResult,
    check_spectral_radius_bound,
    optimize_stable_gait,
    stability_aware_gait,
    stability_aware_optimum,
)
from .tradeoff import (
    TradeoffPoint,
    controlled_symmetries_family,
    optimal_gait_family,
    pareto_front,
    stability_constrained_choice,
    stability_tradeoff,
)

__all__ = [
    "ANKLE_SCHEDULE",
    "CONTINUATION_PARAMETERS",
    "Continuation",
    "DMOCSolution",
    "GAIT_SQP_CONTINUATION_OPTIONS",
    "GAIT_SQP_OPTIONS",
    "InnerSolution",
    "MeshStudy",
    "MultiStartResult",
    "NESTED_CPU_BUDGET_S",
    "NESTED_OUTER_OPTIONS",
    "NLP_METHODS",
    "OBJECTIVE_SCALE",
    "ONE_SHOT_KKT_TOLERANCE",
    "OptimalGait",
    "OuterGaitProblem",
    "PASSIVE_SEED_SLOPE",
    "SLOPE_SCHEDULE",
    "START_ITERATIONS",
    "SearchStart",
    "SolverReport",
    "StabilityAwareOptimum",
    "StableGaitResult",
    "SweepPoint",
    "TradeoffPoint",
    "UNDER_BOUNDS",
    "UNDER_SCUFF_BOUNDS",
    "check_spectral_radius_bound",
    "continuation_starts",
    "continued_guess",
    "controlled_symmetries_family",
    "controlled_symmetries_guess",
    "crossing_fraction",
    "crossing_shifted",
    "hip_only",
    "initial_guesses",
    "inside_step_time",
    "kkt_fit_residual",
    "linear_guess",
    "mesh_check_eta",
    "mesh_study",
    "multi_start",
    "on_slope",
    "one_shot_kkt_residual",
    "optima_distribution",
    "optimal_gait_family",
    "optimal_gait_result",
    "optimize_gait",
    "optimize_stable_gait",
    "outer_kkt_residual",
    "pareto_front",
    "passive_seed",
    "same_optimum",
    "search_starts",
    "solve_dmoc",
    "solve_nested",
    "solve_nlp",
    "solve_one_shot",
    "stability_aware_gait",
    "stability_aware_optimum",
    "stability_constrained_choice",
    "stability_tradeoff",
    "start_table",
    "sweep_step_length",
    "total_violation",
    "underactuated_by_continuation",
    "underactuated_by_slope_continuation",
    "underactuated_optimum",
    "underactuated_optimum_strict",
    "variable_scales",
]

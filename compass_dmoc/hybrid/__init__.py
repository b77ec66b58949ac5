r"""The compass gait as a simple hybrid system, its flow and its limit cycles.

* :mod:`~compass_dmoc.hybrid.geometry` -- the swing-foot height ``H`` (the unilateral
  constraint) and its distance ``d`` along the ground;
* :mod:`~compass_dmoc.hybrid.impact` -- the heel-strike reset ``R`` (plastic impact and leg
  swap) and its Jacobian;
* :mod:`~compass_dmoc.hybrid.system` -- ``HC = (D, U, G, R, f, g)`` (Definition 1 of the
  paper), the controller interface, the compass-gait instance;
* :mod:`~compass_dmoc.hybrid.simulation` -- the hybrid flow under forced semantics, with
  costs and the variational equations;
* :mod:`~compass_dmoc.hybrid.poincare` -- the Poincare map and its exact linearization;
* :mod:`~compass_dmoc.hybrid.limit_cycle` -- Newton's method on it for period-one gaits,
  their Floquet multipliers.
"""

from .geometry import (
    SCUFF_TOLERANCE,
    ground_distance,
    ground_distance_gradient,
    ground_distance_hessian_diagonal,
    hip_height,
    step_length,
    swing_foot_height,
    swing_foot_height_gradient,
    swing_foot_height_hessian_diagonal,
    swing_foot_height_third_diagonal,
)
from .impact import (
    closed_form_impact_jacobian,
    closed_form_impact_map,
    impact_energy_loss,
    impact_map,
    impact_matrices,
    impact_velocity_matrix,
    impact_velocity_matrix_derivatives,
)
from .limit_cycle import (
    LimitCycle,
    continuation_guess,
    default_guess,
    effective_slope,
    find_limit_cycle,
    newton_limit_cycle,
    passive_limit_cycle,
)
from .poincare import LimitCycleError, PoincareEvaluation, poincare_map
from .simulation import (
    COST_FIELDS,
    REFERENCE_ATOL,
    REFERENCE_RTOL,
    FlowInterval,
    HybridFlow,
    apply_reset,
    closed_loop_jacobian,
    integrate_interval,
    simulate_hybrid,
)
from .system import (
    Controller,
    LinearSection,
    Passive,
    PassiveEquivalent,
    SimpleHybridSystem,
    compass_gait_system,
    mechanical_vector_field,
    table_one_vector_field,
)

__all__ = [
    "COST_FIELDS",
    "Controller",
    "FlowInterval",
    "HybridFlow",
    "LimitCycle",
    "LimitCycleError",
    "LinearSection",
    "Passive",
    "PassiveEquivalent",
    "PoincareEvaluation",
    "REFERENCE_ATOL",
    "REFERENCE_RTOL",
    "SCUFF_TOLERANCE",
    "SimpleHybridSystem",
    "apply_reset",
    "closed_form_impact_jacobian",
    "closed_form_impact_map",
    "closed_loop_jacobian",
    "compass_gait_system",
    "continuation_guess",
    "default_guess",
    "effective_slope",
    "find_limit_cycle",
    "ground_distance",
    "ground_distance_gradient",
    "ground_distance_hessian_diagonal",
    "hip_height",
    "impact_energy_loss",
    "impact_map",
    "impact_matrices",
    "impact_velocity_matrix",
    "impact_velocity_matrix_derivatives",
    "integrate_interval",
    "mechanical_vector_field",
    "newton_limit_cycle",
    "passive_limit_cycle",
    "poincare_map",
    "simulate_hybrid",
    "step_length",
    "swing_foot_height",
    "swing_foot_height_gradient",
    "swing_foot_height_hessian_diagonal",
    "swing_foot_height_third_diagonal",
    "table_one_vector_field",
]

r"""Discrete mechanics: the midpoint discrete Lagrangian ``L_d``, its slot derivatives
``D1 L_d`` and ``D2 L_d``, the forced discrete Euler-Lagrange equations, the discrete Legendre
transforms and the variational integrator (:mod:`~compass_dmoc.discrete.mechanics`, the
paper's Sec. III), and the slot terms of a path in closed form for the compass biped
(:mod:`~compass_dmoc.discrete.slot_terms`).
"""

from .mechanics import (
    D1_discrete_lagrangian,
    D2_discrete_lagrangian,
    VariationalIntegration,
    boundary_residuals,
    discrete_euler_lagrange_residuals,
    discrete_forces,
    discrete_lagrangian,
    discrete_legendre_transforms,
    midpoint_and_velocity,
    nodal_from_averages,
    nodal_momenta,
    nodal_velocities,
    slot_derivative_hessians,
    slot_derivative_jacobians,
    slot_parts,
    variational_integrator,
)
from .slot_terms import (
    CompassStructure,
    SlotTerms,
    compass_structure,
    slot_time_step_derivatives,
)

__all__ = [
    "CompassStructure",
    "D1_discrete_lagrangian",
    "D2_discrete_lagrangian",
    "SlotTerms",
    "VariationalIntegration",
    "boundary_residuals",
    "compass_structure",
    "slot_time_step_derivatives",
    "discrete_euler_lagrange_residuals",
    "discrete_forces",
    "discrete_lagrangian",
    "discrete_legendre_transforms",
    "midpoint_and_velocity",
    "nodal_from_averages",
    "nodal_momenta",
    "nodal_velocities",
    "slot_derivative_hessians",
    "slot_derivative_jacobians",
    "slot_parts",
    "variational_integrator",
]

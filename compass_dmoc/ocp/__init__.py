"""The optimal control problems, each an NLP in the form our SQP takes (exact derivatives,
fixed sparsity patterns); nothing here knows a solver:

* :mod:`.dmoc`: :class:`DMOCProblem`, DMOC between two given boundary states (paper, III);
* :mod:`.periodic_gait`: :class:`PeriodicGaitProblem`, the one-shot optimal periodic gait
  by specific cost of transport (paper, IV-V), its variables and rows; its layout
  (:mod:`.layout`) and the derivatives of its residual groups (:mod:`.residuals`);
* :mod:`.inner_gait`: :class:`InnerGaitProblem` and :class:`BoundaryFeasibilityProblem`,
  the restrictions of that NLP the two-layer method solves;
* :mod:`.settings`: :class:`GaitSettings`, :class:`GaitBounds`, :class:`GaitRequestError`,
  what a periodic-gait request says;
* :mod:`.costs`: the discrete costs (effort, interval work, endpoint-power work).

Solving them (:func:`~compass_dmoc.design.dmoc.solve_dmoc`,
:func:`~compass_dmoc.design.optimize.optimize_gait`) is :mod:`compass_dmoc.design`.
"""

from __future__ import annotations

from .costs import (
    effort_integrals,
    endpoint_power_work,
    interval_work,
)
from .dmoc import (
    EFFORT_EPSILON,
    OBJECTIVES,
    DMOCProblem,
    nodal_inputs,
)
from .inner_gait import (
    PARAMETER_NAMES,
    BoundaryFeasibilityProblem,
    InnerGaitProblem,
    parameter_columns,
)
from .layout import GaitLayout, Triplets, consecutive_slices
from .periodic_gait import (
    PeriodicGaitProblem,
    crossing_node,
    resample_path,
)
from .residuals import (
    SlotHessians,
    SlotJacobians,
    boundary_hessian,
    boundary_jacobian,
    clearance_hessian,
    clearance_jacobian,
    dynamics_hessian,
    dynamics_jacobian,
    gauge_jacobian,
    legendre_hessian,
    legendre_jacobian,
    objective_hessian,
    work_hessian,
    work_jacobian,
)
from .settings import (
    COST_QUADRATURES,
    FORMULATIONS,
    GaitBounds,
    GaitRequestError,
    GaitSettings,
)

__all__ = [
    "BoundaryFeasibilityProblem",
    "COST_QUADRATURES",
    "DMOCProblem",
    "EFFORT_EPSILON",
    "FORMULATIONS",
    "GaitBounds",
    "GaitLayout",
    "GaitRequestError",
    "GaitSettings",
    "InnerGaitProblem",
    "OBJECTIVES",
    "PARAMETER_NAMES",
    "PeriodicGaitProblem",
    "SlotHessians",
    "SlotJacobians",
    "Triplets",
    "boundary_hessian",
    "boundary_jacobian",
    "clearance_hessian",
    "clearance_jacobian",
    "consecutive_slices",
    "crossing_node",
    "dynamics_hessian",
    "dynamics_jacobian",
    "effort_integrals",
    "endpoint_power_work",
    "gauge_jacobian",
    "interval_work",
    "legendre_hessian",
    "legendre_jacobian",
    "nodal_inputs",
    "objective_hessian",
    "parameter_columns",
    "resample_path",
    "work_hessian",
    "work_jacobian",
]

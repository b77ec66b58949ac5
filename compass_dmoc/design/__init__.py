"""Gait design: gaits chosen (:mod:`.tradeoff`) or optimized (:mod:`.stable_gait`) for
cost of transport and stability.
"""

from __future__ import annotations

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
    "StabilityAwareOptimum",
    "StableGaitResult",
    "TradeoffPoint",
    "check_spectral_radius_bound",
    "controlled_symmetries_family",
    "optimal_gait_family",
    "optimize_stable_gait",
    "pareto_front",
    "stability_aware_gait",
    "stability_aware_optimum",
    "stability_constrained_choice",
    "stability_tradeoff",
]

r"""Controllers of the compass biped, one concept per module: controlled symmetries, the
paper's Sec. III controller (:mod:`.symmetries`), and the controllers that replay or track a
reference :class:`~compass_dmoc.gait_file.Gait`: the reference (:mod:`.reference`), the
gains (:mod:`.gains`), the feedback controllers (:mod:`.feedback`), LQR (:mod:`.lqr`), the
controllers by name (:mod:`.factory`) and gain tuning (:mod:`.tuning`).

Every controller here implements the :class:`~compass_dmoc.hybrid.system.Controller`
protocol (``u = controller(t, x)`` with ``t`` the step clock, the time since the last
impact) and has an **exact** ``jacobian(t, x) = du/dx``, so the Poincare Jacobian of
:func:`compass_dmoc.hybrid.poincare.poincare_map` stays exact (no finite-difference fallback
is used by any controller of this package).
"""

from __future__ import annotations

from .factory import CONTROLLER_NAMES, make_controller
from .feedback import FeedForward, PhaseTracking, TimePD, check_torque_limit, saturate
from .gains import (
    DEFAULT_LINEAR_PHASE_GAINS,
    DEFAULT_PD_GAINS,
    DEFAULT_PHASE_GAINS,
    PDGains,
    PhaseGains,
    actuated_rows,
    closed_loop_cycle,
    default_phase_gains,
    gains_dict,
)
from .lqr import LQR_ORBITS, LQRDesign, LQRWeights, TimeVaryingLQR, lqr_design
from .reference import (
    DMOC_PRODUCERS,
    INTERPOLATIONS,
    PHASE_CLAMP,
    PHASE_FADE,
    PHASE_VARIABLES,
    GaitReference,
    GaitReferenceError,
    ScalarPPoly,
    check_interpolation,
    default_interpolation,
    max_margin_phase_slope,
    quintic_spline,
    reference_system,
    with_actuation,
)
from .symmetries import ControlledSymmetries, controlled_symmetries_limit_cycle
from .tuning import GainSearch, tune_gains

__all__ = [
    "CONTROLLER_NAMES",
    "ControlledSymmetries",
    "DEFAULT_LINEAR_PHASE_GAINS",
    "DEFAULT_PD_GAINS",
    "DEFAULT_PHASE_GAINS",
    "DMOC_PRODUCERS",
    "FeedForward",
    "GainSearch",
    "GaitReference",
    "GaitReferenceError",
    "INTERPOLATIONS",
    "LQRDesign",
    "LQRWeights",
    "LQR_ORBITS",
    "PDGains",
    "PHASE_CLAMP",
    "PHASE_FADE",
    "PHASE_VARIABLES",
    "PhaseGains",
    "PhaseTracking",
    "ScalarPPoly",
    "TimePD",
    "TimeVaryingLQR",
    "actuated_rows",
    "check_interpolation",
    "check_torque_limit",
    "closed_loop_cycle",
    "controlled_symmetries_limit_cycle",
    "default_interpolation",
    "default_phase_gains",
    "gains_dict",
    "lqr_design",
    "make_controller",
    "max_margin_phase_slope",
    "quintic_spline",
    "reference_system",
    "saturate",
    "tune_gains",
    "with_actuation",
]

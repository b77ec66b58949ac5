r"""Gains of the tracking controllers (:class:`PDGains`, :class:`PhaseGains` and their
defaults) and the closed-loop limit cycle a choice of gains gives
(:func:`closed_loop_cycle`).

Gains are parameters (:class:`PDGains`, :class:`PhaseGains`; defaults
:data:`DEFAULT_PD_GAINS`, :data:`DEFAULT_PHASE_GAINS`, :data:`DEFAULT_LINEAR_PHASE_GAINS`
from documented grid scans);
:func:`tune_gains` picks them by a Nelder-Mead search that minimizes the spectral radius
of the closed-loop Poincare map. An optional ``torque_limit`` saturates the feedback
controllers (``|u_i| <= limit``; the Jacobian rows of saturated inputs are zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import JOINT_FROM_ABSOLUTE, Actuation
from ..hybrid import SimpleHybridSystem
from ..hybrid.limit_cycle import LimitCycle, newton_limit_cycle
from ..hybrid.poincare import LimitCycleError
from ..hybrid.system import Controller
from .reference import GaitReference

Array = NDArray[Any]


def actuated_rows(actuation: str) -> Array:
    """``S A`` (n_u, 2): the joint errors of the actuated joints from absolute-angle errors."""
    act = Actuation(actuation)
    if act is Actuation.FULL:
        return JOINT_FROM_ABSOLUTE.copy()
    if act is Actuation.UNDER:
        return JOINT_FROM_ABSOLUTE[1:].copy()
    return np.eye(2)


@dataclass(frozen=True)
class PDGains:
    """Joint PD gains of :class:`TimePD`, one per actuated joint (ankle, hip) or (hip,).

    Attributes
    ----------
    kp : (n_u,) N m/rad
    kd : (n_u,) N m s/rad
    """

    kp: tuple[float, ...]
    kd: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"kp_N_m_per_rad": list(self.kp), "kd_N_m_s_per_rad": list(self.kd)}


@dataclass(frozen=True)
class PhaseGains:
    """Gains of :class:`PhaseTracking`.

    Attributes
    ----------
    kp, kd : N m/rad, N m s/rad, hip PD on the output ``y = theta_ns - h(theta_s)``
    kv : N m s/rad, ankle feedback on the phase rate (full actuation only; ignored under)
    """

    kp: float
    kd: float
    kv: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "kp_N_m_per_rad": self.kp,
            "kd_N_m_s_per_rad": self.kd,
            "kv_N_m_s_per_rad": self.kv,
        }


#: Default gains, from a grid scan of the closed-loop spectral radius rho (max |Floquet
#: multiplier|) on the controlled-symmetries gait (fully actuated) and the passive gait
#: (hip only), then rounded. The ankle gain must beat the inverted-pendulum stiffness of
#: the stance leg, (3m + 2M) g l / 2 = 171.5 N m/rad: pd-time full with kp_ankle = 100,
#: 200, 400, 800 N m/rad (kp_hip = 120) gives rho = 1.12, 0.80, 0.22, 0.053.
DEFAULT_PD_GAINS: dict[str, PDGains] = {
    "full": PDGains(kp=(800.0, 120.0), kd=(120.0, 18.0)),
    "under": PDGains(kp=(240.0,), kd=(36.0,)),
    "generalized": PDGains(kp=(800.0, 120.0), kd=(120.0, 18.0)),
}
#: Default phase-controller gains per actuation (same scan; rho = 0.041 full, 0.31 under).
DEFAULT_PHASE_GAINS: dict[str, PhaseGains] = {
    "full": PhaseGains(kp=60.0, kd=18.0, kv=10.0),
    "under": PhaseGains(kp=120.0, kd=6.0),
}
#: Default phase-controller gains with the linear phase variable (a gait whose stance angle
#: is not monotone), from a scan on the interval-work optimum of the fully actuated gait
#: (``tests/data/optimal_full_interval_work.npz``; kp, kd, kv over {60, 120, 240}, {18,
#: 36}, {10, 60, 120, 200}): kv = 10 gives rho = 0.16 but falls from +0.05 rad of theta_s;
#: (60, 18, 60) gives rho = 0.043 and recovers from +-0.05 rad; (240, 36, 200) gives rho
#: = 8e-4 at a 20-step eta of 0.090 instead of 0.076.
DEFAULT_LINEAR_PHASE_GAINS: dict[str, PhaseGains] = {
    "full": PhaseGains(kp=60.0, kd=18.0, kv=60.0),
    "under": PhaseGains(kp=120.0, kd=6.0),
}


def default_phase_gains(reference: GaitReference) -> PhaseGains:
    """:data:`DEFAULT_PHASE_GAINS` (stance phase) or :data:`DEFAULT_LINEAR_PHASE_GAINS`
    (linear phase) for the reference's actuation."""
    table = (
        DEFAULT_LINEAR_PHASE_GAINS if reference.phase_variable == "linear" else DEFAULT_PHASE_GAINS
    )
    return table[reference.gait.actuation]


def closed_loop_cycle(
    system: SimpleHybridSystem,
    controller: Controller,
    guess: ArrayLike,
    *,
    tol: float = 1e-10,
    max_iterations: int = 20,
) -> LimitCycle | None:
    """The closed-loop fixed point by Newton from ``guess``, or ``None`` if there is none."""
    try:
        return newton_limit_cycle(
            system, controller, guess, tol=tol, max_iterations=max_iterations, t_max=5.0
        )
    except LimitCycleError:
        return None


def gains_dict(controller: Controller) -> dict[str, Any]:
    """The gains of a controller of this module as named fields (empty for feed-forward)."""
    g = getattr(controller, "gains", None)
    return dict(g) if isinstance(g, dict) else {}

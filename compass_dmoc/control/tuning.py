r"""Gain selection by search: :func:`tune_gains` minimizes the spectral radius of the
closed-loop Poincare map over the gains (Nelder-Mead on log-gains).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem
from .factory import make_controller
from .gains import DEFAULT_PD_GAINS, PDGains, PhaseGains, closed_loop_cycle, default_phase_gains
from .reference import GaitReference, reference_system

Array = NDArray[Any]


@dataclass
class GainSearch:
    """Result of :func:`tune_gains`.

    Attributes
    ----------
    gains : the best gains found (PDGains or PhaseGains)
    spectral_radius : max |Floquet multiplier| of the closed loop with them
    initial_spectral_radius : with the starting gains (inf if no fixed point)
    evaluations : number of closed-loop fixed-point solves
    history : list of (log-gain vector, spectral radius) evaluated
    """

    gains: Any
    spectral_radius: float
    initial_spectral_radius: float
    evaluations: int
    history: list[tuple[list[float], float]] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "gains": self.gains.to_dict(),
            "spectral_radius": self.spectral_radius,
            "initial_spectral_radius": self.initial_spectral_radius,
            "evaluations": self.evaluations,
            "method": "Nelder-Mead on log-gains minimizing max |Floquet multiplier|",
        }


def _gain_vector(gains: PDGains | PhaseGains, actuation: str) -> Array:
    if isinstance(gains, PDGains):
        return np.array([*gains.kp, *gains.kd], dtype=float)
    vals = [gains.kp, gains.kd] + ([gains.kv] if actuation == "full" else [])
    return np.array(vals, dtype=float)


def _gains_from_vector(template: PDGains | PhaseGains, v: Array) -> PDGains | PhaseGains:
    if isinstance(template, PDGains):
        n = len(template.kp)
        return PDGains(kp=tuple(float(a) for a in v[:n]), kd=tuple(float(a) for a in v[n:]))
    kv = float(v[2]) if v.size > 2 else template.kv
    return PhaseGains(kp=float(v[0]), kd=float(v[1]), kv=kv)


def tune_gains(
    gait: Gait,
    controller_name: str,
    initial: PDGains | PhaseGains | None = None,
    *,
    system: SimpleHybridSystem | None = None,
    max_evaluations: int = 40,
    gain_range: tuple[float, float] = (1.0, 1000.0),
    progress: Callable[[str], None] | None = None,
    interpolation: str | None = None,
    phase: str = "auto",
) -> GainSearch:
    r"""Pick tracking gains by minimizing the closed-loop spectral radius (documented search).

    The search variable is ``log k`` of every gain (``pd-time``: ``kp``, ``kd`` per actuated
    joint; ``phase``: ``kp``, ``kd`` and, fully actuated, ``kv``), clipped to
    ``gain_range``. The objective is ``rho(k) = max |lambda_i|`` of the closed-loop
    Poincare map at its fixed point (Newton from the gait's start state, exact Jacobian);
    a gain set without a fixed point scores ``10``. Nelder-Mead (SciPy) from ``initial``
    (the defaults) for at most ``max_evaluations`` fixed-point solves. The spectral radius
    is not smooth where two multipliers cross; Nelder-Mead does not need it to be.
    ``phase`` (:data:`PHASE_VARIABLES`) is the phase variable of the ``phase`` controller.
    """
    if controller_name not in ("pd-time", "phase"):
        raise ValueError(f"only 'pd-time' and 'phase' have gains, got {controller_name!r}")
    reference = GaitReference(gait, phase=phase)
    system = system or reference_system(gait)
    if initial is None:
        initial = (
            DEFAULT_PD_GAINS[gait.actuation]
            if controller_name == "pd-time"
            else default_phase_gains(reference)
        )
    lo, hi = math.log(gain_range[0]), math.log(gain_range[1])
    history: list[tuple[list[float], float]] = []

    def rho_of(logk: Array) -> float:
        k = np.exp(np.clip(logk, lo, hi))
        ctrl = make_controller(
            controller_name, reference, _gains_from_vector(initial, k), None, interpolation
        )
        cycle = closed_loop_cycle(system, ctrl, gait.start_state)
        r = 10.0 if cycle is None else float(np.max(np.abs(cycle.floquet_multipliers)))
        history.append(([float(a) for a in k], r))
        if progress is not None:
            progress(f"  gains {np.round(k, 2).tolist()}: rho = {r:.4f}")
        return r

    x0 = np.log(np.maximum(_gain_vector(initial, gait.actuation), gain_range[0]))
    rho0 = rho_of(x0)
    res = minimize(
        rho_of,
        x0,
        method="Nelder-Mead",
        options={"maxfev": max(1, max_evaluations - 1), "xatol": 1e-2, "fatol": 1e-4},
    )
    best = min(history, key=lambda item: item[1])
    gains = _gains_from_vector(initial, np.array(best[0]))
    del res
    return GainSearch(
        gains=gains,
        spectral_radius=best[1],
        initial_spectral_radius=rho0,
        evaluations=len(history),
        history=history,
    )

r"""Robustness of a closed loop to model error.

Robustness to model error (:func:`robustness`)
    The nominal controller (built on the nominal gait and model) drives a plant whose leg
    mass, hip mass or leg length is off by +-10%: does it still walk 20 steps from ``x*``,
    where does it settle (the perturbed closed-loop fixed point, by Newton), and at what
    cost of tracking.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..hybrid import SimpleHybridSystem, compass_gait_system
from ..hybrid.simulation import REFERENCE_RTOL, HybridFlow
from ..hybrid.system import Controller
from ..parallel import Job, run_jobs
from ..parameters import CompassParameters
from .cost_of_transport import SETTLED_TOL, TrackingCost, flow_cost, tracking_cost
from .floquet import FloquetResult, floquet_analysis, state_deviation

Array = NDArray[Any]

#: Model errors of :func:`robustness`: (parameter, relative change).
DEFAULT_MODEL_ERRORS: tuple[tuple[str, float], ...] = (
    ("mass_leg", -0.1),
    ("mass_leg", 0.1),
    ("mass_hip", -0.1),
    ("mass_hip", 0.1),
    ("leg_length", -0.1),
    ("leg_length", 0.1),
)


@dataclass
class RobustnessCase:
    """The nominal controller on a perturbed plant.

    Attributes
    ----------
    parameter : "mass_leg", "mass_hip" or "leg_length"
    change : relative change (e.g. -0.1)
    walks : completed all steps from the nominal fixed point
    cost : TrackingCost of those steps
    settled : FloquetResult of the perturbed closed loop (its fixed point and multipliers)
    shift : ``||x*_perturbed - x*||_inf`` [rad, rad/s] (NaN if no fixed point)
    settled_eta : eta of one step of the perturbed fixed point (NaN if none)
    """

    parameter: str
    change: float
    walks: bool
    cost: TrackingCost
    settled: FloquetResult
    shift: float
    settled_eta: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter,
            "relative_change": self.change,
            "walks": self.walks,
            "eta_20_steps": self.cost.eta,
            "cost": self.cost.to_dict(),
            "settled": self.settled.to_dict(),
            "fixed_point_shift": self.shift,
            "settled_eta": self.settled_eta,
        }


def perturbed_system(
    system: SimpleHybridSystem, parameter: str, change: float
) -> SimpleHybridSystem:
    """The same biped (model type, actuation) with ``parameter`` scaled by ``1 + change``."""
    params = system.params or CompassParameters()
    if parameter not in ("mass_leg", "mass_hip", "leg_length", "gravity"):
        raise ValueError(f"cannot perturb {parameter!r}; use mass_leg, mass_hip or leg_length")
    new = params.with_(**{parameter: getattr(params, parameter) * (1.0 + change)})
    model = type(system.model)(new) if system.model is not None else None
    return compass_gait_system(model=model, actuation=system.actuation)


def robustness(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    *,
    cases: Sequence[tuple[str, float]] = DEFAULT_MODEL_ERRORS,
    n_steps: int = 20,
    progress: Callable[[str], None] | None = None,
    rtol: float = REFERENCE_RTOL,
    executor: Executor | None = None,
) -> list[RobustnessCase]:
    """The nominal controller on each perturbed plant of ``cases`` (module docstring); the
    walks at the ODE tolerance ``rtol`` (the reference one by default; stopped once settled,
    see :data:`SETTLED_TOL`), the settled fixed point at the reference one. One
    job per case on ``executor`` (None: in this process)."""
    out = run_jobs(executor, robustness_jobs(system, controller, x_star, cases, n_steps, rtol))
    for case in out:
        say_case(progress, case)
    return out


def robustness_jobs(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    cases: Sequence[tuple[str, float]],
    n_steps: int,
    rtol: float,
) -> list[Job]:
    xs = np.asarray(x_star, dtype=float)
    return [
        (robustness_case, (system, controller, xs, parameter, change, n_steps, rtol))
        for parameter, change in cases
    ]


def robustness_case(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    parameter: str,
    change: float,
    n_steps: int = 20,
    rtol: float = REFERENCE_RTOL,
) -> RobustnessCase:
    """The nominal controller on the plant with ``parameter`` scaled by ``1 + change``:
    ``n_steps`` steps from ``x*`` and the perturbed closed loop's fixed point."""
    xs = np.asarray(x_star, dtype=float)
    plant = perturbed_system(system, parameter, change)
    cost = tracking_cost(plant, controller, xs, n_steps, rtol=rtol, settled_tol=SETTLED_TOL)
    walks = cost.status == "completed" and cost.steps == n_steps
    # Newton from where the walk settled (next to the perturbed fixed point) if it walked
    guess = cost.final_state if walks and cost.final_state is not None else xs
    settled = floquet_analysis(plant, controller, guess)
    shift = settled_eta = math.nan
    if settled.cycle is not None:
        shift = state_deviation(settled.fixed_point, xs)
        one = flow_cost(
            plant,
            controller,
            HybridFlow(intervals=[settled.cycle.interval], status="completed", message=""),
        )
        settled_eta = one.eta
    return RobustnessCase(parameter, change, walks, cost, settled, shift, settled_eta)


def say_case(progress: Callable[[str], None] | None, case: RobustnessCase) -> None:
    if progress is not None:
        progress(
            f"  {case.parameter} {case.change:+.0%}: walks={case.walks} eta={case.cost.eta:.5f} "
            f"rho={case.settled.spectral_radius:.4f}"
        )

r"""Push recovery: the largest horizontal hip impulse a closed loop recovers from.

Push recovery (:func:`push_response`, :func:`max_push`)
    A horizontal impulse ``P`` [N s] on the hip at ``push_fraction`` (0.5) of the
    fixed-point step, applied as the instantaneous velocity change of the model,

    .. math::

        \delta\dot\theta = M(\theta)^{-1} J_\mathrm{hip}(\theta)^T (P, 0)^T, \qquad
        J_\mathrm{hip} = \frac{\partial}{\partial\theta}
        l(-\sin\theta_s, \cos\theta_s) = \begin{pmatrix}-l\cos\theta_s & 0\\
        -l\sin\theta_s & 0\end{pmatrix},

    then the walk goes on; the largest forward (``P > 0``, toward +x) and backward
    impulse the walker recovers from are found by bisection.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..hybrid import SimpleHybridSystem
from ..hybrid.limit_cycle import LimitCycle
from ..hybrid.simulation import integrate_interval
from ..hybrid.system import Controller
from ..parallel import Job, run_jobs
from .basins import bisect_radius
from .floquet import DIVERGENCE_LIMIT, WALK_RTOL, ConvergenceRun, run_steps, state_deviation

Array = NDArray[Any]


class _ClockShift:
    """``controller(t + offset, x)``: resumes the step clock after an interruption."""

    def __init__(self, controller: Controller, offset: float) -> None:
        self.controller = controller
        self.offset = float(offset)
        self.name = controller.name
        self.actuation = controller.actuation
        breaks = getattr(controller, "breakpoints", None)
        # the jumps of a piecewise-constant replay, on the shifted clock
        self.breakpoints = None if breaks is None else np.asarray(breaks) - self.offset

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return self.controller(t + self.offset, x)

    def jacobian(self, t: float, x: ArrayLike) -> Array | None:
        return self.controller.jacobian(t + self.offset, x)


def hip_impulse_velocity_change(
    system: SimpleHybridSystem, q: ArrayLike, impulse: ArrayLike
) -> Array:
    r"""``delta dtheta = M^{-1} J_hip^T P`` (2,) rad/s for an impulse ``P`` (2,) N s at the hip.

    ``P`` in world axes (x forward, z up); ``J_hip`` as in the module docstring.
    """
    if system.params is None:
        raise ValueError("a hip push needs a compass system (system.params gives the leg length)")
    q = np.asarray(q, dtype=float).reshape(2)
    p = np.asarray(impulse, dtype=float).reshape(2)
    length = system.params.leg_length
    jac = np.array([[-length * math.cos(q[0]), 0.0], [-length * math.sin(q[0]), 0.0]])
    mass = np.asarray(system.model.mass_matrix(q), dtype=float)
    return np.asarray(np.linalg.solve(mass, jac.T @ p))


def push_response(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    impulse: float,
    *,
    push_fraction: float = 0.5,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    linearization: ArrayLike | None = None,
) -> ConvergenceRun:
    """Walk on after a horizontal hip impulse ``impulse`` [N s] at ``push_fraction`` of the
    fixed-point step (module docstring). ``deviations[0]`` is the size of the velocity
    jump [rad/s]; the run counts the pushed step. ``rtol``: ODE tolerance of the walk;
    ``linearization``: ``DP_z`` at ``x*`` for the early verdicts of :func:`run_steps`."""
    x_star = cycle.post_impact
    t_push = push_fraction * cycle.step_time
    atol = 0.1 * rtol
    first, status, message = integrate_interval(
        system, controller, x_star, 0.0, t_push, rtol=rtol, atol=atol, dense_output=False
    )
    if status != "no_impact":
        return ConvergenceRun(False, status, 0, np.zeros(1), f"before the push: {message}")
    x = first.x[-1].copy()
    dv = hip_impulse_velocity_change(system, x[:2], (impulse, 0.0))
    x[2:] += dv
    second, status, message = integrate_interval(
        system, _ClockShift(controller, t_push), x, 0.0, 5.0, rtol=rtol, atol=atol,
        dense_output=False,
    )  # fmt: skip
    dev0 = float(np.max(np.abs(dv)))
    if status != "impact" or second.pre_impact is None:
        return ConvergenceRun(False, status, 0, np.array([dev0]), message)
    x1 = np.asarray(system.reset(second.pre_impact), dtype=float)
    if not state_deviation(x1, x_star) < DIVERGENCE_LIMIT:
        return ConvergenceRun(False, "diverged", 1, np.array([dev0]), "after the pushed step")
    rest = run_steps(
        system, controller, x1, x_star, n_steps=n_steps - 1, rtol=rtol,
        linearization=linearization,
    )  # fmt: skip
    return ConvergenceRun(
        rest.converged,
        rest.status,
        rest.steps + 1,
        np.concatenate([[dev0], rest.deviations]),
        rest.message,
    )


@dataclass
class PushRecovery:
    """Largest recoverable hip impulses.

    Attributes
    ----------
    forward, backward : N s, largest recovered impulse toward +x / -x (as magnitudes)
    forward_at_limit, backward_at_limit : recovered even at ``p_max``
    forward_failure, backward_failure : status of the first failing push
    push_fraction : when the push is applied, as a fraction of the step time
    """

    forward: float
    backward: float
    forward_at_limit: bool
    backward_at_limit: bool
    forward_failure: str
    backward_failure: str
    push_fraction: float

    @property
    def max_push(self) -> float:
        """``min(forward, backward)`` [N s]: the push the walker survives either way."""
        return min(self.forward, self.backward)

    def to_dict(self) -> dict[str, Any]:
        return {
            "forward_N_s": self.forward,
            "backward_N_s": self.backward,
            "forward_at_limit": self.forward_at_limit,
            "backward_at_limit": self.backward_at_limit,
            "forward_failure": self.forward_failure,
            "backward_failure": self.backward_failure,
            "push_fraction": self.push_fraction,
        }


def max_push(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    *,
    p_max: float = 60.0,
    iterations: int = 8,
    push_fraction: float = 0.5,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    executor: Executor | None = None,
    linearization: ArrayLike | None = None,
) -> PushRecovery:
    """Bisection for the largest forward and backward hip impulse [N s] still recovered
    (one job per direction on ``executor``; None: in this process; ``linearization``:
    ``DP_z`` at ``x*`` for the early verdicts of :func:`run_steps`)."""
    jobs = push_jobs(
        system, controller, cycle, p_max, iterations, push_fraction, n_steps, rtol, linearization
    )
    return push_recovery(run_jobs(executor, jobs), push_fraction)


def push_jobs(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    p_max: float,
    iterations: int,
    push_fraction: float,
    n_steps: int,
    rtol: float,
    linearization: ArrayLike | None = None,
) -> list[Job]:
    """The forward and the backward :func:`push_bisection` jobs."""
    return [
        (push_bisection, (system, controller, cycle, sign, p_max, iterations, push_fraction,
                          n_steps, rtol, linearization))
        for sign in (1.0, -1.0)
    ]  # fmt: skip


def push_bisection(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    sign: float,
    p_max: float = 60.0,
    iterations: int = 8,
    push_fraction: float = 0.5,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    linearization: ArrayLike | None = None,
) -> tuple[float, float, bool, str]:
    """Bisection on the impulse ``sign * p``, ``0 <= p <= p_max`` [N s]: ``(largest
    recovered p, smallest failing p, recovered at p_max, status of the failure)``."""

    def converges(p: float) -> tuple[bool, str]:
        run = push_response(
            system,
            controller,
            cycle,
            sign * p,
            push_fraction=push_fraction,
            n_steps=n_steps,
            rtol=rtol,
            linearization=linearization,
        )
        return run.converged, run.status

    return bisect_radius(converges, p_max, iterations)


def push_recovery(
    results: Sequence[tuple[float, float, bool, str]], push_fraction: float
) -> PushRecovery:
    (f, _, fl, fs), (b, _, bl, bs) = results
    return PushRecovery(f, b, fl, bl, fs, bs, push_fraction)


def push_recovery_runs(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    impulses: Sequence[float],
    *,
    n_steps: int = 25,
    executor: Executor | None = None,
) -> dict[float, ConvergenceRun]:
    """:func:`push_response` for each impulse [N s] (for the push-recovery figure), one job
    per impulse on ``executor`` (None: in this process)."""
    jobs: list[Job] = [
        (_push_run, (system, controller, cycle, float(p), n_steps)) for p in impulses
    ]
    runs = run_jobs(executor, jobs)
    return {float(p): run for p, run in zip(impulses, runs, strict=True)}


def _push_run(
    system: SimpleHybridSystem,
    controller: Controller,
    cycle: LimitCycle,
    impulse: float,
    n_steps: int,
) -> ConvergenceRun:
    return push_response(system, controller, cycle, impulse, n_steps=n_steps)

r"""Stability, robustness and cost of tracking of a gait under a controller.

The paper leaves open (section VI) whether its optimal gaits are stable and what tracking
them costs. For any closed loop ``(system, controller)`` (a reference gait replayed or
tracked by :mod:`compass_dmoc.tracking`, or any :class:`~compass_dmoc.hybrid.system.Controller`)
this module measures:

Floquet multipliers (:func:`floquet_analysis`)
    The fixed point ``x*`` of the Poincare map on the post-impact section, by Newton
    (:func:`compass_dmoc.hybrid.limit_cycle.newton_limit_cycle`, exact Jacobian from the
    variational equations and the saltation matrix), and the eigenvalues of its
    linearization. ``rho = max |lambda|``; the gait is exponentially stable iff
    ``rho < 1``. :func:`finite_difference_poincare_jacobian` is an independent check.

Basin slices (:func:`basin_radii`)
    Along each direction ``e`` of the section coordinates ``z = (theta_s, dtheta_s,
    dtheta_ns)`` (both signs), the largest ``r`` such that the walker started at the
    post-impact state ``chart(z* + r e)`` converges back to ``x*``; bisection on ``r``
    over simulated steps (the basin is assumed star-shaped along ``e``: the answer is the
    first failure found by bisection, a lower estimate where it is not). A perturbation
    of ``theta_s`` on the section moves ``theta_ns = -2 slope - theta_s`` with it (the
    inter-leg angle changes).

Convergence (:func:`run_steps`)
    Up to ``n_steps`` steps; *converged* when the post-impact deviation
    ``||x_k - x*||_inf`` (rad, rad/s) falls below ``tol`` (1e-6), or when all steps were
    walked and the deviation shrank geometrically over the last five steps
    (``(dev_K / dev_{K-5})^{1/5} < 0.95`` and ``dev_K < dev_0 / 10``; a walk settling on
    another cycle has a ratio tending to 1). A fall, a missing impact or a deviation
    above ``1`` is a failure. Given the fixed point's Poincare Jacobian ``DP_z`` (as
    :func:`analyze` does), a walk stops early once it is in the linear regime of the
    cycle (its last step within 5 % of what ``DP_z`` predicted, deviation <= 1e-2) and
    the remaining steps predicted by ``DP_z`` pass either test with a margin (below
    ``tol / 4``, or a ratio below 0.90 and ``dev_K < dev_0 / 20``); otherwise it walks
    on. Only a success is predicted, never a failure.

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

Robustness to model error (:func:`robustness`)
    The nominal controller (built on the nominal gait and model) drives a plant whose leg
    mass, hip mass or leg length is off by +-10%: does it still walk 20 steps from ``x*``,
    where does it settle (the perturbed closed-loop fixed point, by Newton), and at what
    cost of tracking.

Cost of tracking (:func:`tracking_cost`)
    ``eta = (1/(W d)) int |dtheta^T B u| dt`` over ``n_steps`` simulated steps, ``W`` the
    plant's weight and ``d`` the distance actually walked (the sum of the step lengths at
    the heel strikes). ``int |p| dt`` is its own quadrature of the simulated flow
    (:func:`absolute_work`): on every solver step of the dense output the power ``p`` is
    split at its sign changes (``brentq``) and each piece is integrated by 6-point
    Gauss-Legendre; its signed counterpart reproduces the simulation's ``work``
    quadrature (tested).

Stability-aware optimization (:func:`stability_aware_gait`, :func:`stability_tradeoff`)
    Beyond the paper: minimize ``eta`` subject to ``rho <= rho_max`` on the open-loop
    (time-indexed feed-forward) Poincare map, by shooting over a coarse torque profile
    (every iterate is an exact limit cycle of the continuous hybrid system); sweeping
    ``rho_max`` gives the eta-vs-stability curve. :func:`stability_aware_optimum` runs it
    from any gait and records the starting point (``compass-dmoc gait --max-spectral-radius
    RHO`` from the optimizer's gait; :func:`optimize_stable_gait` is the library form).
    :func:`stability_tradeoff` scores any family of gaits (e.g. optimal gaits for a sweep
    of a bound) by ``(eta, rho)`` and :func:`pareto_front` /
    :func:`stability_constrained_choice` select from it.

Accuracy and cost: the Floquet analysis and the cost of tracking integrate at the
reference tolerance (rtol 1e-11), the basin and push walks at :data:`WALK_RTOL` (1e-8),
about half the ODE steps; a cost-of-tracking walk that has settled on its cycle
(:data:`SETTLED_TOL`) counts its remaining steps as copies of the last one.
:func:`analyze` runs the walks as independent jobs (one per basin direction, push
direction and model error) on a ``concurrent.futures`` executor, a process pool by
default (:mod:`compass_dmoc.parallel`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .conventions import state_to_dict
from .cost_of_transport import gait_cost_of_transport
from .gait_file import Gait
from .hybrid import SimpleHybridSystem, compass_gait_system, step_length
from .hybrid.limit_cycle import LimitCycle, newton_limit_cycle
from .hybrid.poincare import LimitCycleError, poincare_map
from .hybrid.simulation import (
    REFERENCE_RTOL,
    FlowInterval,
    HybridFlow,
    integrate_interval,
    simulate_hybrid,
)
from .hybrid.system import Controller
from .parallel import (
    InlineExecutor,
    Job,
    default_executor,
    job_result,
    run_jobs,
    submit_jobs,
)
from .parameters import CompassParameters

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
#: Largest per-step shrink factor of the deviation (over the last five steps) that counts
#: as geometric convergence when the tolerance was not reached within the steps.
GEOMETRIC_RATIO: float = 0.95
#: Largest post-impact deviation [rad, rad/s] still counted as "on the way back".
DIVERGENCE_LIMIT: float = 1.0
#: Relative ODE tolerance of the basin and push walks (``atol = rtol / 10``). Such a walk
#: asks whether the deviation from ``x*`` falls below ``tol`` (1e-6): at 1e-8 the
#: post-impact state of a step is off the 1e-11 reference by <= 6e-9 on the shipped gaits
#: under every controller (measured), 150x below ``tol``, at about half the ODE steps. The
#: Floquet analysis and the cost of tracking keep 1e-11: ``int |p| dt`` is integrated on
#: the solver's steps, and on the longer steps of 1e-8 eta moved by up to 1e-5 (measured).
WALK_RTOL: float = 1e-8
#: A walk of the cost of tracking whose consecutive post-impact states agree to this [rad,
#: rad/s] is on its limit cycle: :func:`analyze` and :func:`robustness` count its remaining
#: steps as copies of the last one (not simulated; eta then moves by < 1e-6 relative,
#: measured on the shipped gaits).
SETTLED_TOL: float = 1e-7

#: Early verdict of a walk from the Floquet linearization (:func:`run_steps` with
#: ``linearization``): trusted once the walk's last step landed within this fraction of its
#: deviation from where the linearized map ``z_k - z* = DP_z (z_{k-1} - z*)`` put it...
LINEAR_REGIME_ERROR: float = 0.05
#: ... and that deviation [rad, rad/s] is at most this.
LINEAR_REGIME_DEVIATION: float = 1e-2
#: Margins of the predicted verdict: the predicted deviation falls below ``tol`` divided by
#: this, or the predicted geometric shrink factor stays below ``GEOMETRIC_RATIO`` minus
#: :data:`LINEAR_RATIO_MARGIN` (and the last deviation below half the ``dev_0 / 10`` of the
#: geometric test).
LINEAR_VERDICT_MARGIN: float = 4.0
LINEAR_RATIO_MARGIN: float = 0.05

#: Newton tolerance of :func:`floquet_analysis` [rad, rad/s]: the Poincare map at the
#: reference ODE tolerance carries ~1e-10 of integration error (measured, phase-tracking
#: loop of the optimal gait), so Newton stops at 1e-9; the walks judge convergence at 1e-6.
FLOQUET_TOL: float = 1e-9

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)


# ============================================================================================
# Floquet multipliers
# ============================================================================================
@dataclass
class FloquetResult:
    """Fixed point of the closed-loop Poincare map and its multipliers.

    Attributes
    ----------
    status : "ok" or "no_fixed_point"
    message : str
    cycle : LimitCycle or None
    multipliers : (3,) complex (empty if no fixed point), decreasing modulus
    spectral_radius : max |multiplier| (inf if no fixed point)
    stable : bool
    fixed_point : (4,) post-impact state x* (Newton's best iterate if it failed)
    """

    status: str
    message: str
    cycle: LimitCycle | None = field(repr=False)
    multipliers: NDArray[np.complex128]
    spectral_radius: float
    stable: bool
    fixed_point: Array

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": self.status,
            "message": self.message,
            "floquet_multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers],
            "floquet_moduli": [float(abs(z)) for z in self.multipliers],
            "spectral_radius": float(self.spectral_radius),
            "stable": bool(self.stable),
            "fixed_point": state_to_dict(self.fixed_point),
        }
        if self.cycle is not None:
            out["step_time_s"] = float(self.cycle.step_time)
            out["step_length_m"] = float(self.cycle.step_length)
            out["newton_iterations"] = int(self.cycle.newton_iterations)
        return out


def floquet_analysis(
    system: SimpleHybridSystem,
    controller: Controller,
    guess: ArrayLike,
    *,
    tol: float = FLOQUET_TOL,
    max_iterations: int = 25,
) -> FloquetResult:
    """Newton fixed point of the Poincare map from ``guess`` (a post-impact state) and its
    Floquet multipliers. Never raises for a missing fixed point: ``status`` says so.

    The variational equations ride on the state's steps (``jacobian_error_control=False``
    of :func:`compass_dmoc.hybrid.limit_cycle.newton_limit_cycle`): on the shipped gaits the moduli
    agree with the fully error-controlled ones to 2e-7 (measured) at up to 5x fewer steps;
    ``tol`` (:data:`FLOQUET_TOL`) sits above the map's integration error."""
    x0 = np.asarray(guess, dtype=float).reshape(4)
    try:
        lc = newton_limit_cycle(
            system,
            controller,
            x0,
            tol=tol,
            max_iterations=max_iterations,
            t_max=5.0,
            jacobian_error_control=False,
        )
    except LimitCycleError as exc:
        best = exc.best_guess if exc.best_guess is not None else x0
        return FloquetResult(
            "no_fixed_point", str(exc), None, np.zeros(0, complex), math.inf, False, best
        )
    mult = lc.floquet_multipliers
    rho = float(np.max(np.abs(mult)))
    return FloquetResult(
        "ok",
        f"fixed point in {lc.newton_iterations} Newton iteration(s), residual {lc.residual:.2g}",
        lc,
        mult,
        rho,
        rho < 1.0,
        lc.post_impact.copy(),
    )


def finite_difference_poincare_jacobian(
    system: SimpleHybridSystem,
    controller: Controller,
    x: ArrayLike,
    step: float = 1e-5,
) -> Array:
    """``DP_z`` (3, 3) in the section coordinates by central differences of simulated steps.

    ``step`` [rad, rad/s]: the simulated map carries ~1e-10 of integration noise in stiff
    closed loops (high gains), so the difference quotient's noise is ~1e-10 / step.

    An independent check of the exact (variational + saltation) Jacobian of
    :func:`compass_dmoc.hybrid.poincare.poincare_map`.
    """
    section = system.section
    assert section is not None
    z = section.coordinates(x)
    out = np.empty((z.size, z.size))
    for j in range(z.size):
        e = np.zeros(z.size)
        e[j] = step
        plus = poincare_map(system, controller, section.chart(z + e), jacobian=False).x_next
        minus = poincare_map(system, controller, section.chart(z - e), jacobian=False).x_next
        out[:, j] = (section.coordinates(plus) - section.coordinates(minus)) / (2 * step)
    return out


# ============================================================================================
# Walking on from a perturbed state
# ============================================================================================
@dataclass
class ConvergenceRun:
    """Steps walked from a perturbed state.

    Attributes
    ----------
    converged : bool (module docstring)
    status : "converged", "geometric", "not_converging", "diverged", "fell", ...
    steps : number of impacts
    deviations : (steps + 1,) ``||x_k - x*||_inf`` of the post-impact states [rad, rad/s]
    message : str
    """

    converged: bool
    status: str
    steps: int
    deviations: Array
    message: str


def _deviation(x: Array, x_star: Array) -> float:
    return float(np.max(np.abs(np.asarray(x) - x_star)))


def run_steps(
    system: SimpleHybridSystem,
    controller: Controller,
    x0: ArrayLike,
    x_star: ArrayLike,
    *,
    n_steps: int = 25,
    tol: float = 1e-6,
    first_deviation: float | None = None,
    rtol: float = WALK_RTOL,
    linearization: ArrayLike | None = None,
) -> ConvergenceRun:
    """Walk up to ``n_steps`` steps from the post-impact state ``x0`` and judge convergence
    to ``x*`` (module docstring). ``first_deviation`` overrides ``dev_0`` (for a push, whose
    perturbation happens inside the first step). ``rtol``: ODE tolerance (``atol = rtol /
    10``), :data:`WALK_RTOL` by default. ``linearization``: ``DP_z`` (3, 3) at ``x*`` in
    the section coordinates (:attr:`~compass_dmoc.hybrid.limit_cycle.LimitCycle.poincare_jacobian`):
    a walk that it shows converging stops early (module docstring); None: every step is
    walked."""
    xs = np.asarray(x_star, dtype=float)
    x = np.asarray(x0, dtype=float)
    devs = [first_deviation if first_deviation is not None else _deviation(x, xs)]
    x_prev: Array | None = None
    jz = None if linearization is None else np.asarray(linearization, dtype=float)
    for k in range(n_steps):
        if devs[-1] < tol:
            return ConvergenceRun(True, "converged", k, np.array(devs), f"within {tol:g}")
        if jz is not None and x_prev is not None:
            verdict = _linear_verdict(system, jz, x_prev, x, xs, devs, n_steps, tol)
            if verdict is not None:
                return ConvergenceRun(
                    True, verdict, k, np.array(devs),
                    f"{verdict}, predicted by the linearized Poincare map after {k} steps",
                )  # fmt: skip
        x_prev = x
        flow = simulate_hybrid(
            system, controller, x, n_steps=1, t_max=5.0, rtol=rtol, atol=0.1 * rtol,
            dense_output=False,
        )  # fmt: skip
        if not flow.success:
            return ConvergenceRun(False, flow.status, k, np.array(devs), flow.message)
        x = flow.final_state
        devs.append(_deviation(x, xs))
        if not devs[-1] < DIVERGENCE_LIMIT:
            return ConvergenceRun(
                False, "diverged", k + 1, np.array(devs), f"deviation {devs[-1]:.3g}"
            )
    d = np.array(devs)
    if d[-1] < tol:
        return ConvergenceRun(True, "converged", n_steps, d, f"within {tol:g}")
    ratio = (d[-1] / d[-6]) ** 0.2 if d.size >= 6 and d[-6] > 0 else math.inf
    # a walk settling on another cycle at distance D has dev_k = D + c lambda^k, ratio -> 1
    if ratio < GEOMETRIC_RATIO and d[-1] < 0.1 * d[0]:
        return ConvergenceRun(
            True, "geometric", n_steps, d, f"deviation shrinking by {ratio:.3f} per step"
        )
    return ConvergenceRun(
        False, "not_converging", n_steps, d, f"deviation {d[-1]:.3g} after {n_steps} steps"
    )


def _linear_verdict(
    system: SimpleHybridSystem,
    jz: Array,
    x_prev: Array,
    x: Array,
    x_star: Array,
    devs: Sequence[float],
    n_steps: int,
    tol: float,
) -> str | None:
    """``"converged"`` or ``"geometric"`` if the rest of the walk, predicted by the linearized
    map ``e_{j+1} = DP_z e_j`` (``e = z - z*``, deviations ``||T e||_inf``, ``T`` the
    chart's Jacobian), passes that test of :func:`run_steps` with the margins of the
    module docstring and the last step agreed with the prediction; None otherwise."""
    section = system.section
    assert section is not None
    zs = section.coordinates(x_star)
    tmat = section.chart_jacobian()
    dev = devs[-1]
    e = section.coordinates(x) - zs
    one_step = jz @ (section.coordinates(x_prev) - zs)
    if not (
        dev <= LINEAR_REGIME_DEVIATION
        and float(np.max(np.abs(tmat @ (one_step - e)))) <= LINEAR_REGIME_ERROR * dev
    ):
        return None
    predicted = list(devs)
    while len(predicted) <= n_steps:
        e = jz @ e
        predicted.append(float(np.max(np.abs(tmat @ e))))
        if predicted[-1] < tol / LINEAR_VERDICT_MARGIN:
            return "converged"
    d = np.array(predicted)
    if d.size < 6 or not d[-6] > 0.0:
        return None
    ratio = (d[-1] / d[-6]) ** 0.2
    if ratio < GEOMETRIC_RATIO - LINEAR_RATIO_MARGIN and d[-1] < 0.05 * d[0]:
        return "geometric"
    return None


# ============================================================================================
# Basin slices
# ============================================================================================
@dataclass
class BasinSlice:
    """Largest converging perturbation along one direction of the section.

    Attributes
    ----------
    coordinate : name of the section coordinate perturbed
    sign : +1 or -1
    radius : largest converging perturbation found [rad or rad/s]
    unit : "rad" or "rad/s"
    at_limit : True if the walker still converged at ``r_max`` (radius is a lower bound)
    first_failure : smallest failing perturbation found (inf if none)
    failure_status : status of the run at ``first_failure``
    """

    coordinate: str
    sign: int
    radius: float
    unit: str
    at_limit: bool
    first_failure: float
    failure_status: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "coordinate": self.coordinate,
            "sign": self.sign,
            "radius": self.radius,
            "unit": self.unit,
            "at_limit": self.at_limit,
            "first_failure": self.first_failure if math.isfinite(self.first_failure) else None,
            "failure_status": self.failure_status,
        }


def _bisect(
    converges: Callable[[float], tuple[bool, str]], r_max: float, iterations: int
) -> tuple[float, float, bool, str]:
    """``(largest converging r, smallest failing r, converged at r_max, failure status)``."""
    ok, status = converges(r_max)
    if ok:
        return r_max, math.inf, True, ""
    lo, hi, fail_status = 0.0, r_max, status
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok, status = converges(mid)
        if ok:
            lo = mid
        else:
            hi, fail_status = mid, status
    return lo, hi, False, fail_status


def basin_radii(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    *,
    coordinates: Sequence[str] | None = None,
    r_max: float | dict[str, float] | None = None,
    iterations: int = 8,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    executor: Executor | None = None,
    linearization: ArrayLike | None = None,
) -> list[BasinSlice]:
    """Basin slices along ``coordinates`` (default all three section coordinates), both signs.

    ``r_max`` [rad or rad/s]: the largest perturbation tried (default 0.6 rad for
    ``theta_s``, 4 rad/s for the rates); bisection with ``iterations`` halvings gives the
    radius to ``r_max / 2^iterations``. ``rtol``: ODE tolerance of the walks;
    ``linearization``: ``DP_z`` at ``x*`` for the early verdicts of :func:`run_steps`. Each
    slice is one job on ``executor`` (:mod:`compass_dmoc.parallel`; None: in this process).
    """
    jobs = _basin_jobs(
        system, controller, x_star, coordinates, r_max, iterations, n_steps, rtol, linearization
    )
    return list(run_jobs(executor, jobs))


def _basin_jobs(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    coordinates: Sequence[str] | None,
    r_max: float | dict[str, float] | None,
    iterations: int,
    n_steps: int,
    rtol: float,
    linearization: ArrayLike | None = None,
) -> list[Job]:
    """One :func:`basin_slice` job per coordinate and sign (the order of the slices)."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    names = section.coordinate_names
    chosen = tuple(coordinates) if coordinates is not None else names
    defaults = {n: (0.6 if not n.startswith("d") else 4.0) for n in names}
    if isinstance(r_max, dict):
        defaults.update(r_max)
    elif r_max is not None:
        defaults = {n: float(r_max) for n in names}
    jobs: list[Job] = []
    for name in chosen:
        if name not in names:
            raise ValueError(f"unknown section coordinate {name!r}; valid: {names}")
        for sign in (1, -1):
            args = (system, controller, xs, name, sign, defaults[name], iterations, n_steps, rtol,
                    linearization)  # fmt: skip
            jobs.append((basin_slice, args))
    return jobs


def basin_slice(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    coordinate: str,
    sign: int,
    r_max: float,
    iterations: int = 8,
    n_steps: int = 25,
    rtol: float = WALK_RTOL,
    linearization: ArrayLike | None = None,
) -> BasinSlice:
    """The basin slice along ``sign`` times the section coordinate ``coordinate``
    (bisection on ``[0, r_max]``, see :func:`basin_radii`)."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    zs = section.coordinates(xs)
    j = section.coordinate_names.index(coordinate)

    def converges(r: float) -> tuple[bool, str]:
        z = zs.copy()
        z[j] += sign * r
        run = run_steps(
            system, controller, section.chart(z), xs, n_steps=n_steps, rtol=rtol,
            linearization=linearization,
        )  # fmt: skip
        return run.converged, run.status

    radius, fail, at_limit, status = _bisect(converges, r_max, iterations)
    unit = "rad/s" if coordinate.startswith("d") else "rad"
    return BasinSlice(coordinate, sign, radius, unit, at_limit, fail, status)


# ============================================================================================
# Push recovery
# ============================================================================================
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
    if not _deviation(x1, x_star) < DIVERGENCE_LIMIT:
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
    jobs = _push_jobs(
        system, controller, cycle, p_max, iterations, push_fraction, n_steps, rtol, linearization
    )
    return _push_recovery(run_jobs(executor, jobs), push_fraction)


def _push_jobs(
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

    return _bisect(converges, p_max, iterations)


def _push_recovery(
    results: Sequence[tuple[float, float, bool, str]], push_fraction: float
) -> PushRecovery:
    (f, _, fl, fs), (b, _, bl, bs) = results
    return PushRecovery(f, b, fl, bl, fs, bs, push_fraction)


# ============================================================================================
# Cost of tracking
# ============================================================================================
def _actuator_power(
    system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, t: Array
) -> Array:
    """Power of each input ``(B^T dtheta)_i u_i`` [W], (len(t), n_u); the row sums are
    ``dtheta^T B u``."""
    x = iv.state(t)
    b = np.asarray(system.input_map, dtype=float)
    u = np.array(
        [np.asarray(controller(tk - iv.t0, xk), dtype=float) for tk, xk in zip(t, x, strict=True)]
    )
    return np.asarray((x[:, 2:] @ b) * u.reshape(t.size, -1))


def _power(system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, t: Array) -> Array:
    return np.asarray(np.sum(_actuator_power(system, controller, iv, t), axis=1))


def absolute_work(
    system: SimpleHybridSystem,
    controller: Controller,
    interval: FlowInterval,
    per_actuator: bool = False,
) -> tuple[float, float]:
    r"""``(int |p| dt, int p dt)`` [J] over a simulated interval, ``p = dtheta^T B u``.

    On every solver step ``[t_i, t_{i+1}]`` of the dense output, ``p`` is sampled at the
    ends and the 6 Gauss points; a sign change between consecutive samples is located by
    ``brentq`` and the step split there; each piece is integrated by 6-point
    Gauss-Legendre (exact for the smooth power up to the dense-output accuracy).

    ``per_actuator=True`` gives ``sum_i int |p_i| dt`` instead, ``p_i = (B^T dtheta)_i u_i``
    the power of input ``i`` (each actuator pays for its own braking; no actuator's
    negative work powers another), with the same sign-change splitting per input.
    """
    if not per_actuator:
        return _absolute_integral(lambda t: _power(system, controller, interval, t), interval.t)
    n_u = int(np.asarray(system.input_map).shape[1])
    parts = [_absolute_integral(_one_input_power(system, controller, interval, i), interval.t)
             for i in range(n_u)]  # fmt: skip
    return float(sum(a for a, _ in parts)), float(sum(n for _, n in parts))


def _one_input_power(
    system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, i: int
) -> Callable[[Array], Array]:
    def power(t: Array) -> Array:
        return np.asarray(_actuator_power(system, controller, iv, t)[:, i])

    return power


def _absolute_integral(power: Callable[[Array], Array], ts: Array) -> tuple[float, float]:
    """``(int |p| dt, int p dt)`` of a smooth ``p(t)`` over the solver steps ``ts``."""
    abs_w = net_w = 0.0
    for a, b in zip(ts[:-1], ts[1:], strict=True):
        if b <= a:
            continue
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        nodes = np.concatenate([[a], mid + half * _GAUSS_X, [b]])
        pw = power(nodes)
        cuts = [a]
        for i in range(nodes.size - 1):
            if pw[i] * pw[i + 1] < 0.0:
                cuts.append(
                    brentq(
                        lambda s: float(power(np.array([s]))[0]),
                        nodes[i],
                        nodes[i + 1],
                        xtol=1e-14,
                    )
                )
        cuts.append(b)
        if len(cuts) == 2:
            val = half * float(_GAUSS_W @ pw[1:-1])
            abs_w += abs(val)
            net_w += val
            continue
        for c0, c1 in zip(cuts[:-1], cuts[1:], strict=True):
            m, h = 0.5 * (c0 + c1), 0.5 * (c1 - c0)
            val = h * float(_GAUSS_W @ power(m + h * _GAUSS_X))
            abs_w += abs(val)
            net_w += val
    return abs_w, net_w


@dataclass
class TrackingCost:
    """Cost of transport of a simulated walk.

    Attributes
    ----------
    status : the simulation's status ("completed", "fell", ...)
    steps : impacts walked
    eta : ``sum |work| / (W d)`` (NaN if no step was completed)
    absolute_work : J, ``int |p| dt`` over the completed steps
    net_work : J, ``int p dt``
    distance : m, sum of the step lengths at the heel strikes
    weight : N, the plant's weight ``W``
    step_absolute_work, step_net_work : (steps,) J per step
    step_lengths, step_times : (steps,) m, s
    impact_losses : (steps,) J
    simulated_steps : steps actually simulated; the others repeat the last one (a walk
        settled on its limit cycle, see :func:`tracking_cost`)
    final_state : (4,) post-impact state after the last simulated step (None if none)
    """

    status: str
    steps: int
    eta: float
    absolute_work: float
    net_work: float
    distance: float
    weight: float
    step_absolute_work: Array
    step_net_work: Array
    step_lengths: Array
    step_times: Array
    impact_losses: Array
    simulated_steps: int = -1
    final_state: Array | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.simulated_steps < 0:
            self.simulated_steps = self.steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "steps": self.steps,
            "eta": self.eta,
            "absolute_work_J": self.absolute_work,
            "net_work_J": self.net_work,
            "distance_m": self.distance,
            "weight_N": self.weight,
            "mean_step_length_m": float(np.mean(self.step_lengths)) if self.steps else None,
            "mean_step_time_s": float(np.mean(self.step_times)) if self.steps else None,
            "simulated_steps": self.simulated_steps,
        }


def flow_cost(
    system: SimpleHybridSystem, controller: Controller, flow: HybridFlow, repeat_last: int = 0
) -> TrackingCost:
    """:class:`TrackingCost` of the completed steps of a simulated ``flow``, and of
    ``repeat_last`` more steps equal to its last one (a flow settled on its cycle)."""
    params = system.params or CompassParameters()
    done = [iv for iv in flow.intervals if iv.pre_impact is not None]
    aw, nw, lengths, times, losses = [], [], [], [], []
    for iv in done:
        a, n = absolute_work(system, controller, iv)
        aw.append(a)
        nw.append(n)
        assert iv.pre_impact is not None
        lengths.append(step_length(params, iv.pre_impact))
        times.append(iv.duration)
        losses.append(float(iv.impact_energy_loss or 0.0))
    simulated = len(done)
    if done and repeat_last > 0:
        for values in (aw, nw, lengths, times, losses):
            values.extend([values[-1]] * repeat_last)
    dist = float(np.sum(lengths))
    w = params.weight
    eta = float(np.sum(aw) / (w * dist)) if done and dist > 0 else math.nan
    return TrackingCost(
        status=flow.status,
        steps=len(aw),
        eta=eta,
        absolute_work=float(np.sum(aw)),
        net_work=float(np.sum(nw)),
        distance=dist,
        weight=float(w),
        step_absolute_work=np.array(aw),
        step_net_work=np.array(nw),
        step_lengths=np.array(lengths),
        step_times=np.array(times),
        impact_losses=np.array(losses),
        simulated_steps=simulated,
        final_state=flow.final_state.copy() if flow.intervals else None,
    )


def tracking_cost(
    system: SimpleHybridSystem,
    controller: Controller,
    x0: ArrayLike,
    n_steps: int = 20,
    rtol: float = REFERENCE_RTOL,
    settled_tol: float | None = None,
) -> TrackingCost:
    """Simulate ``n_steps`` steps from the post-impact state ``x0`` and take their ``eta``
    (``rtol``: ODE tolerance, ``atol = rtol / 10``).

    With ``settled_tol`` [rad, rad/s] the walk stops once two consecutive post-impact
    states agree to it (``||x_k - x_{k-1}||_inf < settled_tol``): it is then on a limit
    cycle, and the remaining steps are counted as copies of the last simulated one
    (``simulated_steps`` says how many were simulated).
    """
    if settled_tol is None:
        flow = simulate_hybrid(
            system, controller, x0, n_steps=n_steps, t_max=5.0 * n_steps, rtol=rtol,
            atol=0.1 * rtol,
        )  # fmt: skip
        return flow_cost(system, controller, flow)
    intervals: list[FlowInterval] = []
    x, t = np.asarray(x0, dtype=float), 0.0
    status, message = "completed", ""
    for k in range(n_steps):
        step = simulate_hybrid(
            system, controller, x, n_steps=1, t0=t, t_max=5.0 * n_steps, rtol=rtol,
            atol=0.1 * rtol,
        )  # fmt: skip
        intervals += step.intervals
        if not step.success:
            status, message = step.status, step.message
            break
        x_next, t = step.final_state, step.t_final
        settled = float(np.max(np.abs(x_next - x))) < settled_tol
        x = x_next
        if settled:
            flow = HybridFlow(intervals, "completed", f"settled after {k + 1} step(s)")
            return flow_cost(system, controller, flow, repeat_last=n_steps - k - 1)
    return flow_cost(system, controller, HybridFlow(intervals, status, message))


def gait_eta(gait: Gait) -> float:
    """The reference gait's own discrete ``eta``, with the quadrature it was optimized for
    (:func:`compass_dmoc.cost_of_transport.gait_cost_of_transport`)."""
    return gait_cost_of_transport(gait).eta


# ============================================================================================
# Robustness to model error
# ============================================================================================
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
    out = run_jobs(executor, _robustness_jobs(system, controller, x_star, cases, n_steps, rtol))
    for case in out:
        _say_case(progress, case)
    return out


def _robustness_jobs(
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
        shift = _deviation(settled.fixed_point, xs)
        one = flow_cost(
            plant,
            controller,
            HybridFlow(intervals=[settled.cycle.interval], status="completed", message=""),
        )
        settled_eta = one.eta
    return RobustnessCase(parameter, change, walks, cost, settled, shift, settled_eta)


def _say_case(progress: Callable[[str], None] | None, case: RobustnessCase) -> None:
    if progress is not None:
        progress(
            f"  {case.parameter} {case.change:+.0%}: walks={case.walks} eta={case.cost.eta:.5f} "
            f"rho={case.settled.spectral_radius:.4f}"
        )


# ============================================================================================
# Everything for one gait x controller
# ============================================================================================
@dataclass
class StabilityReport:
    """All figures of merit of one gait under one controller.

    Attributes
    ----------
    gait_name, controller_name, actuation : str
    gains : dict, the controller gains used (named, with units)
    floquet : FloquetResult
    reference_eta : the gait's own discrete ``eta``
    nominal : TrackingCost over ``n_steps`` from the fixed point (None if no fixed point)
    basin : list of BasinSlice (empty if skipped or no fixed point)
    push : PushRecovery or None
    model_errors : list of RobustnessCase
    elapsed : s
    interpolation : feed-forward torque between the nodes ("spline", "piecewise-constant")
    """

    gait_name: str
    controller_name: str
    actuation: str
    gains: dict[str, Any]
    floquet: FloquetResult
    reference_eta: float
    nominal: TrackingCost | None
    basin: list[BasinSlice] = field(default_factory=list)
    push: PushRecovery | None = None
    model_errors: list[RobustnessCase] = field(default_factory=list)
    elapsed: float = 0.0
    interpolation: str = "spline"

    @property
    def basin_radius(self) -> float:
        """Smallest basin radius over the angle direction(s) [rad] (NaN if not computed)."""
        r = [b.radius for b in self.basin if b.unit == "rad"]
        return float(min(r)) if r else math.nan

    @property
    def basin_rate_radius(self) -> float:
        """Smallest basin radius over the rate directions [rad/s] (NaN if not computed)."""
        r = [b.radius for b in self.basin if b.unit == "rad/s"]
        return float(min(r)) if r else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {
            "gait": self.gait_name,
            "controller": self.controller_name,
            "actuation": self.actuation,
            "interpolation": self.interpolation,
            "gains": self.gains,
            "floquet": self.floquet.to_dict(),
            "reference_eta": self.reference_eta,
            "nominal": self.nominal.to_dict() if self.nominal is not None else None,
            "basin": [b.to_dict() for b in self.basin],
            "basin_radius_rad": _finite_or_none(self.basin_radius),
            "basin_rate_radius_rad_per_s": _finite_or_none(self.basin_rate_radius),
            "push": self.push.to_dict() if self.push is not None else None,
            "model_errors": [c.to_dict() for c in self.model_errors],
            "elapsed_s": self.elapsed,
            "units": {
                "angles": "rad",
                "rates": "rad/s",
                "impulse": "N s",
                "work": "J",
                "eta": "1 (specific cost of transport)",
            },
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def analyze(
    system: SimpleHybridSystem,
    controller: Controller,
    gait: Gait,
    *,
    basin: bool = True,
    push: bool = True,
    model_errors: bool = True,
    n_steps: int = 20,
    basin_iterations: int = 8,
    progress: Callable[[str], None] | None = None,
    rtol: float = WALK_RTOL,
    executor: Executor | None = None,
    early_verdicts: bool = True,
) -> StabilityReport:
    """Floquet multipliers, basin slices, push recovery, model errors and the cost of
    tracking of ``gait`` under ``controller`` on ``system`` (module docstring).

    The Floquet analysis runs here at the reference accuracy; then the walks (the cost of
    tracking and each model error at the reference accuracy, stopped once settled; each
    basin slice and push direction at the ODE tolerance ``rtol``) are independent jobs on
    ``executor``: None makes a process pool of
    :func:`compass_dmoc.parallel.default_executor` (one worker per core) for this call;
    :class:`compass_dmoc.parallel.InlineExecutor` runs them in this process; any other
    ``concurrent.futures.Executor`` (e.g. a Dask client's ``get_executor()``) works too.
    The report is the same whichever executor runs the jobs. ``early_verdicts``: the basin
    and push walks stop once the fixed point's linearized Poincare map shows them
    converging (:func:`run_steps`; False: every walk takes all its steps).
    """
    import time

    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    gains = dict(getattr(controller, "gains", {}) or {})
    fl = floquet_analysis(system, controller, gait.start_state)
    say(f"Floquet: {fl.message}; rho = {fl.spectral_radius:.4f}")
    report = StabilityReport(
        gait.name, controller.name, system.actuation, gains, fl, gait_eta(gait), None
    )
    report.interpolation = str(getattr(controller, "interpolation", "spline"))
    if fl.cycle is None:
        report.elapsed = time.perf_counter() - t0
        return report
    xs = fl.fixed_point
    ref = REFERENCE_RTOL  # the cost of tracking's walks (WALK_RTOL comment)
    linear = fl.cycle.poincare_jacobian if early_verdicts else None
    # the longest jobs first, so that the last ones to start are short
    groups: dict[str, list[Job]] = {
        "model_errors": (
            _robustness_jobs(system, controller, xs, DEFAULT_MODEL_ERRORS, n_steps, ref)
            if model_errors
            else []
        ),
        "nominal": [(tracking_cost, (system, controller, xs, n_steps, ref, SETTLED_TOL))],
        "push": _push_jobs(
            system, controller, fl.cycle, 60.0, basin_iterations, 0.5, 25, rtol, linear
        )
        if push
        else [],
        "basin": _basin_jobs(system, controller, xs, None, None, basin_iterations, 25, rtol, linear)
        if basin
        else [],
    }
    jobs = [job for group in groups.values() for job in group]
    kinds = [kind for kind, group in groups.items() for _ in group]

    def done(i: int, result: Any) -> None:
        if kinds[i] == "basin":
            say(f"  basin {result.sign:+d} {result.coordinate}: {result.radius:.4g} {result.unit}")
        elif kinds[i] == "push":
            say(f"  push {'forward' if jobs[i][1][3] > 0 else 'backward'}: {result[0]:.3g} N s")
        elif kinds[i] == "model_errors":
            _say_case(progress, result)
        else:
            say(f"cost of tracking over {n_steps} steps: eta = {result.eta:.5f}")

    own = executor is None and len(jobs) > 1  # one job gains nothing from a pool
    pool = executor if executor is not None else (default_executor() if own else InlineExecutor())
    try:
        results = _gather(pool, jobs, done)
    finally:
        if own:
            pool.shutdown()
    by_kind: dict[str, list[Any]] = {kind: [] for kind in groups}
    for kind, result in zip(kinds, results, strict=True):
        by_kind[kind].append(result)
    report.nominal = by_kind["nominal"][0]
    if basin:
        report.basin = by_kind["basin"]
        say(
            "basin: "
            + ", ".join(f"{b.sign:+d} {b.coordinate}: {b.radius:.4g}" for b in report.basin)
        )
    if push:
        report.push = _push_recovery(by_kind["push"], 0.5)
        say(f"push: forward {report.push.forward:.3g} N s, backward {report.push.backward:.3g} N s")
    report.model_errors = by_kind["model_errors"]
    report.elapsed = time.perf_counter() - t0
    return report


def _gather(executor: Executor, jobs: Sequence[Job], done: Callable[[int, Any], None]) -> list[Any]:
    """The results of ``jobs`` in order; ``done(i, result)`` as each one finishes (in this
    process, right after the job; on a pool, in the order they complete)."""
    if isinstance(executor, InlineExecutor):
        out = []
        for i, (fn, args) in enumerate(jobs):
            out.append(fn(*args))
            done(i, out[-1])
        return out
    futures = submit_jobs(executor, jobs)
    index = {f: i for i, f in enumerate(futures)}
    results: list[Any] = [None] * len(jobs)
    for future in as_completed(futures):
        i = index[future]
        results[i] = job_result(executor, future)
        done(i, results[i])
    return results


# ============================================================================================
# Two-dimensional basin slice (for the figure)
# ============================================================================================
@dataclass
class BasinGrid:
    """Convergence on a grid of perturbations of two section coordinates.

    Attributes
    ----------
    coordinates : (name_a, name_b)
    offsets_a, offsets_b : (n_a,), (n_b,) perturbations [rad or rad/s]
    converged : (n_b, n_a) bool
    steps : (n_b, n_a) impacts walked before the verdict
    """

    coordinates: tuple[str, str]
    offsets_a: Array
    offsets_b: Array
    converged: Array
    steps: Array


def basin_grid(
    system: SimpleHybridSystem,
    controller: Controller,
    x_star: ArrayLike,
    *,
    coordinates: tuple[str, str] = ("theta_s", "dtheta_ns"),
    extent: tuple[float, float] = (0.3, 1.5),
    n: int = 11,
    n_steps: int = 25,
    progress: Callable[[str], None] | None = None,
) -> BasinGrid:
    """Converge-or-not on an ``n x n`` grid of post-impact perturbations
    ``z* + (a e_a + b e_b)``, ``|a| <= extent[0]``, ``|b| <= extent[1]``."""
    section = system.section
    assert section is not None
    xs = np.asarray(x_star, dtype=float)
    zs = section.coordinates(xs)
    names = section.coordinate_names
    ja, jb = names.index(coordinates[0]), names.index(coordinates[1])
    oa = np.linspace(-extent[0], extent[0], n)
    ob = np.linspace(-extent[1], extent[1], n)
    conv = np.zeros((n, n), dtype=bool)
    steps = np.zeros((n, n), dtype=int)
    for i, b in enumerate(ob):
        for k, a in enumerate(oa):
            z = zs.copy()
            z[ja] += a
            z[jb] += b
            run = run_steps(system, controller, section.chart(z), xs, n_steps=n_steps)
            conv[i, k], steps[i, k] = run.converged, run.steps
        if progress is not None:
            progress(f"  basin grid row {i + 1}/{n}")
    return BasinGrid((coordinates[0], coordinates[1]), oa, ob, conv, steps)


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


# ============================================================================================
# Stability-aware gait selection: eta against the spectral radius over a family of gaits
# ============================================================================================
@dataclass
class TradeoffPoint:
    """One gait of a family: its cost and the spectral radius of its closed loop.

    Attributes
    ----------
    label : str, what distinguishes this member (e.g. ``"min_step_length=0.35"``)
    gait : Gait
    eta : the gait's own discrete eta
    spectral_radius : max |multiplier| of ``controller_name`` tracking it (inf: no cycle)
    controller_name : str
    """

    label: str
    gait: Gait = field(repr=False)
    eta: float
    spectral_radius: float
    controller_name: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "eta": self.eta,
            "spectral_radius": self.spectral_radius
            if math.isfinite(self.spectral_radius)
            else None,
            "controller": self.controller_name,
            "step_time_s": self.gait.step_time,
        }


def stability_tradeoff(
    family: Sequence[tuple[str, Gait]],
    controller_name: str = "feedforward",
    *,
    progress: Callable[[str], None] | None = None,
) -> list[TradeoffPoint]:
    r"""``(eta, rho)`` of every gait of ``family`` under ``controller_name``.

    The outer loop of the stability-aware optimization: a parametrized family of gaits
    (optimal gaits for a sweep of a bound, or any other family) is scored by its cost of
    transport and by the spectral radius of the closed-loop (or, with ``"feedforward"``,
    the open-loop) Poincare map; :func:`pareto_front` and
    :func:`stability_constrained_choice` then trade one for the other,

    .. math::

        \min_{g \in \text{family}} \eta(g) \quad\text{s.t.}\quad \rho(g) \le \rho_\max .
    """
    from .tracking import make_controller, reference_system

    out = []
    for label, gait in family:
        try:
            ctrl = make_controller(controller_name, gait)
            fl = floquet_analysis(reference_system(gait), ctrl, gait.start_state)
            rho = fl.spectral_radius
        except ValueError as exc:  # a gait the controller cannot take (e.g. no phase)
            rho = math.inf
            if progress is not None:
                progress(f"  {label}: {exc}")
        point = TradeoffPoint(label, gait, gait_eta(gait), rho, controller_name)
        if progress is not None:
            progress(f"  {label}: eta = {point.eta:.5f}, rho = {rho:.4f}")
        out.append(point)
    return out


def pareto_front(points: Sequence[TradeoffPoint]) -> list[TradeoffPoint]:
    """Members not dominated in (eta, rho) (both lower is better), sorted by rho."""
    finite = [p for p in points if math.isfinite(p.spectral_radius) and math.isfinite(p.eta)]
    front = [
        p
        for p in finite
        if not any(
            (q.eta <= p.eta and q.spectral_radius <= p.spectral_radius)
            and (q.eta < p.eta or q.spectral_radius < p.spectral_radius)
            for q in finite
        )
    ]
    return sorted(front, key=lambda p: p.spectral_radius)


def stability_constrained_choice(
    points: Sequence[TradeoffPoint], rho_max: float
) -> TradeoffPoint | None:
    """The lowest-eta member with ``rho <= rho_max``, or ``None`` if none qualifies."""
    ok = [p for p in points if p.spectral_radius <= rho_max and math.isfinite(p.eta)]
    return min(ok, key=lambda p: p.eta) if ok else None


def controlled_symmetries_family(
    gammas: Sequence[float], params: CompassParameters | None = None, intervals: int = 200
) -> list[tuple[str, Gait]]:
    """The controlled-symmetries gaits for several ``gamma`` [rad] (full actuation): a
    family always at hand for :func:`stability_tradeoff`."""
    from .controllers import controlled_symmetries_limit_cycle

    params = params or CompassParameters()
    fam = []
    for g in gammas:
        lc = controlled_symmetries_limit_cycle(params, float(g), actuation="full")
        fam.append((f"gamma={g:.4g}", lc.to_gait(intervals, f"controlled-symmetries {g:.4g}")))
    return fam


# ============================================================================================
# Stability-aware optimization by shooting: min eta s.t. rho <= rho_max
# ============================================================================================
@dataclass
class StableGaitResult:
    """A feed-forward gait optimized under a bound on its open-loop spectral radius.

    Attributes
    ----------
    rho_max : the bound
    status : "converged", "max_iterations", "infeasible" or "failed"
    message : str
    eta : cost of transport of the resulting limit cycle (|power| quadrature, one step)
    spectral_radius : max |multiplier| of its open-loop (time-indexed replay) Poincare map
    step_length : m
    step_time : s
    torques : (knots, n_u) N m, the optimized interval torques
    gait : Gait of the resulting limit cycle (200 intervals), or None
    iterations : SQP iterations
    evaluations : limit-cycle solves
    """

    rho_max: float
    status: str
    message: str
    eta: float
    spectral_radius: float
    step_length: float
    step_time: float
    torques: Array
    gait: Gait | None = field(repr=False)
    iterations: int = 0
    evaluations: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "rho_max": self.rho_max,
            "status": self.status,
            "message": self.message,
            "eta": self.eta,
            "spectral_radius": self.spectral_radius,
            "step_length_m": self.step_length,
            "step_time_s": self.step_time,
            "torques_N_m": np.asarray(self.torques).tolist(),
            "iterations": self.iterations,
            "evaluations": self.evaluations,
        }


#: ``(eta, rho, step length [m], limit cycle)`` of one torque profile of
#: :func:`stability_aware_gait` (``(nan, 10, 0, None)`` where no limit cycle was found).
_ShootingValue = tuple[float, float, float, LimitCycle | None]


def _shooting_point(
    system: SimpleHybridSystem, initial: Gait, pv: Array, knots: int, guess: Array
) -> _ShootingValue:
    """The limit cycle of the open-loop replay of the interval torques ``pv`` (Newton from
    the post-impact state ``guess``), its ``eta`` (``int |p| dt / (W d)``), ``rho`` and
    step length."""
    from .tracking import FeedForward, GaitReference

    n_u = initial.u.shape[1]
    gait = _profile_gait(initial, np.asarray(pv).reshape(knots, n_u), knots)
    ctrl = FeedForward(GaitReference(gait), "time")
    fl = floquet_analysis(system, ctrl, guess)
    if fl.cycle is None:
        return (math.nan, 10.0, 0.0, None)
    aw, _ = absolute_work(system, ctrl, fl.cycle.interval)
    d = fl.cycle.step_length
    return (aw / (initial.params.weight * d), fl.spectral_radius, d, fl.cycle)


def _profile_gait(template: Gait, ubar: Array, knots: int) -> Gait:
    """A gait on ``knots`` uniform intervals of ``[0, T]`` with interval torques ``ubar``
    (states resampled from ``template``; a time-indexed replay uses only the torques)."""
    from .hybrid_dmoc import nodal_from_averages

    t = np.linspace(0.0, template.step_time, knots + 1)
    q, dq, _ = template.sample(t)
    return Gait(
        name=f"{template.name} (stability-aware)",
        time=t,
        q=q,
        dq=dq,
        u=nodal_from_averages(ubar),
        actuation=template.actuation,
        params=template.params,
        meta={"source": "compass_dmoc.stability.stability_aware_gait"},
        robot=template.robot,
    )


def stability_aware_gait(
    initial: Gait,
    rho_max: float,
    *,
    knots: int = 8,
    min_step_length: float = 0.35,
    torque_limit: float = 100.0,
    max_iterations: int = 40,
    step: float = 1e-3,
    initial_radius: float = 0.5,
    max_radius: float = 4.0,
    min_radius: float = 1e-3,
    penalty: float = 10.0,
    progress: Callable[[str], None] | None = None,
    executor: Executor | None = None,
) -> StableGaitResult:
    r"""Minimize the cost of transport of a periodic gait subject to ``rho <= rho_max``.

    Shooting formulation: the decision variables are the interval torques ``p``
    ((knots, n_u) N m, on a uniform grid of the initial gait's step time, replayed as the
    area-preserving spline of :mod:`compass_dmoc.tracking`, time-indexed, open loop). For
    each ``p`` the gait is the limit cycle those torques produce (Newton on the Poincare
    map, warm-started), so every iterate is an exactly periodic gait of the continuous
    hybrid system and ``rho(p)`` is the spectral radius of its open-loop Poincare map:

    .. math::

        \min_p\ \eta(p) = \frac{\int_0^{T(p)} |\dot\theta^T B u_p|\,dt}{W\,d(p)}
        \quad\text{s.t.}\quad \rho(p) \le \rho_\max,\quad d(p) \ge d_\min,\quad
        |p| \le \tau_\max .

    Solver: sequential linear programming with an infinity-norm trust region (radius
    ``initial_radius`` N m, doubled on success up to ``max_radius``, halved on failure,
    stop below ``min_radius``): each iteration solves the LP
    ``min g . delta + P (s_1 + s_2)`` s.t. ``c + J delta + s >= 0``, ``|delta| <= r``,
    torque bounds, ``s >= 0``, with forward-difference gradients ``g``, ``J`` of step
    ``step`` [N m] (the map's integration noise is ~1e-10, so ``step`` must not be tiny),
    and accepts the step if the merit ``eta + P sum max(-c, 0)`` (``P = penalty``) falls.
    A trust region, not a line search, because a long step leaves the region where a
    limit cycle exists at all. ``rho`` is not smooth where two multipliers cross; the
    result reports the measured ``rho`` of the returned cycle. Never raises for a failed
    search (it returns its best feasible iterate, or the initial one, with ``status``);
    raises ``ValueError`` for a bound ``rho_max`` that is not a positive number or fewer
    than 2 knots. The gradient's columns are independent jobs on ``executor`` (None: in
    this process), each Newton solve started from the fixed point at the current iterate.
    """
    from scipy.optimize import linprog

    from .tracking import GaitReference, reference_system

    check_spectral_radius_bound(rho_max)
    if knots < 2 or max_iterations < 0:
        raise ValueError(f"need knots >= 2 and max_iterations >= 0, got {knots}, {max_iterations}")
    system = reference_system(initial)
    n_u = initial.u.shape[1]
    ubar0 = np.array(
        [initial.sample(t)[2] for t in (np.arange(knots) + 0.5) * initial.step_time / knots]
    )
    # impulse-preserving start: average the initial torques over each coarse interval
    ref0 = GaitReference(initial)
    edges = np.linspace(0.0, initial.step_time, knots + 1)
    for k in range(knots):
        ts = 0.5 * (edges[k] + edges[k + 1]) + 0.5 * (edges[k + 1] - edges[k]) * _GAUSS_X
        ubar0[k] = 0.5 * sum(w * ref0.input(t) for w, t in zip(_GAUSS_W, ts, strict=True))
    cache: dict[bytes, _ShootingValue] = {}
    guess = [initial.start_state.copy()]
    count = [0]

    def evaluate(pv: Array) -> _ShootingValue:
        key = np.round(pv, 12).tobytes()
        if key in cache:
            return cache[key]
        count[0] += 1
        val = _shooting_point(system, initial, pv, knots, guess[0])
        if val[3] is not None:
            guess[0] = val[3].post_impact.copy()
        cache[key] = val
        return val

    def values_of(val: _ShootingValue) -> Array:
        eta, rho, d, _ = val
        return np.array([eta if math.isfinite(eta) else 10.0, rho_max - rho, d - min_step_length])

    def values(pv: Array) -> Array:
        return values_of(evaluate(pv))

    def gradient(pv: Array, f0: Array) -> Array:
        # the columns are independent jobs, each Newton from the fixed point at pv
        points = [pv + step * np.eye(pv.size)[j] for j in range(pv.size)]
        todo = [p for p in points if np.round(p, 12).tobytes() not in cache]
        jobs: list[Job] = [(_shooting_point, (system, initial, p, knots, guess[0])) for p in todo]
        for p, val in zip(todo, run_jobs(executor, jobs), strict=True):
            cache[np.round(p, 12).tobytes()] = val
        count[0] += len(todo)
        g = np.empty((3, pv.size))
        for j, p in enumerate(points):
            g[:, j] = (values_of(cache[np.round(p, 12).tobytes()]) - f0) / step
        return g

    def merit(f: Array) -> float:
        return float(f[0] + penalty * np.sum(np.maximum(-f[1:], 0.0)))

    pv = ubar0.ravel().copy()
    lo, hi = -torque_limit, torque_limit
    radius, status, msg, it = initial_radius, "max_iterations", "iteration limit reached", 0
    f = values(pv)
    try:
        while it < max_iterations:
            it += 1
            g = gradient(pv, f)
            # LP in (delta, slack): min g0 . delta + P sum(slack)
            # s.t. c + J delta + slack >= 0, |delta| <= radius, torque bounds, slack >= 0
            n = pv.size
            cost = np.concatenate([g[0], penalty * np.ones(2)])
            a_ub = np.hstack([-g[1:], -np.eye(2)])
            box = [(max(-radius, lo - pv[j]), min(radius, hi - pv[j])) for j in range(n)]
            lp = linprog(
                cost, A_ub=a_ub, b_ub=f[1:], bounds=box + [(0.0, None)] * 2, method="highs"
            )
            if lp.status != 0:
                status, msg = "failed", f"trust-region LP failed: {lp.message}"
                break
            trial = pv + lp.x[:n]
            ft = values(trial)
            if merit(ft) < merit(f) - 1e-12:
                pv, f = trial, ft
                radius = min(2.0 * radius, max_radius)
            else:
                radius *= 0.5
            if progress is not None:
                progress(
                    f"  iteration {it}: eta = {f[0]:.5f}, rho = {rho_max - f[1]:.4f}, "
                    f"d = {f[2] + min_step_length:.4f} m, radius = {radius:.3g} N m"
                )
            if radius < min_radius:
                status, msg = "converged", f"trust radius below {min_radius:g} N m"
                break
    except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
        status, msg = "failed", f"optimizer error: {exc}"
    p_best = pv
    eta, rho, d, cycle = evaluate(p_best)
    if cycle is None or rho > rho_max + 1e-6 or d < min_step_length - 1e-6:
        feasible = [
            (v[0], k) for k, v in cache.items()
            if v[3] is not None and v[1] <= rho_max and v[2] >= min_step_length
        ]  # fmt: skip
        if feasible:
            _, key = min(feasible, key=lambda item: item[0])
            p_best = np.frombuffer(key, dtype=float).copy()
            eta, rho, d, cycle = evaluate(p_best)
            msg += "; returned the best feasible iterate"
        else:
            status = "infeasible"
    return StableGaitResult(
        rho_max=float(rho_max),
        status=status,
        message=msg,
        eta=float(eta),
        spectral_radius=float(rho),
        step_length=float(d),
        step_time=float(cycle.step_time) if cycle is not None else math.nan,
        torques=p_best.reshape(knots, n_u),
        gait=cycle.to_gait(200, f"stability-aware (rho <= {rho_max:g})")
        if cycle is not None
        else None,
        iterations=it,
        evaluations=count[0],
    )


def check_spectral_radius_bound(rho_max: float) -> float:
    """``rho_max`` as a float if it is a finite positive bound, else ``ValueError``."""
    try:
        value = float(rho_max)
    except (TypeError, ValueError):
        raise ValueError(f"the spectral-radius bound must be a number, got {rho_max!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(
            f"the spectral-radius bound must be a finite number > 0 (a bound on max "
            f"|Floquet multiplier|), got {rho_max!r}"
        )
    return value


@dataclass
class StabilityAwareOptimum:
    """An optimizer's gait re-optimized under a bound on its open-loop spectral radius.

    Attributes
    ----------
    initial_name : name of the gait the search started from
    initial_eta : its own discrete eta (:func:`gait_eta`)
    initial_spectral_radius : max |multiplier| of its open-loop replay (its faithful
        :func:`~compass_dmoc.tracking.default_interpolation`; inf: no fixed point)
    result : StableGaitResult of :func:`stability_aware_gait`
    meets_bound : the returned gait exists and ``result.spectral_radius <= rho_max``
    """

    initial_name: str
    initial_eta: float
    initial_spectral_radius: float
    result: StableGaitResult
    meets_bound: bool

    @property
    def gait(self) -> Gait | None:
        """The resulting gait (a limit cycle of the continuous hybrid system) or None."""
        return self.result.gait

    def to_dict(self) -> dict[str, Any]:
        def finite(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        r = self.result
        return {
            "rho_max": r.rho_max,
            "spectral_radius": finite(r.spectral_radius),
            "eta": finite(r.eta),
            "meets_bound": self.meets_bound,
            "status": r.status,
            "message": r.message,
            "map": "open-loop Poincare map of the time-indexed feed-forward replay",
            "eta_definition": "int |dtheta^T B u| dt / (W d) over one simulated step of the "
            "limit cycle (the initial eta: the gait's own discrete eta)",
            "initial": {
                "name": self.initial_name,
                "eta": finite(self.initial_eta),
                "spectral_radius": finite(self.initial_spectral_radius),
            },
            "search": r.to_dict(),
        }


def stability_aware_optimum(
    initial: Gait,
    rho_max: float,
    *,
    knots: int = 8,
    max_iterations: int = 40,
    min_step_length: float = 0.35,
    torque_limit: float | None = 100.0,
    progress: Callable[[str], None] | None = None,
) -> StabilityAwareOptimum:
    r"""``compass-dmoc gait --max-spectral-radius``: :func:`stability_aware_gait` from a gait.

    Measures the starting gait (its discrete eta and the spectral radius of its open-loop
    replay), then minimizes eta subject to ``rho <= rho_max`` on the open-loop Poincare
    map by shooting over ``knots`` interval torques (``max_iterations`` trust-region
    iterations, step length ``>= min_step_length`` m, ``|torque| <= torque_limit`` N m;
    None: 1000 N m). The resulting gait's ``meta`` records ``rho_max``,
    ``spectral_radius``, ``eta`` and ``stability_status``. ``rho_max`` must be finite and
    > 0 (``ValueError``); a failed search returns its status, never raises.
    """
    from .tracking import make_controller, reference_system

    rho_max = check_spectral_radius_bound(rho_max)
    say = progress or (lambda _m: None)
    try:
        fl = floquet_analysis(
            reference_system(initial), make_controller("feedforward", initial), initial.start_state
        )
        rho0 = fl.spectral_radius
    except ValueError as exc:  # a gait that cannot be replayed (e.g. too few intervals)
        say(f"initial gait: {exc}")
        rho0 = math.inf
    eta0 = gait_eta(initial)
    say(f"initial gait {initial.name!r}: eta = {eta0:.5f}, open-loop rho = {rho0:.4f}")
    say(f"minimizing eta subject to rho <= {rho_max:g} ({knots} torque knots)")
    res = stability_aware_gait(
        initial,
        rho_max,
        knots=knots,
        max_iterations=max_iterations,
        min_step_length=min_step_length,
        torque_limit=1000.0 if torque_limit is None else float(torque_limit),
        progress=progress,
    )
    meets = res.gait is not None and res.spectral_radius <= rho_max
    if res.gait is not None:
        res.gait.meta.update(
            {
                "rho_max": res.rho_max,
                "spectral_radius": res.spectral_radius,
                "eta": res.eta,
                "stability_status": res.status,
                "initial_gait": initial.name,
            }
        )
    say(f"done: {res.status}, eta = {res.eta:.5f}, rho = {res.spectral_radius:.4f}")
    return StabilityAwareOptimum(initial.name, eta0, rho0, res, meets)


def optimize_stable_gait(
    settings: Any,
    rho_max: float,
    *,
    knots: int = 8,
    max_iterations: int = 40,
    formulation: str = "one-shot",
    progress: Callable[[str], None] | None = None,
) -> tuple[Any, StabilityAwareOptimum]:
    """The library form of ``compass-dmoc gait ... --max-spectral-radius RHO``.

    :func:`compass_dmoc.hybrid_dmoc.optimize_gait` with ``settings`` (a ``GaitSettings``),
    then :func:`stability_aware_optimum` from its gait with the same step-length floor and
    torque bound. Returns ``(OptimalGait, StabilityAwareOptimum)``.
    """
    from .hybrid_dmoc import optimize_gait

    check_spectral_radius_bound(rho_max)
    optimum = optimize_gait(settings, formulation=formulation)
    stable = stability_aware_optimum(
        optimum.gait,
        rho_max,
        knots=knots,
        max_iterations=max_iterations,
        min_step_length=settings.bounds.min_step_length,
        torque_limit=settings.bounds.torque_limit,
        progress=progress,
    )
    return optimum, stable


# ============================================================================================
# The summary table (gait x controller)
# ============================================================================================
def table_row(report: StabilityReport) -> dict[str, Any]:
    """One row of the gait x controller table: named fields with units in their names."""
    row: dict[str, Any] = {
        "gait": report.gait_name,
        "actuation": report.actuation,
        "controller": report.controller_name,
        "interpolation": report.interpolation,
        "max_abs_multiplier": report.floquet.spectral_radius,
        "basin_radius_rad": report.basin_radius,
        "basin_rate_radius_rad_per_s": report.basin_rate_radius,
        "max_push_N_s": report.push.max_push if report.push is not None else math.nan,
        "push_forward_N_s": report.push.forward if report.push is not None else math.nan,
        "push_backward_N_s": report.push.backward if report.push is not None else math.nan,
        "eta_reference": report.reference_eta,
        "eta_nominal": report.nominal.eta if report.nominal is not None else math.nan,
    }
    for case in report.model_errors:
        key = f"eta_{case.parameter}_{'+' if case.change > 0 else '-'}{abs(case.change):.0%}"
        row[key] = case.cost.eta if case.walks else math.nan
    return row


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown table of :func:`table_row` rows (NaN: not computed / the walker fell)."""
    if not rows:
        return ""
    keys = list(rows[0])
    for r in rows[1:]:
        keys += [k for k in r if k not in keys]

    def cell(v: Any) -> str:
        if isinstance(v, float):
            if not math.isfinite(v):
                return "-" if math.isnan(v) else "inf"
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(r.get(k, math.nan)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def optimal_gait_family(
    min_step_lengths: Sequence[float],
    actuation: str = "full",
    *,
    intervals: int = 30,
    valid_only: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[tuple[str, Gait]]:
    """Optimal periodic gaits (:func:`compass_dmoc.hybrid_dmoc.optimize_gait`, one-shot,
    from the controlled-symmetries guess) for a sweep of the step-length bound [m]: the
    family over which :func:`stability_tradeoff` trades the optimizer's eta for rho.
    Gaits that fail the optimizer's validation are left out when ``valid_only``."""
    from .hybrid_dmoc import GaitBounds, GaitSettings, optimize_gait

    fam = []
    for d in min_step_lengths:
        settings = GaitSettings(
            actuation=actuation, intervals=intervals, bounds=GaitBounds(min_step_length=float(d))
        )
        res = optimize_gait(settings, validate=valid_only)
        if progress is not None:
            progress(f"  d >= {d:g} m: eta = {res.eta:.5f}, valid = {res.valid}")
        if res.valid or not valid_only:
            fam.append((f"min_step_length={d:g}", res.gait))
    return fam

r"""Floquet multipliers of a closed loop ``(system, controller)``, and walking on from a
perturbed state.

Floquet multipliers (:func:`floquet_analysis`)
    The fixed point ``x*`` of the Poincare map on the post-impact section, by Newton
    (:func:`compass_dmoc.hybrid.limit_cycle.newton_limit_cycle`, exact Jacobian from the
    variational equations and the saltation matrix), and the eigenvalues of its
    linearization. ``rho = max |lambda|``; the gait is exponentially stable iff
    ``rho < 1``. :func:`finite_difference_poincare_jacobian` is an independent check.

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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import state_to_dict
from ..hybrid import SimpleHybridSystem
from ..hybrid.limit_cycle import LimitCycle, newton_limit_cycle
from ..hybrid.poincare import LimitCycleError, poincare_map
from ..hybrid.simulation import simulate_hybrid
from ..hybrid.system import Controller

Array = NDArray[Any]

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


def state_deviation(x: Array, x_star: Array) -> float:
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
    devs = [first_deviation if first_deviation is not None else state_deviation(x, xs)]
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
        devs.append(state_deviation(x, xs))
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

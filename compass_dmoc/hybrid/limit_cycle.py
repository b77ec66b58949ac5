r"""Periodic gaits (hybrid limit cycles) and their Floquet multipliers: Newton on the
Poincare map of :mod:`compass_dmoc.hybrid.poincare`.

Fixed point
-----------
Newton's method on ``r(z) = P_z(z) - z`` with the exact ``DP_z - I``, with step halving if
a trial step falls or raises the residual. No long simulation is used. The default guess is
the paper's controlled-symmetries gait placed on the section; when Newton fails from it and
the closed loop is a passive walker in disguise (passive, or controlled symmetries = passive
on the slope ``slope + gamma``), a continuation in (mass ratio, equivalent slope) from the
paper's gait supplies the guess. A converged cycle with a vanishing step (the biped at
rest) is rejected.

Cost: typically 2-6 Newton iterations of one variational simulation each (~0.05 s with
the analytic model): about 0.2 s for the paper's gait, a few seconds with continuation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import STATE_FIELDS, state_to_dict
from ..gait_file import Gait, robot_record
from ..paper import PAPER_CS_POST_IMPACT
from ..parameters import PAPER_GAMMA, CompassParameters
from .geometry import step_length
from .poincare import LimitCycleError, PoincareEvaluation, poincare_map
from .simulation import FlowInterval
from .system import (
    Controller,
    LinearSection,
    Passive,
    PassiveEquivalent,
    SimpleHybridSystem,
    compass_gait_system,
)

Array = NDArray[np.float64]


@dataclass
class LimitCycle:
    """A period-one hybrid limit cycle (one step of a periodic gait).

    Attributes
    ----------
    system : SimpleHybridSystem
    controller : Controller
    pre_impact : (4,) state on the guard at heel strike [rad, rad/s]
    post_impact : (4,) state after the reset, the start of the step (fixed point of ``P``)
    step_time : s
    step_length : m, distance along the ground between the feet at heel strike
    cost : dict
        ``int_norm_u`` = int ||B u||_2 dt [N m s] (the paper's 8.0032 for the
        controlled-symmetries step), ``int_norm_u_squared`` = int ||B u||^2 dt
        [N^2 m^2 s], ``work`` = int dtheta^T B u dt [J], integrated as quadrature
        states with the dynamics over one step.
    impact_energy_loss : J, kinetic energy lost at heel strike (= ``work`` on the cycle)
    floquet_multipliers : (3,) complex, sorted by decreasing modulus
    stable : bool, all ``|multiplier| < 1``
    interval : FlowInterval of the step (``t0 = 0``)
    poincare_jacobian : (3, 3) ``DP_z`` in the section coordinates
    monodromy : (4, 4) fixed-period monodromy ``Xi Phi``
    section_coordinates : names of ``z``
    newton_iterations : int
    residual : ||P_z(z) - z|| at the returned fixed point
    """

    system: SimpleHybridSystem = field(repr=False)
    controller: Any = field(repr=False)
    pre_impact: Array
    post_impact: Array
    step_time: float
    step_length: float
    cost: dict[str, float]
    impact_energy_loss: float
    floquet_multipliers: NDArray[np.complex128]
    stable: bool
    interval: FlowInterval = field(repr=False)
    poincare_jacobian: Array = field(repr=False)
    monodromy: Array = field(repr=False)
    section_coordinates: tuple[str, ...] = ()
    newton_iterations: int = 0
    residual: float = 0.0

    @property
    def controller_name(self) -> str:
        return str(getattr(self.controller, "name", type(self.controller).__name__))

    @property
    def gamma(self) -> float | None:
        """The controlled-symmetries angle [rad], ``None`` for other controllers."""
        g = getattr(self.controller, "gamma", None)
        return None if g is None else float(g)

    def to_gait(self, n_intervals: int = 100, name: str | None = None) -> Gait:
        """The step on a uniform grid of ``n_intervals`` intervals as a :class:`Gait`.

        Nodal states from the dense output of the simulation (the last node is
        ``pre_impact``), nodal inputs ``u_k = controller(t_k, x_k)`` for the system's
        actuation; ``meta`` records the cycle's summary (:meth:`to_dict`).
        """
        if n_intervals < 1:
            raise ValueError(f"n_intervals must be >= 1, got {n_intervals}")
        t = np.linspace(0.0, self.step_time, n_intervals + 1)
        x = self.interval.state(t)
        x[0], x[-1] = self.post_impact, self.pre_impact
        u = np.array(
            [np.asarray(self.controller(tk, xk), dtype=float) for tk, xk in zip(t, x, strict=True)]
        )
        params = self.system.params or CompassParameters()
        return Gait(
            name=name or f"{self.controller_name} limit cycle",
            time=t,
            q=x[:, :2],
            dq=x[:, 2:],
            u=u.reshape(t.size, -1),
            actuation=self.system.actuation,
            params=params,
            meta={"source": "compass_dmoc.hybrid.limit_cycle.find_limit_cycle", **self.to_dict()},
            robot=robot_record(self.system.model),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON summary with named fields (SI units; complex numbers as ``[re, im]``)."""
        params = self.system.params
        pdict: dict[str, Any] = params.to_dict() if params is not None else {}
        pdict = {
            "mass_leg": pdict.get("mass_leg"),
            "mass_hip": pdict.get("mass_hip"),
            "leg_length": pdict.get("leg_length"),
            "leg_com": params.com_from_foot if params is not None else None,
            "leg_inertia": pdict.get("leg_inertia"),
            "gravity": pdict.get("gravity"),
            "gamma": self.gamma,
            "slope": pdict.get("slope"),
        }
        robot = getattr(self.system.model, "identity", None)
        return {
            "controller": self.controller_name,
            "actuation": self.system.actuation,
            "params": pdict,
            **({"robot": dict(robot)} if robot is not None else {}),
            "pre_impact": state_to_dict(self.pre_impact),
            "post_impact": state_to_dict(self.post_impact),
            "step_time": float(self.step_time),
            "step_length": float(self.step_length),
            "cost": {k: float(v) for k, v in self.cost.items()},
            "impact_energy_loss": float(self.impact_energy_loss),
            "floquet_multipliers": [
                [float(z.real), float(z.imag)] for z in self.floquet_multipliers
            ],
            "stable": bool(self.stable),
            "units": {
                "angles": "rad",
                "rates": "rad/s",
                "step_time": "s",
                "step_length": "m",
                "int_norm_u": "N m s",
                "int_norm_u_squared": "N^2 m^2 s",
                "work": "J",
                "impact_energy_loss": "J",
            },
            "newton_iterations": int(self.newton_iterations),
            "fixed_point_residual": float(self.residual),
        }


def default_guess(system: SimpleHybridSystem, controller: Controller) -> Array:
    """A post-impact guess from the paper's controlled-symmetries gait.

    Controlled symmetries with angle ``gamma`` on slope ``s`` is the passive walker on
    slope ``s + gamma`` in the angles ``theta - gamma``; either way the heel strike is
    symmetric about ``theta = -s`` (the guard ``th_s + th_ns = -2 s``). The guess keeps
    the paper's half inter-leg angle ``alpha`` and its rates scaled by ``sqrt(g/l)``:
    ``(-s + alpha, -s - alpha, dtheta_s, dtheta_ns)``. The controller does not enter.
    """
    params = system.params or CompassParameters()
    alpha = PAPER_CS_POST_IMPACT[0]
    centre = -params.slope
    scale = math.sqrt((params.gravity / params.leg_length) / 9.8)
    return np.array(
        [
            centre + alpha,
            centre - alpha,
            scale * PAPER_CS_POST_IMPACT[2],
            scale * PAPER_CS_POST_IMPACT[3],
        ]
    )


def effective_slope(system: SimpleHybridSystem, controller: Controller) -> float | None:
    """Slope of the passive walker the closed loop is equivalent to [rad], if known.

    A controller that says so (:class:`~compass_dmoc.hybrid.system.PassiveEquivalent`:
    passive, the ground slope; controlled symmetries, ground slope + gamma); otherwise
    ``None``.
    """
    if system.params is None:
        return None
    if isinstance(controller, PassiveEquivalent):
        return controller.equivalent_passive_slope(system.params.slope)
    return None


def continuation_guess(
    params: CompassParameters,
    slope: float,
    gamma: float = 0.0,
    *,
    max_solves: int = 40,
) -> Array:
    r"""Post-impact guess by continuation from the paper's gait, for a passive-equivalent loop.

    ``slope`` [rad] is the equivalent passive slope ``sigma`` (the ground's plus ``gamma``).
    The passive compass gait depends only on the mass ratio ``beta = m/M``, the slope
    ``sigma`` and the legs' shape ``a/l``, ``I_c/(m l^2)`` (masses scale out; ``l`` and ``g``
    only set the time scale ``sqrt(l/g)``). Starting from the paper's gait (``beta = 1/2``,
    ``sigma = pi/50``, ``a/l = 1/2``, ``I_c = 0``), the passive cycle of a unit biped
    (``l = 1``, ``g = 9.8``) is followed along a straight path in
    ``(log beta, sigma, a/l, I_c/(m l^2))`` with adaptive steps, then mapped to the target: angles
    ``+ gamma`` (controlled symmetries is the passive gait rotated by ``gamma``), rates
    ``* sqrt((g/l)/9.8)``.

    Raises :class:`LimitCycleError` when the path cannot be followed.
    """
    if not slope > 0.0:
        raise LimitCycleError(
            f"the equivalent passive slope (slope + gamma) is {slope:.4g} rad: with no downhill "
            "slope to supply the impact losses there is no walking gait"
        )
    beta0, slope0 = 0.5, PAPER_GAMMA
    beta1 = params.mass_leg / params.mass_hip
    com1 = params.com_from_foot / params.leg_length
    inertia1 = params.leg_inertia / (params.mass_leg * params.leg_length**2)

    def unit(s: float) -> CompassParameters:
        beta = math.exp((1 - s) * math.log(beta0) + s * math.log(beta1))
        return CompassParameters(
            mass_leg=10.0 * beta,
            mass_hip=10.0,
            slope=(1 - s) * slope0 + s * slope,
            leg_com=None if params.leg_com is None else (1 - s) * 0.5 + s * com1,
            leg_inertia=s * inertia1 * 10.0 * beta,
        )

    x = PAPER_CS_POST_IMPACT - np.array([slope0, slope0, 0.0, 0.0])
    s, ds, solves = 0.0, 0.5, 0
    while s < 1.0:
        s_next = min(1.0, s + ds)
        p_prev, p_next = unit(s), unit(s_next)
        shift = p_next.slope - p_prev.slope
        trial = x - np.array([shift, shift, 0.0, 0.0])
        solves += 1
        try:
            # intermediate cycles only seed the next solve: a looser tolerance is enough
            lc = newton_limit_cycle(compass_gait_system(p_next), Passive(), trial, tol=1e-8)
            if lc.step_length < 1e-3:
                raise LimitCycleError("degenerate")
        except LimitCycleError as exc:
            ds *= 0.5
            if ds < 1.0 / 256 or solves >= max_solves:
                raise LimitCycleError(
                    f"continuation from the paper's gait to m/M = {beta1:.4g}, slope + gamma = "
                    f"{slope:.4g} rad lost the gait at m/M = {p_next.mass_leg / 10:.4g}, "
                    f"slope + gamma = {p_next.slope:.4g} rad"
                ) from exc
            continue
        x, s, ds = lc.post_impact, s_next, min(1.0, 2.0 * ds)
    scale = math.sqrt((params.gravity / params.leg_length) / 9.8)
    return np.array([x[0] + gamma, x[1] + gamma, scale * x[2], scale * x[3]])


def find_limit_cycle(
    system: SimpleHybridSystem,
    controller: Controller,
    guess: ArrayLike | None = None,
    *,
    tol: float = 1e-11,
    max_iterations: int = 30,
    t_max: float = 10.0,
    min_step_length: float = 1e-3,
) -> LimitCycle:
    r"""The period-one limit cycle through the Poincare section, by Newton's method.

    Parameters
    ----------
    system : SimpleHybridSystem
        Must have a ``section`` (post-impact states).
    controller : Controller
    guess : (n_x,) post-impact state, optional
        Projected onto the section. By default :func:`default_guess`; if Newton fails from
        it and the closed loop is a passive walker in disguise (:func:`effective_slope`),
        :func:`continuation_guess` supplies a second guess.
    tol : float
        Convergence: ``||P_z(z) - z||_inf < tol`` (rad, rad/s).
    max_iterations : int
        Newton iterations per guess.
    t_max : s
        Longest step accepted.
    min_step_length : float
        Fraction of the leg length below which a converged cycle is the degenerate
        standing "gait" (zero inter-leg angle) and is rejected.

    Returns
    -------
    LimitCycle

    Raises
    ------
    LimitCycleError
        If no (non-degenerate) cycle is found; ``best_guess`` holds the best iterate.
    """

    def solve(x0: ArrayLike) -> LimitCycle:
        lc = newton_limit_cycle(
            system, controller, x0, tol=tol, max_iterations=max_iterations, t_max=t_max
        )
        length = system.params.leg_length if system.params is not None else 1.0
        if not abs(lc.step_length) >= min_step_length * length:
            raise LimitCycleError(
                f"Newton converged to a degenerate gait (step length {lc.step_length:.3g} m, "
                f"below {min_step_length:g} l): the biped comes to rest, no walking cycle",
                best_guess=lc.post_impact,
                residual=lc.residual,
            )
        return lc

    if guess is not None:
        return solve(guess)
    try:
        return solve(default_guess(system, controller))
    except LimitCycleError as first:
        slope = effective_slope(system, controller)
        if slope is None or system.params is None:
            raise
        try:
            x0 = continuation_guess(system.params, slope, float(getattr(controller, "gamma", 0.0)))
        except LimitCycleError as second:
            raise LimitCycleError(
                f"{first}; {second}", first.best_guess, first.residual
            ) from second
        return solve(x0)


def newton_limit_cycle(
    system: SimpleHybridSystem,
    controller: Controller,
    guess: ArrayLike,
    *,
    tol: float = 1e-11,
    max_iterations: int = 30,
    t_max: float = 10.0,
    jacobian_error_control: bool = True,
) -> LimitCycle:
    r"""Newton's method for the fixed point of the Poincare map from ``guess``.

    Parameters
    ----------
    system : SimpleHybridSystem
        Must have a ``section`` (post-impact states).
    controller : Controller
    guess : (n_x,) post-impact state
        Projected onto the section.
    tol : float
        Convergence: ``||P_z(z) - z||_inf < tol`` (rad, rad/s).
    max_iterations : int
    t_max : s
        Longest step accepted.
    jacobian_error_control : bool
        False: the variational equations ride on the state's steps (:func:`poincare_map`;
        several times cheaper with stiff feedback, the map then carries its integration
        error of ~1e-10, so ``tol`` should be ~1e-9).

    Returns
    -------
    LimitCycle

    Raises
    ------
    LimitCycleError
        If Newton does not converge (with the best iterate in ``best_guess``).
    """
    section = system.section
    if section is None:
        raise ValueError("the system has no Poincare section")
    x_guess = np.asarray(guess, dtype=float)
    if x_guess.shape != (system.n_state,) or not np.all(np.isfinite(x_guess)):
        raise ValueError(f"guess must be a finite ({system.n_state},) state, got {x_guess!r}")
    cmat, tmat = section.coordinates_jacobian(), section.chart_jacobian()
    evaluate = _section_residual(system, controller, t_max, jacobian_error_control)
    z = section.coordinates(x_guess)
    res = evaluate(z)
    if res is None:
        raise LimitCycleError(
            f"no step from the initial guess {state_to_dict(section.chart(z))} ends in an impact",
            best_guess=section.chart(z),
        )
    ev, r = res
    best = (float(np.max(np.abs(r))), z)
    for iteration in range(1, max_iterations + 1):
        dz = _newton_step(ev, r, cmat, tmat, section, best)
        norm_r = float(np.max(np.abs(r)))
        try:
            lam, trial = _step_halving(evaluate, z, dz, norm_r, tol)
        except LimitCycleError as exc:
            raise LimitCycleError(
                f"Newton line search failed at iteration {iteration} "
                f"(residual {norm_r:.3g}); no limit cycle near the guess",
                best_guess=section.chart(best[1]),
                residual=best[0],
            ) from exc
        z = z + lam * dz
        ev, r = trial
        norm = float(np.max(np.abs(r)))
        if norm < best[0]:
            best = (norm, z)
        if norm < tol:
            return _limit_cycle(system, controller, ev, iteration, norm)
    raise LimitCycleError(
        f"Newton did not converge in {max_iterations} iterations (residual {best[0]:.3g})",
        best_guess=section.chart(best[1]),
        residual=best[0],
    )


def _newton_step(
    ev: PoincareEvaluation,
    r: Array,
    cmat: Array,
    tmat: Array,
    section: LinearSection,
    best: tuple[float, Array],
) -> NDArray[Any]:
    """``dz = -(DP_z - I)^{-1} r`` with ``DP_z = C DP T``; :class:`LimitCycleError` (with the
    best iterate ``best = (residual, z)``) when ``DP_z`` has a multiplier 1."""
    assert ev.jacobian is not None
    jz = cmat @ ev.jacobian @ tmat
    eye = np.eye(tmat.shape[1])
    try:
        return np.linalg.solve(jz - eye, -r)
    except np.linalg.LinAlgError as exc:
        raise LimitCycleError(
            f"Newton step undefined (a Floquet multiplier equals 1): {exc}",
            best_guess=section.chart(best[1]),
            residual=best[0],
        ) from exc


def _section_residual(
    system: SimpleHybridSystem,
    controller: Controller,
    t_max: float,
    jacobian_error_control: bool,
) -> Callable[..., tuple[PoincareEvaluation, Array] | None]:
    """``evaluate(z, jacobian=True)``: the Poincare map at the section coordinates ``z`` and
    the residual ``P_z(z) - z``, or None when the step does not end in an impact."""
    section = system.section
    assert section is not None

    def evaluate(z: Array, jacobian: bool = True) -> tuple[PoincareEvaluation, Array] | None:
        try:
            ev = poincare_map(
                system,
                controller,
                section.chart(z),
                jacobian=jacobian,
                t_max=t_max,
                jacobian_error_control=jacobian_error_control,
            )
        except LimitCycleError:
            return None
        return ev, section.coordinates(ev.x_next) - z

    return evaluate


def _step_halving(
    evaluate: Callable[..., tuple[PoincareEvaluation, Array] | None],
    z: Array,
    dz: NDArray[Any],
    norm_r: float,
    tol: float,
) -> tuple[float, tuple[PoincareEvaluation, Array]]:
    """The Newton step length ``lam`` in 1, 1/2, 1/4, ... and its evaluation: the first whose
    step ends in an impact without raising the residual ``norm_r`` (or any, once
    ``norm_r < 10 tol``: converged to round-off). Raises :class:`LimitCycleError` below
    ``lam = 1e-4``."""
    lam = 1.0
    while True:
        # a shortened step is often rejected: its trial skips the variational
        # equations, which only the accepted point needs (they cost 2-3x the plain
        # step, measured)
        with_jacobian = lam == 1.0
        trial = evaluate(z + lam * dz, jacobian=with_jacobian)
        accept = trial is not None and (
            float(np.max(np.abs(trial[1]))) < max(norm_r, tol) or norm_r < 10 * tol
        )  # the second: converged to round-off, accept the full step
        if accept and not with_jacobian:
            trial = evaluate(z + lam * dz)
            accept = trial is not None
        if accept:
            assert trial is not None
            return lam, trial
        lam *= 0.5
        if lam < 1e-4:
            raise LimitCycleError("no step length down to 1e-4 lowers the residual")


def _limit_cycle(
    system: SimpleHybridSystem,
    controller: Controller,
    ev: PoincareEvaluation,
    iterations: int,
    residual: float,
) -> LimitCycle:
    section = system.section
    assert section is not None and ev.jacobian is not None and ev.monodromy is not None
    iv = ev.interval
    assert iv.pre_impact is not None and iv.post_impact is not None
    jz = section.coordinates_jacobian() @ ev.jacobian @ section.chart_jacobian()
    mult = np.linalg.eigvals(jz).astype(np.complex128)
    mult = mult[np.argsort(-np.abs(mult), kind="stable")]
    params = system.params
    length = step_length(params, iv.pre_impact) if params is not None else float("nan")
    return LimitCycle(
        system=system,
        controller=controller,
        pre_impact=iv.pre_impact.copy(),
        post_impact=ev.x.copy(),
        step_time=iv.duration,
        step_length=length,
        cost=dict(iv.cost),
        impact_energy_loss=float(iv.impact_energy_loss or 0.0),
        floquet_multipliers=mult,
        stable=bool(np.all(np.abs(mult) < 1.0)),
        interval=iv,
        poincare_jacobian=jz,
        monodromy=ev.monodromy,
        section_coordinates=section.coordinate_names,
        newton_iterations=iterations,
        residual=residual,
    )


def passive_limit_cycle(
    params: CompassParameters | None = None,
    *,
    model: Any = None,
    guess: ArrayLike | None = None,
) -> LimitCycle:
    """The passive walker's gait on the downhill slope ``params.slope`` (no control); with a
    ``model`` (e.g. a loaded URDF) its parameters and slope."""
    system = compass_gait_system(params, model=model)
    return find_limit_cycle(system, Passive(system.actuation), guess)


__all__ = [
    "STATE_FIELDS",
    "LimitCycle",
    "default_guess",
    "continuation_guess",
    "effective_slope",
    "find_limit_cycle",
    "newton_limit_cycle",
    "passive_limit_cycle",
]

r"""Stability-aware optimization: the gait of least cost of transport ``eta`` subject to a
bound on the spectral radius ``rho`` of its open-loop Poincare map.

Beyond the paper: minimize ``eta`` subject to ``rho <= rho_max`` on the open-loop
(time-indexed feed-forward) Poincare map, by shooting over a coarse torque profile (every
iterate is an exact limit cycle of the continuous hybrid system,
:func:`stability_aware_gait`); sweeping ``rho_max`` gives the eta-vs-stability curve.
:func:`stability_aware_optimum` runs it from any gait and records the starting point
(``compass-dmoc gait --max-spectral-radius RHO`` from the optimizer's gait;
:func:`optimize_stable_gait` is the library form).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

from ..analysis.cost_of_transport import GAUSS_W, GAUSS_X, absolute_work, gait_eta
from ..analysis.floquet import floquet_analysis
from ..control.factory import make_controller
from ..control.feedback import FeedForward
from ..control.reference import GaitReference, reference_system
from ..discrete import nodal_from_averages
from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem
from ..hybrid.limit_cycle import LimitCycle
from ..parallel import Job, run_jobs
from .optimize import optimize_gait

Array = NDArray[Any]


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
        meta={"source": "compass_dmoc.design.stable_gait.stability_aware_gait"},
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
    area-preserving spline of :mod:`compass_dmoc.control`, time-indexed, open loop). For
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
    check_spectral_radius_bound(rho_max)
    if knots < 2 or max_iterations < 0:
        raise ValueError(f"need knots >= 2 and max_iterations >= 0, got {knots}, {max_iterations}")
    system = reference_system(initial)
    n_u = initial.u.shape[1]
    ubar0 = _impulse_preserving_start(initial, knots)
    shooting = _Shooting(system, initial, knots, rho_max, min_step_length, step, penalty, executor)
    pv, it, status, msg = _trust_region(
        shooting,
        ubar0.ravel().copy(),
        rho_max,
        min_step_length,
        torque_limit,
        max_iterations,
        initial_radius,
        max_radius,
        min_radius,
        progress,
    )
    return _shooting_result(shooting, pv, it, status, msg, knots, n_u)


def _impulse_preserving_start(initial: Gait, knots: int) -> Array:
    """The initial gait's torques on ``knots`` uniform intervals, each the average of the
    torque over its interval (same impulse; 6-point Gauss-Legendre): ``(knots, n_u)``."""
    ubar0 = np.array(
        [initial.sample(t)[2] for t in (np.arange(knots) + 0.5) * initial.step_time / knots]
    )
    # impulse-preserving start: average the initial torques over each coarse interval
    ref0 = GaitReference(initial)
    edges = np.linspace(0.0, initial.step_time, knots + 1)
    for k in range(knots):
        ts = 0.5 * (edges[k] + edges[k + 1]) + 0.5 * (edges[k + 1] - edges[k]) * GAUSS_X
        ubar0[k] = 0.5 * sum(w * ref0.input(t) for w, t in zip(GAUSS_W, ts, strict=True))
    return ubar0


class _Shooting:
    """The shooting problem of :func:`stability_aware_gait`: the limit cycle of each torque
    profile ``pv`` (cached by its bytes, Newton warm-started at the last fixed point), the
    values ``(eta, rho_max - rho, d - d_min)``, their forward-difference gradient (columns
    as jobs on ``executor``) and the merit ``eta + P sum max(-c, 0)``."""

    def __init__(
        self,
        system: SimpleHybridSystem,
        initial: Gait,
        knots: int,
        rho_max: float,
        min_step_length: float,
        step: float,
        penalty: float,
        executor: Executor | None,
    ) -> None:
        self.system, self.initial, self.knots = system, initial, knots
        self.rho_max, self.min_step_length = rho_max, min_step_length
        self.step, self.penalty, self.executor = step, penalty, executor
        self.cache: dict[bytes, _ShootingValue] = {}
        self.guess = initial.start_state.copy()
        self.count = 0

    def evaluate(self, pv: Array) -> _ShootingValue:
        key = np.round(pv, 12).tobytes()
        if key in self.cache:
            return self.cache[key]
        self.count += 1
        val = _shooting_point(self.system, self.initial, pv, self.knots, self.guess)
        if val[3] is not None:
            self.guess = val[3].post_impact.copy()
        self.cache[key] = val
        return val

    def values_of(self, val: _ShootingValue) -> Array:
        eta, rho, d, _ = val
        return np.array(
            [eta if math.isfinite(eta) else 10.0, self.rho_max - rho, d - self.min_step_length]
        )

    def values(self, pv: Array) -> Array:
        return self.values_of(self.evaluate(pv))

    def gradient(self, pv: Array, f0: Array) -> Array:
        # the columns are independent jobs, each Newton from the fixed point at pv
        step, cache = self.step, self.cache
        points = [pv + step * np.eye(pv.size)[j] for j in range(pv.size)]
        todo = [p for p in points if np.round(p, 12).tobytes() not in cache]
        jobs: list[Job] = [
            (_shooting_point, (self.system, self.initial, p, self.knots, self.guess)) for p in todo
        ]
        for p, val in zip(todo, run_jobs(self.executor, jobs), strict=True):
            cache[np.round(p, 12).tobytes()] = val
        self.count += len(todo)
        g = np.empty((3, pv.size))
        for j, p in enumerate(points):
            g[:, j] = (self.values_of(cache[np.round(p, 12).tobytes()]) - f0) / step
        return g

    def merit(self, f: Array) -> float:
        return float(f[0] + self.penalty * np.sum(np.maximum(-f[1:], 0.0)))


def _trust_region(
    shooting: _Shooting,
    pv: Array,
    rho_max: float,
    min_step_length: float,
    torque_limit: float,
    max_iterations: int,
    initial_radius: float,
    max_radius: float,
    min_radius: float,
    progress: Callable[[str], None] | None,
) -> tuple[Array, int, str, str]:
    """The sequential linear programming of :func:`stability_aware_gait` from ``pv``:
    ``(last accepted pv, iterations, status, message)``."""
    penalty = shooting.penalty
    lo, hi = -torque_limit, torque_limit
    radius, status, msg, it = initial_radius, "max_iterations", "iteration limit reached", 0
    f = shooting.values(pv)
    try:
        while it < max_iterations:
            it += 1
            g = shooting.gradient(pv, f)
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
            ft = shooting.values(trial)
            if shooting.merit(ft) < shooting.merit(f) - 1e-12:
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
    return pv, it, status, msg


def _shooting_result(
    shooting: _Shooting, pv: Array, it: int, status: str, msg: str, knots: int, n_u: int
) -> StableGaitResult:
    """The result at ``pv``, or at the cheapest feasible iterate if ``pv`` is not feasible
    (``status`` ``"infeasible"`` if none is)."""
    rho_max, min_step_length = shooting.rho_max, shooting.min_step_length
    p_best = pv
    eta, rho, d, cycle = shooting.evaluate(p_best)
    if cycle is None or rho > rho_max + 1e-6 or d < min_step_length - 1e-6:
        feasible = [
            (v[0], k) for k, v in shooting.cache.items()
            if v[3] is not None and v[1] <= rho_max and v[2] >= min_step_length
        ]  # fmt: skip
        if feasible:
            _, key = min(feasible, key=lambda item: item[0])
            p_best = np.frombuffer(key, dtype=float).copy()
            eta, rho, d, cycle = shooting.evaluate(p_best)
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
        evaluations=shooting.count,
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
        :func:`~compass_dmoc.control.reference.default_interpolation`; inf: no fixed point)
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

    :func:`compass_dmoc.design.optimize.optimize_gait` with ``settings`` (a ``GaitSettings``),
    then :func:`stability_aware_optimum` from its gait with the same step-length floor and
    torque bound. Returns ``(OptimalGait, StabilityAwareOptimum)``.
    """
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

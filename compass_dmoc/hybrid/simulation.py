r"""Hybrid flow of a :class:`~compass_dmoc.hybrid.system.SimpleHybridSystem` under forced semantics.

Forced semantics (the paper, Section II): on each hybrid interval the continuous dynamics
``xdot = f(x) + g(x) u`` run until the *first* time the state reaches the guard
(``H = 0``, ``dH/dt < 0`` and the extra guard condition); the reset ``R`` is applied there
and the next interval starts.

Numerics
--------
* The dynamics are integrated by one of SciPy's ODE solvers (``DOP853`` by default,
  ``rtol = 1e-11``, ``atol = 1e-12``) stepped by hand, so that every step's dense output is
  searched for guard crossings: ``H`` is sampled at 8 sub-points of each step, and a
  downward sign change is refined by ``brentq`` on the dense output (``xtol = 1e-15`` s).
  A crossing that fails the extra guard condition (the compass gait's mid-stance scuff)
  is ignored and integration goes on.
* The costs are quadrature states integrated with the dynamics (same error control):

  .. math::

      J_1 = \int \|B u\|_2 \, dt \;[\mathrm{N\,m\,s}], \qquad
      J_2 = \int \|B u\|_2^2 \, dt \;[\mathrm{N^2\,m^2\,s}], \qquad
      W = \int \dot\theta^T B u \, dt \;[\mathrm{J}],

  over the generalized forces ``tau = B u`` (for the paper's ``B = I`` these are the
  inputs themselves). ``J_1`` is the number the paper reports (8.0032 N m s for the
  controlled-symmetries step); ``J_2`` is the squared effort DMOC minimizes; ``W`` is the
  work of the inputs (energy balance: ``E(t_1) - E(t_0) = W`` on an interval).
* With ``variational=True`` the state-transition matrix ``Phi = dx(t)/dx(t_0)`` is
  integrated alongside (``dPhi/dt = (F_x + F_u du/dx) Phi``), for the Poincare map.
* A controller whose output jumps at known step-clock times (a piecewise-constant
  replay of DMOC's interval torques) may list them in an attribute ``breakpoints``
  (increasing, s). The interval is then integrated knot to knot: the solver restarts at
  every breakpoint (no step straddles a jump, so the error control does not stall), and
  on ``[b_i, b_{i+1}]`` the controller is called with the step clock clamped into
  ``[b_i, b_{i+1})``, i.e. with the value of the segment being integrated, also at its
  right end. Jumps at fixed times add no saltation term to ``Phi``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.integrate as sint
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .system import Controller, SimpleHybridSystem

Array = NDArray[np.float64]

#: Names of the quadrature states, in the order they follow the state.
COST_FIELDS: tuple[str, str, str] = ("int_norm_u", "int_norm_u_squared", "work")
_N_COST = len(COST_FIELDS)
#: Sub-points per solver step at which the guard function is sampled.
_GUARD_SAMPLES = 8
#: Without dense output (``dense_output=False``) the guard is first sampled on the cubic
#: Hermite interpolant of the step's ends (states and rates, error ~h^4 |x^(4)| / 384, below
#: 1e-7 on the walks' steps); the step's own dense output and the exact search follow only
#: where a sample comes within this margin [units of H: m for the compass] of the guard.
_GUARD_MARGIN = 1e-3
_HERMITE_S = np.linspace(0.0, 1.0, _GUARD_SAMPLES + 1)
#: Cubic Hermite basis at the sub-points: columns weigh (y0, h f0, y1, h f1).
_HERMITE = np.stack(
    [
        2 * _HERMITE_S**3 - 3 * _HERMITE_S**2 + 1,
        _HERMITE_S**3 - 2 * _HERMITE_S**2 + _HERMITE_S,
        -2 * _HERMITE_S**3 + 3 * _HERMITE_S**2,
        _HERMITE_S**3 - _HERMITE_S**2,
    ],
    axis=1,
)


def _may_cross_guard(
    system: Any, solver: Any, t_prev: float, y_prev: Array, f_prev: Array, n: int
) -> bool:
    """Whether the Hermite interpolant of the last solver step comes within
    ``_GUARD_MARGIN`` of the guard (then the exact search runs on the step's dense output)."""
    h = solver.t - t_prev
    ends = np.stack([y_prev, h * f_prev, solver.y[:n], h * solver.f[:n]])
    near = min(float(system.unilateral_constraint(xk)) for xk in _HERMITE @ ends)
    return near <= _GUARD_MARGIN


#: A guard crossing needs the interval to have lasted this long [s] (not the reset point).
_MIN_INTERVAL = 1e-9
#: Default ODE tolerances: the reference accuracy (Poincare maps, Floquet multipliers).
REFERENCE_RTOL: float = 1e-11
REFERENCE_ATOL: float = 1e-12


@dataclass
class FlowInterval:
    """One hybrid interval ``[t0, t1]`` of a flow.

    Attributes
    ----------
    t0, t1 : s
        Start and end; ``t1`` is the impact time when ``pre_impact`` is set.
    t : (K,) s
        The solver's step times, from ``t0`` to ``t1``.
    x : (K, n_x)
        States at ``t`` (rad, rad/s for the compass gait).
    u : (K, n_u) N m
        Controller outputs at ``t`` (evaluated on first use: a walk judged by its impacts
        never reads them, and they cost one controller call per solver step).
    pre_impact, post_impact : (n_x,) or None
        ``x(t1)`` on the guard and ``R(x(t1))``; ``None`` if the interval ended otherwise.
    cost : dict
        ``int_norm_u`` [N m s], ``int_norm_u_squared`` [N^2 m^2 s], ``work`` [J] over
        the interval (see the module docstring).
    dense : scipy.integrate.OdeSolution or None
        Dense output of the augmented state (state, then the three quadratures); None for
        an interval integrated with ``dense_output=False``.
    state_transition : (n_x, n_x) or None
        ``Phi(t1) = dx(t1^-)/dx(t0)`` at fixed final time, if computed.
    impact_energy_loss : J or None
        ``T(pre_impact) - T(post_impact)``, if the system knows its kinetic energy.
    controller : the controller that drove the interval (``u = controller(t - t0, x)``)
    """

    t0: float
    t1: float
    t: Array
    x: Array
    pre_impact: Array | None
    post_impact: Array | None
    cost: dict[str, float]
    dense: Any = field(repr=False)
    controller: Controller = field(repr=False)
    state_transition: Array | None = field(default=None, repr=False)
    impact_energy_loss: float | None = None
    _u: Array | None = field(default=None, init=False, repr=False)

    @property
    def u(self) -> Array:
        """``(K, n_u)`` N m: the controller outputs at the step times ``t``."""
        if self._u is None:
            u = [np.asarray(self.controller(t - self.t0, x), dtype=float)
                 for t, x in zip(self.t, self.x, strict=True)]  # fmt: skip
            self._u = np.array(u).reshape(self.t.size, -1)
        return self._u

    @property
    def duration(self) -> float:
        """``t1 - t0`` [s]."""
        return self.t1 - self.t0

    def state(self, t: ArrayLike) -> Array:
        """States at times ``t`` in ``[t0, t1]`` (dense output), shape ``t.shape + (n_x,)``."""
        tt = np.asarray(t, dtype=float)
        if np.any(tt < self.t0 - 1e-12) or np.any(tt > self.t1 + 1e-12):
            raise ValueError(f"times must lie in [{self.t0}, {self.t1}] s")
        n = self.x.shape[1]
        y = np.asarray(self._dense()(np.clip(tt, self.t0, self.t1)))
        return np.moveaxis(y[:n], 0, -1)

    def _dense(self) -> Any:
        if self.dense is None:
            raise ValueError("this interval was integrated without dense output")
        return self.dense

    def quadratures(self, t: ArrayLike) -> Array:
        """Running cost quadratures (``COST_FIELDS``) at times ``t``, shape ``t.shape + (3,)``."""
        tt = np.clip(np.asarray(t, dtype=float), self.t0, self.t1)
        n = self.x.shape[1]
        y = np.asarray(self._dense()(tt))
        return np.moveaxis(y[n : n + _N_COST], 0, -1)


@dataclass
class HybridFlow:
    """A hybrid flow: the intervals in order, and why it stopped.

    Attributes
    ----------
    intervals : list of FlowInterval
    status : str
        ``"completed"`` (the requested number of impacts happened), ``"fell"`` (a failure
        state, e.g. the hip reached the ground), ``"no_impact"`` (``t_max`` reached without
        an impact) or ``"solver_failed"``.
    message : str
        A readable reason.
    """

    intervals: list[FlowInterval]
    status: str
    message: str

    @property
    def success(self) -> bool:
        return self.status == "completed"

    @property
    def impacts(self) -> int:
        """Number of resets applied."""
        return sum(iv.post_impact is not None for iv in self.intervals)

    @property
    def t_final(self) -> float:
        return self.intervals[-1].t1 if self.intervals else float("nan")

    @property
    def final_state(self) -> Array:
        """State at the end of the flow (after the last reset, if the flow ended with one)."""
        last = self.intervals[-1]
        return last.post_impact if last.post_impact is not None else last.x[-1]

    def total_cost(self) -> dict[str, float]:
        """Sums of the interval costs over the flow."""
        return {k: float(sum(iv.cost[k] for iv in self.intervals)) for k in COST_FIELDS}


def _solver_class(method: str) -> type:
    cls = getattr(sint, method, None)
    if not (isinstance(cls, type) and issubclass(cls, sint.OdeSolver)):
        raise ValueError(f"unknown ODE method {method!r}; use 'DOP853' or 'Radau'")
    return cls


def closed_loop_jacobian(
    system: SimpleHybridSystem,
    controller: Controller,
    t: float,
    x: Array,
    u: Array | None = None,
    du: Array | None = None,
) -> Array:
    """``A = F_x + F_u du/dx`` (n_x, n_x) of the closed loop at step-clock time ``t``.

    Uses the controller's exact ``jacobian``; if it returns ``None``, central differences
    with step ``1e-6`` (relative) replace it. ``u = controller(t, x)`` and ``du/dx`` may be
    passed in.
    """
    if u is None:
        u = np.asarray(controller(t, x), dtype=float)
    fx, fu = system.vector_field_jacobian(x, u)
    if du is None:
        du = controller.jacobian(t, x)
    if du is None:
        du = np.empty((u.size, x.size))
        for j in range(x.size):
            h = 1e-6 * max(1.0, abs(x[j]))
            e = np.zeros(x.size)
            e[j] = h
            du[:, j] = (np.asarray(controller(t, x + e)) - np.asarray(controller(t, x - e))) / (
                2 * h
            )
    return np.asarray(fx + fu @ du)


def _segment_breaks(controller: Controller, t0: float, t_end: float) -> list[float]:
    """The controller's ``breakpoints`` (step clock, s) that fall inside ``(t0, t_end)``."""
    breaks = getattr(controller, "breakpoints", None)
    if breaks is None:
        return []
    clock = sorted(float(b) for b in np.asarray(breaks, dtype=float).ravel())
    return [b for b in clock if t0 < t0 + b < t_end]


def _augmented_rhs(
    system: SimpleHybridSystem,
    controller: Controller,
    t0: float,
    seg: list[float],
    variational: bool,
) -> Callable[[float, Array], Array]:
    """``dy/dt`` of the augmented state ``y = (x, J_1, J_2, W[, vec Phi])`` (module docstring).

    The controller sees the step clock ``t - t0`` clamped into ``seg`` (the segment between
    breakpoints being integrated; the caller moves it).
    """
    n, b = system.n_state, np.asarray(system.input_map, dtype=float)
    n_y = n + _N_COST + (n * n if variational else 0)
    # a controller that gives u and du/dx from one evaluation saves one per stage
    both = getattr(controller, "value_and_jacobian", None) if variational else None

    def rhs(t: float, y: Array) -> Array:
        x = y[:n]
        s = min(max(t - t0, seg[0]), seg[1])
        du = None
        if both is not None:
            u, du = both(s, x)
            u = np.asarray(u, dtype=float)
        else:
            u = np.asarray(controller(s, x), dtype=float)
        tau = b @ u
        tau_sq = float(tau @ tau)
        dy = np.empty(n_y)
        dy[:n] = system.vector_field(x, u)
        dy[n] = math.sqrt(tau_sq)
        dy[n + 1] = tau_sq
        dy[n + 2] = float(x[n // 2 :] @ tau)
        if variational:
            a = closed_loop_jacobian(system, controller, s, x, u, du)
            dy[n + _N_COST :] = (a @ y[n + _N_COST :].reshape(n, n)).ravel()
        return dy

    return rhs


def _guard_crossing(
    system: SimpleHybridSystem, dense: Any, t_prev: float, t_next: float, t0: float
) -> float | None:
    """The first downward zero of ``H`` on the step ``[t_prev, t_next]`` (dense output
    ``dense``) that is at least ``_MIN_INTERVAL`` after ``t0`` and meets the guard
    condition, or None: ``H`` at ``_GUARD_SAMPLES`` sub-steps, then ``brentq``."""
    n = system.n_state

    def guard_fn(t: float) -> float:
        return float(system.unilateral_constraint(np.asarray(dense(t))[:n]))

    sub = np.linspace(t_prev, t_next, _GUARD_SAMPLES + 1)
    x_sub = np.asarray(dense(sub))[:n]  # one call for all sub-points
    hs = [float(system.unilateral_constraint(x_sub[:, k])) for k in range(sub.size)]
    for i in range(_GUARD_SAMPLES):
        if not (hs[i] > 0.0 >= hs[i + 1]):
            continue
        root = brentq(guard_fn, sub[i], sub[i + 1], xtol=1e-15, rtol=1e-15)
        if root - t0 < _MIN_INTERVAL:
            continue
        if system.guard_condition(np.asarray(dense(root))[:n]):
            return float(root)
    return None


def _flow_interval(
    controller: Controller,
    t0: float,
    ts: list[float],
    ys: list[Array],
    interps: list[Any],
    status: str,
    n: int,
    variational: bool,
    dense_output: bool,
) -> FlowInterval:
    """The :class:`FlowInterval` of the integrated steps (times ``ts``, augmented states
    ``ys``, dense outputs ``interps``)."""
    t_arr = np.asarray(ts)
    y_arr = np.asarray(ys)
    x_arr = y_arr[:, :n]
    cost = {k: float(y_arr[-1, n + i]) for i, k in enumerate(COST_FIELDS)}
    if len(ts) < 2:
        raise RuntimeError("the ODE solver took no step")  # pragma: no cover
    dense_sol = sint.OdeSolution(t_arr, interps) if dense_output else None
    phi = y_arr[-1, n + _N_COST :].reshape(n, n).copy() if variational else None
    return FlowInterval(
        t0=float(t0),
        t1=float(t_arr[-1]),
        t=t_arr,
        x=x_arr,
        pre_impact=x_arr[-1].copy() if status == "impact" else None,
        post_impact=None,
        cost=cost,
        dense=dense_sol,
        controller=controller,
        state_transition=phi,
    )


def _augmented_start(
    x0: Array, n_y: int, variational: bool, atol: float, variational_error_control: bool
) -> tuple[Array, Array]:
    """``y(t0) = (x0, 0, 0, 0[, vec I])`` and the absolute tolerance of each entry of ``y``."""
    n = x0.size
    y0 = np.zeros(n_y)
    y0[:n] = x0
    if variational:
        y0[n + _N_COST :] = np.eye(n).ravel()
    tolerance = np.full(n_y, float(atol))
    if not variational_error_control:
        # the step size follows the state and the quadratures; Phi rides on those steps
        tolerance[n + _N_COST :] = np.inf
    return y0, tolerance


# About 80 lines, half of them signature and docstring: one stepping loop (restarts at the
# controller's breakpoints, guard detection per step, failure), kept in one place so that
# the order of the events that end an interval reads at once.
def integrate_interval(
    system: SimpleHybridSystem,
    controller: Controller,
    x0: ArrayLike,
    t0: float = 0.0,
    t_end: float = 10.0,
    *,
    variational: bool = False,
    rtol: float = REFERENCE_RTOL,
    atol: float = REFERENCE_ATOL,
    method: str = "DOP853",
    dense_output: bool = True,
    variational_error_control: bool = True,
) -> tuple[FlowInterval, str, str]:
    """Integrate one hybrid interval from ``(t0, x0)`` to the first guard crossing.

    Returns ``(interval, status, message)`` with status ``"impact"``, ``"fell"``,
    ``"no_impact"`` (reached ``t_end``) or ``"solver_failed"``. The reset is *not*
    applied to ``interval`` here; :func:`simulate_hybrid` does that.
    ``dense_output=False``: the interval keeps no dense output (``dense`` is None; for a
    walk judged by its impacts), and a step's dense output is only built where the guard
    comes near (``_GUARD_MARGIN``); the impacts found are the same.
    ``variational_error_control=False``: the step size is chosen on the state and the
    quadratures alone and ``Phi`` is integrated on those steps (with stiff feedback the
    error control of ``Phi`` takes up to 5x the steps the state needs; the state is then
    accurate to its tolerance, not far beyond it).
    """
    x0 = np.asarray(x0, dtype=float).reshape(system.n_state)
    n = system.n_state
    n_y = n + _N_COST + (n * n if variational else 0)

    # segment of the step clock being integrated (the whole interval without breakpoints)
    seg = [-np.inf, np.inf]
    breaks = _segment_breaks(controller, t0, t_end)
    rhs = _augmented_rhs(system, controller, t0, seg, variational)

    y0, tolerance = _augmented_start(x0, n_y, variational, atol, variational_error_control)
    solver_class = _solver_class(method)

    def start_segment(i: int, t_start: float, y_start: Array) -> Any:
        # clamp the clock with the breakpoints themselves (t0 + b - t0 may round below b)
        seg[0] = -np.inf if i == 0 else breaks[i - 1]
        seg[1] = np.inf if i == len(breaks) else float(np.nextafter(breaks[i], -np.inf))
        bound = t_end if i == len(breaks) else t0 + breaks[i]
        return solver_class(rhs, t_start, y_start, t_bound=bound, rtol=rtol, atol=tolerance)

    segment = 0
    solver = start_segment(segment, t0, y0)
    ts, ys, interps = [t0], [y0], []
    status, message = "no_impact", f"no impact within t_max = {t_end:.6g} s"
    while True:
        if solver.status == "finished" and segment < len(breaks):
            segment += 1  # a breakpoint: restart the solver there
            solver = start_segment(segment, solver.t, solver.y.copy())
        if solver.status != "running":
            break
        t_prev = solver.t
        y_prev, f_prev = solver.y[:n].copy(), solver.f[:n].copy()
        msg = solver.step()
        if solver.status == "failed":
            status, message = "solver_failed", f"ODE solver failed at t = {t_prev:.6g} s: {msg}"
            break
        if dense_output or _may_cross_guard(system, solver, t_prev, y_prev, f_prev, n):
            dense = solver.dense_output()
            t_hit = _guard_crossing(system, dense, t_prev, solver.t, t0)
            if t_hit is not None:
                interps.append(dense)
                ts.append(t_hit)
                ys.append(np.asarray(dense(t_hit)))
                status, message = "impact", f"impact at t = {t_hit:.10g} s"
                break
            if dense_output:
                interps.append(dense)
        ts.append(solver.t)
        ys.append(solver.y.copy())
        reason = system.failure(solver.y[:n])
        if reason is not None:
            status, message = "fell", f"{reason} (t = {solver.t:.6g} s)"
            break

    interval = _flow_interval(controller, t0, ts, ys, interps, status, n, variational, dense_output)
    return interval, status, message


def apply_reset(system: SimpleHybridSystem, interval: FlowInterval) -> Array:
    """``x^+ = R(x^-)`` at the end of an interval that ended in an impact: sets the
    interval's ``post_impact`` and ``impact_energy_loss = T(x^-) - T(x^+)`` [J] (when the
    system has ``kinetic_energy``) and returns ``x^+``."""
    assert interval.pre_impact is not None
    interval.post_impact = np.asarray(system.reset(interval.pre_impact), dtype=float)
    if system.kinetic_energy is not None:
        interval.impact_energy_loss = float(
            system.kinetic_energy(interval.pre_impact) - system.kinetic_energy(interval.post_impact)
        )
    return interval.post_impact


def simulate_hybrid(
    system: SimpleHybridSystem,
    controller: Controller,
    x0: ArrayLike,
    *,
    n_steps: int = 1,
    t_max: float = 10.0,
    t0: float = 0.0,
    variational: bool = False,
    rtol: float = REFERENCE_RTOL,
    atol: float = REFERENCE_ATOL,
    method: str = "DOP853",
    dense_output: bool = True,
) -> HybridFlow:
    """Simulate the closed-loop hybrid flow from ``x0`` for ``n_steps`` impacts.

    Parameters
    ----------
    system : SimpleHybridSystem
    controller : Controller
        ``u = controller(s, x)`` with ``s`` the time since the last reset.
    x0 : (n_x,)
        Initial state (for a gait: a post-impact state).
    n_steps : int
        Stop after this many resets (status ``"completed"``).
    t_max : s
        Final time of the whole flow; reaching it without the requested impacts gives
        status ``"no_impact"``.
    variational : bool
        Also integrate the state-transition matrix of each interval.
    rtol, atol, method
        ODE solver settings (see the module docstring).
    dense_output : bool
        Keep each interval's dense output (False: a walk judged by its impacts, see
        :func:`integrate_interval`).

    Returns
    -------
    HybridFlow
        Never raises for a failing gait: a fall or a missing impact is a status.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if not t_max > t0:
        raise ValueError(f"t_max must exceed t0 = {t0}, got {t_max}")
    x = np.asarray(x0, dtype=float).reshape(system.n_state)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"initial state must be finite, got {x}")
    intervals: list[FlowInterval] = []
    t = float(t0)
    status, message = "completed", ""
    for _ in range(n_steps):
        if t >= t_max:
            status, message = "no_impact", f"reached t_max = {t_max:.6g} s at an impact"
            break
        interval, st, msg = integrate_interval(
            system,
            controller,
            x,
            t,
            t_max,
            variational=variational,
            rtol=rtol,
            atol=atol,
            method=method,
            dense_output=dense_output,
        )
        intervals.append(interval)
        if st != "impact":
            status, message = st, msg
            break
        x, t = apply_reset(system, interval), interval.t1
    if status == "completed":
        message = f"{len(intervals)} impact(s), last at t = {t:.10g} s"
    return HybridFlow(intervals=intervals, status=status, message=message)

r"""Gains by LQR: the time-varying LQR tracker (:class:`TimeVaryingLQR`) with gains from
the periodic discrete-time Riccati equation on the lifted step-to-step map
(:func:`lqr_design`), linearized along the closed loop's limit cycle (or the gait).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import PPoly
from scipy.linalg import expm

from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem
from .feedback import FeedForward, check_torque_limit, saturate
from .gains import PDGains, actuated_rows, closed_loop_cycle
from .reference import (
    GaitReference,
    ScalarPPoly,
    check_interpolation,
    default_interpolation,
    quintic_spline,
    reference_system,
)

Array = NDArray[Any]


@dataclass(frozen=True)
class LQRWeights:
    """Weights of :func:`lqr_design` (continuous-time densities, scaled by the sub-step).

    Attributes
    ----------
    q : (4,) state weights on (theta_s, theta_ns, dtheta_s, dtheta_ns) errors
        [1/(rad^2 s), 1/(rad^2 s), s/rad^2, s/rad^2]
    r : input weight [1/(N^2 m^2 s)], the same for every actuator

    The defaults (errors of 0.01 rad or 0.1 rad/s cost as much as 1 N m) were picked on the
    interval-work optimum of the fully actuated gait (``optimal-full`` before the endpoint-
    power cost): rho 0.08 at a tracking cost within 1 % of the open-loop one;
    ``r = 0.01`` gives rho 1e-3 with twice the gains.
    """

    q: tuple[float, float, float, float] = (1.0e4, 1.0e4, 1.0e2, 1.0e2)
    r: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"q_state": list(self.q), "r_input": self.r}


#: Nominal orbits :func:`lqr_design` linearizes along.
LQR_ORBITS: tuple[str, ...] = ("cycle", "gait")


@dataclass
class LQRDesign:
    """Result of :func:`lqr_design`: time-varying LQR gains along one step.

    Attributes
    ----------
    times : (M,) s, step-clock times at which the gains are given (sub-interval midpoints)
    gains : (M, n_u, 4) N m/rad, N m s/rad; ``u = u_ff + K(t) (x_ref(t) - x)``
    state_times : (K,) s and states : (K, 4) rad, rad/s: the nominal orbit ``x_ref``
    segment_ends : (S,) s, ends of the pieces of ``x_ref`` (the torque knots and the
        step end): ``x_ref`` is interpolated piece by piece
    orbit : "cycle" (the open-loop limit cycle of the feed-forward torques) or "gait"
    step_time : s, duration of the nominal step
    riccati_periods : periods of the backward Riccati recursion until it was periodic
    converged : the recursion reached ``tol``
    predicted_multipliers : (3,) complex, eigenvalues of the LQR closed loop's linearized
        step-to-step map (largest modulus first; the fourth, structurally zero, dropped)
    open_loop_multipliers : (3,) complex, the same for ``K = 0`` (the feed-forward replay)
    weights : LQRWeights
    interpolation : feed-forward torque ("spline" or "piecewise-constant")
    """

    times: Array
    gains: Array
    state_times: Array
    states: Array
    segment_ends: Array
    orbit: str
    step_time: float
    riccati_periods: int
    converged: bool
    predicted_multipliers: NDArray[np.complex128]
    open_loop_multipliers: NDArray[np.complex128]
    weights: LQRWeights
    interpolation: str

    def pd_projection(self, actuation: str) -> PDGains:
        """Constant joint PD gains closest (least squares over the step) to ``K(t)``:
        ``kp_j = mean_t K_j(t)[:2] . (SA)_j / |(SA)_j|^2``, ``kd_j`` likewise with the rates.
        A summary of the LQR gains in the units of :class:`PDGains`, not a substitute."""
        sa = actuated_rows(actuation)
        kbar = self.gains.mean(axis=0)
        norm = np.sum(sa * sa, axis=1)
        kp = np.sum(kbar[:, :2] * sa, axis=1) / norm
        kd = np.sum(kbar[:, 2:] * sa, axis=1) / norm
        return PDGains(kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd))

    def to_dict(self) -> dict[str, Any]:
        def gains_at(frac: float) -> list[list[float]]:
            i = min(int(frac * len(self.times)), len(self.times) - 1)
            return np.asarray(self.gains[i]).tolist()

        return {
            "method": "periodic discrete-time LQR (backward Riccati recursion over the lifted "
            "step, impact jump DR (I - f n^T / n.f)) on the linearization along the orbit",
            "orbit": self.orbit,
            "weights": self.weights.to_dict(),
            "interpolation": self.interpolation,
            "sub_intervals": int(len(self.times)),
            "riccati_periods": self.riccati_periods,
            "converged": self.converged,
            "gains_start_N_m_per_rad": gains_at(0.0),
            "gains_mid_step_N_m_per_rad": gains_at(0.5),
            "gains_mean_N_m_per_rad": np.asarray(self.gains.mean(axis=0)).tolist(),
            "gain_columns": ["theta_s", "theta_ns", "dtheta_s", "dtheta_ns"],
            "predicted_moduli": [float(abs(z)) for z in self.predicted_multipliers],
            "open_loop_predicted_moduli": [float(abs(z)) for z in self.open_loop_multipliers],
        }


def _zoh(a: Array, b: Array, h: float) -> tuple[Array, Array]:
    """Zero-order-hold discretization ``(expm(A h), int_0^h expm(A s) ds B)``."""
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = expm(big * h)
    return e[:n, :n], e[:n, n:]


def _piecewise_quintic(times: Array, states: Array, ends: Array) -> PPoly:
    """``states`` (K, d) at ``times`` interpolated piece by piece between the ``ends`` (a
    quintic per piece through its samples, ends included), joined into one PPoly."""
    cs, xs = [], []
    lo = float(times[0])
    for hi in ends:
        sel = (times >= lo - 1e-15) & (times <= hi + 1e-15)
        pp = quintic_spline(times[sel], states[sel])
        cs.append(pp.c)
        xs.append(pp.x[:-1])
        lo = float(hi)
    xs.append(np.array([float(ends[-1])]))
    return PPoly(np.concatenate(cs, axis=1), np.concatenate(xs))


# Over 80 lines with its docstring, which states the periodic Riccati recursion, its
# discretization and units in full; the body is about 40 lines.
def lqr_design(
    gait: Gait,
    *,
    system: SimpleHybridSystem | None = None,
    weights: LQRWeights | None = None,
    interpolation: str | None = None,
    orbit: str = "cycle",
    sub_intervals: int | None = None,
    max_periods: int = 500,
    tol: float = 1e-10,
) -> LQRDesign:
    r"""Time-varying LQR gains that make a gait the attractor of a time-indexed tracker.

    Nominal orbit ``x_ref(t)``, ``t in [0, T]`` (``orbit``):

    * ``"cycle"`` (default): the limit cycle of the open-loop replay of the gait's torques
      (:class:`FeedForward`, Newton on the Poincare map, which finds it stable or not). It
      is an exact periodic solution of the continuous hybrid system, so the tracker's
      feedback vanishes on it: the closed loop walks the same cycle at the same cost of
      transport as the replay, only stabilized. A DMOC gait's nodes differ from it by the
      discretization error (0.03 rad/s on the interval-work optimum, N = 24);
    * ``"gait"``: the gait's own nodes (``T`` its step time); falls back to this when the
      replay has no limit cycle.

    Linearize along the orbit: on each of ``M`` sub-intervals ``[s_i, s_{i+1}]`` (every
    torque interval cut into ``sub_intervals`` pieces, default ``ceil(200 / N)``) the
    deviation ``e = x - x_ref`` obeys ``de/dt = A e + B v`` (``A = F_x``, ``B = F_u`` at
    the orbit and the feed-forward torque at the midpoint), discretized by zero-order
    hold, ``e_{i+1} = Phi_i e_i + Gamma_i v_i``. The heel strike maps the deviation at the
    nominal impact time to the deviation after the reset (the step clock restarts there):

    .. math::

        e^+ = J e^-, \qquad J = DR\,\Big(I - \frac{f^- n^T}{n^T f^-}\Big),

    ``n = dH/dx`` and ``f^-`` the vector field at the nominal pre-impact state: the lifted
    step-to-step map of the linearized Poincare map (with ``v = 0`` its eigenvalues are
    the open-loop Floquet multipliers, up to the sub-step discretization). The
    discrete-time LQR ``min sum_i e_i^T Q h_i e_i + v_i^T R h_i v_i`` over infinitely many
    steps has the periodic Riccati solution

    .. math::

        P_M = J^T P_0 J, \qquad K_i = (R h_i + \Gamma_i^T P_{i+1} \Gamma_i)^{-1}
        \Gamma_i^T P_{i+1} \Phi_i, \qquad
        P_i = Q h_i + \Phi_i^T P_{i+1} (\Phi_i - \Gamma_i K_i),

    iterated backward over whole steps until ``P_0`` repeats to ``tol`` (relative).
    :class:`TimeVaryingLQR` applies ``v = -K(t) e`` with ``K(t)`` a smooth spline through
    the ``K_i`` at the sub-interval midpoints. ``interpolation`` defaults to
    :func:`default_interpolation`.
    """
    reference = GaitReference(gait)
    system = system or reference_system(gait)
    weights = weights or LQRWeights()
    interpolation = check_interpolation(interpolation or default_interpolation(gait))
    if orbit not in LQR_ORBITS:
        raise ValueError(f"orbit must be one of {', '.join(LQR_ORBITS)}, got {orbit!r}")
    if sub_intervals is None:
        sub_intervals = max(1, math.ceil(200 / gait.intervals))
    if sub_intervals < 1:
        raise ValueError(f"sub_intervals must be >= 1, got {sub_intervals}")
    piecewise = interpolation == "piecewise-constant"

    def u_ff(t: float) -> Array:
        return reference.interval_input(t) if piecewise else reference.input(t)

    orbit, t_end, ends, per_piece, samples, states, x_minus = _nominal_orbit(
        gait, reference, system, orbit, interpolation, sub_intervals
    )
    orbit_pp = ScalarPPoly(_piecewise_quintic(samples, states, ends))
    phis, gammas, mids, hs = _linearize_along(system, orbit_pp, u_ff, _grid(ends, per_piece))
    jump = _impact_jump(system, x_minus, u_ff(t_end))
    gains, periods, converged = _periodic_riccati(phis, gammas, hs, jump, weights, max_periods, tol)
    return LQRDesign(
        times=np.asarray(mids),
        gains=gains,
        state_times=samples,
        states=states,
        segment_ends=ends,
        orbit=orbit,
        step_time=t_end,
        riccati_periods=periods,
        converged=converged,
        predicted_multipliers=_step_map_multipliers(phis, gammas, jump, gains),
        open_loop_multipliers=_step_map_multipliers(phis, gammas, jump, np.zeros_like(gains)),
        weights=weights,
        interpolation=interpolation,
    )


def _nominal_orbit(
    gait: Gait,
    reference: GaitReference,
    system: SimpleHybridSystem,
    orbit: str,
    interpolation: str,
    sub_intervals: int,
) -> tuple[str, float, Array, int, Array, Array, Array]:
    """The orbit :func:`lqr_design` linearizes along: ``(orbit, T, piece ends, sub-intervals
    per piece, sample times, states at them, pre-impact state)``; ``orbit`` falls back to
    ``"gait"`` when the replay has no limit cycle."""
    piecewise = interpolation == "piecewise-constant"
    cycle = None
    if orbit == "cycle":
        cycle = closed_loop_cycle(
            system, FeedForward(reference, "time", interpolation), gait.start_state
        )
        if cycle is None:
            orbit = "gait"
    # pieces of the orbit: with piecewise-constant torques the orbit's acceleration jumps
    # at the knots, so it is interpolated knot to knot; a spline torque gives a smooth orbit
    t_end = float(cycle.step_time) if cycle is not None else float(gait.step_time)
    if piecewise:
        ends = np.array([*(float(t) for t in gait.time[1:] if t < t_end - 1e-9), t_end])
        per_piece = sub_intervals
    else:
        ends = np.array([t_end])
        per_piece = sub_intervals * gait.intervals
    samples = _grid(ends, max(5, per_piece))  # >= 6 points per piece for a quintic
    if cycle is not None:
        states = np.asarray(cycle.interval.state(samples))
        x_minus = np.asarray(cycle.pre_impact, dtype=float)
    else:
        states = np.array([np.concatenate(reference.state(t)) for t in samples])
        x_minus = gait.end_state
    return orbit, t_end, ends, per_piece, samples, states, x_minus


def _grid(ends: Array, n: int) -> Array:
    """``n`` uniform sub-intervals on each piece ``[ends[i-1], ends[i]]`` (from 0), joined."""
    starts = np.concatenate([[0.0], ends[:-1]])
    frac = np.arange(n) / n
    pieces = [a + frac * (b - a) for a, b in zip(starts, ends, strict=True)]
    return np.concatenate([*pieces, ends[-1:]])


def _linearize_along(
    system: SimpleHybridSystem,
    orbit_pp: ScalarPPoly,
    u_ff: Callable[[float], Array],
    lqr_grid: Array,
) -> tuple[list[Array], list[Array], list[float], list[float]]:
    """``(Phi_i, Gamma_i, midpoints, h_i)``: the zero-order-hold discretization of
    ``de/dt = A e + B v`` on each sub-interval of ``lqr_grid``, ``A = F_x``, ``B = F_u`` at
    the orbit ``orbit_pp`` and the feed-forward torque ``u_ff`` at the midpoint."""
    phis, gammas, mids, hs = [], [], [], []
    for a, b in zip(lqr_grid[:-1], lqr_grid[1:], strict=True):
        mid, h = 0.5 * (a + b), b - a
        fx, fu = system.vector_field_jacobian(orbit_pp.eval(mid)[0], u_ff(mid))
        phi, gam = _zoh(np.asarray(fx), np.asarray(fu), h)
        phis.append(phi)
        gammas.append(gam)
        mids.append(mid)
        hs.append(h)
    return phis, gammas, mids, hs


def _impact_jump(system: SimpleHybridSystem, x_minus: Array, u_minus: Array) -> Array:
    """``J = DR (I - f^- n^T / (n^T f^-))``: the deviation at the nominal impact time to the
    deviation after the reset (:func:`lqr_design`), at the pre-impact state ``x_minus``."""
    f_minus = np.asarray(system.vector_field(x_minus, u_minus), dtype=float)
    n_vec = np.asarray(system.unilateral_constraint_gradient(x_minus), dtype=float)
    return np.asarray(system.reset_jacobian(x_minus), dtype=float) @ (
        np.eye(4) - np.outer(f_minus, n_vec) / float(n_vec @ f_minus)
    )


def _periodic_riccati(
    phis: list[Array],
    gammas: list[Array],
    hs: list[float],
    jump: Array,
    weights: LQRWeights,
    max_periods: int,
    tol: float,
) -> tuple[Array, int, bool]:
    """``(K_i, periods, converged)``: the periodic Riccati recursion of :func:`lqr_design`
    iterated backward over whole steps until ``P_0`` repeats to ``tol`` (relative)."""
    q_mat = np.diag(np.asarray(weights.q, dtype=float))
    n_u = gammas[0].shape[1]
    r_mat = weights.r * np.eye(n_u)
    p0 = q_mat.copy()
    gains = np.zeros((len(phis), n_u, 4))
    converged, periods = False, 0
    while periods < max_periods:
        periods += 1
        p = jump.T @ p0 @ jump
        for i in range(len(phis) - 1, -1, -1):
            phi, gam, h = phis[i], gammas[i], hs[i]
            pg = p @ gam
            k_i = np.linalg.solve(r_mat * h + gam.T @ pg, pg.T @ phi)
            gains[i] = k_i
            p = q_mat * h + phi.T @ p @ (phi - gam @ k_i)
            p = 0.5 * (p + p.T)
        change = float(np.max(np.abs(p - p0)) / max(1.0, float(np.max(np.abs(p)))))
        p0 = p
        if change < tol:
            converged = True
            break
    return gains, periods, converged


def _step_map_multipliers(
    phis: list[Array], gammas: list[Array], jump: Array, k: Array
) -> NDArray[np.complex128]:
    """The three largest eigenvalues of the lifted step-to-step map
    ``J prod_i (Phi_i - Gamma_i K_i)`` (by modulus, descending)."""
    m = np.eye(4)
    for i in range(len(phis)):
        m = (phis[i] - gammas[i] @ k[i]) @ m
    ev = np.asarray(np.linalg.eigvals(jump @ m), dtype=complex)
    return np.asarray(ev[np.argsort(-np.abs(ev))][:3], dtype=np.complex128)


class TimeVaryingLQR:
    r"""Feed-forward plus time-varying LQR state feedback (:func:`lqr_design`),

    .. math::

        u = u_\mathrm{ff}(t) + K(t)\,(x_\mathrm{ref}(t) - x), \qquad du/dx = -K(t),

    ``x_ref`` the design's nominal orbit (interpolated piece by piece between the torque
    knots), ``K(t)`` a C4 spline through the design's gains, both continued past the ends
    as the reference signals. ``u_ff`` interpolated as the design's ``interpolation``
    (then :attr:`breakpoints` are the knots and the orbit's piece ends). Name
    ``"lqr-time"``.
    """

    name = "lqr-time"

    def __init__(
        self,
        reference: GaitReference | Gait,
        design: LQRDesign,
        torque_limit: float | None = None,
    ) -> None:
        self.reference = (
            reference if isinstance(reference, GaitReference) else GaitReference(reference)
        )
        self.actuation = self.reference.gait.actuation
        self.design = design
        self.interpolation = design.interpolation
        self.torque_limit = check_torque_limit(torque_limit)
        self._piecewise = design.interpolation == "piecewise-constant"
        # the orbit's pieces join with a kink at the knots: integrate knot to knot always
        self.breakpoints: Array | None = np.unique(
            np.concatenate([design.segment_ends[:-1], self.reference.interior_knots])
            if self._piecewise
            else design.segment_ends[:-1]
        )
        self._k = ScalarPPoly(quintic_spline(design.times, design.gains))
        self._x = ScalarPPoly(
            _piecewise_quintic(design.state_times, design.states, design.segment_ends)
        )
        self._shape = design.gains.shape[1:]

    @property
    def gains(self) -> dict[str, Any]:
        return {**self.design.to_dict(), "torque_limit_N_m": self.torque_limit}

    def gain(self, t: float) -> Array:
        """``K(t)`` (n_u, 4)."""
        return self._k.eval(t)[0].reshape(self._shape)

    def orbit(self, t: float) -> Array:
        """``x_ref(t)`` (4,) rad, rad/s."""
        return self._x.eval(t)[0]

    def _unsaturated(self, t: float, x: Array, gain: Array | None = None) -> Array:
        u_ff = self.reference.interval_input(t) if self._piecewise else self.reference.input(t)
        k = self.gain(t) if gain is None else gain
        return np.asarray(u_ff + k @ (self.orbit(t) - x))

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return saturate(self._unsaturated(t, np.asarray(x, dtype=float)), self.torque_limit)

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        return self.value_and_jacobian(t, x)[1]

    def value_and_jacobian(self, t: float, x: ArrayLike) -> tuple[Array, Array]:
        """``(u, du/dx)`` with one lookup of ``K(t)`` (the variational equations need both)."""
        k = self.gain(t)
        u = self._unsaturated(t, np.asarray(x, dtype=float), k)
        jac = -k
        if self.torque_limit is not None:
            jac[np.abs(u) > self.torque_limit] = 0.0
        return saturate(u, self.torque_limit), np.asarray(jac)

    def __repr__(self) -> str:
        return f"TimeVaryingLQR({self.reference.gait.name!r}, {self.design.weights})"

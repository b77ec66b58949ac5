r"""Discrete mechanics of the compass biped: midpoint discrete Lagrangian, forced discrete
Euler-Lagrange equations, discrete Legendre transforms and a variational integrator.

The paper's section III (after Marsden & West). On each interval ``[t_k, t_k + h]`` the
action is approximated by the midpoint rule

.. math::

    L_d(q_k, q_{k+1}) = h\,L\Big(\frac{q_k + q_{k+1}}{2}, \frac{q_{k+1} - q_k}{h}\Big),
    \qquad L(q, \dot q) = \tfrac12 \dot q^T M(q) \dot q - V(q),

and the forcing by the left and right discrete forces
``u_k^- = u_k^+ = (h/4) B (u_k + u_{k+1})`` (generalized forces, ``B`` the input map).
With ``m = (q_0 + q_1)/2``, ``v = (q_1 - q_0)/h``, ``w_a(m, v) = v^T (dM/dq_a)(m) v``:

.. math::

    D_1 L_d = \tfrac h4 w - \tfrac h2 N(m) - M(m) v, \qquad
    D_2 L_d = \tfrac h4 w - \tfrac h2 N(m) + M(m) v.

Forced discrete Euler-Lagrange (DEL) equations at the interior nodes ``k = 1..N-1``::

    D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) + u_{k-1}^+ + u_k^- = 0,

discrete Legendre transforms ``p_k^- = -D1 L_d(q_k, q_{k+1}) - u_k^-`` and
``p_{k+1}^+ = D2 L_d(q_k, q_{k+1}) + u_k^+``, and the boundary conditions that equate
them with the continuous momenta ``M(q) dq`` at ``t = 0`` and ``t = T``::

    M(q(0)) dq(0) + D1 L_d(q_0, q_1) + u_0^- = 0,
    -M(q(T)) dq(T) + D2 L_d(q_{N-1}, q_N) + u_{N-1}^+ = 0.

(The paper prints ``D1`` in the end condition; the Legendre transform has ``D2``.)

Every function is vectorized over intervals: ``q0``, ``q1`` of shape ``(..., 2)``.
Values work with any model of :mod:`compass_dmoc.model` (the Pinocchio model gives
``dM/dq`` state by state through ``mass_matrix_jacobian``); first and second
derivatives need the analytic model's ``mass_matrix_derivatives`` (orders 2 and 3) and
``gravity_hessian``, which Pinocchio 4.1's Python bindings do not expose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "VariationalIntegration",
    "D1_discrete_lagrangian",
    "D2_discrete_lagrangian",
    "boundary_residuals",
    "discrete_euler_lagrange_residuals",
    "discrete_forces",
    "discrete_lagrangian",
    "discrete_legendre_transforms",
    "midpoint_and_velocity",
    "nodal_from_averages",
    "nodal_momenta",
    "nodal_velocities",
    "slot_derivative_hessians",
    "slot_derivative_jacobians",
    "slot_parts",
    "variational_integrator",
]


def midpoint_and_velocity(q0: ArrayLike, q1: ArrayLike, h: float) -> tuple[Array, Array]:
    """``m = (q0 + q1)/2`` [rad] and ``v = (q1 - q0)/h`` [rad/s], the midpoint rule's
    configuration and velocity on each interval, each ``(..., 2)``."""
    q0a = np.asarray(q0, dtype=float)
    q1a = np.asarray(q1, dtype=float)
    if q0a.shape[-1:] != (2,) or q1a.shape[-1:] != (2,):
        raise ValueError(
            f"q0 and q1 must have a last axis of size 2 (theta_s, theta_ns), got shapes "
            f"{q0a.shape} and {q1a.shape}"
        )
    if not h > 0.0:
        raise ValueError(f"time step h must be > 0 s, got {h}")
    return 0.5 * (q0a + q1a), (q1a - q0a) / h


def _mass_matrix_gradient(model: Any, q: Array) -> Array:
    """``dM/dq`` with entry ``[..., i, j, a] = d M_ij / d q_a``, shape ``(..., 2, 2, 2)``."""
    if hasattr(model, "mass_matrix_derivatives"):
        return np.asarray(model.mass_matrix_derivatives(q, 1))
    if hasattr(model, "mass_matrix_jacobian"):
        flat = q.reshape(-1, 2)
        out = np.array([model.mass_matrix_jacobian(x) for x in flat])
        return out.reshape(q.shape[:-1] + (2, 2, 2))
    raise TypeError("model must provide mass_matrix_derivatives(q, 1) or mass_matrix_jacobian(q)")


def _require_second_order(model: Any) -> None:
    for name in ("mass_matrix_derivatives", "gravity_jacobian", "gravity_hessian"):
        if not hasattr(model, name):
            raise TypeError(
                f"exact derivatives of the discrete Lagrangian need model.{name}; use "
                "AnalyticCompassModel or PinocchioCompassModel"
            )


def discrete_lagrangian(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> Array:
    r"""``L_d(q0, q1) = h [ 1/2 v^T M(m) v - V(m) ]`` [J s], shape ``(...)``.

    Parameters
    ----------
    model : CompassModel
    q0, q1 : (..., 2) rad, configurations at the ends of the interval
    h : float, s, time step
    """
    m, v = midpoint_and_velocity(q0, q1, h)
    kinetic = 0.5 * np.einsum("...i,...ij,...j->...", v, model.mass_matrix(m), v)
    return h * (kinetic - np.asarray(model.potential_energy(m)))


def slot_parts(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> tuple[Array, Array]:
    """``g = (h/4) w - (h/2) N(m)`` and ``p = M(m) v``, each ``(..., 2)``: the parts of the
    slot derivatives ``D1 L_d = g - p`` and ``D2 L_d = g + p``."""
    m, v = midpoint_and_velocity(q0, q1, h)
    dm = _mass_matrix_gradient(model, m)
    w = np.einsum("...i,...ija,...j->...a", v, dm, v)
    g = 0.25 * h * w - 0.5 * h * np.asarray(model.gravity(m))
    p = np.einsum("...ij,...j->...i", model.mass_matrix(m), v)
    return g, p


def D1_discrete_lagrangian(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> Array:  # noqa: N802
    r"""``D_1 L_d(q0, q1) = (h/4) v^T dM(m) v - (h/2) N(m) - M(m) v`` [N m s], ``(..., 2)``."""
    g, p = slot_parts(model, q0, q1, h)
    return g - p


def D2_discrete_lagrangian(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> Array:  # noqa: N802
    r"""``D_2 L_d(q0, q1) = (h/4) v^T dM(m) v - (h/2) N(m) + M(m) v`` [N m s], ``(..., 2)``."""
    g, p = slot_parts(model, q0, q1, h)
    return g + p


def _midpoint_to_slots(h: float) -> Array:
    """``T`` with ``(m, v) = T (q0, q1)``: ``m = (q0+q1)/2``, ``v = (q1-q0)/h``; (4, 4)."""
    eye = np.eye(2)
    return np.block([[0.5 * eye, 0.5 * eye], [-eye / h, eye / h]])


def slot_derivative_jacobians(
    model: Any, q0: ArrayLike, q1: ArrayLike, h: float
) -> tuple[Array, Array]:
    r"""Exact Jacobians of ``D1 L_d`` and ``D2 L_d`` w.r.t. ``x = (q0, q1)``.

    In the midpoint coordinates ``(m, v)``:
    ``dg/dm = (h/4) v^T d^2M v - (h/2) dN/dq``, ``dg_c/dv_e = (h/2) (dM/dq_c v)_e``,
    ``dp_i/dm_d = (dM/dq_d v)_i``, ``dp/dv = M``; then ``d/dx = d/d(m, v) T``.

    Returns
    -------
    (J1, J2) : each (..., 2, 4) [N m s / rad], ``J1[..., c, :] = d (D1 L_d)_c / d(q0, q1)``.
    """
    _require_second_order(model)
    m, v = midpoint_and_velocity(q0, q1, h)
    mm = model.mass_matrix(m)
    dm = model.mass_matrix_derivatives(m, 1)
    d2m = model.mass_matrix_derivatives(m, 2)
    dn = model.gravity_jacobian(m)
    g_m = 0.25 * h * np.einsum("...i,...ijcd,...j->...cd", v, d2m, v) - 0.5 * h * dn
    g_v = 0.5 * h * np.einsum("...ejc,...j->...ce", dm, v)
    p_m = np.einsum("...ijd,...j->...id", dm, v)
    jg = np.concatenate([g_m, g_v], axis=-1) @ _midpoint_to_slots(h)
    jp = np.concatenate([p_m, mm], axis=-1) @ _midpoint_to_slots(h)
    return jg - jp, jg + jp


def slot_derivative_hessians(
    model: Any, q0: ArrayLike, q1: ArrayLike, h: float
) -> tuple[Array, Array]:
    r"""Exact second derivatives of ``D1 L_d`` and ``D2 L_d`` w.r.t. ``x = (q0, q1)``.

    In ``(m, v)``, for ``g_c`` and ``p_i`` (summation over repeated indices):
    ``g_c,mm = (h/4) v_i v_j d^3M_ij/dq_c dq_d dq_e - (h/2) d^2N_c/dq_d dq_e``,
    ``g_c,m_d v_e = (h/2) v_j d^2M_ej/dq_c dq_d``, ``g_c,vv = (h/2) dM_de/dq_c``,
    ``p_i,mm = v_j d^2M_ij/dq_d dq_e``, ``p_i,m_d v_e = dM_ie/dq_d``, ``p_i,vv = 0``;
    then ``d^2/dx^2 = T^T d^2/d(m, v)^2 T``.

    Returns
    -------
    (H1, H2) : each (..., 2, 4, 4) [N m s / rad^2],
        ``H1[..., c, a, b] = d^2 (D1 L_d)_c / dx_a dx_b``.
    """
    _require_second_order(model)
    m, v = midpoint_and_velocity(q0, q1, h)
    dm = model.mass_matrix_derivatives(m, 1)
    d2m = model.mass_matrix_derivatives(m, 2)
    d3m = model.mass_matrix_derivatives(m, 3)
    d2n = model.gravity_hessian(m)
    batch = m.shape[:-1]
    hg = np.zeros(batch + (2, 4, 4))
    hp = np.zeros(batch + (2, 4, 4))
    hg[..., :2, :2] = 0.25 * h * np.einsum("...i,...ijcde,...j->...cde", v, d3m, v) - 0.5 * h * d2n
    g_mv = 0.5 * h * np.einsum("...ejcd,...j->...cde", d2m, v)
    hg[..., :2, 2:] = g_mv
    hg[..., 2:, :2] = np.swapaxes(g_mv, -1, -2)
    hg[..., 2:, 2:] = 0.5 * h * np.moveaxis(dm, -1, -3)  # [c, d, e] = dM_de/dq_c
    hp[..., :2, :2] = np.einsum("...ijde,...j->...ide", d2m, v)
    p_mv = np.swapaxes(dm, -1, -2)  # [i, d, e] = dM_ie/dq_d
    hp[..., :2, 2:] = p_mv
    hp[..., 2:, :2] = np.swapaxes(p_mv, -1, -2)
    t = _midpoint_to_slots(h)
    hg = t.T @ hg @ t
    hp = t.T @ hp @ t
    return hg - hp, hg + hp


def discrete_forces(u: ArrayLike, h: float, input_map: ArrayLike | None = None) -> Array:
    r"""``u_k^- = u_k^+ = (h/4) B (u_k + u_{k+1})`` [N m s] for ``k = 0..N-1``, shape (N, 2).

    Parameters
    ----------
    u : (N+1, n_u) N m, nodal inputs
    h : s
    input_map : (2, n_u), ``B``; identity (generalized forces) when omitted
    """
    ua = np.asarray(u, dtype=float)
    if ua.ndim != 2 or ua.shape[0] < 2:
        raise ValueError(f"u must have shape (N+1, n_u) with N >= 1, got {ua.shape}")
    b = np.eye(2) if input_map is None else np.asarray(input_map, dtype=float)
    if b.shape != (2, ua.shape[1]):
        raise ValueError(f"input_map must have shape (2, {ua.shape[1]}), got {b.shape}")
    return 0.25 * h * (ua[:-1] + ua[1:]) @ b.T


def _path(q: ArrayLike) -> Array:
    qa = np.asarray(q, dtype=float)
    if qa.ndim != 2 or qa.shape[1] != 2 or qa.shape[0] < 2:
        raise ValueError(f"q must have shape (N+1, 2) with N >= 1, got {qa.shape}")
    return qa


def discrete_euler_lagrange_residuals(
    model: Any, q: ArrayLike, u: ArrayLike, h: float, input_map: ArrayLike | None = None
) -> Array:
    r"""Forced DEL residuals at the interior nodes ``k = 1..N-1`` [N m s], shape (N-1, 2).

    ``D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) + u_{k-1}^+ + u_k^-``.
    """
    qa = _path(q)
    f = discrete_forces(u, h, input_map)
    d1 = D1_discrete_lagrangian(model, qa[:-1], qa[1:], h)
    d2 = D2_discrete_lagrangian(model, qa[:-1], qa[1:], h)
    return d2[:-1] + d1[1:] + f[:-1] + f[1:]


def boundary_residuals(
    model: Any,
    q: ArrayLike,
    u: ArrayLike,
    h: float,
    start_state: ArrayLike,
    end_state: ArrayLike,
    input_map: ArrayLike | None = None,
) -> tuple[Array, Array]:
    r"""Discrete Legendre boundary conditions [N m s], each (2,).

    start: ``M(q(0)) dq(0) + D1 L_d(q_0, q_1) + u_0^-``;
    end: ``-M(q(T)) dq(T) + D2 L_d(q_{N-1}, q_N) + u_{N-1}^+``.
    ``start_state``/``end_state`` are ``(theta_s, theta_ns, dtheta_s, dtheta_ns)``; the
    position conditions ``q_0 = q(0)``, ``q_N = q(T)`` are not part of these residuals.
    """
    qa = _path(q)
    x0 = np.asarray(start_state, dtype=float).reshape(4)
    xt = np.asarray(end_state, dtype=float).reshape(4)
    f = discrete_forces(u, h, input_map)
    p0 = model.mass_matrix(x0[:2]) @ x0[2:]
    pt = model.mass_matrix(xt[:2]) @ xt[2:]
    start = p0 + D1_discrete_lagrangian(model, qa[0], qa[1], h) + f[0]
    end = -pt + D2_discrete_lagrangian(model, qa[-2], qa[-1], h) + f[-1]
    return start, end


def discrete_legendre_transforms(
    model: Any, q: ArrayLike, u: ArrayLike, h: float, input_map: ArrayLike | None = None
) -> tuple[Array, Array]:
    r"""``p_k^- = -D1 L_d(q_k, q_{k+1}) - u_k^-`` (k = 0..N-1) and
    ``p_{k+1}^+ = D2 L_d(q_k, q_{k+1}) + u_k^+`` (k = 0..N-1) [N m s], each (N, 2).
    """
    qa = _path(q)
    f = discrete_forces(u, h, input_map)
    g, p = slot_parts(model, qa[:-1], qa[1:], h)
    return -(g - p) - f, (g + p) + f


def nodal_momenta(
    model: Any, q: ArrayLike, u: ArrayLike, h: float, input_map: ArrayLike | None = None
) -> Array:
    """Momenta at the nodes [N m s], (N+1, 2): ``p_0^-``, interior ``(p_k^- + p_k^+)/2``
    (equal where the DEL equations hold), ``p_N^+``."""
    pm, pp = discrete_legendre_transforms(model, q, u, h, input_map)
    out = np.empty((pm.shape[0] + 1, 2))
    out[0] = pm[0]
    out[-1] = pp[-1]
    out[1:-1] = 0.5 * (pm[1:] + pp[:-1])
    return out


def nodal_velocities(
    model: Any, q: ArrayLike, u: ArrayLike, h: float, input_map: ArrayLike | None = None
) -> Array:
    """``dq_k = M(q_k)^{-1} p_k`` [rad/s], (N+1, 2), from :func:`nodal_momenta`."""
    p = nodal_momenta(model, q, u, h, input_map)
    return np.linalg.solve(model.mass_matrix(_path(q)), p[..., None])[..., 0]


@dataclass(frozen=True)
class VariationalIntegration:
    """Result of :func:`variational_integrator`.

    Attributes
    ----------
    time : (n+1,) s
    q : (n+1, 2) rad
    dq : (n+1, 2) rad/s, from the discrete Legendre transform ``p_k^+`` (``p_0`` at k=0)
    p : (n+1, 2) N m s
    newton_iterations : (n,) Newton iterations of each step
    converged : bool, every step's Newton solve reached its tolerance
    """

    time: Array
    q: Array
    dq: Array
    p: Array
    newton_iterations: NDArray[np.int64]
    converged: bool


def variational_integrator(
    model: Any,
    start_state: ArrayLike,
    h: float,
    steps: int,
    u: ArrayLike | None = None,
    input_map: ArrayLike | None = None,
    tol: float = 1e-12,
    max_newton: int = 20,
) -> VariationalIntegration:
    r"""Integrate the forced DEL equations forward from ``(q(0), dq(0))``.

    ``p_0 = M(q_0) dq_0``; each step solves ``p_k + D1 L_d(q_k, q_{k+1}) + u_k^- = 0`` for
    ``q_{k+1}`` by Newton's method (exact Jacobian ``d D1/d q_{k+1}``, started from
    ``q_k + h M^{-1} p_k``) and sets ``p_{k+1} = D2 L_d(q_k, q_{k+1}) + u_k^+``: the start
    boundary condition, then the DEL equations, of :mod:`compass_dmoc.discrete.mechanics`.

    Parameters
    ----------
    model : AnalyticCompassModel (needs exact slot Jacobians)
    start_state : (4,) ``(theta_s, theta_ns, dtheta_s, dtheta_ns)`` rad, rad/s
    h : s; steps : number of steps n
    u : (n+1, n_u) N m nodal inputs, zero when omitted; input_map : (2, n_u)
    tol : Newton tolerance on the residual, relative to ``max(1, |p_k|)`` [N m s]
    """
    x0 = np.asarray(start_state, dtype=float).reshape(4)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    b = np.eye(2) if input_map is None else np.asarray(input_map, dtype=float)
    ua = np.zeros((steps + 1, b.shape[1])) if u is None else np.asarray(u, dtype=float)
    if ua.shape != (steps + 1, b.shape[1]):
        raise ValueError(f"u must have shape ({steps + 1}, {b.shape[1]}), got {ua.shape}")
    f = discrete_forces(ua, h, b)
    q = np.empty((steps + 1, 2))
    p = np.empty((steps + 1, 2))
    q[0] = x0[:2]
    p[0] = model.mass_matrix(x0[:2]) @ x0[2:]
    iters = np.zeros(steps, dtype=np.int64)
    ok = True
    for k in range(steps):
        qk, pk = q[k], p[k]
        qn = qk + h * np.linalg.solve(model.mass_matrix(qk), pk)
        scale = tol * max(1.0, float(np.max(np.abs(pk))))
        for it in range(1, max_newton + 1):
            r = pk + D1_discrete_lagrangian(model, qk, qn, h) + f[k]
            iters[k] = it
            if np.max(np.abs(r)) <= scale:
                break
            j1, _ = slot_derivative_jacobians(model, qk, qn, h)
            qn = qn - np.linalg.solve(j1[:, 2:], r)
        else:
            ok = False
        q[k + 1] = qn
        p[k + 1] = D2_discrete_lagrangian(model, qk, qn, h) + f[k]
    dq = np.asarray(np.linalg.solve(model.mass_matrix(q), p[..., None])[..., 0], dtype=float)
    time = np.linspace(0.0, h * steps, steps + 1)
    return VariationalIntegration(time, q, dq, p, iters, ok)


def nodal_from_averages(ubar: ArrayLike) -> Array:
    """Nodal inputs (N+1, n_u) with interval averages ``ubar`` (N, n_u) and the gauge
    ``sum_k (-1)^k u_k = 0``: ``u_{k+1} = 2 ubar_k - u_k`` from ``u_0 = 0``, then the
    alternating shift that fixes the gauge (it leaves every average unchanged)."""
    ub = np.asarray(ubar, dtype=float)
    u = np.zeros((ub.shape[0] + 1, ub.shape[1]))
    for k in range(ub.shape[0]):
        u[k + 1] = 2.0 * ub[k] - u[k]
    sign = (-1.0) ** np.arange(u.shape[0])
    return u - np.outer(sign, sign @ u) / u.shape[0]

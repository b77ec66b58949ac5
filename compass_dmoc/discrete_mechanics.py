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

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "CompassStructure",
    "SlotTerms",
    "VariationalIntegration",
    "D1_discrete_lagrangian",
    "D2_discrete_lagrangian",
    "boundary_residuals",
    "compass_structure",
    "discrete_euler_lagrange_residuals",
    "discrete_forces",
    "discrete_lagrangian",
    "discrete_legendre_transforms",
    "nodal_momenta",
    "nodal_velocities",
    "slot_derivative_hessians",
    "slot_derivative_jacobians",
    "variational_integrator",
]


def _pair(q0: ArrayLike, q1: ArrayLike, h: float) -> tuple[Array, Array]:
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
    m, v = _pair(q0, q1, h)
    kinetic = 0.5 * np.einsum("...i,...ij,...j->...", v, model.mass_matrix(m), v)
    return h * (kinetic - np.asarray(model.potential_energy(m)))


def _slot_parts(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> tuple[Array, Array]:
    """``g = (h/4) w - (h/2) N(m)`` and ``p = M(m) v``, each ``(..., 2)``."""
    m, v = _pair(q0, q1, h)
    dm = _mass_matrix_gradient(model, m)
    w = np.einsum("...i,...ija,...j->...a", v, dm, v)
    g = 0.25 * h * w - 0.5 * h * np.asarray(model.gravity(m))
    p = np.einsum("...ij,...j->...i", model.mass_matrix(m), v)
    return g, p


def D1_discrete_lagrangian(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> Array:  # noqa: N802
    r"""``D_1 L_d(q0, q1) = (h/4) v^T dM(m) v - (h/2) N(m) - M(m) v`` [N m s], ``(..., 2)``."""
    g, p = _slot_parts(model, q0, q1, h)
    return g - p


def D2_discrete_lagrangian(model: Any, q0: ArrayLike, q1: ArrayLike, h: float) -> Array:  # noqa: N802
    r"""``D_2 L_d(q0, q1) = (h/4) v^T dM(m) v - (h/2) N(m) + M(m) v`` [N m s], ``(..., 2)``."""
    g, p = _slot_parts(model, q0, q1, h)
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
    m, v = _pair(q0, q1, h)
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
    m, v = _pair(q0, q1, h)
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


@dataclass(frozen=True)
class CompassStructure:
    r"""The structure of the compass biped's Lagrangian that the fused slot terms use.

    ``M(q) = [[m_ss, -b cos Delta], [-b cos Delta, m_nn]]`` with ``Delta = q_s - q_ns``
    [kg m^2] and ``N(q) = dV/dq = (-v_s sin q_s, v_n sin q_ns)`` [N m]: only one entry
    of ``M`` varies, through one angle, and gravity is separable. Identified from a
    model's public ``mass_matrix`` and ``gravity`` by :func:`compass_structure`.
    """

    m_ss: float
    m_nn: float
    b: float
    v_s: float
    v_n: float


def compass_structure(model: Any) -> CompassStructure | None:
    """The :class:`CompassStructure` of ``model``, or None if it does not have it.

    The constants are read off ``M(0)`` and ``N`` at right angles, then the structured
    ``M`` and ``N`` are compared with the model's at a few fixed configurations (to
    1e-12 relative); a model of any other form gets None (and the generic path).
    """
    try:
        m0 = np.asarray(model.mass_matrix(np.zeros(2)), dtype=float)
        half = 0.5 * np.pi
        st = CompassStructure(
            m_ss=float(m0[0, 0]),
            m_nn=float(m0[1, 1]),
            b=-float(m0[0, 1]),
            v_s=-float(np.asarray(model.gravity(np.array([half, 0.0])))[0]),
            v_n=float(np.asarray(model.gravity(np.array([0.0, half])))[1]),
        )
        qs = np.array([[0.3, -0.7], [-1.1, 0.4], [2.0, 2.9]])
        mm = np.asarray(model.mass_matrix(qs), dtype=float)
        nn = np.asarray(model.gravity(qs), dtype=float)
    except (AttributeError, TypeError, ValueError, IndexError):
        return None
    off = -st.b * np.cos(qs[:, 0] - qs[:, 1])
    m_expected = np.empty((3, 2, 2))
    m_expected[:, 0, 0], m_expected[:, 1, 1] = st.m_ss, st.m_nn
    m_expected[:, 0, 1] = m_expected[:, 1, 0] = off
    n_expected = np.stack([-st.v_s * np.sin(qs[:, 0]), st.v_n * np.sin(qs[:, 1])], axis=1)
    scale_m = max(abs(st.m_ss), abs(st.m_nn), abs(st.b), 1e-300)
    scale_n = max(abs(st.v_s), abs(st.v_n), 1e-300)
    if mm.shape != (3, 2, 2) or nn.shape != (3, 2):
        return None
    if np.max(np.abs(mm - m_expected)) > 1e-12 * scale_m:
        return None
    if np.max(np.abs(nn - n_expected)) > 1e-12 * scale_n:
        return None
    return st


_E = np.array([1.0, -1.0])  # dDelta/dq


class SlotTerms:
    r"""``D1 L_d``, ``D2 L_d``, their Jacobians and multiplier-weighted Hessians on a batch
    of intervals, sharing every model term (one evaluation per iterate of an NLP).

    With the :class:`CompassStructure` (``mu(Delta) = -b cos Delta`` the varying entry
    of ``M``, ``e = (1, -1) = dDelta/dq``, ``S = [[0, 1], [1, 0]]``, ``P = v_s v_ns``)
    every term is closed form in ``(m, v)``:
    ``g = (h/2) (mu' P e - N(m))``, ``p = M(m) v``, ``D1 = g - p``, ``D2 = g + p``;
    ``dg/dm = (h/2) (mu'' P e e^T - dN/dq)``, ``dg/dv = (h/2) mu' e (S v)^T``,
    ``dp/dm = mu' (S v) e^T``, ``dp/dv = M``. The weighted Hessian
    ``sum_c l1_c d^2 (D1)_c + l2_c d^2 (D2)_c`` is, with ``alpha = l1 + l2``,
    ``beta = l2 - l1``, ``s = alpha . e``, the symmetric ``K`` in ``(m, v)``:
    ``K_mm = [(h/2) mu''' P s + mu'' beta^T S v] e e^T - (h/2) diag(alpha_c N_c'')``,
    ``K_mv = e r^T`` with ``r = (h/2) mu'' s S v + mu' S beta``, ``K_vv = (h/2) mu' s S``;
    then ``d^2/dx^2 = T^T K T`` for ``x = (q0, q1)`` (:func:`slot_derivative_hessians`
    has the general formulas, which other models go through). Both derivatives are
    affine in six scalars per interval; the maps to the (n, 2, 4) Jacobians and
    (n, 4, 4) Hessians are built once per ``(structure, h)`` (``_structured_bases``).

    Parameters
    ----------
    model : the model (the structured path if :func:`compass_structure` finds one)
    q0, q1 : (n, 2) rad; h : s
    structure : the model's structure, if already known (saves identifying it)
    """

    def __init__(
        self,
        model: Any,
        q0: ArrayLike,
        q1: ArrayLike,
        h: float,
        structure: CompassStructure | None = None,
    ) -> None:
        self.model = model
        self.h = float(h)
        self.q0 = np.asarray(q0, dtype=float)
        self.q1 = np.asarray(q1, dtype=float)
        self.m, self.v = _pair(self.q0, self.q1, h)
        self.structure = structure if structure is not None else compass_structure(model)
        self._values: tuple[Array, Array] | None = None
        self._jac: Array | None = None
        if self.structure is not None:
            st, m, v = self.structure, self.m, self.v
            delta = m[..., 0] - m[..., 1]
            self._sin, self._cos = np.sin(delta), np.cos(delta)
            self._sin_m = np.sin(m)
            self._mu1 = st.b * self._sin  # mu' (mu = -b cos Delta); mu'' = b cos, mu''' = -b sin
            self._p = v[..., 0] * v[..., 1]

    def values(self) -> tuple[Array, Array]:
        """``(D1 L_d, D2 L_d)`` [N m s], each (n, 2)."""
        if self._values is None:
            if self.structure is None:
                g, p = _slot_parts(self.model, self.q0, self.q1, self.h)
            else:
                st, v, hh = self.structure, self.v, 0.5 * self.h
                # g = (h/2) (mu' P e - N(m)), p = diag(M) v + mu S v
                g = (hh * self._mu1 * self._p)[..., None] * _E + self._sin_m * np.array(
                    [hh * st.v_s, -hh * st.v_n]
                )
                p = v * np.array([st.m_ss, st.m_nn]) - (st.b * self._cos)[..., None] * v[..., ::-1]
            self._values = (g - p, g + p)
        return self._values

    def jacobians(self) -> tuple[Array, Array]:
        """``(dD1/dx, dD2/dx)`` for ``x = (q0, q1)``, each (n, 2, 4) [N m s / rad]."""
        jac = self.jacobian_array()
        return jac[..., 0, :, :], jac[..., 1, :, :]

    def jacobian_array(self) -> Array:
        """Both Jacobians in one array, (n, 2, 2, 4): ``[k, 0]`` of D1, ``[k, 1]`` of D2."""
        if self._jac is None:
            if self.structure is None:
                j1, j2 = slot_derivative_jacobians(self.model, self.q0, self.q1, self.h)
                self._jac = np.stack([j1, j2], axis=-3)
            else:
                const, lin, _ = _structured_bases(self.structure, self.h)
                jac = self._jacobian_scalars() @ lin + const
                self._jac = jac.reshape(self.v.shape[:-1] + (2, 2, 4))
        return self._jac

    def _jacobian_scalars(self) -> Array:
        """``(g_m00, g_m11, (h/2) mu'' P, mu' v_ns, mu' v_s, mu)``, (n, 6)."""
        st, v, hh = self.structure, self.v, 0.5 * self.h
        assert st is not None
        m = self.m
        out = np.empty(v.shape[:-1] + (6,))
        mu2p = hh * st.b * self._cos * self._p
        out[..., 0] = mu2p + hh * st.v_s * np.cos(m[..., 0])
        out[..., 1] = mu2p - hh * st.v_n * np.cos(m[..., 1])
        out[..., 2] = mu2p
        out[..., 3:5] = self._mu1[..., None] * v[..., ::-1]
        out[..., 5] = -st.b * self._cos
        return out

    def weighted_hessian(self, l1: ArrayLike, l2: ArrayLike) -> Array:
        """``sum_c l1_c d^2(D1 L_d)_c/dx^2 + l2_c d^2(D2 L_d)_c/dx^2``, (n, 4, 4).

        Parameters
        ----------
        l1, l2 : (n, 2) weights (the multipliers of the rows of D1 and of D2)
        """
        w1 = np.asarray(l1, dtype=float)
        w2 = np.asarray(l2, dtype=float)
        if self.structure is None:
            h1, h2 = slot_derivative_hessians(self.model, self.q0, self.q1, self.h)
            return np.einsum("...c,...cab->...ab", w1, h1) + np.einsum("...c,...cab->...ab", w2, h2)
        st, v, hh = self.structure, self.v, 0.5 * self.h
        alpha = w1 + w2
        beta = w2 - w1
        s = alpha[..., 0] - alpha[..., 1]
        mu1, mu2 = self._mu1, st.b * self._cos
        sc = np.empty(v.shape[:-1] + (6,))
        sc[..., 0] = -hh * mu1 * self._p * s + mu2 * (
            beta[..., 0] * v[..., 1] + beta[..., 1] * v[..., 0]
        )
        sc[..., 1] = -hh * st.v_s * alpha[..., 0] * self._sin_m[..., 0]  # -(h/2) alpha_0 N_0''
        sc[..., 2] = hh * st.v_n * alpha[..., 1] * self._sin_m[..., 1]  # -(h/2) alpha_1 N_1''
        sc[..., 3:5] = (hh * mu2 * s)[..., None] * v[..., ::-1] + mu1[..., None] * beta[..., ::-1]
        sc[..., 5] = hh * mu1 * s
        _, _, lin = _structured_bases(st, self.h)
        return (sc @ lin).reshape(v.shape[:-1] + (4, 4))


def _structured_jacobian_blocks(sc: Array, st: CompassStructure, h: float) -> Array:
    """Slot Jacobians (..., 2, 2, 4) (D1, D2) from the six scalars of
    ``SlotTerms._jacobian_scalars``: ``d/dq0 = d/dm / 2 - d/dv / h``,
    ``d/dq1 = d/dm / 2 + d/dv / h`` applied to ``dg/d(m, v)`` and ``dp/d(m, v)``."""
    hh = 0.5 * h
    shape = sc.shape[:-1]
    gm = np.empty(shape + (2, 2))
    gm[..., 0, 0], gm[..., 1, 1] = sc[..., 0], sc[..., 1]
    gm[..., 0, 1] = gm[..., 1, 0] = -sc[..., 2]
    gv = np.empty(shape + (2, 2))  # (h/2) mu' e (S v)^T
    gv[..., 0, :] = hh * sc[..., 3:5]
    gv[..., 1, :] = -hh * sc[..., 3:5]
    pm = np.empty(shape + (2, 2))  # mu' (S v) e^T, halved (the m-part of both slots)
    pm[..., :, 0] = 0.5 * sc[..., 3:5]
    pm[..., :, 1] = -0.5 * sc[..., 3:5]
    pv = np.empty(shape + (2, 2))  # M / h
    pv[..., 0, 0], pv[..., 1, 1] = st.m_ss / h, st.m_nn / h
    pv[..., 0, 1] = pv[..., 1, 0] = sc[..., 5] / h
    jg = np.concatenate([0.5 * gm - gv / h, 0.5 * gm + gv / h], axis=-1)
    jp = np.concatenate([pm - pv, pm + pv], axis=-1)
    return np.stack([jg - jp, jg + jp], axis=-3)


def _structured_hessian_blocks(sc: Array, h: float) -> Array:
    """Weighted slot Hessians (..., 4, 4) from the six scalars ``(a, g0, g1, r0, r1,
    kappa)`` of ``K`` (``K_mm = a e e^T + diag(g)``, ``K_mv = e r^T``, ``K_vv = kappa S``):
    ``H_st = K_mm/4 + (sig_t K_mv + sig_s K_vm)/(2h) + sig_s sig_t K_vv/h^2``,
    ``sig = (-1, +1)`` for the slots ``(q0, q1)``."""
    shape = sc.shape[:-1]
    a, g0, g1, kappa = sc[..., 0], sc[..., 1], sc[..., 2], sc[..., 5]
    kmm = np.empty(shape + (2, 2))
    kmm[..., 0, 0] = 0.25 * (a + g0)
    kmm[..., 1, 1] = 0.25 * (a + g1)
    kmm[..., 0, 1] = kmm[..., 1, 0] = -0.25 * a
    kmv = np.empty(shape + (2, 2))  # K_mv / (2h)
    kmv[..., 0, :] = sc[..., 3:5] / (2.0 * h)
    kmv[..., 1, :] = -kmv[..., 0, :]
    kvm = np.swapaxes(kmv, -1, -2)
    kvv = np.zeros(shape + (2, 2))
    kvv[..., 0, 1] = kvv[..., 1, 0] = kappa / (h * h)
    sym, anti = kmv + kvm, kmv - kvm
    out = np.empty(shape + (4, 4))
    out[..., :2, :2] = kmm - sym + kvv
    out[..., 2:, 2:] = kmm + sym + kvv
    out[..., :2, 2:] = kmm + anti - kvv
    out[..., 2:, :2] = kmm - anti - kvv
    return out


@functools.lru_cache(maxsize=64)
def _structured_bases(st: CompassStructure, h: float) -> tuple[Array, Array, Array]:
    """The affine maps of :class:`SlotTerms`: Jacobians ``= scalars @ lin_j + const_j``
    (flattened (16,)), Hessians ``= scalars @ lin_h`` (flattened (16,)); evaluated once
    on unit scalars from the block formulas above."""
    eye = np.eye(6)
    const_j = _structured_jacobian_blocks(np.zeros(6), st, h).reshape(16)
    lin_j = _structured_jacobian_blocks(eye, st, h).reshape(6, 16) - const_j
    lin_h = _structured_hessian_blocks(eye, h).reshape(6, 16)
    for arr in (const_j, lin_j, lin_h):
        arr.setflags(write=False)
    return const_j, lin_j, lin_h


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
    g, p = _slot_parts(model, qa[:-1], qa[1:], h)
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
    boundary condition, then the DEL equations, of :mod:`compass_dmoc.discrete_mechanics`.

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

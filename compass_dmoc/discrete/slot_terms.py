r"""The slot terms of a path for the compass biped's Lagrangian: ``D1 L_d``, ``D2 L_d``, their
Jacobians and multiplier-weighted Hessians on a batch of intervals, in closed form.

The compass biped's ``M(q)`` has one varying entry, ``-b cos(q_s - q_ns)``, and its gravity
is separable (:class:`CompassStructure`, identified from a model by
:func:`compass_structure`); with it every term of the midpoint discrete Lagrangian's slot
derivatives (:mod:`compass_dmoc.discrete.mechanics`) is a closed form in the midpoint
``m`` and velocity ``v`` of each interval, and :class:`SlotTerms` computes them once per
iterate of an NLP. A model without that structure goes through the general formulas of
:func:`~compass_dmoc.discrete.mechanics.slot_derivative_jacobians` and
:func:`~compass_dmoc.discrete.mechanics.slot_derivative_hessians`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mechanics import (
    midpoint_and_velocity,
    slot_derivative_hessians,
    slot_derivative_jacobians,
    slot_parts,
)

Array = NDArray[np.float64]

__all__ = ["CompassStructure", "SlotTerms", "compass_structure", "slot_time_step_derivatives"]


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
        self.m, self.v = midpoint_and_velocity(self.q0, self.q1, h)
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
                g, p = slot_parts(self.model, self.q0, self.q1, self.h)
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


def slot_time_step_derivatives(
    model: Any, q0: ArrayLike, q1: ArrayLike, h: float
) -> tuple[Array, Array, Array, Array, Array, Array]:
    r"""``d/dh`` of ``D1 L_d``, ``D2 L_d`` (midpoint rule) and their mixed second derivatives.

    With ``m = (q0 + q1)/2``, ``Delta = q1 - q0``, ``a_c = Delta^T dM/dq_c(m) Delta``,
    ``p = M(m) Delta``:

    .. math::

        D_{1,2} L_d = \frac{a}{4h} - \frac h2 N(m) \mp \frac{p}{h}, \qquad
        \partial_h D_{1,2} = -\frac{a}{4h^2} - \frac{N}{2} \pm \frac{p}{h^2}, \qquad
        \partial_h^2 D_{1,2} = \frac{a}{2h^3} \mp \frac{2p}{h^3},

    and ``d/d(q0, q1) = (d/dm / 2 - d/dDelta, d/dm / 2 + d/dDelta)`` of ``partial_h D`` with
    ``da_c/dm_d = Delta^T d^2M/dq_c dq_d Delta``, ``da_c/dDelta_e = 2 (dM/dq_c Delta)_e``,
    ``dp_c/dm_d = (dM/dq_d Delta)_c``, ``dp/dDelta = M``.

    Parameters
    ----------
    model : AnalyticCompassModel or PinocchioCompassModel (``mass_matrix_derivatives``,
        ``gravity_jacobian``)
    q0, q1 : (..., 2) rad; h : s

    Returns
    -------
    (D1_h, D2_h) : (..., 2) [N m]; (D1_hx, D2_hx) : (..., 2, 4) [N m/rad], derivative of
    ``partial_h D`` w.r.t. ``x = (q0, q1)``; (D1_hh, D2_hh) : (..., 2) [N m / s].
    """
    q0a = np.asarray(q0, dtype=float)
    q1a = np.asarray(q1, dtype=float)
    m = 0.5 * (q0a + q1a)
    dlt = q1a - q0a
    mm = model.mass_matrix(m)
    d1m = model.mass_matrix_derivatives(m, 1)
    d2m = model.mass_matrix_derivatives(m, 2)
    a = np.einsum("...i,...ijc,...j->...c", dlt, d1m, dlt)
    p = np.einsum("...ij,...j->...i", mm, dlt)
    nn = np.asarray(model.gravity(m))
    h2, h3 = h * h, h * h * h
    g_h = -a / (4.0 * h2) - 0.5 * nn
    d1_h, d2_h = g_h + p / h2, g_h - p / h2
    d1_hh, d2_hh = a / (2.0 * h3) - 2.0 * p / h3, a / (2.0 * h3) + 2.0 * p / h3
    a_m = np.einsum("...i,...ijcd,...j->...cd", dlt, d2m, dlt)
    a_d = 2.0 * np.einsum("...ejc,...j->...ce", d1m, dlt)
    p_m = np.einsum("...cjd,...j->...cd", d1m, dlt)
    gh_m = -a_m / (4.0 * h2) - 0.5 * np.asarray(model.gravity_jacobian(m))
    gh_d = -a_d / (4.0 * h2)

    def to_slots(f_m: Array, f_d: Array) -> Array:
        return np.concatenate([0.5 * f_m - f_d, 0.5 * f_m + f_d], axis=-1)

    d1_hx = to_slots(gh_m + p_m / h2, gh_d + mm / h2)
    d2_hx = to_slots(gh_m - p_m / h2, gh_d - mm / h2)
    return d1_h, d2_h, d1_hx, d2_hx, d1_hh, d2_hh

r"""The analytic general compass: Goswami's compass biped in closed form, vectorized.

Each leg has mass ``m`` with its centre of mass on the leg at ``a`` from the foot
(``b = l - a`` from the hip) and inertia ``I_c`` about it, the hip a point mass ``M``;
``a = b = l/2, I_c = 0`` is Ames & Gregg's Table I (the paper's reference [2]). See
:mod:`compass_dmoc.model` for the equations and the interface it shares with
:class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..parameters import CompassParameters

Array = NDArray[Any]

# d Delta / d q for Delta = theta_s - theta_ns.
_DDELTA = np.array([1.0, -1.0])


def as_configuration(q: ArrayLike) -> Array:
    """``q`` as a float array whose last axis has size 2 (else ``ValueError``)."""
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1:] != (2,):
        raise ValueError(
            "configuration must have a last axis of size 2 (theta_s, theta_ns), "
            f"got shape {arr.shape}"
        )
    return arr


@dataclass(frozen=True)
class CompassCoefficients:
    r"""The constants of the general compass's Lagrangian and impact balance.

    ``M = [[m_ss, -k cos Delta], [-k cos Delta, m_nn]]``, ``V = v_s cos th_s - v_n cos th_ns``:
    ``m_ss = m a^2 + I_c + (m + M) l^2``, ``m_nn = m b^2 + I_c``, ``k = m l b``,
    ``v_s = g (m a + (m + M) l)``, ``v_n = g m b``; impact: ``j_foot = 2 m a l + M l^2``,
    ``j_trail = I_c - m a b`` (:meth:`AnalyticCompassModel.impact_matrices`).
    """

    m_ss: float
    m_nn: float
    k: float
    v_s: float
    v_n: float
    j_foot: float
    j_trail: float

    @classmethod
    def of(cls, p: CompassParameters) -> CompassCoefficients:
        m, mh, lg, g = p.mass_leg, p.mass_hip, p.leg_length, p.gravity
        a, b, i_c = p.com_from_foot, p.com_from_hip, p.leg_inertia
        return cls(
            m_ss=m * a * a + i_c + (m + mh) * lg * lg,
            m_nn=m * b * b + i_c,
            k=m * lg * b,
            v_s=g * (m * a + (m + mh) * lg),
            v_n=g * m * b,
            j_foot=2.0 * m * a * lg + mh * lg * lg,
            j_trail=i_c - m * a * b,
        )


class AnalyticCompassModel:
    """Closed-form general compass biped (module docstring), vectorized.

    Parameters
    ----------
    params : CompassParameters
        Masses [kg], leg length [m], leg centre of mass [m] and inertia [kg m^2],
        gravity [m/s^2].
    """

    def __init__(self, params: CompassParameters | None = None) -> None:
        self.params = params or CompassParameters()
        self.coefficients = c = CompassCoefficients.of(self.params)
        self._m_ss, self._m_nn, self._b = c.m_ss, c.m_nn, c.k  # M_sn = -b cos(Delta)
        self._vs, self._vn = c.v_s, c.v_n  # V = vs cos(ts) - vn cos(tns)

    @property
    def identity(self) -> dict[str, Any]:
        """Names the robot for results to record: the analytic compass of ``params``."""
        return {"source": "analytic", "params": self.params.to_dict()}

    # -- impact ------------------------------------------------------------------------------
    def impact_matrices(self, q: ArrayLike) -> tuple[Array, Array]:
        r"""``(Q^+, Q^-)`` (2, 2) [kg m^2] of the plastic impact ``Q^+ dtheta^+ = Q^- dtheta^-``.

        ``q = theta^-`` (2,), ``c = cos(th_s^- - th_ns^-)``; ``dtheta^-`` in the pre-impact
        labelling, ``dtheta^+`` after the leg swap. Row 1: angular momentum of the whole
        biped about the impacting foot (the ground impulse acts there); row 2: of the
        trailing (old stance) leg about the hip (its only impulse is the hip's). Summing
        ``I_c omega + m (r - p) x v`` over the bodies:

        .. math::

            Q^- = \begin{pmatrix} (2 m a l + M l^2) c - m a b + I_c & I_c - m a b \\
                                  I_c - m a b & 0 \end{pmatrix},\quad
            Q^+ = \begin{pmatrix} m_{ss} - m l b c & m_{nn} - m l b c \\
                                  -m l b c & m_{nn} \end{pmatrix}

        (the first row of ``Q^+`` is the sum of the rows of ``M(theta^+)``, the second its
        second row). ``a = b = l/2, I_c = 0`` is Goswami, Thuilot & Espiau's point-mass form.
        """
        q = as_configuration(q).reshape(2)
        co = self.coefficients
        c = float(np.cos(q[0] - q[1]))
        q_minus = np.array([[co.j_foot * c + co.j_trail, co.j_trail], [co.j_trail, 0.0]])
        q_plus = np.array([[co.m_ss - co.k * c, co.m_nn - co.k * c], [-co.k * c, co.m_nn]])
        return q_plus, q_minus

    def impact_matrices_cos_derivatives(self) -> tuple[Array, Array]:
        """``(dQ^+/dc, dQ^-/dc)`` (2, 2) [kg m^2]: both matrices are affine in ``c``."""
        co = self.coefficients
        return -co.k * np.array([[1.0, 1.0], [1.0, 0.0]]), np.array([[co.j_foot, 0.0], [0.0, 0.0]])

    # -- mass matrix and its derivatives --------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        c = np.cos(q[..., 0] - q[..., 1])
        out = np.empty(q.shape[:-1] + (2, 2))
        out[..., 0, 0] = self._m_ss
        out[..., 1, 1] = self._m_nn
        out[..., 0, 1] = out[..., 1, 0] = -self._b * c
        return out

    def mass_matrix_derivatives(self, q: ArrayLike, order: int) -> Array:
        r"""``d^k M / dq^k`` for ``k = order`` in 1..3 [kg m^2 / rad^k].

        Shape ``(..., 2, 2) + (2,) * order``; entry ``[..., i, j, a, b, ...]`` is
        ``d^k M_ij / dq_a dq_b ...``. Only ``M_sn = -b cos(Delta)`` varies, so
        ``d^k M_sn = -b cos^{(k)}(Delta) prod(dDelta/dq)``.
        """
        if order not in (1, 2, 3):
            raise ValueError(f"order must be 1, 2 or 3, got {order}")
        q = as_configuration(q)
        delta = q[..., 0] - q[..., 1]
        # k-th derivative of cos: -sin, -cos, sin
        dk = (-np.sin(delta), -np.cos(delta), np.sin(delta))[order - 1]
        outer = _DDELTA
        for _ in range(order - 1):
            outer = np.multiply.outer(outer, _DDELTA)
        off = -self._b * dk[(...,) + (None,) * order] * outer
        out = np.zeros(q.shape[:-1] + (2, 2) + (2,) * order)
        tail: tuple[slice, ...] = (slice(None),) * order
        out[(Ellipsis, 0, 1) + tail] = off
        out[(Ellipsis, 1, 0) + tail] = off
        return out

    # -- potential and its derivatives ------------------------------------------------------
    def potential_energy(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        return self._vs * np.cos(q[..., 0]) - self._vn * np.cos(q[..., 1])

    def gravity(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        return np.stack([-self._vs * np.sin(q[..., 0]), self._vn * np.sin(q[..., 1])], axis=-1)

    def gravity_jacobian(self, q: ArrayLike) -> Array:
        """``dN/dq`` [N m/rad], shape ``(..., 2, 2)``, entry ``[i, a] = dN_i/dq_a``."""
        q = as_configuration(q)
        out = np.zeros(q.shape[:-1] + (2, 2))
        out[..., 0, 0] = -self._vs * np.cos(q[..., 0])
        out[..., 1, 1] = self._vn * np.cos(q[..., 1])
        return out

    def gravity_hessian(self, q: ArrayLike) -> Array:
        """``d^2 N / dq^2`` [N m/rad^2], shape ``(..., 2, 2, 2)``, entry ``[i, a, b]``."""
        q = as_configuration(q)
        out = np.zeros(q.shape[:-1] + (2, 2, 2))
        out[..., 0, 0, 0] = self._vs * np.sin(q[..., 0])
        out[..., 1, 1, 1] = -self._vn * np.sin(q[..., 1])
        return out

    # -- velocity terms ----------------------------------------------------------------------
    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """``C = [[0, -b sin(Delta) dtheta_ns], [b sin(Delta) dtheta_s, 0]]`` [kg m^2/s]."""
        q = as_configuration(q)
        dq = as_configuration(dq)
        s = self._b * np.sin(q[..., 0] - q[..., 1])
        out = np.zeros(np.broadcast_shapes(q.shape, dq.shape)[:-1] + (2, 2))
        out[..., 0, 1] = -s * dq[..., 1]
        out[..., 1, 0] = s * dq[..., 0]
        return out

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> Array:
        dq = as_configuration(dq)
        return 0.5 * np.einsum("...i,...ij,...j->...", dq, self.mass_matrix(q), dq)

    # -- forward dynamics ------------------------------------------------------------------
    def acceleration(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
        """``ddq = M^{-1}(tau - C dq - N)`` [rad/s^2] (one state)."""
        q, dq, tau = (np.asarray(a, dtype=float) for a in (q, dq, tau))
        mass = self.mass_matrix(q)
        rhs = tau - self.coriolis_matrix(q, dq) @ dq - self.gravity(q)
        return np.linalg.solve(mass, rhs)

    def acceleration_derivatives(
        self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        r"""``ddq = M^{-1}(tau - C dq - N)`` and its exact partials, holding ``tau`` fixed.

        One state. Returns ``(ddq (2,), d ddq/dq (2, 2), d ddq/d dq (2, 2), M^{-1} (2, 2))``. With
        ``(C dq)_i = sum_jk Gamma_ijk dq_j dq_k``, ``Gamma_ijk = dM_ij/dq_k - 1/2 dM_jk/dq_i``,
        ``d ddq/dq_a = M^{-1}(-d(C dq)/dq_a - dN/dq_a - dM/dq_a ddq)``,
        ``d ddq/d dq = -M^{-1} d(C dq)/d dq``.
        """
        q, dq, tau = (np.asarray(a, dtype=float) for a in (q, dq, tau))
        mass = self.mass_matrix(q)
        minv = np.linalg.inv(mass)
        d1 = self.mass_matrix_derivatives(q, 1)  # [i, j, k]
        d2 = self.mass_matrix_derivatives(q, 2)  # [i, j, k, a]
        gam = d1 - 0.5 * np.transpose(d1, (2, 0, 1))  # Gamma_ijk = dM_ij/dq_k - 1/2 dM_jk/dq_i
        cdq = np.einsum("ijk,j,k->i", gam, dq, dq)
        ddq = minv @ (tau - cdq - self.gravity(q))
        dcdq_ddq = np.einsum("ilk,k->il", gam, dq) + np.einsum("ikl,k->il", gam, dq)
        dgam = d2 - 0.5 * np.transpose(d2, (2, 0, 1, 3))
        dcdq_dq = np.einsum("ijka,j,k->ia", dgam, dq, dq)
        grav_jac = self.gravity_jacobian(q)
        dm_ddq = np.einsum("ija,j->ia", d1, ddq)
        return ddq, minv @ (-dcdq_dq - grav_jac - dm_ddq), -minv @ dcdq_ddq, minv

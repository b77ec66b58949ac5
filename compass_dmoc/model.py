r"""Lagrangian model of the compass biped: ``L = 1/2 dq^T M(q) dq - V(q)``.

Two implementations of one interface, both in the absolute angles
``q = (theta_s, theta_ns)`` of :mod:`compass_dmoc.conventions`:

* :class:`PinocchioCompassModel` -- the URDF of :mod:`compass_dmoc.urdf` through
  Pinocchio (``crba``, ``rnea``, ``computeGeneralizedGravity``, ``impulseDynamics``),
  mapped from joint coordinates by the constant matrix ``A``
  (``M_theta = A^T M_joint A``, ``N_theta = A^T g_joint``).
* :class:`AnalyticCompassModel` -- the closed form of Ames & Gregg's Table I
  (the paper's reference [2]), vectorized over leading batch axes and with exact
  derivatives of every order the discrete mechanics needs.

Both accept a single state (``q`` of shape ``(2,)``) or a batch (``(..., 2)``).

The analytic form, with ``Delta = theta_s - theta_ns``:

.. math::

    M(q) = \begin{pmatrix} (5m/4 + M) l^2 & -(m l^2/2)\cos\Delta \\
                           -(m l^2/2)\cos\Delta & m l^2/4 \end{pmatrix},\qquad
    V(q) = \tfrac{g l}{2}\big((3m + 2M)\cos\theta_s - m\cos\theta_{ns}\big).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import ABSOLUTE_FROM_JOINT, JOINT_FROM_ABSOLUTE
from .parameters import CompassParameters
from .urdf import compass_urdf

Array = NDArray[Any]

# d Delta / d q for Delta = theta_s - theta_ns.
_DDELTA = np.array([1.0, -1.0])


class CompassModel(Protocol):
    """What every compass-biped model provides (absolute angles, SI units)."""

    params: CompassParameters

    def mass_matrix(self, q: ArrayLike) -> Array:
        """``M(q)`` [kg m^2], shape ``(..., 2, 2)``."""
        ...

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """``C(q, dq)`` [kg m^2/s] with ``C dq = dM/dt dq - dT/dq``, shape ``(..., 2, 2)``."""
        ...

    def gravity(self, q: ArrayLike) -> Array:
        """``N(q) = dV/dq`` [N m], shape ``(..., 2)``."""
        ...

    def potential_energy(self, q: ArrayLike) -> Array:
        """``V(q)`` [J] (zero at the height of the stance foot), shape ``(...)``."""
        ...

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """``T = 1/2 dq^T M(q) dq`` [J], shape ``(...)``."""
        ...


def _as_q(q: ArrayLike) -> Array:
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1:] != (2,):
        raise ValueError(
            "configuration must have a last axis of size 2 (theta_s, theta_ns), "
            f"got shape {arr.shape}"
        )
    return arr


def coriolis_force(model: CompassModel, q: ArrayLike, dq: ArrayLike) -> Array:
    """``C(q, dq) dq`` [N m], shape ``(..., 2)``."""
    return np.einsum("...ij,...j->...i", model.coriolis_matrix(q, dq), np.asarray(dq, dtype=float))


def total_energy(model: CompassModel, q: ArrayLike, dq: ArrayLike) -> Array:
    """``E = T + V`` [J]."""
    return model.kinetic_energy(q, dq) + model.potential_energy(q)


def forward_dynamics(model: CompassModel, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
    """``ddq = M^{-1} (tau - C dq - N)`` [rad/s^2] for generalized forces ``tau`` [N m]."""
    rhs = np.asarray(tau, dtype=float) - coriolis_force(model, q, dq) - model.gravity(q)
    return np.linalg.solve(model.mass_matrix(q), rhs[..., None])[..., 0]


class AnalyticCompassModel:
    """Closed-form compass biped (Table I of Ames & Gregg), vectorized.

    Parameters
    ----------
    params : CompassParameters
        Masses [kg], leg length [m], gravity [m/s^2].
    """

    def __init__(self, params: CompassParameters | None = None) -> None:
        self.params = params or CompassParameters()
        p = self.params
        l2 = p.leg_length**2
        self._m_ss = (1.25 * p.mass_leg + p.mass_hip) * l2
        self._m_nn = 0.25 * p.mass_leg * l2
        self._b = 0.5 * p.mass_leg * l2  # M_sn = -b cos(Delta)
        self._vs = 0.5 * p.gravity * p.leg_length * (3.0 * p.mass_leg + 2.0 * p.mass_hip)
        self._vn = 0.5 * p.gravity * p.leg_length * p.mass_leg  # V = vs cos(ts) - vn cos(tns)

    # -- mass matrix and its derivatives --------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        q = _as_q(q)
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
        q = _as_q(q)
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
        q = _as_q(q)
        return self._vs * np.cos(q[..., 0]) - self._vn * np.cos(q[..., 1])

    def gravity(self, q: ArrayLike) -> Array:
        q = _as_q(q)
        return np.stack([-self._vs * np.sin(q[..., 0]), self._vn * np.sin(q[..., 1])], axis=-1)

    def gravity_jacobian(self, q: ArrayLike) -> Array:
        """``dN/dq`` [N m/rad], shape ``(..., 2, 2)``, entry ``[i, a] = dN_i/dq_a``."""
        q = _as_q(q)
        out = np.zeros(q.shape[:-1] + (2, 2))
        out[..., 0, 0] = -self._vs * np.cos(q[..., 0])
        out[..., 1, 1] = self._vn * np.cos(q[..., 1])
        return out

    def gravity_hessian(self, q: ArrayLike) -> Array:
        """``d^2 N / dq^2`` [N m/rad^2], shape ``(..., 2, 2, 2)``, entry ``[i, a, b]``."""
        q = _as_q(q)
        out = np.zeros(q.shape[:-1] + (2, 2, 2))
        out[..., 0, 0, 0] = self._vs * np.sin(q[..., 0])
        out[..., 1, 1, 1] = -self._vn * np.sin(q[..., 1])
        return out

    # -- velocity terms ----------------------------------------------------------------------
    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """``C = [[0, -b sin(Delta) dtheta_ns], [b sin(Delta) dtheta_s, 0]]`` [kg m^2/s]."""
        q = _as_q(q)
        dq = _as_q(dq)
        s = self._b * np.sin(q[..., 0] - q[..., 1])
        out = np.zeros(np.broadcast_shapes(q.shape, dq.shape)[:-1] + (2, 2))
        out[..., 0, 1] = -s * dq[..., 1]
        out[..., 1, 0] = s * dq[..., 0]
        return out

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> Array:
        dq = _as_q(dq)
        return 0.5 * np.einsum("...i,...ij,...j->...", dq, self.mass_matrix(q), dq)


class PinocchioCompassModel:
    """The compass biped URDF through Pinocchio, in absolute angles.

    Parameters
    ----------
    params : CompassParameters
        Masses, lengths and gravity; the URDF is generated from them and
        ``model.gravity`` is set to ``-g e_z`` (Pinocchio's default is 9.81).

    Notes
    -----
    Joint coordinates are ``q_joint = A q`` with ``A`` =
    :data:`~compass_dmoc.conventions.JOINT_FROM_ABSOLUTE`, so
    ``M(q) = A^T M_joint(A q) A``, ``N(q) = A^T g_joint(A q)``, ``C(q, dq) dq = A^T
    (C_joint dq_joint)``. Batched inputs are evaluated state by state.
    """

    def __init__(self, params: CompassParameters | None = None) -> None:
        import pinocchio as pin

        self._pin = pin
        self.params = params or CompassParameters()
        self.model = pin.buildModelFromXML(compass_urdf(self.params))
        self.model.gravity.linear = np.array([0.0, 0.0, -self.params.gravity])
        self.data = self.model.createData()
        self.floating_model = pin.buildModelFromXML(compass_urdf(self.params, floating_base=True))
        self.floating_model.gravity.linear = np.array([0.0, 0.0, -self.params.gravity])
        self.floating_data = self.floating_model.createData()
        self.swing_foot_frame = self.floating_model.getFrameId("swing_foot")
        self.fixed_swing_foot_frame = self.model.getFrameId("swing_foot")

    # -- single-state kernels ------------------------------------------------------------
    def _mass_one(self, q: Array) -> Array:
        mj = self._pin.crba(self.model, self.data, JOINT_FROM_ABSOLUTE @ q)
        mj = np.triu(mj) + np.triu(mj, 1).T  # crba fills the upper triangle
        return JOINT_FROM_ABSOLUTE.T @ mj @ JOINT_FROM_ABSOLUTE

    def _gravity_one(self, q: Array) -> Array:
        gj = self._pin.computeGeneralizedGravity(self.model, self.data, JOINT_FROM_ABSOLUTE @ q)
        return JOINT_FROM_ABSOLUTE.T @ gj

    def _coriolis_one(self, q: Array, dq: Array) -> Array:
        cj = self._pin.computeCoriolisMatrix(
            self.model, self.data, JOINT_FROM_ABSOLUTE @ q, JOINT_FROM_ABSOLUTE @ dq
        )
        return JOINT_FROM_ABSOLUTE.T @ cj @ JOINT_FROM_ABSOLUTE

    def _potential_one(self, q: Array) -> float:
        return float(
            self._pin.computePotentialEnergy(self.model, self.data, JOINT_FROM_ABSOLUTE @ q)
        )

    def _kinetic_one(self, q: Array, dq: Array) -> float:
        return float(
            self._pin.computeKineticEnergy(
                self.model, self.data, JOINT_FROM_ABSOLUTE @ q, JOINT_FROM_ABSOLUTE @ dq
            )
        )

    # -- the CompassModel interface --------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        q = _as_q(q)
        return np.array([self._mass_one(x) for x in q.reshape(-1, 2)]).reshape(
            q.shape[:-1] + (2, 2)
        )

    def gravity(self, q: ArrayLike) -> Array:
        q = _as_q(q)
        return np.array([self._gravity_one(x) for x in q.reshape(-1, 2)]).reshape(q.shape)

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        q, dq = np.broadcast_arrays(_as_q(q), _as_q(dq))
        out = [
            self._coriolis_one(a, b)
            for a, b in zip(q.reshape(-1, 2), dq.reshape(-1, 2), strict=True)
        ]
        return np.array(out).reshape(q.shape[:-1] + (2, 2))

    def potential_energy(self, q: ArrayLike) -> Array:
        q = _as_q(q)
        return np.array([self._potential_one(x) for x in q.reshape(-1, 2)]).reshape(q.shape[:-1])

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> Array:
        q, dq = np.broadcast_arrays(_as_q(q), _as_q(dq))
        out = [
            self._kinetic_one(a, b)
            for a, b in zip(q.reshape(-1, 2), dq.reshape(-1, 2), strict=True)
        ]
        return np.array(out).reshape(q.shape[:-1])

    # -- derivatives from Pinocchio's derivative algorithms ------------------------------------
    def mass_matrix_jacobian(self, q: ArrayLike) -> Array:
        """``dM/dq`` [kg m^2/rad] at one state, shape ``(2, 2, 2)``, by ``computeRNEADerivatives``.

        With ``dq = 0`` and ``ddq = e_j``, RNEA returns ``M e_j + g``; its ``q``-derivative
        minus ``dg/dq`` is column ``j`` of ``dM/dq`` (joint coordinates, then mapped).
        """
        q = _as_q(q).reshape(2)
        pin = self._pin
        qj = JOINT_FROM_ABSOLUTE @ q
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, qj)
        djoint = np.zeros((2, 2, 2))  # [i, j, k] = d M_joint_ij / d qj_k
        for j in range(2):
            dtau_dq, _, _ = pin.computeRNEADerivatives(
                self.model, self.data, qj, np.zeros(2), np.eye(2)[j]
            )
            djoint[:, j, :] = np.asarray(dtau_dq) - np.asarray(dg)
        # M_theta = A^T M_joint(A q) A  =>  dM_theta/dq_a = sum_k A^T dM_joint/dqj_k A A_ka
        return np.einsum(
            "ri,rsk,sj,ka->ija",
            JOINT_FROM_ABSOLUTE,
            djoint,
            JOINT_FROM_ABSOLUTE,
            JOINT_FROM_ABSOLUTE,
        )

    def gravity_jacobian(self, q: ArrayLike) -> Array:
        """``dN/dq`` [N m/rad] at one state, shape ``(2, 2)``.

        From Pinocchio's ``computeGeneralizedGravityDerivatives``, mapped to absolute angles.
        """
        q = _as_q(q).reshape(2)
        dg = self._pin.computeGeneralizedGravityDerivatives(
            self.model, self.data, JOINT_FROM_ABSOLUTE @ q
        )
        return JOINT_FROM_ABSOLUTE.T @ np.asarray(dg) @ JOINT_FROM_ABSOLUTE

    # -- kinematics and impact on the free-base model -----------------------------------------
    def _floating_config(self, q: Array) -> Array:
        return np.concatenate([[0.0, 0.0], JOINT_FROM_ABSOLUTE @ q])

    def swing_foot_position(self, q: ArrayLike) -> Array:
        """Swing-foot position ``(x, z)`` [m] relative to the stance foot (fixed-base model)."""
        pin = self._pin
        qj = JOINT_FROM_ABSOLUTE @ _as_q(q).reshape(2)
        pin.framesForwardKinematics(self.model, self.data, qj)
        p = self.data.oMf[self.fixed_swing_foot_frame].translation
        return np.array([p[0], p[2]])

    def plastic_impact_velocity(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """Velocities ``dq^+`` [rad/s] just after a plastic, non-slipping swing-foot impact.

        Solves the impulse balance of the free-base model (stance foot on prismatic x, z)
        with Pinocchio's ``impulseDynamics``: ``M_f (v^+ - v^-) = J^T Lambda``,
        ``J v^+ = 0`` with ``J`` the swing foot's translational (x, z) Jacobian and
        ``r_coeff = 0``. Returns the absolute-angle velocities *before* the leg swap,
        ``(dtheta_s, dtheta_ns)`` of the pre-impact labelling, and the velocity of the
        old stance foot is whatever the impulse gives it (it lifts off).

        Returns
        -------
        (4,) array: ``(dx_old_stance_foot, dz_old_stance_foot, dtheta_s, dtheta_ns)``.
        """
        pin = self._pin
        q = _as_q(q).reshape(2)
        dq = _as_q(dq).reshape(2)
        fm, fd = self.floating_model, self.floating_data
        qf = self._floating_config(q)
        vf = np.concatenate([[0.0, 0.0], JOINT_FROM_ABSOLUTE @ dq])
        pin.computeJointJacobians(fm, fd, qf)
        pin.framesForwardKinematics(fm, fd, qf)
        jac = pin.getFrameJacobian(
            fm, fd, self.swing_foot_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        jxz = np.asarray(jac)[[0, 2], :]
        vplus = np.asarray(pin.impulseDynamics(fm, fd, qf, vf, jxz, 0.0, 0.0))
        return np.concatenate([vplus[:2], ABSOLUTE_FROM_JOINT @ vplus[2:]])

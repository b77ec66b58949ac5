r"""What every compass-biped model provides: the Lagrangian ``L = 1/2 dq^T M(q) dq - V(q)``.

In the absolute angles ``q = (theta_s, theta_ns)`` of :mod:`compass_dmoc.conventions`, a
model gives ``M(q)``, ``C(q, dq)``, ``N(q) = dV/dq`` and the energies, for a single state
(``q`` of shape ``(2,)``) or a batch (``(..., 2)``); the Euler-Lagrange equation
``M(q) ddq + C(q, dq) dq + N(q) = tau`` gives the forward dynamics. Two implementations:
:class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel` (a URDF through Pinocchio) and
:class:`~compass_dmoc.model.analytic.AnalyticCompassModel` (the closed form).

The general compass: each leg has mass ``m`` with its centre of mass on the leg at ``a``
from the foot (``b = l - a`` from the hip) and inertia ``I_c`` about it, the hip a point
mass ``M``; with ``Delta = theta_s - theta_ns``,

.. math::

    M(q) = \begin{pmatrix} m a^2 + I_c + (m + M) l^2 & -m l b\cos\Delta \\
                           -m l b\cos\Delta & m b^2 + I_c \end{pmatrix},\qquad
    V(q) = g\big((m a + (m + M) l)\cos\theta_s - m b\cos\theta_{ns}\big).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..parameters import CompassParameters

Array = NDArray[Any]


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

    def mass_matrix_derivatives(self, q: ArrayLike, order: int) -> Array:
        """``d^k M/dq^k`` [kg m^2/rad^k], ``k = order`` in 1..3, shape
        ``(..., 2, 2) + (2,) * k``."""
        ...

    def gravity_jacobian(self, q: ArrayLike) -> Array:
        """``dN/dq`` [N m/rad], shape ``(..., 2, 2)``, entry ``[i, a] = dN_i/dq_a``."""
        ...

    def gravity_hessian(self, q: ArrayLike) -> Array:
        """``d^2N/dq^2`` [N m/rad^2], shape ``(..., 2, 2, 2)``."""
        ...

    def acceleration(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
        """``ddq = M^{-1}(tau - C dq - N)`` [rad/s^2] at one state, generalized forces ``tau``."""
        ...

    def acceleration_derivatives(
        self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        """``(ddq, d ddq/dq, d ddq/d dq, M^{-1})`` at one state, holding ``tau`` fixed."""
        ...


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


__all__ = ["CompassModel", "coriolis_force", "forward_dynamics", "total_energy"]

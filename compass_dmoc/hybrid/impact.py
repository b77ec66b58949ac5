r"""The heel-strike reset: the plastic impact of the swing foot followed by the leg swap.

The reset is a perfectly plastic, non-slipping impact of the swing foot followed by the
leg swap: ``theta^+ = (th_ns^-, th_s^-)``, ``dtheta^+ = (dth_ns', dth_s')`` where ``dth'``
are the post-impact rates in the pre-impact labelling (:func:`impact_map`). The closed
form balances two angular momenta (:func:`impact_matrices`,
``Q^+ dtheta' = Q^- dtheta^-``); a Pinocchio model solves the impulse balance
(``impulseDynamics``) instead.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import LEG_SWAP
from ..model import AnalyticCompassModel, CompassModel
from ..parameters import CompassParameters

Array = NDArray[np.float64]


def impact_matrices(params: CompassParameters, q: ArrayLike) -> tuple[Array, Array]:
    r"""``(Q^+, Q^-)`` (2, 2) [kg m^2] of the impact balance ``Q^+ dtheta^+ = Q^- dtheta^-``.

    Rows: (1) angular momentum of the whole biped about the impacting (new stance) foot,
    (2) angular momentum of the trailing (old stance) leg about the hip; both are conserved
    (the ground impulse acts at the new stance foot, the old stance foot leaves the ground
    without impulse, and the only impulse on the trailing leg is the hip's). For the
    general compass, with ``c = cos(th_s^- - th_ns^-)``:

    .. math::

        Q^- = \begin{pmatrix} (2 m a l + M l^2) c - m a b + I_c & I_c - m a b \\
                              I_c - m a b & 0 \end{pmatrix},\quad
        Q^+ = \begin{pmatrix} m_{ss} - m l b c & m_{nn} - m l b c \\
                              -m l b c & m_{nn} \end{pmatrix}

    (:meth:`~compass_dmoc.model.analytic.AnalyticCompassModel.impact_matrices`; ``a = b = l/2``,
    ``I_c = 0`` is Goswami, Thuilot & Espiau's point-mass form).
    """
    return AnalyticCompassModel(params).impact_matrices(q)


def impact_velocity_matrix(params: CompassParameters, q: ArrayLike) -> Array:
    """``P(theta^-) = (Q^+)^{-1} Q^-`` (2, 2): ``dtheta^+ = P dtheta^-`` (after the swap)."""
    q_plus, q_minus = impact_matrices(params, q)
    return np.asarray(np.linalg.solve(q_plus, q_minus), dtype=float)


def closed_form_impact_map(params: CompassParameters, x: ArrayLike) -> Array:
    r"""Closed-form compass-gait reset ``R(x^-) = (S theta^-, P(theta^-) dtheta^-)`` (4,).

    ``S`` swaps the legs, ``P = (Q^+)^{-1} Q^-`` from angular-momentum conservation
    (:func:`impact_matrices`). Does not depend on the slope or on gravity.
    """
    x = np.asarray(x, dtype=float).reshape(4)
    return np.concatenate([LEG_SWAP @ x[:2], impact_velocity_matrix(params, x[:2]) @ x[2:]])


def closed_form_impact_jacobian(params: CompassParameters, x: ArrayLike) -> Array:
    r"""Exact ``dR/dx`` (4, 4) of :func:`closed_form_impact_map`.

    ``dR/dx = [[S, 0], [dP/dtheta dtheta^-, P]]``; ``P`` depends on ``theta`` only through
    ``c = cos(th_s - th_ns)`` and ``Q^\pm`` are affine in ``c``:
    ``dP/dc = (Q^+)^{-1}(dQ^-/dc - dQ^+/dc P)`` (:func:`impact_velocity_matrix_derivatives`),
    ``dc/dtheta = (-sin(th_s - th_ns), sin(th_s - th_ns))``.
    """
    x = np.asarray(x, dtype=float).reshape(4)
    p, dp_dc, _ = impact_velocity_matrix_derivatives(params, x[:2])
    s = np.sin(x[0] - x[1])
    dc_dtheta = np.array([-s, s])
    jac = np.zeros((4, 4))
    jac[:2, :2] = LEG_SWAP
    jac[2:, :2] = np.outer(dp_dc @ x[2:], dc_dtheta)
    jac[2:, 2:] = p
    return jac


def impact_map(model: CompassModel, x: ArrayLike) -> Array:
    r"""Reset of the compass gait: plastic swing-foot impact, then the leg swap (4,).

    With a model that offers ``plastic_impact_velocity`` (:class:`PinocchioCompassModel`:
    ``pin.impulseDynamics`` on the free-base model, ``M_f (v^+ - v^-) = J^T Lambda``,
    ``J v^+ = 0``) the post-impact rates come from the impulse balance; otherwise
    (:class:`AnalyticCompassModel`) from the equivalent closed form
    :func:`closed_form_impact_map`. Then ``theta^+ = (th_ns^-, th_s^-)`` and the rates
    swap likewise.

    Parameters
    ----------
    model : CompassModel
    x : (4,) pre-impact state ``(theta_s, theta_ns, dtheta_s, dtheta_ns)`` [rad, rad/s]
    """
    x = np.asarray(x, dtype=float).reshape(4)
    impulse = getattr(model, "plastic_impact_velocity", None)
    if impulse is None:
        return closed_form_impact_map(model.params, x)
    v = np.asarray(impulse(x[:2], x[2:]), dtype=float)
    return np.concatenate([LEG_SWAP @ x[:2], LEG_SWAP @ v[2:]])


def impact_energy_loss(model: CompassModel, x: ArrayLike) -> float:
    """``T(x^-) - T(R(x^-))`` [J] >= 0: kinetic energy dissipated by the impact at ``x^-``."""
    x = np.asarray(x, dtype=float).reshape(4)
    xp = impact_map(model, x)
    return float(model.kinetic_energy(x[:2], x[2:]) - model.kinetic_energy(xp[:2], xp[2:]))


def impact_velocity_matrix_derivatives(
    params: CompassParameters, q: ArrayLike
) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any]]:
    r"""``P(c)``, ``dP/dc``, ``d^2P/dc^2`` (each (2, 2)) of ``dtheta^+ = P dtheta^-``,
    ``c = cos(theta_s - theta_ns)``.

    ``Q^+ P = Q^-`` (:func:`compass_dmoc.hybrid.impact.impact_matrices`, the general compass) with
    ``Q^\pm`` affine in ``c``: ``dQ^-/dc = [[2 m a l + M l^2, 0], [0, 0]]``,
    ``dQ^+/dc = -m l b [[1, 1], [1, 0]]``, so ``dP/dc = (Q^+)^{-1}(dQ^-/dc - dQ^+/dc P)`` and
    ``d^2P/dc^2 = -2 (Q^+)^{-1} dQ^+/dc dP/dc``.
    """
    twin = AnalyticCompassModel(params)
    q_plus, q_minus = twin.impact_matrices(q)
    pm = np.linalg.solve(q_plus, q_minus)
    dq_plus, dq_minus = twin.impact_matrices_cos_derivatives()
    dp = np.linalg.solve(q_plus, dq_minus - dq_plus @ pm)
    d2p = np.linalg.solve(q_plus, -2.0 * dq_plus @ dp)
    return pm, dp, d2p

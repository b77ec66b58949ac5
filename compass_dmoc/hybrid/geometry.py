r"""Compass-gait geometry: the swing foot's height above the ground and its distance along it.

Angles are absolute, counter-clockwise from the upward gravity vertical
(:mod:`compass_dmoc.conventions`). The hip is at ``l (-sin th_s, cos th_s)`` from the
stance foot, the swing foot at ``l (sin th_ns - sin th_s, cos th_s - cos th_ns)``. The
ground through the stance foot descends toward +x with slope ``sigma = params.slope``
unit tangent ``(cos sigma, -sin sigma)`` and unit normal ``(sin sigma, cos sigma)``.
Projecting the swing-foot vector on them gives

.. math::

    H(\theta) = l\,(\cos(\theta_s + \sigma) - \cos(\theta_{ns} + \sigma))
              = -2 l \sin\!\big(\tfrac{\theta_s + \theta_{ns}}{2} + \sigma\big)
                     \sin\!\big(\tfrac{\theta_s - \theta_{ns}}{2}\big),

    d(\theta) = l\,(\sin(\theta_{ns} + \sigma) - \sin(\theta_s + \sigma))

(height of the swing foot above the ground, the unilateral constraint of the hybrid
system, and its distance along the ground ahead of the stance foot). The factorization
shows the two ways the foot reaches the ground: ``th_s = th_ns`` (legs parallel:
mid-stance scuffing, where ``d = 0``; a rigid compass dips its swing foot through the
ground there and, as in every compass-gait study, that is not an impact) and
``th_s + th_ns = -2 sigma`` (heel strike, the guard, with ``d > 0``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..parameters import CompassParameters

Array = NDArray[np.float64]

#: A heel strike needs the swing foot ahead of the stance foot by more than this fraction of
#: the leg length; the mid-stance scuff (legs parallel) has the foot exactly level with it.
SCUFF_TOLERANCE: float = 1e-6


def swing_foot_height(params: CompassParameters, q: ArrayLike) -> Array:
    r"""``H = l (cos(th_s + sigma) - cos(th_ns + sigma))`` [m]: swing-foot height above the ground.

    ``q : (..., 2) rad``; ``sigma = params.slope`` [rad] (positive downhill toward +x).
    """
    q = np.asarray(q, dtype=float)
    slope = params.slope
    return params.leg_length * (np.cos(q[..., 0] + slope) - np.cos(q[..., 1] + slope))


def swing_foot_height_gradient(params: CompassParameters, q: ArrayLike) -> Array:
    """``dH/dq = l (-sin(th_s + sigma), sin(th_ns + sigma))`` [m/rad], shape ``(..., 2)``."""
    q = np.asarray(q, dtype=float)
    slope = params.slope
    return params.leg_length * np.stack(
        [-np.sin(q[..., 0] + slope), np.sin(q[..., 1] + slope)], axis=-1
    )


def swing_foot_height_hessian_diagonal(params: CompassParameters, q: ArrayLike) -> Array:
    """Diagonal of ``d^2H/dq^2`` (the Hessian is diagonal): ``l (-cos(th_s + sigma),
    cos(th_ns + sigma))`` [m/rad^2], shape ``(..., 2)``."""
    q = np.asarray(q, dtype=float)
    slope = params.slope
    return params.leg_length * np.stack(
        [-np.cos(q[..., 0] + slope), np.cos(q[..., 1] + slope)], axis=-1
    )


def swing_foot_height_third_diagonal(params: CompassParameters, q: ArrayLike) -> Array:
    """Diagonal of ``d^3H/dq^3`` (only ``d^3H/dq_i^3`` is nonzero): ``l (sin(th_s + sigma),
    -sin(th_ns + sigma))`` [m/rad^3], shape ``(..., 2)``."""
    q = np.asarray(q, dtype=float)
    slope = params.slope
    return params.leg_length * np.stack(
        [np.sin(q[..., 0] + slope), -np.sin(q[..., 1] + slope)], axis=-1
    )


def ground_distance(params: CompassParameters, q: ArrayLike) -> Array:
    r"""``d = l (sin(th_ns + sigma) - sin(th_s + sigma))`` [m]: swing foot ahead of the stance foot.

    Signed distance along the ground (positive: the swing foot is ahead, toward +x).
    """
    q = np.asarray(q, dtype=float)
    slope = params.slope
    return params.leg_length * (np.sin(q[..., 1] + slope) - np.sin(q[..., 0] + slope))


def ground_distance_gradient(params: CompassParameters, q: ArrayLike) -> Array:
    """``dd/dq = l (-cos(th_s + sigma), cos(th_ns + sigma))`` [m/rad]: the diagonal of
    ``d^2H/dq^2`` (``d`` and ``H`` are the sine and cosine differences of the same angles),
    :func:`swing_foot_height_hessian_diagonal`."""
    return swing_foot_height_hessian_diagonal(params, q)


def ground_distance_hessian_diagonal(params: CompassParameters, q: ArrayLike) -> Array:
    """Diagonal of ``d^2d/dq^2`` (the Hessian is diagonal), ``l (sin(th_s + sigma),
    -sin(th_ns + sigma))`` [m/rad^2]: :func:`swing_foot_height_third_diagonal`."""
    return swing_foot_height_third_diagonal(params, q)


def step_length(params: CompassParameters, x: ArrayLike) -> float:
    r"""Step length [m] of a heel-strike state: the distance along the ground between the feet.

    ``d = l (sin(th_ns + sigma) - sin(th_s + sigma))``; on flat ground at heel strike
    (``th_ns = -th_s``) this is the paper's ``l (|sin th_s| + |sin th_ns|)``.
    """
    x = np.asarray(x, dtype=float)
    return float(ground_distance(params, x[:2]))


def hip_height(params: CompassParameters, q: ArrayLike) -> Array:
    """``l cos(th_s + sigma)`` [m]: hip height above the ground through the stance foot."""
    q = np.asarray(q, dtype=float)
    return params.leg_length * np.cos(q[..., 0] + params.slope)

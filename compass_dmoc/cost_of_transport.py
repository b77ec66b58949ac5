r"""Specific cost of transport of one step of a periodic gait, and its impact-loss bound.

The paper (section V, after McGeer) rates a gait by the specific resistance

.. math::

    \eta = \frac{P_\mathrm{avg}}{W V_\mathrm{avg}}
         = \frac{1}{W d} \int_0^T \big|\dot\theta^T B u\big|\, dt ,

with ``W = (M + 2 m) g`` the weight [N], ``d`` the step length at heel strike [m]
(:func:`compass_dmoc.hybrid.step_length`, on flat ground ``l (|sin th_s| + |sin th_ns|)``)
and ``dtheta^T B u`` the mechanical power of the inputs [W]. (The paper prints
``theta^T B u``; the power needs the velocities.) Positive and negative work both cost:
a motor braking the leg spends energy too.

Discretization (the paper's ``C_d``, midpoint rule on the interval averages)
-----------------------------------------------------------------------------
On interval ``k`` DMOC takes ``dtheta = (q_{k+1} - q_k)/h`` and the input constant at the
interval average ``ubar_k = (u_k + u_{k+1})/2`` (:mod:`compass_dmoc.gait_file`), so

.. math::

    h\,C\Big(\tfrac{q_k + q_{k+1}}{2}, \tfrac{q_{k+1} - q_k}{h}, \bar u_k\Big)
    = \frac{|e_k|}{W d}, \qquad e_k = (q_{k+1} - q_k)^T B\,\bar u_k \ \text{[J]},

the work of the inputs over the interval; the time step drops out. ``|.|`` is treated
exactly, not smoothed: an optimizer splits ``e_k = e_k^+ - e_k^-`` with
``e_k^\pm >= 0`` and minimizes ``sum_k (e_k^+ + e_k^-)``, which equals
``sum_k |e_k|`` at every optimum (:mod:`compass_dmoc.hybrid_dmoc`).

Impact-loss lower bound (MODEL.md)
----------------------------------
Over one period of a periodic gait the mechanical energy returns to its value, so the
net work of the inputs equals the kinetic energy the heel strike dissipates,
``sum_k e_k = Delta T_impact``. Hence ``sum |e_k| >= sum e_k`` gives

.. math::

    \eta \;\ge\; \eta_\mathrm{impact} = \frac{T(x^-) - T(R(x^-))}{W d},

with equality exactly when the input power is never negative.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import Actuation, input_map
from .hybrid import impact_energy_loss, step_length
from .model import CompassModel
from .parameters import CompassParameters

Array = NDArray[Any]

__all__ = [
    "CostOfTransport",
    "cost_of_transport",
    "impact_loss_lower_bound",
    "interval_work",
]


def interval_work(q: ArrayLike, u: ArrayLike, actuation: Actuation | str) -> Array:
    r"""Work of the inputs on each interval, ``e_k = (q_{k+1} - q_k)^T B (u_k + u_{k+1})/2`` [J].

    Parameters
    ----------
    q : (N+1, 2) rad, nodal configurations ``(theta_s, theta_ns)``
    u : (N+1, n_u) N m, nodal inputs of ``actuation``
    actuation : the input set (sets ``B``)

    Returns
    -------
    (N,) J
    """
    qa = np.asarray(q, dtype=float)
    ua = np.asarray(u, dtype=float)
    b = input_map(actuation)
    if qa.ndim != 2 or qa.shape[1] != 2 or qa.shape[0] < 2:
        raise ValueError(f"q must have shape (N+1, 2) with N >= 1, got {qa.shape}")
    if ua.shape != (qa.shape[0], b.shape[1]):
        raise ValueError(
            f"u must have shape ({qa.shape[0]}, {b.shape[1]}) for actuation "
            f"{Actuation(actuation).value!r}, got {ua.shape}"
        )
    ubar = 0.5 * (ua[:-1] + ua[1:])
    return np.asarray(np.einsum("ki,ij,kj->k", np.diff(qa, axis=0), b, ubar))


@dataclass(frozen=True)
class CostOfTransport:
    """Cost of transport of one step and its parts.

    Attributes
    ----------
    eta : specific cost of transport (dimensionless), ``sum |e_k| / (W d)``
    positive_work : J, ``sum max(e_k, 0)``
    negative_work : J, ``sum max(-e_k, 0)`` (>= 0: the work absorbed by the inputs)
    net_work : J, ``sum e_k``
    step_length : m, ``d``
    weight : N, ``W``
    impact_loss : J, kinetic energy lost at the heel strike ending the step, or NaN
    lower_bound : ``impact_loss / (W d)`` (dimensionless), or NaN
    """

    eta: float
    positive_work: float
    negative_work: float
    net_work: float
    step_length: float
    weight: float
    impact_loss: float
    lower_bound: float

    def to_dict(self) -> dict[str, float]:
        """Named fields: ``eta`` (1), works [J], ``step_length`` [m], ``weight`` [N]."""
        return {
            "eta": self.eta,
            "positive_work_J": self.positive_work,
            "negative_work_J": self.negative_work,
            "net_work_J": self.net_work,
            "step_length_m": self.step_length,
            "weight_N": self.weight,
            "impact_loss_J": self.impact_loss,
            "impact_loss_lower_bound": self.lower_bound,
        }


def cost_of_transport(
    q: ArrayLike,
    u: ArrayLike,
    actuation: Actuation | str,
    params: CompassParameters,
    pre_impact_velocity: ArrayLike | None = None,
    model: CompassModel | None = None,
) -> CostOfTransport:
    r"""``eta = sum_k |e_k| / (W d)`` of a discrete step (module docstring).

    Parameters
    ----------
    q : (N+1, 2) rad, nodal path; ``q_N`` is the heel-strike configuration (sets ``d``)
    u : (N+1, n_u) N m, nodal inputs
    actuation : input set
    params : physical parameters (``W``, ``l``, slope)
    pre_impact_velocity : (2,) rad/s, ``dq(T)``; with it the impact loss and the lower
        bound are filled in (NaN otherwise)
    model : model used for the impact (closed form of the analytic model by default)
    """
    e = interval_work(q, u, actuation)
    qa = np.asarray(q, dtype=float)
    d = step_length(params, np.concatenate([qa[-1], np.zeros(2)]))
    if not d > 0.0:
        raise ValueError(
            f"the last node is not a heel strike ahead of the stance foot (step length {d:.6g} "
            "m <= 0); the cost of transport needs d > 0"
        )
    w = params.weight
    loss = bound = float("nan")
    if pre_impact_velocity is not None:
        loss = impact_loss_lower_bound(
            np.concatenate([qa[-1], np.asarray(pre_impact_velocity, dtype=float)]), params, model
        )
        bound = loss
        loss = bound * w * d
    return CostOfTransport(
        eta=float(np.sum(np.abs(e)) / (w * d)),
        positive_work=float(np.sum(np.maximum(e, 0.0))),
        negative_work=float(np.sum(np.maximum(-e, 0.0))),
        net_work=float(np.sum(e)),
        step_length=float(d),
        weight=float(w),
        impact_loss=float(loss),
        lower_bound=float(bound),
    )


def impact_loss_lower_bound(
    pre_impact_state: ArrayLike, params: CompassParameters, model: CompassModel | None = None
) -> float:
    r"""``eta_impact = (T(x^-) - T(R(x^-))) / (W d)``: no periodic gait ending in ``x^-`` has
    a lower cost of transport (module docstring).

    Parameters
    ----------
    pre_impact_state : (4,) ``(theta_s, theta_ns, dtheta_s, dtheta_ns)`` rad, rad/s, on the guard
    params : physical parameters
    model : model whose impact map is used (the analytic model's closed form by default)
    """
    from .model import AnalyticCompassModel

    x = np.asarray(pre_impact_state, dtype=float).reshape(4)
    mdl: Any = model if model is not None else AnalyticCompassModel(params)
    d = step_length(params, x)
    if not d > 0.0:
        raise ValueError(f"pre-impact state has step length {d:.6g} m <= 0 (not a heel strike)")
    return float(impact_energy_loss(mdl, x) / (params.weight * d))

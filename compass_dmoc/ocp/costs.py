r"""The discrete costs the NLPs minimize, as functions of nodal paths and inputs.

* :func:`effort_integrals`: the effort of the DMOC problem (:mod:`compass_dmoc.ocp.dmoc`),
  ``sum_k h ||ubar_k||`` [N m s] and ``sum_k h ||ubar_k||^2`` [N^2 m^2 s];
* :func:`interval_work`: the paper's work per interval, ``e_k = (q_{k+1} - q_k)^T B ubar_k``
  [J];
* :func:`endpoint_power_work`: the endpoint-power halves ``(h/2) dq_{k+s}^T B ubar_k`` [J]
  of the periodic-gait problem's default cost (:mod:`compass_dmoc.ocp.periodic_gait`).

The cost of transport built from them, and why the endpoint-power quadrature is the
default, are in :mod:`compass_dmoc.analysis.cost_of_transport`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import Actuation, input_map

Array = NDArray[Any]

__all__ = ["effort_integrals", "endpoint_power_work", "interval_work"]


def effort_integrals(u: ArrayLike, h: float) -> tuple[float, float]:
    r"""``(int ||u||_2 dt, int ||u||^2 dt)`` by the midpoint rule over interval averages.

    ``sum_k h ||(u_k + u_{k+1})/2||`` [N m s] and ``sum_k h ||(u_k + u_{k+1})/2||^2``
    [N^2 m^2 s], for nodal inputs ``u`` (N+1, n_u) [N m] on a uniform grid of step ``h``.
    """
    ua = np.asarray(u, dtype=float)
    ubar = 0.5 * (ua[:-1] + ua[1:])
    sq = np.sum(ubar * ubar, axis=1)
    return float(h * np.sum(np.sqrt(sq))), float(h * np.sum(sq))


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
    qa, ua, b = _nodal_arrays(q, "q", u, actuation)
    ubar = 0.5 * (ua[:-1] + ua[1:])
    return np.asarray(np.einsum("ki,ij,kj->k", np.diff(qa, axis=0), b, ubar))


def _nodal_arrays(
    x: ArrayLike, name: str, u: ArrayLike, actuation: Actuation | str
) -> tuple[Array, Array, Array]:
    """``x`` (N+1, 2) and ``u`` (N+1, n_u) as float arrays with ``B``; ValueError naming the
    argument whose shape is wrong."""
    xa = np.asarray(x, dtype=float)
    ua = np.asarray(u, dtype=float)
    b = input_map(actuation)
    if xa.ndim != 2 or xa.shape[1] != 2 or xa.shape[0] < 2:
        raise ValueError(f"{name} must have shape (N+1, 2) with N >= 1, got {xa.shape}")
    if ua.shape != (xa.shape[0], b.shape[1]):
        raise ValueError(
            f"u must have shape ({xa.shape[0]}, {b.shape[1]}) for actuation "
            f"{Actuation(actuation).value!r}, got {ua.shape}"
        )
    return xa, ua, b


def endpoint_power_work(
    dq: ArrayLike,
    u: ArrayLike,
    actuation: Actuation | str,
    step_time: float,
    per_actuator: bool = False,
) -> Array:
    r"""Endpoint-power work halves ``(h/2) dq_{k+s}^T B ubar_k`` [J], (N, 2) (module docstring).

    ``per_actuator=True``: each input's share ``(h/2) (B^T dq_{k+s})_i ubar_{k,i}``, (N, 2,
    n_u), whose sum over ``i`` is the above (for a cost that splits each actuator's work
    into positive and negative parts).

    Parameters
    ----------
    dq : (N+1, 2) rad/s, nodal velocities (discrete Legendre transforms, boundary velocities)
    u : (N+1, n_u) N m, nodal inputs of ``actuation``
    actuation : the input set (sets ``B``)
    step_time : s, ``T = N h``

    Returns
    -------
    (N, 2) J: column 0 at the interval's start node, column 1 at its end node
    """
    va, ua, b = _nodal_arrays(dq, "dq", u, actuation)
    if not (np.isfinite(step_time) and step_time > 0.0):
        raise ValueError(f"step_time must be a finite time > 0 s, got {step_time}")
    h = float(step_time) / (va.shape[0] - 1)
    ubar = 0.5 * (ua[:-1] + ua[1:])
    if per_actuator:
        return 0.5 * h * np.stack([(va[:-1] @ b) * ubar, (va[1:] @ b) * ubar], axis=1)
    bu = ubar @ b.T
    return 0.5 * h * np.stack([np.sum(va[:-1] * bu, 1), np.sum(va[1:] * bu, 1)], axis=1)

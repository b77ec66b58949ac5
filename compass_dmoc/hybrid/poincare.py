r"""The Poincare map of a simple hybrid system and its exact linearization.

Section
-------
The Poincare section is the set of **post-impact states** (just after the reset),
``Sigma = R(G)``. For the compass gait it is the hyperplane
``th_s + th_ns = -2 slope`` (both feet on the ground), charted by the three free
coordinates ``z = (theta_s, dtheta_s, dtheta_ns)``
(:class:`~compass_dmoc.hybrid.system.LinearSection`). The Poincare map is
``P(x) = R(phi(tau(x), x))`` with ``tau(x)`` the time of the first guard crossing, and in
coordinates ``P_z(z) = C P(chart(z))``.

Linearization (exact)
---------------------
With ``Phi = dphi(tau, x)/dx`` from the variational equations along the flow, ``n = dH/dx``
at the pre-impact state ``x^-``, ``f^- = F(x^-, u^-)`` and ``f^+ = F(x^+, u^+)`` the closed-loop
vector field just before and just after the reset, and ``DR`` the exact reset Jacobian,

.. math::

    DP = DR \Big(I - \frac{f^- n^T}{n^T f^-}\Big)\Phi, \qquad
    \Xi = DR + \frac{(f^+ - DR f^-)\, n^T}{n^T f^-}, \qquad
    \mathcal M = \Xi\,\Phi .

``Xi`` is the saltation matrix and ``M`` the fixed-period monodromy matrix; ``M`` has the
trivial multiplier 1 along the flow (``M f^+ = f^+`` on the cycle), ``DP`` has the trivial
multiplier 0 along ``f^+`` (time shifts are projected out by the section). The trivial
multiplier is removed by restricting ``DP`` to the section's tangent space ``T Sigma``
(which ``DP`` maps into itself): ``DP_z = C DP T`` with ``T`` the chart Jacobian. The
eigenvalues of ``DP_z`` are the Floquet multipliers; the cycle is exponentially stable when
they all have modulus < 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import state_to_dict
from .simulation import FlowInterval, apply_reset, integrate_interval
from .system import Controller, SimpleHybridSystem

Array = NDArray[np.float64]


class LimitCycleError(RuntimeError):
    """No limit cycle was found; ``best_guess`` holds Newton's best iterate (post-impact state)."""

    def __init__(self, message: str, best_guess: Array | None = None, residual: float = math.inf):
        super().__init__(message)
        self.best_guess = best_guess
        self.residual = residual


@dataclass
class PoincareEvaluation:
    """One evaluation of the Poincare map at a post-impact state.

    Attributes
    ----------
    x : (n_x,) post-impact state the step starts from
    x_next : (n_x,) post-impact state after one step, ``P(x)``
    interval : FlowInterval of the step (``pre_impact``, ``post_impact`` set)
    jacobian : (n_x, n_x) ``DP`` or None
    monodromy : (n_x, n_x) ``Xi Phi`` or None
    saltation : (n_x, n_x) ``Xi`` or None
    """

    x: Array
    x_next: Array
    interval: FlowInterval
    jacobian: Array | None = None
    monodromy: Array | None = None
    saltation: Array | None = None


def poincare_map(
    system: SimpleHybridSystem,
    controller: Controller,
    x: ArrayLike,
    *,
    jacobian: bool = True,
    t_max: float = 10.0,
    jacobian_error_control: bool = True,
) -> PoincareEvaluation:
    """``P(x)``: one step from the post-impact state ``x`` to the next post-impact state.

    Raises :class:`LimitCycleError` if the step does not end in an impact (it fell, or no
    impact within ``t_max`` seconds). With ``jacobian=True`` also returns the exact ``DP``,
    the saltation matrix and the monodromy matrix (module docstring).
    ``jacobian_error_control=False``: the variational equations ride on the steps the
    state needs (:func:`~compass_dmoc.hybrid.simulation.integrate_interval`).
    """
    x = np.asarray(x, dtype=float).reshape(system.n_state)
    interval, status, message = integrate_interval(
        system,
        controller,
        x,
        0.0,
        t_max,
        variational=jacobian,
        variational_error_control=jacobian_error_control,
    )
    if status != "impact" or interval.pre_impact is None:
        raise LimitCycleError(
            f"the step from {state_to_dict(x)} did not end in an impact: {message}"
        )
    xm = interval.pre_impact
    xp = apply_reset(system, interval)
    out = PoincareEvaluation(x=x, x_next=xp, interval=interval)
    if jacobian:
        phi = interval.state_transition
        assert phi is not None
        n = system.unilateral_constraint_gradient(xm)
        f_minus = system.vector_field(
            xm, np.asarray(controller(interval.duration, xm), dtype=float)
        )
        f_plus = system.vector_field(xp, np.asarray(controller(0.0, xp), dtype=float))
        rate = float(n @ f_minus)
        if rate >= 0.0:
            raise LimitCycleError(
                f"grazing impact (dH/dt = {rate:.3g} >= 0): the Poincare map is not smooth"
            )
        dr = system.reset_jacobian(xm)
        eye = np.eye(system.n_state)
        out.jacobian = dr @ (eye - np.outer(f_minus, n) / rate) @ phi
        out.saltation = dr + np.outer(f_plus - dr @ f_minus, n) / rate
        out.monodromy = out.saltation @ phi
    return out


__all__ = ["LimitCycleError", "PoincareEvaluation", "poincare_map"]

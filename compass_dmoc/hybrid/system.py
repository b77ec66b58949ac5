r"""Simple hybrid (mechanical) control systems, their controllers, and the compass-gait instance.

A simple hybrid control system (Definition 1 of the paper) is ``HC = (D, U, G, R, f, g)``:

* domain ``D = {x : H(x) >= 0}`` from a unilateral constraint ``H`` (swing-foot height),
* guard ``G = {x in D : H(x) = 0, dH/dt(x) < 0}``, intersected with an optional extra
  event condition (for the compass gait: the swing foot is *ahead* of the stance foot),
* reset map ``R : G -> D``,
* continuous dynamics ``xdot = f(x) + g(x) u``; inputs ``u`` enter the generalized forces
  through the input map ``B`` (``tau = B u``).

For a Lagrangian system ``M(q) qdd + C(q, qd) qd + N(q) = B u`` the vector field is
``f = (qd, M^{-1}(-C qd - N))``, ``g = (0, M^{-1} B)``.

Controllers
-----------
The inputs come from a feedback law ``u = controller(t, x)`` (:class:`Controller`), any
object with

* ``__call__(t, x) -> u`` (n_u,) [N m]: the inputs of the system's ``actuation``;
* ``jacobian(t, x) -> du/dx`` (n_u, n_x), exact, or ``None`` if unavailable (the
  variational equations then fall back to central differences);
* ``actuation`` (str) and ``name`` (str).

``t`` is the *step clock*: the time since the start of the current hybrid interval (the
last reset), so time-indexed controllers (feed-forward plus PD along a gait) restart at
every impact and the Poincare map of the closed loop stays autonomous. Controllers of the
state only ignore it. :class:`Passive` (``u = 0``) is the passive walker.

The compass-gait instance (:func:`compass_gait_system`)
--------------------------------------------------------
The unilateral constraint is the swing-foot height ``H`` of
:mod:`compass_dmoc.hybrid.geometry`, the guard its heel-strike zero (``th_s + th_ns =
-2 sigma`` with the swing foot ahead), the reset the plastic impact of
:mod:`compass_dmoc.hybrid.impact`. The post-impact states lie on the hyperplane
``th_s + th_ns = -2 sigma``, which is the Poincare section (:class:`LinearSection`).

Routes (the model decides;
:class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel` says which of its
quantities come from Pinocchio and which from its load-verified identified compass
``model.params``):

* vector field and its Jacobian: the analytic model's scalar closed form
  (:func:`table_one_vector_field`); for any other model ``aba`` /
  ``computeABADerivatives`` or the model's ``M, C, N`` (:func:`mechanical_vector_field`);
* reset :func:`~compass_dmoc.hybrid.impact.impact_map` (``impulseDynamics`` for a
  Pinocchio model); its Jacobian
  :func:`~compass_dmoc.hybrid.impact.closed_form_impact_jacobian` of ``model.params`` (for
  a loaded URDF: the identified compass whose impact map the load verified against
  ``impulseDynamics``);
* ``H = l (cos(th_s + sigma) - cos(th_ns + sigma))`` with ``l = model.params.leg_length``
  (for a loaded URDF the verified swing-foot frame placement); guard: ``H = 0``,
  ``dH/dt < 0``, and the swing foot ahead by more than ``SCUFF_TOLERANCE l``
  (:func:`~compass_dmoc.hybrid.geometry.ground_distance`).
* Failure: the hip at or below the ground (``|th_s + sigma| >= pi/2``).
* Section: post-impact states, ``th_s + th_ns = -2 sigma``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import STATE_FIELDS, Actuation, input_map
from ..model import AnalyticCompassModel, CompassModel
from ..model.analytic import CompassCoefficients
from ..parameters import CompassParameters
from .geometry import (
    SCUFF_TOLERANCE,
    ground_distance,
    swing_foot_height,
    swing_foot_height_gradient,
)
from .impact import closed_form_impact_jacobian, impact_map

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------------
@runtime_checkable
class Controller(Protocol):
    """``u = controller(t, x)``; see the module docstring."""

    name: str
    actuation: str

    def __call__(self, t: float, x: ArrayLike) -> Array: ...

    def jacobian(self, t: float, x: ArrayLike) -> Array | None: ...


@runtime_checkable
class PassiveEquivalent(Protocol):
    """A closed loop that is the passive walker on another ground slope.

    ``equivalent_passive_slope(slope)`` [rad] is that slope when the ground's is ``slope``
    (the passive walker: ``slope``; controlled symmetries: ``slope + gamma``). The limit-cycle
    search continues such a loop from the passive walker's gait when Newton fails.
    """

    def equivalent_passive_slope(self, slope: float) -> float: ...


class Passive:
    """No control: ``u = 0`` (the passive walker).

    Parameters
    ----------
    actuation : Actuation
        The input set of the system it drives (sets ``n_u``).
    """

    name = "passive"

    def __init__(self, actuation: Actuation | str = Actuation.GENERALIZED) -> None:
        self.actuation = Actuation(actuation).value
        self._n_u = input_map(self.actuation).shape[1]

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return np.zeros(self._n_u)

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        return np.zeros((self._n_u, np.asarray(x).shape[-1]))

    def equivalent_passive_slope(self, slope: float) -> float:
        """The passive walker is itself: the ground slope [rad]."""
        return float(slope)

    def __repr__(self) -> str:
        return f"Passive(actuation={self.actuation!r})"


# --------------------------------------------------------------------------------------------
# Poincare section
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinearSection:
    r"""A hyperplane ``{x : n . x = c}`` of the state space with a chart of ``n_x - 1`` coordinates.

    The chart keeps every state entry except the one with the largest ``|n_k|`` (the last
    such entry on a tie), which is solved for: ``x_k = (c - sum_{i != k} n_i x_i) / n_k``.
    For the compass gait (``n = (1, 1, 0, 0)``, ``c = -2 sigma``) the free coordinates are
    ``(theta_s, dtheta_s, dtheta_ns)`` and ``theta_ns = -2 sigma - theta_s``.

    Attributes
    ----------
    normal : (n_x,) array
    offset : float
    names : tuple of the state field names (n_x,)
    """

    normal: Array
    offset: float
    names: tuple[str, ...] = STATE_FIELDS

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=float)
        if n.ndim != 1 or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
            raise ValueError("section normal must be a finite, non-zero vector")
        object.__setattr__(self, "normal", n)

    @property
    def eliminated(self) -> int:
        """Index of the state entry solved for by the chart."""
        a = np.abs(self.normal)
        return int(a.size - 1 - np.argmax(a[::-1]))

    @property
    def free(self) -> tuple[int, ...]:
        """Indices of the state entries that are the section's coordinates."""
        k = self.eliminated
        return tuple(i for i in range(self.normal.size) if i != k)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(self.names[i] for i in self.free)

    def residual(self, x: ArrayLike) -> float:
        """``n . x - c`` (zero on the section)."""
        return float(self.normal @ np.asarray(x, dtype=float) - self.offset)

    def coordinates(self, x: ArrayLike) -> Array:
        """``z = C x`` (n_x - 1,): the free entries of ``x``."""
        return np.asarray(x, dtype=float)[list(self.free)].copy()

    def chart(self, z: ArrayLike) -> Array:
        """The state on the section with free coordinates ``z``."""
        z = np.asarray(z, dtype=float)
        k, free = self.eliminated, list(self.free)
        x = np.empty(self.normal.size)
        x[free] = z
        x[k] = (self.offset - self.normal[free] @ z) / self.normal[k]
        return x

    def project(self, x: ArrayLike) -> Array:
        """``chart(coordinates(x))``: onto the section, keeping the free coordinates."""
        return self.chart(self.coordinates(x))

    def coordinates_jacobian(self) -> Array:
        """``C = dz/dx`` (n_x - 1, n_x)."""
        return np.eye(self.normal.size)[list(self.free)]

    def chart_jacobian(self) -> Array:
        """``T = dx/dz`` (n_x, n_x - 1); its columns span the section's tangent space."""
        k, free = self.eliminated, list(self.free)
        t = np.zeros((self.normal.size, len(free)))
        t[free, range(len(free))] = 1.0
        t[k] = -self.normal[free] / self.normal[k]
        return t


# --------------------------------------------------------------------------------------------
# The general system
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimpleHybridSystem:
    r"""``HC = (D, U, G, R, f, g)`` with exact derivatives for the Poincare linearization.

    Attributes
    ----------
    n_state : int
        Dimension ``n_x`` of the state.
    input_map : (n_q, n_u) array
        ``B``: generalized forces ``tau = B u`` [N m].
    actuation : str
        Name of the input set (:class:`~compass_dmoc.conventions.Actuation`).
    vector_field : callable ``(x, u) -> (n_x,)``
        ``F(x, u) = f(x) + g(x) u``.
    vector_field_jacobian : callable ``(x, u) -> (F_x (n_x, n_x), F_u (n_x, n_u))``
        Exact partial derivatives of ``F``; ``F_u = g(x)``.
    unilateral_constraint : callable ``x -> float``
        ``H(x)``; the domain is ``H >= 0``.
    unilateral_constraint_gradient : callable ``x -> (n_x,)``
        ``dH/dx``.
    reset : callable ``x^- -> x^+``
    reset_jacobian : callable ``x^- -> (n_x, n_x)``
        ``dR/dx`` at a guard state.
    guard_condition : callable ``x -> bool``
        Extra event condition on top of ``H = 0, dH/dt < 0`` (always true by default).
    failure : callable ``x -> str | None``
        Reason why ``x`` is a failed state (the biped fell), or ``None``.
    section : LinearSection or None
        The Poincare section holding the post-impact states ``R(G)``.
    kinetic_energy, potential_energy : callables ``x -> float`` or None
        Energies [J], for energy balances and impact losses.
    name : str
    params : CompassParameters or None
        Physical parameters, when the system is a compass biped.
    model : CompassModel or None
        The Lagrangian model behind the vector field, when there is one.
    info : dict
        Free description.
    """

    n_state: int
    input_map: Array
    actuation: str
    vector_field: Callable[[Array, Array], Array]
    vector_field_jacobian: Callable[[Array, Array], tuple[Array, Array]]
    unilateral_constraint: Callable[[Array], float]
    unilateral_constraint_gradient: Callable[[Array], Array]
    reset: Callable[[Array], Array]
    reset_jacobian: Callable[[Array], Array]
    guard_condition: Callable[[Array], bool] = field(default=lambda x: True)
    failure: Callable[[Array], str | None] = field(default=lambda x: None)
    section: LinearSection | None = None
    kinetic_energy: Callable[[Array], float] | None = None
    potential_energy: Callable[[Array], float] | None = None
    name: str = "simple hybrid system"
    params: CompassParameters | None = None
    model: Any = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_input(self) -> int:
        return int(np.asarray(self.input_map).shape[1])

    def drift(self, x: ArrayLike) -> Array:
        """``f(x) = F(x, 0)`` (n_x,)."""
        return self.vector_field(np.asarray(x, dtype=float), np.zeros(self.n_input))

    def control_matrix(self, x: ArrayLike) -> Array:
        """``g(x) = dF/du`` (n_x, n_u)."""
        return self.vector_field_jacobian(np.asarray(x, dtype=float), np.zeros(self.n_input))[1]

    def constraint_rate(self, x: ArrayLike, u: ArrayLike | None = None) -> float:
        """``dH/dt = dH/dx . F(x, u)``."""
        x = np.asarray(x, dtype=float)
        uu = np.zeros(self.n_input) if u is None else np.asarray(u, dtype=float)
        return float(self.unilateral_constraint_gradient(x) @ self.vector_field(x, uu))

    def in_guard(self, x: ArrayLike, u: ArrayLike | None = None, tol: float = 1e-9) -> bool:
        """``|H(x)| <= tol``, ``dH/dt < 0`` and the extra guard condition."""
        x = np.asarray(x, dtype=float)
        return (
            abs(self.unilateral_constraint(x)) <= tol
            and self.constraint_rate(x, u) < 0.0
            and bool(self.guard_condition(x))
        )


# --------------------------------------------------------------------------------------------
# Continuous dynamics with exact Jacobians
# --------------------------------------------------------------------------------------------
def table_one_vector_field(
    params: CompassParameters, b: Array
) -> tuple[Callable[[Array, Array], Array], Callable[[Array, Array], tuple[Array, Array]]]:
    r"""Scalar closed form of :func:`mechanical_vector_field` for the analytic general compass.

    With ``Delta = th_s - th_ns``, ``c = cos Delta``, ``s = sin Delta`` and the constants of
    :class:`~compass_dmoc.model.analytic.CompassCoefficients` (``a_s = m_ss``, ``a_n = m_nn``,
    ``k = m l b``, ``v_s``, ``v_n``): ``M = [[a_s, -k c], [-k c, a_n]]``,
    ``r = tau - C dq - N``
    ``= (tau_s + k s w_ns^2 + v_s sin th_s, tau_ns - k s w_s^2 - v_n sin th_ns)``,
    ``ddq = M^{-1} r``, ``d ddq/dq_a = M^{-1}(dr/dq_a - dM/dq_a ddq)`` with
    ``dM/dDelta = [[0, k s], [k s, 0]]``, ``d ddq/dw = M^{-1} dr/dw``. Equal to the
    generic path of :class:`~compass_dmoc.model.analytic.AnalyticCompassModel` (tested).
    """
    co = CompassCoefficients.of(params)
    a_s, a_n, k, v_s, v_n = co.m_ss, co.m_nn, co.k, co.v_s, co.v_n
    n_u = b.shape[1]
    # the state and input as Python floats: the ODE solver calls these at every stage
    b0, b1 = np.asarray(b, dtype=float).tolist()

    def parts(x: Array, u: Array) -> tuple[float, ...]:
        ts, tns, ws, wns = np.asarray(x, dtype=float).tolist()
        ul = np.asarray(u, dtype=float).reshape(-1).tolist()
        tau = (
            sum(bj * uj for bj, uj in zip(b0, ul, strict=True)),
            sum(bj * uj for bj, uj in zip(b1, ul, strict=True)),
        )
        d = ts - tns
        c, sn = math.cos(d), math.sin(d)
        det = a_s * a_n - (k * c) ** 2
        i11, i12, i22 = a_n / det, k * c / det, a_s / det
        r1 = tau[0] + k * sn * wns * wns + v_s * math.sin(ts)
        r2 = tau[1] - k * sn * ws * ws - v_n * math.sin(tns)
        return ts, tns, ws, wns, c, sn, i11, i12, i22, i11 * r1 + i12 * r2, i12 * r1 + i22 * r2

    def vector_field(x: Array, u: Array) -> Array:
        _, _, ws, wns, _, _, _, _, _, acc_s, acc_ns = parts(x, u)
        return np.array([ws, wns, acc_s, acc_ns])

    def vector_field_jacobian(x: Array, u: Array) -> tuple[Array, Array]:
        ts, tns, ws, wns, c, sn, i11, i12, i22, acc_s, acc_ns = parts(x, u)
        minv = np.array([[i11, i12], [i12, i22]])
        # d r / d Delta, minus dM/dDelta ddq, then the direct angle terms
        g1 = k * c * wns * wns - k * sn * acc_ns
        g2 = -k * c * ws * ws - k * sn * acc_s
        dr_dq = np.array([[g1 + v_s * math.cos(ts), -g1], [g2, -g2 - v_n * math.cos(tns)]])
        dr_dw = np.array([[0.0, 2.0 * k * sn * wns], [-2.0 * k * sn * ws, 0.0]])
        fx = np.zeros((4, 4))
        fx[0, 2] = fx[1, 3] = 1.0
        fx[2:, :2] = minv @ dr_dq
        fx[2:, 2:] = minv @ dr_dw
        fu = np.zeros((4, n_u))
        fu[2:] = minv @ b
        return fx, fu

    return vector_field, vector_field_jacobian


def mechanical_vector_field(
    model: CompassModel, b: Array
) -> tuple[Callable[[Array, Array], Array], Callable[[Array, Array], tuple[Array, Array]]]:
    """``F(x, u) = (dq, M^{-1}(B u - C dq - N))`` and its exact Jacobian ``(F_x, F_u)``.

    Generic over the model interface (the model's ``acceleration`` and
    ``acceleration_derivatives``: ``aba`` and ``computeABADerivatives`` for Pinocchio
    models). For exactly :class:`AnalyticCompassModel` use the faster scalar
    :func:`table_one_vector_field`.
    """

    def vector_field(x: Array, u: Array) -> Array:
        q, dq = x[:2], x[2:]
        return np.concatenate([dq, model.acceleration(q, dq, b @ u)])

    def vector_field_jacobian(x: Array, u: Array) -> tuple[Array, Array]:
        _, dq_, ddq_, minv = model.acceleration_derivatives(x[:2], x[2:], b @ u)
        fx = np.zeros((4, 4))
        fx[:2, 2:] = np.eye(2)
        fx[2:, :2] = dq_
        fx[2:, 2:] = ddq_
        fu = np.zeros((4, b.shape[1]))
        fu[2:] = minv @ b
        return fx, fu

    return vector_field, vector_field_jacobian


def compass_gait_system(
    params: CompassParameters | None = None,
    model: CompassModel | None = None,
    actuation: Actuation | str = Actuation.GENERALIZED,
) -> SimpleHybridSystem:
    r"""The compass biped as a :class:`SimpleHybridSystem`.

    Parameters
    ----------
    params : CompassParameters
        Masses, leg length, gravity and ground slope (the paper's by default). When a
        model is given its parameters are used and ``params`` must be ``None`` or equal.
    model : CompassModel, optional
        :class:`AnalyticCompassModel` (default, fast) or :class:`PinocchioCompassModel`
        (dynamics by ``aba``/``computeABADerivatives``, reset by ``impulseDynamics``).
    actuation : Actuation
        Input set: generalized forces ``B = I`` (the paper), ``full`` (ankle, hip:
        ``B = A^T``) or ``under`` (hip only).

    The routes each quantity takes are in the module docstring.
    """
    if model is None:
        params = params or CompassParameters()
        model = AnalyticCompassModel(params)
    elif params is not None and params != model.params:
        raise ValueError(f"params {params} differ from the model's {model.params}")
    p = model.params
    b = input_map(actuation)
    if type(model) is AnalyticCompassModel:
        vf, vf_jac = table_one_vector_field(model.params, b)
    else:
        vf, vf_jac = mechanical_vector_field(model, b)
    mdl = model

    def constraint(x: Array) -> float:
        return float(swing_foot_height(p, x[:2]))

    def constraint_gradient(x: Array) -> Array:
        return np.concatenate([swing_foot_height_gradient(p, x[:2]), np.zeros(2)])

    def guard_condition(x: Array) -> bool:
        return bool(ground_distance(p, x[:2]) > SCUFF_TOLERANCE * p.leg_length)

    def failure(x: Array) -> str | None:
        if abs(x[0] + p.slope) >= 0.5 * np.pi:
            return f"fell: stance leg at {x[0]:.3f} rad, hip at or below the ground"
        return None

    def reset(x: Array) -> Array:
        return impact_map(mdl, x)

    def reset_jacobian(x: Array) -> Array:
        return closed_form_impact_jacobian(p, x)

    def kinetic(x: Array) -> float:
        return float(mdl.kinetic_energy(x[:2], x[2:]))

    def potential(x: Array) -> float:
        return float(mdl.potential_energy(x[:2]))

    return SimpleHybridSystem(
        n_state=4,
        input_map=b,
        actuation=Actuation(actuation).value,
        vector_field=vf,
        vector_field_jacobian=vf_jac,
        unilateral_constraint=constraint,
        unilateral_constraint_gradient=constraint_gradient,
        reset=reset,
        reset_jacobian=reset_jacobian,
        guard_condition=guard_condition,
        failure=failure,
        section=LinearSection(np.array([1.0, 1.0, 0.0, 0.0]), -2.0 * p.slope),
        kinetic_energy=kinetic,
        potential_energy=potential,
        name="compass gait",
        params=p,
        model=mdl,
        info={"model_name": type(mdl).__name__},
    )

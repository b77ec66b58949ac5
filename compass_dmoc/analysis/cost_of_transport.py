r"""Specific cost of transport of one step of a periodic gait, and its impact-loss bound.

The paper (section V, after McGeer) rates a gait by the specific resistance

.. math::

    \eta = \frac{P_\mathrm{avg}}{W V_\mathrm{avg}}
         = \frac{1}{W d} \int_0^T \big|\dot\theta^T B u\big|\, dt ,

with ``W = (M + 2 m) g`` the weight [N], ``d`` the step length at heel strike [m]
(:func:`compass_dmoc.hybrid.geometry.step_length`, on flat ground ``l (|sin th_s| + |sin th_ns|)``)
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
``sum_k |e_k|`` at every optimum (:mod:`compass_dmoc.ocp.periodic_gait`).

Endpoint-power quadrature (the library's default cost, beyond the paper)
--------------------------------------------------------------------------
The interval work cannot see the power change sign INSIDE an interval: an optimizer can
drive ``e_k`` to zero while large torques act and the power swings from positive to
negative (the replayed torques of such optima cost 1.4-6x the discrete eta). The
trapezoid of ``|power|`` at both ends of every interval, with the nodal velocities of the
discrete Legendre transforms (``dq_k = M(q_k)^{-1} p_k``),

.. math::

    \int_{t_k}^{t_{k+1}} |\dot\theta^T B \bar u_k|\,dt \approx
    \frac h2 \big(|\dot\theta_k^T B \bar u_k| + |\dot\theta_{k+1}^T B \bar u_k|\big),

sees it: with the power linear across the interval it over-estimates ``int |P|`` exactly
when the sign changes, and equals the trapezoid of ``P`` otherwise
(:func:`endpoint_power_work`). Both halves are split into ``+/-`` parts as above.

Impact-loss lower bound
-----------------------
Over one period of a periodic gait (:doc:`/paper`) the mechanical energy returns to its
value, so the net work of the inputs equals the kinetic energy the heel strike dissipates,
``sum_k e_k = Delta T_impact``. Hence ``sum |e_k| >= sum e_k`` gives

.. math::

    \eta \;\ge\; \eta_\mathrm{impact} = \frac{T(x^-) - T(R(x^-))}{W d},

with equality exactly when the input power is never negative. (With the endpoint-power
quadrature the halves sum to the trapezoid of the power, equal to ``sum_k e_k`` up to
``O(h^2)``, so the bound holds to that order.)

Cost of tracking (:func:`tracking_cost`)
----------------------------------------
    ``eta = (1/(W d)) int |dtheta^T B u| dt`` over ``n_steps`` simulated steps, ``W`` the
    plant's weight and ``d`` the distance actually walked (the sum of the step lengths at
    the heel strikes). ``int |p| dt`` is its own quadrature of the simulated flow
    (:func:`absolute_work`): on every solver step of the dense output the power ``p`` is
    split at its sign changes (``brentq``) and each piece is integrated by 6-point
    Gauss-Legendre; its signed counterpart reproduces the simulation's ``work``
    quadrature (tested).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from ..conventions import Actuation
from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem, impact_energy_loss, step_length
from ..hybrid.simulation import REFERENCE_RTOL, FlowInterval, HybridFlow, simulate_hybrid
from ..hybrid.system import Controller
from ..model import AnalyticCompassModel, CompassModel
from ..ocp.costs import endpoint_power_work, interval_work
from ..parameters import CompassParameters

Array = NDArray[Any]

__all__ = [
    "CostOfTransport",
    "GAUSS_W",
    "GAUSS_X",
    "SETTLED_TOL",
    "TrackingCost",
    "absolute_work",
    "cost_of_transport",
    "flow_cost",
    "gait_cost_of_transport",
    "gait_eta",
    "impact_loss_lower_bound",
    "tracking_cost",
]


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
    *,
    quadrature: str = "interval-work",
    dq: ArrayLike | None = None,
    step_time: float | None = None,
    per_actuator: bool = False,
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
    quadrature : "interval-work" (the paper's ``e_k``) or "endpoint-power" (the halves of
        :func:`endpoint_power_work`, which need ``dq`` (N+1, 2) rad/s and ``step_time`` s)
    per_actuator : endpoint-power only: split each input's work separately, ``eta = sum_i
        |e_i| / (W d)`` (each actuator pays for its own braking)
    """
    if quadrature == "interval-work":
        if per_actuator:
            raise ValueError("per_actuator needs the endpoint-power quadrature")
        e = interval_work(q, u, actuation)
    elif quadrature == "endpoint-power":
        if dq is None or step_time is None:
            raise ValueError("the endpoint-power quadrature needs dq (N+1, 2) and step_time")
        e = endpoint_power_work(dq, u, actuation, step_time, per_actuator).ravel()
    else:
        raise ValueError(
            f"quadrature must be 'interval-work' or 'endpoint-power', got {quadrature!r}"
        )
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
    x = np.asarray(pre_impact_state, dtype=float).reshape(4)
    mdl: Any = model if model is not None else AnalyticCompassModel(params)
    d = step_length(params, x)
    if not d > 0.0:
        raise ValueError(f"pre-impact state has step length {d:.6g} m <= 0 (not a heel strike)")
    return float(impact_energy_loss(mdl, x) / (params.weight * d))


def gait_cost_of_transport(gait: Any) -> CostOfTransport:
    """:func:`cost_of_transport` of a :class:`~compass_dmoc.gait_file.Gait` with the quadrature
    its producer optimized (``gait.meta["cost_quadrature"]``, ``["work_per_actuator"]``; the
    interval work when the file does not say, as for the limit cycles), its nodal velocities
    and step time."""
    quad = str(gait.meta.get("cost_quadrature", "interval-work"))
    per = bool(gait.meta.get("work_per_actuator", False))
    return cost_of_transport(
        gait.q,
        gait.u,
        gait.actuation,
        gait.params,
        gait.dq[-1],
        quadrature=quad,
        dq=gait.dq,
        step_time=gait.step_time,
        per_actuator=per,
    )


#: A walk of the cost of tracking whose consecutive post-impact states agree to this [rad,
#: rad/s] is on its limit cycle: :func:`analyze` and :func:`robustness` count its remaining
#: steps as copies of the last one (not simulated; eta then moves by < 1e-6 relative,
#: measured on the shipped gaits).
SETTLED_TOL: float = 1e-7
GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(6)


def _actuator_power(
    system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, t: Array
) -> Array:
    """Power of each input ``(B^T dtheta)_i u_i`` [W], (len(t), n_u); the row sums are
    ``dtheta^T B u``."""
    x = iv.state(t)
    b = np.asarray(system.input_map, dtype=float)
    u = np.array(
        [np.asarray(controller(tk - iv.t0, xk), dtype=float) for tk, xk in zip(t, x, strict=True)]
    )
    return np.asarray((x[:, 2:] @ b) * u.reshape(t.size, -1))


def _power(system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, t: Array) -> Array:
    return np.asarray(np.sum(_actuator_power(system, controller, iv, t), axis=1))


def absolute_work(
    system: SimpleHybridSystem,
    controller: Controller,
    interval: FlowInterval,
    per_actuator: bool = False,
) -> tuple[float, float]:
    r"""``(int |p| dt, int p dt)`` [J] over a simulated interval, ``p = dtheta^T B u``.

    On every solver step ``[t_i, t_{i+1}]`` of the dense output, ``p`` is sampled at the
    ends and the 6 Gauss points; a sign change between consecutive samples is located by
    ``brentq`` and the step split there; each piece is integrated by 6-point
    Gauss-Legendre (exact for the smooth power up to the dense-output accuracy).

    ``per_actuator=True`` gives ``sum_i int |p_i| dt`` instead, ``p_i = (B^T dtheta)_i u_i``
    the power of input ``i`` (each actuator pays for its own braking; no actuator's
    negative work powers another), with the same sign-change splitting per input.
    """
    if not per_actuator:
        return _absolute_integral(lambda t: _power(system, controller, interval, t), interval.t)
    n_u = int(np.asarray(system.input_map).shape[1])
    parts = [_absolute_integral(_one_input_power(system, controller, interval, i), interval.t)
             for i in range(n_u)]  # fmt: skip
    return float(sum(a for a, _ in parts)), float(sum(n for _, n in parts))


def _one_input_power(
    system: SimpleHybridSystem, controller: Controller, iv: FlowInterval, i: int
) -> Callable[[Array], Array]:
    def power(t: Array) -> Array:
        return np.asarray(_actuator_power(system, controller, iv, t)[:, i])

    return power


def _absolute_integral(power: Callable[[Array], Array], ts: Array) -> tuple[float, float]:
    """``(int |p| dt, int p dt)`` of a smooth ``p(t)`` over the solver steps ``ts``."""
    abs_w = net_w = 0.0
    for a, b in zip(ts[:-1], ts[1:], strict=True):
        if b <= a:
            continue
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        nodes = np.concatenate([[a], mid + half * GAUSS_X, [b]])
        pw = power(nodes)
        cuts = [a]
        for i in range(nodes.size - 1):
            if pw[i] * pw[i + 1] < 0.0:
                cuts.append(
                    brentq(
                        lambda s: float(power(np.array([s]))[0]),
                        nodes[i],
                        nodes[i + 1],
                        xtol=1e-14,
                    )
                )
        cuts.append(b)
        if len(cuts) == 2:
            val = half * float(GAUSS_W @ pw[1:-1])
            abs_w += abs(val)
            net_w += val
            continue
        for c0, c1 in zip(cuts[:-1], cuts[1:], strict=True):
            m, h = 0.5 * (c0 + c1), 0.5 * (c1 - c0)
            val = h * float(GAUSS_W @ power(m + h * GAUSS_X))
            abs_w += abs(val)
            net_w += val
    return abs_w, net_w


@dataclass
class TrackingCost:
    """Cost of transport of a simulated walk.

    Attributes
    ----------
    status : the simulation's status ("completed", "fell", ...)
    steps : impacts walked
    eta : ``sum |work| / (W d)`` (NaN if no step was completed)
    absolute_work : J, ``int |p| dt`` over the completed steps
    net_work : J, ``int p dt``
    distance : m, sum of the step lengths at the heel strikes
    weight : N, the plant's weight ``W``
    step_absolute_work, step_net_work : (steps,) J per step
    step_lengths, step_times : (steps,) m, s
    impact_losses : (steps,) J
    simulated_steps : steps actually simulated; the others repeat the last one (a walk
        settled on its limit cycle, see :func:`tracking_cost`)
    final_state : (4,) post-impact state after the last simulated step (None if none)
    """

    status: str
    steps: int
    eta: float
    absolute_work: float
    net_work: float
    distance: float
    weight: float
    step_absolute_work: Array
    step_net_work: Array
    step_lengths: Array
    step_times: Array
    impact_losses: Array
    simulated_steps: int = -1
    final_state: Array | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.simulated_steps < 0:
            self.simulated_steps = self.steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "steps": self.steps,
            "eta": self.eta,
            "absolute_work_J": self.absolute_work,
            "net_work_J": self.net_work,
            "distance_m": self.distance,
            "weight_N": self.weight,
            "mean_step_length_m": float(np.mean(self.step_lengths)) if self.steps else None,
            "mean_step_time_s": float(np.mean(self.step_times)) if self.steps else None,
            "simulated_steps": self.simulated_steps,
        }


def flow_cost(
    system: SimpleHybridSystem, controller: Controller, flow: HybridFlow, repeat_last: int = 0
) -> TrackingCost:
    """:class:`TrackingCost` of the completed steps of a simulated ``flow``, and of
    ``repeat_last`` more steps equal to its last one (a flow settled on its cycle)."""
    params = system.params or CompassParameters()
    done = [iv for iv in flow.intervals if iv.pre_impact is not None]
    aw, nw, lengths, times, losses = [], [], [], [], []
    for iv in done:
        a, n = absolute_work(system, controller, iv)
        aw.append(a)
        nw.append(n)
        assert iv.pre_impact is not None
        lengths.append(step_length(params, iv.pre_impact))
        times.append(iv.duration)
        losses.append(float(iv.impact_energy_loss or 0.0))
    simulated = len(done)
    if done and repeat_last > 0:
        for values in (aw, nw, lengths, times, losses):
            values.extend([values[-1]] * repeat_last)
    dist = float(np.sum(lengths))
    w = params.weight
    eta = float(np.sum(aw) / (w * dist)) if done and dist > 0 else math.nan
    return TrackingCost(
        status=flow.status,
        steps=len(aw),
        eta=eta,
        absolute_work=float(np.sum(aw)),
        net_work=float(np.sum(nw)),
        distance=dist,
        weight=float(w),
        step_absolute_work=np.array(aw),
        step_net_work=np.array(nw),
        step_lengths=np.array(lengths),
        step_times=np.array(times),
        impact_losses=np.array(losses),
        simulated_steps=simulated,
        final_state=flow.final_state.copy() if flow.intervals else None,
    )


def tracking_cost(
    system: SimpleHybridSystem,
    controller: Controller,
    x0: ArrayLike,
    n_steps: int = 20,
    rtol: float = REFERENCE_RTOL,
    settled_tol: float | None = None,
) -> TrackingCost:
    """Simulate ``n_steps`` steps from the post-impact state ``x0`` and take their ``eta``
    (``rtol``: ODE tolerance, ``atol = rtol / 10``).

    With ``settled_tol`` [rad, rad/s] the walk stops once two consecutive post-impact
    states agree to it (``||x_k - x_{k-1}||_inf < settled_tol``): it is then on a limit
    cycle, and the remaining steps are counted as copies of the last simulated one
    (``simulated_steps`` says how many were simulated).
    """
    if settled_tol is None:
        flow = simulate_hybrid(
            system, controller, x0, n_steps=n_steps, t_max=5.0 * n_steps, rtol=rtol,
            atol=0.1 * rtol,
        )  # fmt: skip
        return flow_cost(system, controller, flow)
    intervals: list[FlowInterval] = []
    x, t = np.asarray(x0, dtype=float), 0.0
    status, message = "completed", ""
    for k in range(n_steps):
        step = simulate_hybrid(
            system, controller, x, n_steps=1, t0=t, t_max=5.0 * n_steps, rtol=rtol,
            atol=0.1 * rtol,
        )  # fmt: skip
        intervals += step.intervals
        if not step.success:
            status, message = step.status, step.message
            break
        x_next, t = step.final_state, step.t_final
        settled = float(np.max(np.abs(x_next - x))) < settled_tol
        x = x_next
        if settled:
            flow = HybridFlow(intervals, "completed", f"settled after {k + 1} step(s)")
            return flow_cost(system, controller, flow, repeat_last=n_steps - k - 1)
    return flow_cost(system, controller, HybridFlow(intervals, status, message))


def gait_eta(gait: Gait) -> float:
    """The reference gait's own discrete ``eta``, with the quadrature it was optimized for
    (:func:`compass_dmoc.analysis.cost_of_transport.gait_cost_of_transport`)."""
    return gait_cost_of_transport(gait).eta

"""Validation of an optimized gait: discrete guard check, replay of its torques in the
continuous hybrid simulation, mesh check (:func:`validate_gait`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..control.feedback import FeedForward
from ..conventions import state_to_dict
from ..gait_file import Gait
from ..hybrid import (
    SCUFF_TOLERANCE,
    compass_gait_system,
    ground_distance,
    step_length,
    swing_foot_height,
)
from ..hybrid.simulation import simulate_hybrid
from .cost_of_transport import absolute_work, gait_cost_of_transport


@dataclass(frozen=True)
class ValidationTolerances:
    """When a gait counts as validated (defaults in brackets).

    Attributes
    ----------
    replay_state : [0.05] max |x_sim(T_sim^-) - x_N| over (rad, rad/s) at the replayed impact
    replay_time : [0.05] |T_sim - T| / T
    mesh : [0.05] |eta(2N) - eta(N)| / eta(N)
    guard : [1e-9] m, a node counts as touching the ground when H <= this
    replay_eta : [0.1] |eta_replay - eta| / eta: the replayed step's continuous-time cost of
        transport ``int |dtheta^T B u| dt / (W d)`` against the discrete one. The discrete
        eta of the paper's interval-work quadrature sees the power only through the interval
        works ``dq_k^T B ubar_k``; an optimum can make those vanish while the power changes
        sign inside the interval (measured, fully actuated, N = 24: discrete 0.0085, replayed
        0.05), and the 2N mesh check does not see it because the finer optimum does the
        same. The default endpoint-power quadrature passes (same problem: 0.00905 against
        0.00920 replayed)
    """

    replay_state: float = 0.05
    replay_time: float = 0.05
    mesh: float = 0.05
    guard: float = 1e-9
    replay_eta: float = 0.1


@dataclass(frozen=True)
class GaitValidation:
    """Validation figures of one gait (:func:`validate_gait`).

    Attributes
    ----------
    valid : all checks passed; reasons : why not (empty when valid)
    premature_guard_node : first node k < N with the swing foot ahead and at/below the
        ground (a heel strike before the end), or None
    touch_nodes : interior nodes where H(q_k) <= tolerance (mid-stance touches)
    min_height_after_crossing : m, lowest H at nodes after the legs cross, before N
    replay_status : hybrid simulation status ("completed", "fell", "no_impact", ...)
    replay_step_time : s; replay_step_length : m
    replay_state_error : max |x_sim^- - x_N| [rad, rad/s]; replay_end_state : named dict
    replay_time_error : s, T_sim - T
    eta_N, eta_2N : cost of transport at N and 2N intervals; mesh_change : relative
    eta_replay : the replayed step's continuous-time cost of transport (``int |p| dt`` by
        :func:`compass_dmoc.analysis.cost_of_transport.absolute_work`, ``sum_i int |p_i| dt``
        for a gait whose ``meta["work_per_actuator"]`` is true, over ``W`` times the replayed step
        length); NaN without a replayed step
    """

    valid: bool
    reasons: tuple[str, ...]
    premature_guard_node: int | None
    touch_nodes: tuple[int, ...]
    min_height_after_crossing: float
    replay_status: str
    replay_step_time: float
    replay_step_length: float
    replay_state_error: float
    replay_end_state: dict[str, float] | None
    replay_time_error: float
    eta_N: float
    eta_2N: float
    mesh_change: float
    eta_replay: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["reasons"] = list(self.reasons)
        d["touch_nodes"] = list(self.touch_nodes)
        return d


def guard_check(gait: Gait, tolerance: float = 1e-9) -> tuple[int | None, tuple[int, ...], float]:
    """Discrete guard check of a gait: ``(premature node or None, touch nodes, min height
    after the crossing)``. A premature crossing is a node ``0 < k < N`` with the swing foot
    ahead of the stance foot (``d > SCUFF_TOLERANCE l``) and below the ground, ``H(q_k) <
    -tolerance``; the mid-stance scuff (legs parallel, foot level with the stance foot) is
    not one. A node with ``|H| <= tolerance`` is a touch (listed): the foot-clearance rows
    allow the foot "at or above the ground", and an active-set solver (our SQP) returns
    such a grazing node with ``H = 0`` exactly where an interior-point one stayed ~1e-9
    above it."""
    p = gait.params
    q = gait.q
    hgt = swing_foot_height(p, q)
    ahead = ground_distance(p, q) > SCUFF_TOLERANCE * p.leg_length
    interior = np.arange(1, q.shape[0] - 1)
    bad = [int(k) for k in interior if ahead[k] and hgt[k] < -tolerance]
    touch = tuple(int(k) for k in interior if hgt[k] <= tolerance)
    after = [float(hgt[k]) for k in interior if ahead[k]]
    return (bad[0] if bad else None), touch, (min(after) if after else math.inf)


def validate_gait(
    gait: Gait,
    eta_fine: float | None = None,
    eta_coarse: float | None = None,
    tolerances: ValidationTolerances | None = None,
    model: Any = None,
) -> GaitValidation:
    """Check a gait: (1) no guard crossing before the last node, (2) replay of its
    interval-average torques in the continuous hybrid simulation (forced semantics, DOP853
    at rtol 1e-11) from its start state, compared with its end state and step time, (3) the
    mesh check ``|eta(2N) - eta(N)| / eta(N)`` when both values are given.

    The replay is :class:`compass_dmoc.control.feedback.FeedForward` with
    ``interpolation="piecewise-constant"``: ``u = (u_k + u_{k+1})/2`` on ``[t_k, t_{k+1})``
    as DMOC defines it (held at the last interval's value after ``T``), integrated knot to
    knot.

    ``model``: the simulation model, by default the gait's robot (:meth:`Gait.model`: its
    recorded URDF through Pinocchio, else the analytic compass of its params).
    """
    tol = tolerances or ValidationTolerances()
    reasons: list[str] = []
    node, touch, hmin = guard_check(gait, tol.guard)
    if node is not None:
        reasons.append(f"premature guard crossing at node {node} of {gait.intervals}")
    flow, err, t_sim, length, end, eta_replay = _replay(gait, eta_coarse, tol, model, reasons)
    e_n, e_2n, change = _mesh_verdict(eta_fine, eta_coarse, tol, reasons)
    return GaitValidation(
        valid=not reasons,
        reasons=tuple(reasons),
        premature_guard_node=node,
        touch_nodes=touch,
        min_height_after_crossing=hmin,
        replay_status=flow.status,
        replay_step_time=float(t_sim),
        replay_step_length=float(length),
        replay_state_error=float(err),
        replay_end_state=end,
        replay_time_error=float(t_sim - gait.step_time) if math.isfinite(t_sim) else math.nan,
        eta_N=e_n,
        eta_2N=e_2n,
        mesh_change=float(change),
        eta_replay=float(eta_replay),
    )


def _replay(
    gait: Gait,
    eta_coarse: float | None,
    tol: ValidationTolerances,
    model: Any,
    reasons: list[str],
) -> tuple[Any, float, float, float, dict[str, float] | None, float]:
    """Item (2) of :func:`validate_gait`: the replay of the gait's torques, its verdicts
    appended to ``reasons``; returns ``(flow, end-state error, step time, step length, end
    state, eta of the replayed torques)``."""
    system = compass_gait_system(model=model or gait.model(), actuation=gait.actuation)
    controller = FeedForward(gait, "time", "piecewise-constant")
    flow = simulate_hybrid(
        system,
        controller,
        gait.start_state,
        n_steps=1,
        t_max=2.0 * gait.step_time + 1.0,
    )
    iv = flow.intervals[-1]
    eta_replay = math.nan
    if flow.success and iv.pre_impact is not None:
        xs = iv.pre_impact
        err = float(np.max(np.abs(xs - gait.end_state)))
        t_sim = iv.duration
        length = step_length(gait.params, xs)
        end = state_to_dict(xs)
        per = bool(gait.meta.get("work_per_actuator", False))
        abs_work, _ = absolute_work(system, controller, iv, per_actuator=per)
        eta_replay = abs_work / (gait.params.weight * length) if length > 0.0 else math.inf
        eta_ref = float(eta_coarse) if eta_coarse is not None else gait_cost_of_transport(gait).eta
        if abs(eta_replay - eta_ref) > tol.replay_eta * abs(eta_ref):
            reasons.append(
                f"the replayed step costs eta = {eta_replay:.4g} in continuous time, "
                f"{eta_replay / eta_ref:.2f}x the discrete {eta_ref:.4g} (power sign changes "
                "inside the intervals)"
            )
        if err > tol.replay_state:
            reasons.append(f"replay ends {err:.3g} (rad, rad/s) from the optimized end state")
        if abs(t_sim - gait.step_time) > tol.replay_time * gait.step_time:
            reasons.append(f"replayed step lasts {t_sim:.4f} s instead of {gait.step_time:.4f} s")
    else:
        err, t_sim, length, end = math.inf, math.nan, math.nan, None
        reasons.append(f"replay did not produce a step: {flow.message}")
    return flow, err, t_sim, length, end, eta_replay


def _mesh_verdict(
    eta_fine: float | None,
    eta_coarse: float | None,
    tol: ValidationTolerances,
    reasons: list[str],
) -> tuple[float, float, float]:
    """Item (3) of :func:`validate_gait`: ``(eta(N), eta(2N), relative change)``, the
    verdict appended to ``reasons``."""
    e_n = float(eta_coarse) if eta_coarse is not None else math.nan
    e_2n = float(eta_fine) if eta_fine is not None else math.nan
    change = abs(e_2n - e_n) / abs(e_n) if math.isfinite(e_n) and math.isfinite(e_2n) else math.nan
    if math.isfinite(change) and change > tol.mesh:
        reasons.append(f"eta changes by {100 * change:.2f}% from N to 2N intervals")
    elif eta_fine is None or not math.isfinite(e_2n):
        reasons.append("no mesh-convergence value (the 2N solve failed or was skipped)")
    return e_n, e_2n, change

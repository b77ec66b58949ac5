"""What a periodic-gait request is: :class:`GaitSettings` (actuation, grid, physics,
solver options, cost quadrature), :class:`GaitBounds` (the search region) and
:class:`GaitRequestError` for a request that cannot be posed."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..conventions import Actuation
from ..parameters import CompassParameters
from ..solvers import SQPOptions

FORMULATIONS: tuple[str, str] = ("one-shot", "nested")

#: Discretizations of the cost ``int |dtheta^T B u| dt`` (:class:`GaitSettings`).
COST_QUADRATURES: tuple[str, str] = ("endpoint-power", "interval-work")


class GaitRequestError(ValueError):
    """A gait request that cannot be posed (empty range, non-positive limit, ...)."""


@dataclass(frozen=True)
class GaitBounds:
    """Bounds of the periodic-gait search (defaults in brackets; why: the docstring of
    :mod:`compass_dmoc.hybrid_dmoc`).

    Attributes
    ----------
    min_step_length, max_step_length : m [0.35, 1.0], range of ``d`` at heel strike
    min_step_time, max_step_time : s [0.3, 1.0], range of ``T``. Slower steps are cheaper
        (fully actuated, d >= 0.35 m, interval-work cost: eta = 0.0083 at T <= 1 s, 0.0063
        at 1.5 s, 0.0055 at 3 s) but fail the open-loop replay: the stance leg is an
        inverted pendulum and the replay error grows like ``exp(sqrt(g/l) t)``
    torque_limit : N m [100] bound on ``|ubar_k,i|``, or None for none
    foot_clearance : [True] swing foot at or above the ground at every interior node
    min_impact_rate : m/s [0.01] the swing foot hits the ground with ``dH/dt <= -this``
    max_angle : rad [1.2] bound on ``|theta_s|``, ``|theta_ns|`` at every node
    max_rate : rad/s [15] bound on the boundary velocities ``|dq(0)|``, ``|dq(T)|``
    ankle_torque_limit : N m [None] a separate, tighter bound on the ankle's interval averages
        (full actuation; the homotopy to hip-only actuation, :func:`underactuated_by_continuation`)
    scuff_depth : m [0] with ``foot_clearance``, how far the swing foot may dip below the
        ground at an interior node: ``H(q_k) >= -scuff_depth``. 0 keeps ``H(q_k) >= 0``
        exactly (as linear half-planes). A rigid compass keeps ``H >= 0`` only by passing both
        legs through the vertical at the same instant; hip-only actuation cannot time that
        cheaply (interval-work cost: eta 0.054 at N = 24, 0.10 at N = 48, never
        mesh-converged), while a few mm of
        scuff, the mid-stance scuff every compass-gait study ignores, gives a converged gait
    """

    min_step_length: float = 0.35
    max_step_length: float = 1.0
    min_step_time: float = 0.3
    max_step_time: float = 1.0
    torque_limit: float | None = 100.0
    foot_clearance: bool = True
    min_impact_rate: float = 0.01
    max_angle: float = 1.2
    max_rate: float = 15.0
    ankle_torque_limit: float | None = None
    scuff_depth: float = 0.0

    def check(self, params: CompassParameters) -> None:
        """Raise :class:`GaitRequestError` saying which bound is unusable."""
        fin = {k: v for k, v in asdict(self).items() if isinstance(v, float)}
        for k, v in fin.items():
            if not math.isfinite(v):
                raise GaitRequestError(f"{k} must be finite, got {v!r}")
        if not 0.0 < self.min_step_time <= self.max_step_time:
            raise GaitRequestError(
                f"step-time range [{self.min_step_time}, {self.max_step_time}] s is empty or not "
                "positive: need 0 < min_step_time <= max_step_time"
            )
        if not 0.0 < self.min_step_length <= self.max_step_length:
            raise GaitRequestError(
                f"step-length range [{self.min_step_length}, {self.max_step_length}] m is empty "
                "or not positive: need 0 < min_step_length <= max_step_length"
            )
        if self.torque_limit is not None and not (
            math.isfinite(self.torque_limit) and self.torque_limit > 0.0
        ):
            raise GaitRequestError(
                f"torque_limit must be > 0 N m (or None), got {self.torque_limit}"
            )
        if self.ankle_torque_limit is not None and not self.ankle_torque_limit >= 0.0:
            raise GaitRequestError(
                f"ankle_torque_limit must be >= 0 N m (or None), got {self.ankle_torque_limit}"
            )
        if not 0.0 <= self.scuff_depth < 0.5 * params.leg_length:
            raise GaitRequestError(f"scuff_depth must be in [0, l/2) m, got {self.scuff_depth}")
        if not 0.0 < self.max_angle < 0.5 * math.pi:
            raise GaitRequestError(f"max_angle must be in (0, pi/2) rad, got {self.max_angle}")
        if not self.max_rate > 0.0 or not self.min_impact_rate >= 0.0:
            raise GaitRequestError("max_rate must be > 0 rad/s and min_impact_rate >= 0 m/s")
        reach = 2.0 * params.leg_length * math.sin(self.max_angle) * math.cos(params.slope)
        if self.min_step_length >= reach:
            raise GaitRequestError(
                f"min_step_length {self.min_step_length} m is infeasible: with legs of "
                f"{params.leg_length} m and |theta| <= {self.max_angle} rad the longest step is "
                f"{reach:.4f} m"
            )


@dataclass(frozen=True)
class GaitSettings:
    """What to optimize: actuation, grid, bounds, physics and solver settings.

    Attributes
    ----------
    actuation : "full" (ankle and hip) or "under" (hip only); "generalized" also works
    intervals : N >= 4 [30]
    bounds : GaitBounds
    params : CompassParameters (the paper's)
    model : the robot's model, e.g. a
        :class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel` of a loaded URDF (its
        ``params`` must equal ``params``); None: the analytic compass of ``params``
    sqp : SQPOptions of the one-shot solve and of the nested outer solve
    cost_quadrature : how ``int |dtheta^T B u| dt`` is discretized (:data:`COST_QUADRATURES`,
        :mod:`compass_dmoc.hybrid_dmoc`): "endpoint-power" [default], the trapezoid of
        ``|power|`` at both ends of every interval from the nodal Legendre velocities;
        "interval-work", the paper's ``sum_k |(q_{k+1} - q_k)^T B ubar_k|``, which cannot see
        the power change sign inside an interval (its optima cost 1.4-6x more when replayed)
    work_per_actuator : [False] the paper's eta takes ``|dtheta^T B u| = |sum_i p_i|``, the
        power of all inputs together (one energy source whose braking inputs feed the
        driving ones, e.g. a shared DC bus); True takes ``sum_i |p_i|``, ``p_i = (B^T
        dtheta)_i u_i``: each actuator pays for its own positive and negative work. The
        same for hip-only actuation; with the endpoint-power quadrature only
    """

    actuation: str = "full"
    intervals: int = 30
    bounds: GaitBounds = field(default_factory=GaitBounds)
    params: CompassParameters = field(default_factory=CompassParameters)
    sqp: SQPOptions = field(
        default_factory=lambda: SQPOptions(
            max_iterations=300, tol_stationarity=1e-8, qp_eps_abs=1e-9
        )
    )
    cost_quadrature: str = "endpoint-power"
    work_per_actuator: bool = False
    model: Any = None

    def check(self) -> None:
        """Raise :class:`GaitRequestError` for an unusable request."""
        try:
            Actuation(self.actuation)
        except ValueError:
            raise GaitRequestError(
                f"actuation must be one of {[a.value for a in Actuation]}, got {self.actuation!r}"
            ) from None
        if isinstance(self.intervals, bool) or not isinstance(self.intervals, (int, np.integer)):
            raise GaitRequestError(f"intervals must be an integer N >= 4, got {self.intervals!r}")
        if self.intervals < 4:
            raise GaitRequestError(f"intervals must be an integer N >= 4, got {self.intervals}")
        if self.cost_quadrature not in COST_QUADRATURES:
            raise GaitRequestError(
                f"cost_quadrature must be one of {list(COST_QUADRATURES)}, "
                f"got {self.cost_quadrature!r}"
            )
        if self.work_per_actuator and self.cost_quadrature != "endpoint-power":
            raise GaitRequestError(
                "work_per_actuator needs cost_quadrature='endpoint-power' (the per-actuator "
                f"split is not implemented for {self.cost_quadrature!r})"
            )
        if self.model is not None and self.model.params != self.params:
            raise GaitRequestError(
                f"params {self.params} differ from the model's {self.model.params}"
            )
        self.bounds.check(self.params)

    def with_(self, **changes: Any) -> GaitSettings:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {
            "actuation": Actuation(self.actuation).value,
            "intervals": int(self.intervals),
            "bounds": asdict(self.bounds),
            "params": self.params.to_dict(),
            "cost_quadrature": self.cost_quadrature,
            "work_per_actuator": bool(self.work_per_actuator),
            **({"robot": dict(self.model.identity)} if self.model is not None else {}),
        }

r"""Simple Hybrid DMOC: optimal periodic gaits by specific cost of transport (paper, IV-V).

A period-one gait is one step ``[0, T]`` whose pre-impact state ``x^- = (q_N, dq(T))`` is on
the guard and whose start is its reset, ``(q_0, dq(0)) = R(x^-)``. It is found as a
nonlinear program solved by :func:`compass_dmoc.sqp.solve_sqp`, in two formulations:

* **one-shot** (the fast default, beyond the paper): :class:`PeriodicGaitProblem`, the
  discrete path, inputs, boundary velocities, ``T`` and all constraints in one NLP;
* **nested** (the paper's two layers): :class:`InnerGaitProblem` (DMOC between given
  boundary states and ``T``) inside :class:`OuterGaitProblem` (boundary states and ``T``
  under the guard, reset, step-length and impact-rate constraints, solved by our
  :func:`compass_dmoc.sqp.solve_sqp`), whose gradient comes from the inner multipliers by
  the envelope theorem (:func:`solve_nested`).

Both restrict one set of variables, residuals and exact derivatives
(:class:`PeriodicGaitProblem`). Multi-start (:func:`multi_start`) runs seeded guesses
through any ``concurrent.futures.Executor``; :func:`sweep_step_length` tabulates the lowest
validated eta against the step-length floor.

Variables (``N`` intervals, ``n_u`` inputs, ``h = T/N``)
--------------------------------------------------------
``q_0..q_N`` (rad), ``u_0..u_N`` (N m, nodal inputs), ``dq(0)``, ``dq(T)`` (rad/s),
``T`` (s), work slacks ``e_i^+, e_i^- >= 0`` (J; 2N of each, or N with the interval-work
quadrature), clearance slacks ``s_k >= -scuff_depth`` (m, k = 1..N-1, with a scuff
allowance), step-length slack ``s_d in [d_min, d_max]`` (m), impact-rate slack
``s_r <= -r_min`` (m/s) and, with the endpoint-power quadrature, the interior nodal
velocities ``dq_1..dq_{N-1}`` (rad/s).

Objective
---------
``eta = sum_i (e_i^+ + e_i^-) / (W d(q_N))`` (:mod:`compass_dmoc.cost_of_transport`), the
exact split of ``|e_i|`` (at an optimum one of each pair is zero), with
``GaitSettings.cost_quadrature``:

* "endpoint-power" (default): ``e_{2k+s} = (h/2) dq_{k+s}^T B ubar_k``, ``s = 0, 1``, the
  trapezoid of ``|power|`` at both ends of interval ``k`` with the nodal velocities of the
  discrete Legendre transforms. It sees the power change sign inside an interval, and the
  optima's replayed torques cost what the discrete eta says (fully actuated, N = 24:
  discrete 0.00905, 2N 0.00923, replayed 0.00920);
* "interval-work" (the paper's): ``e_k = (q_{k+1} - q_k)^T B ubar_k``. Its optimizer drives
  ``e_k`` to zero while large torques act and the power swings sign inside the interval:
  the same problem's optimum has discrete eta 0.00846 but costs 0.0509 when replayed.

Constraints (rows in this order)
--------------------------------
1. start Legendre ``M(q_0) dq(0) + D1 L_d(q_0, q_1) + u_0^- = 0``; forced DEL at
   ``k = 1..N-1``; end Legendre ``-M(q_N) dq(T) + D2 L_d(q_{N-1}, q_N) + u_{N-1}^+ = 0``
   (:mod:`compass_dmoc.discrete_mechanics`; ``h`` is a variable here, its derivatives are
   :func:`slot_time_step_derivatives`);
2. gauge ``sum_k (-1)^k u_k = 0`` (one row per input): the nodal inputs enter only
   through the interval averages, this removes the one null direction (see
   :mod:`compass_dmoc.dmoc`);
3. work split ``e_i - e_i^+ + e_i^- = 0`` (``e_i`` of the quadrature above);
4. guard ``th_s + th_ns + 2 gamma = 0`` at the last node (with the swing foot ahead,
   item 6, this is ``H(q_N) = 0``: ``H = -2 l sin((th_s + th_ns)/2 + gamma) sin((th_s -
   th_ns)/2)``);
5. foot clearance (optional, default on) as LINEAR inequalities: with ``k_c`` the node
   after which the swing leg passes the stance leg (from the initial guess),
   ``th_s - th_ns >= 0`` and ``th_s + th_ns <= -2 gamma`` at nodes ``1..k_c``, the reverse
   at ``k_c+1..N-1``. Given ``k_c`` this is exactly ``H(q_k) >= 0`` (``|theta| < pi/2``);
   the nonlinear form is degenerate (``grad H = 0`` where the legs are parallel and
   vertical) and breaks the QP subproblems;
6. reset ``q_0 - S q_N = 0`` (leg swap) and ``dq(0) - P(q_N) dq(T) = 0`` (plastic impact,
   :func:`compass_dmoc.hybrid.closed_form_impact_map`, equal to Pinocchio's impulse
   balance);
7. step length ``d(q_N) - s_d = 0`` with ``d_min <= s_d <= d_max``: the swing foot strikes
   ahead, at least ``d_min`` from the stance foot;
8. impact rate ``dH/dq(q_N) dq(T) - s_r = 0`` with ``s_r <= -r_min``: the foot comes down;
9. with a scuff allowance, clearance ``H(q_k) - s_k = 0`` (instead of the half-planes of 5);
10. with the endpoint-power quadrature, interior Legendre rows ``M(q_k) dq_k + D1 L_d(q_k,
    q_{k+1}) + u_k^- = 0`` (``k = 1..N-1``; the forced DEL rows make ``dq_k`` also the
    velocity of ``p_k^-``).

Bounds that exclude degenerate optima (:class:`GaitBounds`)
-----------------------------------------------------------
Without a step-length floor the cost of transport is minimized by ever shorter, faster
steps (MODEL.md; the paper's ``||u||^2`` runs collapsed to a zero step in zero time);
``d_min`` (default 0.35 m, the paper's fully actuated optimum) and ``T_min`` (0.3 s)
exclude that explicitly. ``T_max`` (1 s: slower steps are cheaper still, but their
open-loop replay diverges), ``|ubar_k,i| <= torque_limit`` (100 N m, on
the interval averages that are actually applied), ``|theta| <= 1.2 rad`` and
``|dq| <= 15 rad/s`` at the boundaries keep the search in a physical region.

Solver: our :func:`compass_dmoc.sqp.solve_sqp` with the options :data:`GAIT_SQP_OPTIONS`
on scaled variables (:func:`solve_nlp`, :func:`variable_scales`); SciPy's ``trust-constr``
on the same exact derivatives stays available as ``solve_nlp(..., method="trust-constr")``
for comparison (fully actuated, N = 24, same run: 91 vs 482 iterations, 5.0 vs 22 s on a
loaded machine, eta equal to 3e-8 relative).

Every returned gait is validated (:func:`validate_gait`): no guard crossing before the
last node, replay of its torques in the continuous hybrid simulation (end state, step time,
and the continuous-time eta of the replayed torques against the discrete one), and ``eta``
at ``N`` and ``2N`` intervals.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from . import discrete_mechanics as dm
from .conventions import ACTUATOR_NAMES, LEG_SWAP, Actuation, input_map, input_names, state_to_dict
from .cost_of_transport import cost_of_transport, endpoint_power_work, gait_cost_of_transport
from .gait_file import Gait
from .hybrid import (
    SCUFF_TOLERANCE,
    compass_gait_system,
    ground_distance,
    impact_matrices,
    step_length,
    swing_foot_height,
)
from .model import AnalyticCompassModel
from .parameters import CompassParameters
from .simulation import simulate_hybrid
from .sparsity import SparsityPattern
from .sqp import SQPOptions, solve_sqp

Array = NDArray[Any]

FORMULATIONS: tuple[str, str] = ("one-shot", "nested")

#: Discretizations of the cost ``int |dtheta^T B u| dt`` (:class:`GaitSettings`).
COST_QUADRATURES: tuple[str, str] = ("endpoint-power", "interval-work")


class GaitRequestError(ValueError):
    """A gait request that cannot be posed (empty range, non-positive limit, ...)."""


# ============================================================================================
# Settings
# ============================================================================================
@dataclass(frozen=True)
class GaitBounds:
    """Bounds of the periodic-gait search (defaults in brackets; module docstring says why).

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
    sqp : SQPOptions of the one-shot solve and of the nested outer solve
    cost_quadrature : how ``int |dtheta^T B u| dt`` is discretized (:data:`COST_QUADRATURES`,
        module docstring): "endpoint-power" [default], the trapezoid of ``|power|`` at both
        ends of every interval from the nodal Legendre velocities; "interval-work", the
        paper's ``sum_k |(q_{k+1} - q_k)^T B ubar_k|``, which cannot see the power change sign
        inside an interval (its optima cost 1.4-6x more when replayed)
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
        }


# ============================================================================================
# Derivatives of the discrete Lagrangian's slot derivatives with respect to the time step
# ============================================================================================
def slot_time_step_derivatives(
    model: AnalyticCompassModel, q0: ArrayLike, q1: ArrayLike, h: float
) -> tuple[Array, Array, Array, Array, Array, Array]:
    r"""``d/dh`` of ``D1 L_d``, ``D2 L_d`` (midpoint rule) and their mixed second derivatives.

    With ``m = (q0 + q1)/2``, ``Delta = q1 - q0``, ``a_c = Delta^T dM/dq_c(m) Delta``,
    ``p = M(m) Delta``:

    .. math::

        D_{1,2} L_d = \frac{a}{4h} - \frac h2 N(m) \mp \frac{p}{h}, \qquad
        \partial_h D_{1,2} = -\frac{a}{4h^2} - \frac{N}{2} \pm \frac{p}{h^2}, \qquad
        \partial_h^2 D_{1,2} = \frac{a}{2h^3} \mp \frac{2p}{h^3},

    and ``d/d(q0, q1) = (d/dm / 2 - d/dDelta, d/dm / 2 + d/dDelta)`` of ``partial_h D`` with
    ``da_c/dm_d = Delta^T d^2M/dq_c dq_d Delta``, ``da_c/dDelta_e = 2 (dM/dq_c Delta)_e``,
    ``dp_c/dm_d = (dM/dq_d Delta)_c``, ``dp/dDelta = M``.

    Parameters
    ----------
    model : AnalyticCompassModel
    q0, q1 : (..., 2) rad; h : s

    Returns
    -------
    (D1_h, D2_h) : (..., 2) [N m]; (D1_hx, D2_hx) : (..., 2, 4) [N m/rad], derivative of
    ``partial_h D`` w.r.t. ``x = (q0, q1)``; (D1_hh, D2_hh) : (..., 2) [N m / s].
    """
    q0a = np.asarray(q0, dtype=float)
    q1a = np.asarray(q1, dtype=float)
    m = 0.5 * (q0a + q1a)
    dlt = q1a - q0a
    mm = model.mass_matrix(m)
    d1m = model.mass_matrix_derivatives(m, 1)
    d2m = model.mass_matrix_derivatives(m, 2)
    a = np.einsum("...i,...ijc,...j->...c", dlt, d1m, dlt)
    p = np.einsum("...ij,...j->...i", mm, dlt)
    nn = np.asarray(model.gravity(m))
    h2, h3 = h * h, h * h * h
    g_h = -a / (4.0 * h2) - 0.5 * nn
    d1_h, d2_h = g_h + p / h2, g_h - p / h2
    d1_hh, d2_hh = a / (2.0 * h3) - 2.0 * p / h3, a / (2.0 * h3) + 2.0 * p / h3
    a_m = np.einsum("...i,...ijcd,...j->...cd", dlt, d2m, dlt)
    a_d = 2.0 * np.einsum("...ejc,...j->...ce", d1m, dlt)
    p_m = np.einsum("...cjd,...j->...cd", d1m, dlt)
    gh_m = -a_m / (4.0 * h2) - 0.5 * np.asarray(model.gravity_jacobian(m))
    gh_d = -a_d / (4.0 * h2)

    def to_slots(f_m: Array, f_d: Array) -> Array:
        return np.concatenate([0.5 * f_m - f_d, 0.5 * f_m + f_d], axis=-1)

    d1_hx = to_slots(gh_m + p_m / h2, gh_d + mm / h2)
    d2_hx = to_slots(gh_m - p_m / h2, gh_d - mm / h2)
    return d1_h, d2_h, d1_hx, d2_hx, d1_hh, d2_hh


def impact_velocity_matrix_derivatives(
    params: CompassParameters, q: ArrayLike
) -> tuple[Array, Array, Array]:
    r"""``P(c)``, ``dP/dc``, ``d^2P/dc^2`` (each (2, 2)) of ``dtheta^+ = P dtheta^-``,
    ``c = cos(theta_s - theta_ns)``.

    ``Q^+ P = Q^-`` (:func:`compass_dmoc.hybrid.impact_matrices`) with ``Q^\pm`` affine in
    ``c``: ``dQ^-/dc = [[(m + M) l^2, 0], [0, 0]]``, ``dQ^+/dc = -(m l^2/2) [[1, 1], [1, 0]]``,
    so ``dP/dc = (Q^+)^{-1}(dQ^-/dc - dQ^+/dc P)`` and
    ``d^2P/dc^2 = -2 (Q^+)^{-1} dQ^+/dc dP/dc``.
    """
    m, mh, l2 = params.mass_leg, params.mass_hip, params.leg_length**2
    q_plus, q_minus = impact_matrices(params, q)
    pm = np.linalg.solve(q_plus, q_minus)
    dq_minus = np.array([[(m + mh) * l2, 0.0], [0.0, 0.0]])
    dq_plus = -0.5 * m * l2 * np.array([[1.0, 1.0], [1.0, 0.0]])
    dp = np.linalg.solve(q_plus, dq_minus - dq_plus @ pm)
    d2p = np.linalg.solve(q_plus, -2.0 * dq_plus @ dp)
    return pm, dp, d2p


# ============================================================================================
# Sparse pattern helper
# ============================================================================================


class _Triplets:
    """Collects COO blocks ``(rows, cols, values)`` in a fixed order."""

    def __init__(self) -> None:
        self.r: list[Array] = []
        self.c: list[Array] = []
        self.v: list[Array] = []

    def add(self, rows: ArrayLike, cols: ArrayLike, vals: ArrayLike, sym: bool = False) -> None:
        rr, cc, vv = np.broadcast_arrays(
            np.asarray(rows, dtype=np.int64),
            np.asarray(cols, dtype=np.int64),
            np.asarray(vals, dtype=float),
        )
        self.r.append(rr.ravel())
        self.c.append(cc.ravel())
        self.v.append(vv.ravel())
        if sym:
            self.r.append(cc.ravel())
            self.c.append(rr.ravel())
            self.v.append(vv.ravel())

    def arrays(self) -> tuple[Array, Array, Array]:
        return np.concatenate(self.r), np.concatenate(self.c), np.concatenate(self.v)


# ============================================================================================
# The periodic-gait NLP (one-shot) and its layout
# ============================================================================================
def _consecutive_slices(sizes: Sequence[tuple[str, int]]) -> tuple[dict[str, slice], int]:
    """Named blocks laid end to end: ``{name: slice}`` and the total length."""
    slices: dict[str, slice] = {}
    o = 0
    for name, size in sizes:
        slices[name] = slice(o, o + size)
        o += size
    return slices, o


class PeriodicGaitProblem:
    r"""The one-shot periodic-gait NLP (module docstring) in :func:`solve_sqp`'s protocol.

    Parameters
    ----------
    settings : GaitSettings

    Attributes
    ----------
    n_variables, n_equalities : sizes; N : intervals; n_u : inputs; B : (2, n_u)
    slices : dict name -> slice of the variable vector (``q``, ``u``, ``v0``, ``vT``,
        ``T``, ``ep``, ``em``, ``sd``, ``sr``, ``sc``, ``vn``; empty blocks stay in the dict)
    row_slices : dict name -> slice of the constraint vector (``dynamics``, ``gauge``,
        ``work``, ``guard``, ``reset_q``, ``reset_dq``, ``length``, ``rate``, ``clearance``,
        ``legendre``)
    """

    def __init__(self, settings: GaitSettings, crossing_node: int | None = None) -> None:
        settings.check()
        self.settings = settings
        self.params = settings.params
        self.model = AnalyticCompassModel(self.params)
        self.actuation = Actuation(settings.actuation)
        self.B = input_map(self.actuation)
        self.N = n = int(settings.intervals)
        self.n_u = nu = self.B.shape[1]
        self.clearance = bool(settings.bounds.foot_clearance)
        # a scuff allowance turns the clearance half-planes into H(q_k) - s_k = 0 with
        # s_k >= -depth: away from H = 0 the degenerate point (legs parallel and vertical,
        # grad H = 0) is strictly feasible, so the nonlinear rows are regular where active
        self.scuff = self.clearance and settings.bounds.scuff_depth > 0.0
        m_sc = n - 1 if self.scuff else 0
        if crossing_node is None:
            crossing_node = n // 2
        if not 0 <= int(crossing_node) <= n - 1:
            raise GaitRequestError(f"crossing_node must be in [0, {n - 1}], got {crossing_node}")
        self.crossing_node = int(crossing_node)
        # endpoint power needs the interior nodal velocities as variables (with their
        # Legendre rows) and two power slacks pairs per interval instead of one work pair
        self.endpoint_power = settings.cost_quadrature == "endpoint-power"
        n_w = 2 * n if self.endpoint_power else n
        m_leg = 2 * (n - 1) if self.endpoint_power else 0
        sizes = [
            ("q", 2 * (n + 1)),
            ("u", nu * (n + 1)),
            ("v0", 2),
            ("vT", 2),
            ("T", 1),
            ("ep", n_w),
            ("em", n_w),
            ("sd", 1),
            ("sr", 1),
            ("sc", m_sc),
            ("vn", m_leg),
        ]
        self.slices, self.n_variables = _consecutive_slices(sizes)
        rows = [
            ("dynamics", 2 * (n + 1)),
            ("gauge", nu),
            ("work", n_w),
            ("guard", 1),
            ("reset_q", 2),
            ("reset_dq", 2),
            ("length", 1),
            ("rate", 1),
            ("clearance", m_sc),
            ("legendre", m_leg),
        ]
        self.row_slices, self.n_equalities = _consecutive_slices(rows)
        self.weight = self.params.weight
        z = self.default_point()
        jr, jc, _ = self._jacobian_triplets(z)
        self._jac_rows, self._jac_cols = jr, jc
        self._jac_pattern = SparsityPattern(jr, jc, (self.n_equalities, self.n_variables))
        hr, hc, _ = self._hessian_triplets(z, np.zeros(self.n_equalities), 1.0)
        self._hess_rows, self._hess_cols = hr, hc
        self._hess_pattern = SparsityPattern(hr, hc, (self.n_variables, self.n_variables))
        self._ineq = self._linear_rows()

    @property
    def flat_columns(self) -> Array:
        """Columns of the work slacks ``e^+, e^-``: the objective is linear in them and
        ``e^+ = e^- + const`` is an exactly flat direction (see :class:`ConvexifiedProblem`)."""
        return np.concatenate(
            [
                np.arange(self.n_variables)[self.slices["ep"]],
                np.arange(self.n_variables)[self.slices["em"]],
            ]
        )

    @property
    def positive_columns(self) -> Array:
        """Columns that must stay inside their bounds during a solve (``T > 0``)."""
        return np.arange(self.n_variables)[self.slices["T"]]

    # -- index helpers -------------------------------------------------------------------------
    def col(self, name: str, index: ArrayLike = 0) -> Array:
        """Column(s) of variable block ``name`` at flat position(s) ``index``."""
        return self.slices[name].start + np.asarray(index, dtype=np.int64)

    def qcol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        return 2 * np.asarray(node, dtype=np.int64) + np.asarray(comp, dtype=np.int64)

    def ucol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        return (
            self.slices["u"].start
            + self.n_u * np.asarray(node, dtype=np.int64)
            + np.asarray(comp, dtype=np.int64)
        )

    def row(self, name: str, index: ArrayLike = 0) -> Array:
        return self.row_slices[name].start + np.asarray(index, dtype=np.int64)

    def vcol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        """Column(s) of the nodal velocity ``dq_k`` (``dq(0)``, interior ``vn``, ``dq(T)``;
        endpoint-power quadrature only for the interior nodes)."""
        k = np.asarray(node, dtype=np.int64)
        c = np.asarray(comp, dtype=np.int64)
        inner = self.slices["vn"].start + 2 * (k - 1) + c
        first = self.slices["v0"].start + c
        last = self.slices["vT"].start + c
        return np.where(k == 0, first, np.where(k == self.N, last, inner))

    # -- variables -----------------------------------------------------------------------------
    def default_point(self) -> Array:
        """A generic point (for building patterns): a straight step of mid-range length."""
        n = self.N
        a = 0.3
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        q = (1 - s) * np.array([a, -a]) + s * np.array([-a, a])
        return self.pack(
            q, np.full((n + 1, self.n_u), 0.1), np.array([-1.0, -0.3]), np.array([-1.0, -1.5]), 1.0
        )

    def pack(
        self, q: ArrayLike, u: ArrayLike, v0: ArrayLike, vt: ArrayLike, step_time: float
    ) -> Array:
        """Variable vector from a path; work and inequality slacks from their residuals
        (clipped into their bounds)."""
        n, nu = self.N, self.n_u
        qa = np.asarray(q, dtype=float).reshape(n + 1, 2)
        ua = np.asarray(u, dtype=float).reshape(n + 1, nu)
        z = np.zeros(self.n_variables)
        z[self.slices["q"]] = qa.ravel()
        z[self.slices["u"]] = ua.ravel()
        z[self.slices["v0"]] = np.asarray(v0, dtype=float).reshape(2)
        z[self.slices["vT"]] = np.asarray(vt, dtype=float).reshape(2)
        z[self.slices["T"]] = float(step_time)
        if self.endpoint_power:
            h = float(step_time) / n
            mdl = self.model
            p_plus = -dm.D1_discrete_lagrangian(mdl, qa[1:-1], qa[2:], h) - dm.discrete_forces(
                ua[1:], h, self.B
            )
            vn = np.linalg.solve(mdl.mass_matrix(qa[1:-1]), p_plus[..., None])[..., 0]
            z[self.slices["vn"]] = vn.ravel()
            vel = self._velocities(self.unpack(z))
            e = endpoint_power_work(vel, ua, self.actuation, float(step_time)).ravel()
        else:
            e = np.einsum("ki,ij,kj->k", np.diff(qa, axis=0), self.B, 0.5 * (ua[:-1] + ua[1:]))
        z[self.slices["ep"]] = np.maximum(e, 0.0)
        z[self.slices["em"]] = np.maximum(-e, 0.0)
        p = self.params
        b = self.settings.bounds
        z[self.slices["sd"]] = np.clip(
            ground_distance(p, qa[-1]), b.min_step_length, b.max_step_length
        )
        rate = float(self._dh(qa[-1]) @ z[self.slices["vT"]])
        z[self.slices["sr"]] = min(rate, -b.min_impact_rate)
        if self.scuff:
            z[self.slices["sc"]] = self._height(qa[1:-1])
        lb, ub = self.bounds()
        return np.clip(z, lb, ub)

    def unpack(self, z: ArrayLike) -> dict[str, Any]:
        """Named pieces of ``z``: ``q`` (N+1, 2), ``u`` (N+1, n_u), ``v0``, ``vT`` (2,),
        ``T``, ``ep``, ``em`` (N, or 2N with the endpoint-power quadrature), ``sd``, ``sr``,
        ``sc`` (N-1 with a scuff allowance, else 0), ``vn`` (N-1, 2) interior nodal velocities
        (endpoint-power quadrature, else (0, 2))."""
        za = np.asarray(z, dtype=float)
        if za.shape != (self.n_variables,):
            raise ValueError(f"z must have shape ({self.n_variables},), got {za.shape}")
        s = self.slices
        return {
            "q": za[s["q"]].reshape(self.N + 1, 2),
            "u": za[s["u"]].reshape(self.N + 1, self.n_u),
            "v0": za[s["v0"]],
            "vT": za[s["vT"]],
            "T": float(za[s["T"]][0]),
            "ep": za[s["ep"]],
            "em": za[s["em"]],
            "sd": float(za[s["sd"]][0]),
            "sr": float(za[s["sr"]][0]),
            "sc": za[s["sc"]],
            "vn": za[s["vn"]].reshape(-1, 2),
        }

    @staticmethod
    def _velocities(v: dict[str, Any]) -> Array:
        """Nodal velocity variables (N+1, 2) rad/s: ``dq(0)``, ``vn``, ``dq(T)``."""
        return np.concatenate([v["v0"][None, :], v["vn"], v["vT"][None, :]])

    def initial_guess(self, gait: Gait) -> Array:
        """Resample a gait (any grid, any actuation) onto this problem's grid.

        Positions by cubic Hermite interpolation (nodal positions and velocities), boundary
        velocities and ``T`` from the gait; interval-average inputs sampled at this grid's
        interval midpoints as generalized forces ``B_g ubar_g``, mapped by the
        least-squares ``B^+`` of this actuation (hip only: the best-matching hip torque),
        nodal values rebuilt by :func:`nodal_from_averages`.
        """
        from scipy.interpolate import CubicHermiteSpline

        n = self.N
        s = np.linspace(0.0, 1.0, n + 1)
        # positions: cubic Hermite through the nodal positions and velocities (a coarse
        # optimum keeps its curvature at the nodes; linear interpolation would put all of
        # it there and violate the DEL equations of the finer grid by O(h |N|))
        q = CubicHermiteSpline(gait.time, gait.q, gait.dq, axis=0)(s * gait.step_time)
        # interval averages of the guess at this grid's interval midpoints, as generalized
        # forces, mapped by B^+; nodal values rebuilt from the averages (a zig-zag of the
        # guess's nodal values, invisible to its averages, must not leak in)
        mid = 0.5 * (s[:-1] + s[1:]) * gait.step_time
        _, _, ubar_g = gait.sample(mid)
        ubar = (ubar_g @ gait.input_map.T) @ np.linalg.pinv(self.B).T
        lin = self._torque_limits()
        ubar = np.clip(ubar, -lin, lin)  # start inside the torque limits
        u = nodal_from_averages(ubar)
        return self.pack(q, u, gait.dq[0], gait.dq[-1], gait.step_time)

    # -- geometry ------------------------------------------------------------------------------
    def _height(self, q: Array) -> Array:
        """Swing-foot height above the ground ``H = l (cos(th_s + g) - cos(th_ns + g))`` [m]."""
        g, l = self.params.slope, self.params.leg_length
        return l * (np.cos(q[..., 0] + g) - np.cos(q[..., 1] + g))

    def _dh(self, q: Array) -> Array:
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([-np.sin(q[..., 0] + g), np.sin(q[..., 1] + g)], axis=-1)

    def _d2h(self, q: Array) -> Array:
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([-np.cos(q[..., 0] + g), np.cos(q[..., 1] + g)], axis=-1)

    def _dd(self, q: Array) -> Array:
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([-np.cos(q[..., 0] + g), np.cos(q[..., 1] + g)], axis=-1)

    def _d2d(self, q: Array) -> Array:
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([np.sin(q[..., 0] + g), -np.sin(q[..., 1] + g)], axis=-1)

    # -- objective -----------------------------------------------------------------------------
    def objective(self, z: ArrayLike) -> float:
        """``eta = sum (e^+ + e^-) / (W d(q_N))`` (dimensionless)."""
        v = self.unpack(z)
        d = float(ground_distance(self.params, v["q"][-1]))
        return float((np.sum(v["ep"]) + np.sum(v["em"])) / (self.weight * d))

    def gradient(self, z: ArrayLike) -> Array:
        v = self.unpack(z)
        qn = v["q"][-1]
        d = float(ground_distance(self.params, qn))
        s = float(np.sum(v["ep"]) + np.sum(v["em"]))
        g = np.zeros(self.n_variables)
        g[self.slices["ep"]] = 1.0 / (self.weight * d)
        g[self.slices["em"]] = 1.0 / (self.weight * d)
        g[self.qcol(self.N, np.arange(2))] = -s / (self.weight * d * d) * self._dd(qn)
        return g

    # -- constraints ---------------------------------------------------------------------------
    def constraints(self, z: ArrayLike) -> Array:
        """All residuals in the row order of the module docstring; (n_equalities,)."""
        v = self.unpack(z)
        q, u, n = v["q"], v["u"], self.N
        h = v["T"] / n
        mdl = self.model
        d1 = dm.D1_discrete_lagrangian(mdl, q[:-1], q[1:], h)
        d2 = dm.D2_discrete_lagrangian(mdl, q[:-1], q[1:], h)
        f = dm.discrete_forces(u, h, self.B)
        r = np.zeros((n + 1, 2))
        r[:-1] += d1 + f
        r[1:] += d2 + f
        r[0] += mdl.mass_matrix(q[0]) @ v["v0"]
        r[-1] -= mdl.mass_matrix(q[-1]) @ v["vT"]
        gauge = ((-1.0) ** np.arange(n + 1)) @ u
        if self.endpoint_power:
            halves = endpoint_power_work(self._velocities(v), u, self.actuation, v["T"])
            work = halves.ravel() - v["ep"] + v["em"]
            legendre = np.einsum("kij,kj->ki", mdl.mass_matrix(q[1:-1]), v["vn"]) + d1[1:] + f[1:]
        else:
            ubar = 0.5 * (u[:-1] + u[1:])
            work = np.einsum("ki,ij,kj->k", np.diff(q, axis=0), self.B, ubar) - v["ep"] + v["em"]
            legendre = np.zeros((0, 2))
        p = self.params
        qn, vt = q[-1], v["vT"]
        pm, _, _ = impact_velocity_matrix_derivatives(p, qn)
        return np.concatenate(
            [
                r.ravel(),
                gauge,
                work,
                [float(qn[0] + qn[1] + 2.0 * p.slope)],
                q[0] - LEG_SWAP @ qn,
                v["v0"] - pm @ vt,
                [float(ground_distance(p, qn)) - v["sd"]],
                [float(self._dh(qn) @ vt) - v["sr"]],
                self._height(q[1:-1]) - v["sc"] if self.scuff else np.zeros(0),
                legendre.ravel(),
            ]
        )

    def _jacobian_triplets(self, z: Array) -> tuple[Array, Array, Array]:
        v = self.unpack(z)
        q, u, n, nu = v["q"], v["u"], self.N, self.n_u
        t_step = v["T"]
        h = t_step / n
        mdl, b = self.model, self.B
        tr = _Triplets()
        j = np.arange(n)
        c2 = np.arange(2)
        # -- dynamics rows: slot Jacobians
        j1, j2 = dm.slot_derivative_jacobians(mdl, q[:-1], q[1:], h)
        xcol = self.qcol(np.stack([j, j, j + 1, j + 1], 1), np.tile([0, 1, 0, 1], (n, 1)))
        rows_a = self.row("dynamics", 2 * j[:, None] + c2[None, :])  # node j
        rows_b = rows_a + 2  # node j+1
        tr.add(rows_a[:, :, None], xcol[:, None, :], j1)
        tr.add(rows_b[:, :, None], xcol[:, None, :], j2)
        # time-step column (d/dT = d/dh / N)
        d1_h, d2_h, _, _, _, _ = slot_time_step_derivatives(mdl, q[:-1], q[1:], h)
        f_h = 0.25 * (u[:-1] + u[1:]) @ b.T
        tcol = self.col("T")
        tr.add(rows_a, tcol, (d1_h + f_h) / n)
        tr.add(rows_b, tcol, (d2_h + f_h) / n)
        # forces (h/4) B on u_j and u_j+1 into nodes j and j+1
        quarter = 0.25 * h * b
        for rows in (rows_a, rows_b):
            for src in (j, j + 1):
                cols = self.ucol(src[:, None, None], np.arange(nu)[None, None, :])
                tr.add(rows[:, :, None], cols, np.broadcast_to(quarter, (n, 2, nu)))
        # boundary momenta
        d1m0 = mdl.mass_matrix_derivatives(q[0], 1)
        d1mn = mdl.mass_matrix_derivatives(q[-1], 1)
        r0 = self.row("dynamics", c2)
        rn = self.row("dynamics", 2 * n + c2)
        tr.add(r0[:, None], self.qcol(0, c2)[None, :], np.einsum("cja,j->ca", d1m0, v["v0"]))
        tr.add(r0[:, None], self.col("v0", c2)[None, :], mdl.mass_matrix(q[0]))
        tr.add(rn[:, None], self.qcol(n, c2)[None, :], -np.einsum("cja,j->ca", d1mn, v["vT"]))
        tr.add(rn[:, None], self.col("vT", c2)[None, :], -mdl.mass_matrix(q[-1]))
        # -- gauge
        k = np.arange(n + 1)
        tr.add(
            self.row("gauge", np.arange(nu))[None, :],
            self.ucol(k[:, None], np.arange(nu)[None, :]),
            ((-1.0) ** k)[:, None],
        )
        # -- work split
        ubar = 0.5 * (u[:-1] + u[1:])
        bu = ubar @ b.T  # (n, 2)
        if self.endpoint_power:
            # (h/2) dq_{k+s}^T B ubar_k - e^+ + e^- for side s = 0 (start), 1 (end)
            sides = np.arange(2)
            rw2 = self.row("work", 2 * j[:, None] + sides[None, :])  # (n, 2)
            nodes = j[:, None] + sides[None, :]
            vel = self._velocities(v)[nodes]  # (n, 2 sides, 2)
            tr.add(rw2, tcol, (0.5 / n) * np.einsum("ksc,kc->ks", vel, bu))
            tr.add(
                rw2[:, :, None],
                self.vcol(nodes[:, :, None], c2[None, None, :]),
                0.5 * h * np.broadcast_to(bu[:, None, :], (n, 2, 2)),
            )
            for src in (j, j + 1):
                tr.add(
                    rw2[:, :, None],
                    self.ucol(src[:, None, None], np.arange(nu)[None, None, :]),
                    0.25 * h * (vel @ b),
                )
            tr.add(rw2, self.col("ep", 2 * j[:, None] + sides[None, :]), -1.0)
            tr.add(rw2, self.col("em", 2 * j[:, None] + sides[None, :]), 1.0)
            # interior Legendre rows M(q_k) dq_k + D1 L_d(q_k, q_k+1) + u_k^- = 0
            ki = np.arange(1, n)
            rl = self.row("legendre", 2 * (ki - 1)[:, None] + c2[None, :])  # (n-1, 2)
            tr.add(rl[:, :, None], xcol[ki][:, None, :], j1[ki])
            tr.add(rl, tcol, (d1_h[ki] + f_h[ki]) / n)
            for src in (ki, ki + 1):
                cols = self.ucol(src[:, None, None], np.arange(nu)[None, None, :])
                tr.add(rl[:, :, None], cols, np.broadcast_to(quarter, (n - 1, 2, nu)))
            vk = self._velocities(v)[ki]
            d1mk = mdl.mass_matrix_derivatives(q[ki], 1)
            tr.add(
                rl[:, :, None],
                self.qcol(ki[:, None, None], c2[None, None, :]),
                np.einsum("kcja,kj->kca", d1mk, vk),
            )
            tr.add(
                rl[:, :, None],
                self.vcol(ki[:, None, None], c2[None, None, :]),
                mdl.mass_matrix(q[ki]),
            )
        else:
            dq = np.diff(q, axis=0)
            btdq = 0.5 * dq @ b  # (n, nu)
            rw = self.row("work", j)
            tr.add(rw[:, None], self.qcol(j[:, None], c2[None, :]), -bu)
            tr.add(rw[:, None], self.qcol(j[:, None] + 1, c2[None, :]), bu)
            tr.add(rw[:, None], self.ucol(j[:, None], np.arange(nu)[None, :]), btdq)
            tr.add(rw[:, None], self.ucol(j[:, None] + 1, np.arange(nu)[None, :]), btdq)
            tr.add(rw, self.col("ep", j), -1.0)
            tr.add(rw, self.col("em", j), 1.0)
        # -- guard, reset, length, rate
        qn, vt = q[-1], v["vT"]
        qn_cols = self.qcol(n, c2)
        tr.add(self.row("guard"), qn_cols, 1.0)
        rq = self.row("reset_q", c2)
        tr.add(rq, self.qcol(0, c2), 1.0)
        tr.add(rq[:, None], qn_cols[None, :], -LEG_SWAP)
        pm, dp, _ = impact_velocity_matrix_derivatives(self.params, qn)
        sdel = math.sin(qn[0] - qn[1])
        dc = np.array([-sdel, sdel])
        rv = self.row("reset_dq", c2)
        tr.add(rv, self.col("v0", c2), 1.0)
        tr.add(rv[:, None], qn_cols[None, :], -np.outer(dp @ vt, dc))
        tr.add(rv[:, None], self.col("vT", c2)[None, :], -pm)
        tr.add(self.row("length"), qn_cols, self._dd(qn))
        tr.add(self.row("length"), self.col("sd"), -1.0)
        tr.add(self.row("rate"), qn_cols, self._d2h(qn) * vt)
        tr.add(self.row("rate"), self.col("vT", c2), self._dh(qn))
        tr.add(self.row("rate"), self.col("sr"), -1.0)
        if self.scuff:
            ki = np.arange(1, n)
            rc = self.row("clearance", ki - 1)
            tr.add(rc[:, None], self.qcol(ki[:, None], c2[None, :]), self._dh(q[1:-1]))
            tr.add(rc, self.col("sc", ki - 1), -1.0)
        return tr.arrays()

    def jacobian(self, z: ArrayLike) -> sp.csc_matrix:
        """``dc/dz`` (n_equalities, n_variables), CSC with a fixed pattern."""
        return self._jac_pattern.matrix(self._jacobian_triplets(np.asarray(z, dtype=float))[2])

    def _hessian_triplets(
        self, z: Array, lam: Array, obj_factor: float, convex_objective: bool = False
    ) -> tuple[Array, Array, Array]:
        v = self.unpack(z)
        q, n, nu = v["q"], self.N, self.n_u
        h = v["T"] / n
        mdl, b = self.model, self.B
        tr = _Triplets()
        j = np.arange(n)
        c2 = np.arange(2)
        ln = lam[self.row_slices["dynamics"]].reshape(n + 1, 2)
        mu1, mu2 = ln[:-1], ln[1:]
        # -- dynamics: slot Hessians (q_j, q_j+1), time-step terms, force/time coupling
        h1, h2 = dm.slot_derivative_hessians(mdl, q[:-1], q[1:], h)
        _, _, d1_hx, d2_hx, d1_hh, d2_hh = slot_time_step_derivatives(mdl, q[:-1], q[1:], h)
        xcol = self.qcol(np.stack([j, j, j + 1, j + 1], 1), np.tile([0, 1, 0, 1], (n, 1)))
        hxx = np.einsum("jc,jcab->jab", mu1, h1) + np.einsum("jc,jcab->jab", mu2, h2)
        tr.add(xcol[:, :, None], xcol[:, None, :], hxx)
        hxt = (np.einsum("jc,jca->ja", mu1, d1_hx) + np.einsum("jc,jca->ja", mu2, d2_hx)) / n
        tcol = self.col("T")
        tr.add(xcol, tcol, hxt, sym=True)
        htt = float(np.sum(mu1 * d1_hh) + np.sum(mu2 * d2_hh)) / (n * n)
        tr.add(tcol, tcol, htt)
        htu = 0.25 * (mu1 + mu2) @ b / n  # (n, nu)
        for src in (j, j + 1):
            tr.add(tcol, self.ucol(src[:, None], np.arange(nu)[None, :]), htu, sym=True)
        # boundary momenta: lam . M(q) v
        d1m0 = mdl.mass_matrix_derivatives(q[0], 1)
        d2m0 = mdl.mass_matrix_derivatives(q[0], 2)
        d1mn = mdl.mass_matrix_derivatives(q[-1], 1)
        d2mn = mdl.mass_matrix_derivatives(q[-1], 2)
        l0, lnn = ln[0], ln[-1]
        q0c, qnc = self.qcol(0, c2), self.qcol(n, c2)
        tr.add(q0c[:, None], q0c[None, :], np.einsum("c,cjab,j->ab", l0, d2m0, v["v0"]))
        tr.add(q0c[:, None], self.col("v0", c2)[None, :], np.einsum("c,cja->aj", l0, d1m0), True)
        tr.add(qnc[:, None], qnc[None, :], -np.einsum("c,cjab,j->ab", lnn, d2mn, v["vT"]))
        tr.add(qnc[:, None], self.col("vT", c2)[None, :], -np.einsum("c,cja->aj", lnn, d1mn), True)
        mw = lam[self.row_slices["work"]]
        if self.endpoint_power:
            # -- power split: mu_ks (T/2N) dq_{k+s}^T B (u_k + u_k+1)/2, trilinear
            mu = mw.reshape(n, 2)
            nodes = j[:, None] + np.arange(2)[None, :]
            vel = self._velocities(v)[nodes]  # (n, 2, 2)
            bu = 0.5 * (v["u"][:-1] + v["u"][1:]) @ b.T
            vc = self.vcol(nodes[:, :, None], c2[None, None, :])  # (n, 2, 2)
            tr.add(tcol, vc, (0.5 / n) * mu[:, :, None] * bu[:, None, :], sym=True)
            for src in (j, j + 1):
                ucols = self.ucol(src[:, None, None], np.arange(nu)[None, None, :])
                tr.add(tcol, ucols, (0.25 / n) * mu[:, :, None] * (vel @ b), sym=True)
                tr.add(
                    vc[:, :, :, None],
                    self.ucol(src[:, None, None, None], np.arange(nu)[None, None, None, :]),
                    0.25 * h * mu[:, :, None, None] * b[None, None, :, :],
                    sym=True,
                )
            # -- interior Legendre rows: as the start row, at every interior node
            ki = np.arange(1, n)
            ll = lam[self.row_slices["legendre"]].reshape(n - 1, 2)
            xk = xcol[ki]
            tr.add(xk[:, :, None], xk[:, None, :], np.einsum("kc,kcab->kab", ll, h1[ki]))
            tr.add(xk, tcol, np.einsum("kc,kca->ka", ll, d1_hx[ki]) / n, sym=True)
            tr.add(tcol, tcol, float(np.sum(ll * d1_hh[ki])) / (n * n))
            for src in (ki, ki + 1):
                ucols = self.ucol(src[:, None], np.arange(nu)[None, :])
                tr.add(tcol, ucols, 0.25 * ll @ b / n, sym=True)
            vk = self._velocities(v)[ki]
            qk = self.qcol(ki[:, None], c2[None, :])
            d1mk = mdl.mass_matrix_derivatives(q[ki], 1)
            d2mk = mdl.mass_matrix_derivatives(q[ki], 2)
            tr.add(qk[:, :, None], qk[:, None, :], np.einsum("kc,kcjab,kj->kab", ll, d2mk, vk))
            tr.add(
                qk[:, :, None],
                self.vcol(ki[:, None], c2[None, :])[:, None, :],
                np.einsum("kc,kcja->kaj", ll, d1mk),
                sym=True,
            )
        else:
            # -- work split: mu_k (q_k+1 - q_k)^T B (u_k + u_k+1)/2
            half_b = 0.5 * mw[:, None, None] * b[None, :, :]  # (n, 2, nu)
            for qn_, sgn in ((j, -1.0), (j + 1, 1.0)):
                for un_ in (j, j + 1):
                    tr.add(
                        self.qcol(qn_[:, None, None], c2[None, :, None]),
                        self.ucol(un_[:, None, None], np.arange(nu)[None, None, :]),
                        sgn * half_b,
                        sym=True,
                    )
        # -- reset velocity, length, rate (all at q_N, dq(T)); the guard row is linear
        qn, vt = q[-1], v["vT"]
        m_len = lam[self.row_slices["length"]][0]
        m_rate = lam[self.row_slices["rate"]][0]
        diag = m_len * self._d2d(qn) + m_rate * (self._d2h_rate_diag(qn) * vt)
        tr.add(qnc, qnc, diag)
        tr.add(qnc, self.col("vT", c2), m_rate * self._d2h(qn), sym=True)
        mv = lam[self.row_slices["reset_dq"]]
        _, dp, d2p = impact_velocity_matrix_derivatives(self.params, qn)
        delta = qn[0] - qn[1]
        dc = np.array([-math.sin(delta), math.sin(delta)])
        d2c = -math.cos(delta) * np.array([[1.0, -1.0], [-1.0, 1.0]])
        phi1 = float(mv @ dp @ vt)
        phi2 = float(mv @ d2p @ vt)
        tr.add(qnc[:, None], qnc[None, :], -(phi2 * np.outer(dc, dc) + phi1 * d2c))
        tr.add(qnc[:, None], self.col("vT", c2)[None, :], -np.outer(dc, mv @ dp), sym=True)
        if self.scuff:
            ki = np.arange(1, n)
            mc = lam[self.row_slices["clearance"]]
            tr.add(self.qcol(ki[:, None], c2[None, :]), self.qcol(ki[:, None], c2[None, :]),
                   mc[:, None] * self._d2h(q[1:-1]))  # fmt: skip
        # -- objective: obj_factor * S / (W d(q_N))
        d = float(ground_distance(self.params, qn))
        s = float(np.sum(v["ep"]) + np.sum(v["em"]))
        gd = self._dd(qn)
        w = self.weight
        wcols = self.flat_columns
        cross = 0.0 if convex_objective else -obj_factor / (w * d * d)
        tr.add(wcols[:, None], qnc[None, :], cross * gd[None, :], sym=True)
        hqq = obj_factor * s / w * (2.0 * np.outer(gd, gd) / d**3 - np.diag(self._d2d(qn)) / d**2)
        tr.add(qnc[:, None], qnc[None, :], hqq)
        # -- the whole diagonal (the SQP adds delta I)
        diag_all = np.arange(self.n_variables)
        tr.add(diag_all, diag_all, 0.0)
        return tr.arrays()

    def _d2h_diag(self, q: Array) -> Array:
        """Diagonal of ``d^2H/dq^2``: ``l (-cos(th_s + g), cos(th_ns + g))``."""
        return self._d2h(q)

    def _d2h_rate_diag(self, q: Array) -> Array:
        """Diagonal of ``d^3H/dq^3`` contracted with ``dq``: ``l (sin(th_s+g), -sin(th_ns+g))``."""
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([np.sin(q[..., 0] + g), -np.sin(q[..., 1] + g)], axis=-1)

    def lagrangian_hessian(
        self,
        z: ArrayLike,
        lam: ArrayLike,
        obj_factor: float = 1.0,
        convex_objective: bool = False,
    ) -> sp.csc_matrix:
        """``d^2/dz^2 [obj_factor f + lam^T c]`` (full symmetric CSC, fixed pattern).

        ``convex_objective=True`` drops the objective's cross term ``d^2 f/de dq_N =
        -grad d/(W d^2)`` (what remains of ``d^2 f`` is positive semi-definite at a heel
        strike): the ratio ``sum e / d`` is not convex, and with the flat direction of the
        work slacks that term gives the QP model negative curvature (used by
        :class:`ConvexifiedProblem`; the exact Hessian is the default)."""
        la = np.asarray(lam, dtype=float)
        if la.shape != (self.n_equalities,):
            raise ValueError(f"lam must have shape ({self.n_equalities},), got {la.shape}")
        vals = self._hessian_triplets(np.asarray(z, dtype=float), la, obj_factor, convex_objective)[
            2
        ]
        return self._hess_pattern.matrix(vals)

    def bounds(self) -> tuple[Array, Array]:
        """Variable bounds (module docstring, :class:`GaitBounds`)."""
        b = self.settings.bounds
        lb = np.full(self.n_variables, -np.inf)
        ub = np.full(self.n_variables, np.inf)
        s = self.slices
        lb[s["q"]], ub[s["q"]] = -b.max_angle, b.max_angle
        for name in ("v0", "vT"):
            lb[s[name]], ub[s[name]] = -b.max_rate, b.max_rate
        lb[s["T"]], ub[s["T"]] = b.min_step_time, b.max_step_time
        lb[s["ep"]] = 0.0
        lb[s["em"]] = 0.0
        lb[s["sd"]], ub[s["sd"]] = b.min_step_length, b.max_step_length
        ub[s["sr"]] = -b.min_impact_rate
        lb[s["sc"]] = -b.scuff_depth
        return lb, ub

    def _torque_limits(self) -> Array:
        """Bound on ``|ubar_k,i|`` per input [N m] (inf where none)."""
        bnd = self.settings.bounds
        lims = np.full(self.n_u, np.inf if bnd.torque_limit is None else bnd.torque_limit)
        if bnd.ankle_torque_limit is not None and "ankle" in input_names(self.actuation):
            lims[0] = min(lims[0], bnd.ankle_torque_limit)
        return lims

    def _linear_rows(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        """Torque limits on the interval averages, then the foot-clearance half-planes."""
        n, nu = self.N, self.n_u
        rows: list[Array] = []
        cols: list[Array] = []
        vals: list[Array] = []
        lo: list[Array] = []
        up: list[Array] = []
        r0 = 0
        lims = self._torque_limits()
        if np.any(np.isfinite(lims)):
            j = np.arange(n)
            rr = np.repeat((nu * j[:, None] + np.arange(nu)[None, :])[:, None, :], 2, axis=1)
            cc = self.ucol(np.stack([j, j + 1], 1)[:, :, None], np.arange(nu)[None, None, :])
            rows.append(rr.ravel())
            cols.append(cc.ravel())
            vals.append(np.full(rr.size, 0.5))
            lo.append(np.tile(-lims, n))
            up.append(np.tile(lims, n))
            r0 = n * nu
        if self.clearance and not self.scuff:
            # node k: a_k = th_s - th_ns (sign of the legs' order), b_k = th_s + th_ns + 2 gamma
            # (sign of the hip's side); H = -2 l sin(b/2) sin(a/2) >= 0 <=> a b <= 0, taken as
            # a >= 0, b <= 0 up to the crossing node and a <= 0, b >= 0 after it.
            k = np.arange(1, n)
            before = k <= self.crossing_node
            ra = r0 + 2 * (k - 1)
            for r, sign_b in ((ra, -1.0), (ra + 1, 1.0)):
                rows.append(np.repeat(r, 2))
                cols.append(self.qcol(np.repeat(k, 2), np.tile([0, 1], k.size)))
                vals.append(np.tile([1.0, sign_b], k.size))
            off = -2.0 * self.params.slope
            lo_a = np.where(before, 0.0, -np.inf)
            up_a = np.where(before, np.inf, 0.0)
            lo_b = np.where(before, -np.inf, off)
            up_b = np.where(before, off, np.inf)
            lo.append(np.stack([lo_a, lo_b], 1).ravel())
            up.append(np.stack([up_a, up_b], 1).ravel())
        if not rows:
            return None
        m = int(sum(a.size for a in lo))
        cmat = sp.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(m, self.n_variables),
        )
        return cmat, np.concatenate(lo), np.concatenate(up)

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        """``l <= C z <= u``: ``|ubar_k,i| <= torque_limit``, then the clearance rows
        ``th_s - th_ns >= 0, th_s + th_ns <= -2 gamma`` at nodes ``1..k_c`` and the reverse at
        ``k_c+1..N-1``; None without either."""
        return self._ineq

    # -- reading a solution ------------------------------------------------------------------------
    def nodal_velocities(self, z: ArrayLike) -> Array:
        """Nodal velocities (N+1, 2) rad/s: ``dq(0)``, discrete Legendre transforms inside
        (:func:`compass_dmoc.discrete_mechanics.nodal_velocities`), ``dq(T)``."""
        v = self.unpack(z)
        if self.endpoint_power:
            return self._velocities(v).copy()
        dq = dm.nodal_velocities(self.model, v["q"], v["u"], v["T"] / self.N, self.B)
        dq[0], dq[-1] = v["v0"], v["vT"]
        return dq

    def to_gait(
        self, z: ArrayLike, name: str = "optimal", meta: dict[str, Any] | None = None
    ) -> Gait:
        """The step as a :class:`~compass_dmoc.gait_file.Gait` (nodal inputs gauge-fixed)."""
        v = self.unpack(z)
        t = np.linspace(0.0, v["T"], self.N + 1)
        return Gait(
            name,
            t,
            v["q"].copy(),
            self.nodal_velocities(z),
            v["u"].copy(),
            self.actuation.value,
            self.params,
            dict(meta or {}),
        )


# ============================================================================================
# The SQP's view of a problem: scaled objective and a convexified QP Hessian
# ============================================================================================
class ConvexifiedProblem:
    r"""What :func:`solve_sqp` is given: ``problem`` with a scaled objective and a positive
    definite QP Hessian.

    (Written when ``solve_sqp``'s curvature test ignored its own ``delta I``; it now tests
    ``d^T (W + delta I) d >= kappa d^T d``.) The
    periodic-gait Lagrangian has exactly flat directions (``e^+`` and ``e^-`` raised together
    leave every constraint unchanged; the objective is linear in them) and, away from a
    minimum, negative curvature, so the exact ``W`` fails the test. The matrix returned here is

    .. math::

        W_c = W + \rho J^T J + \sigma I,

    with ``J`` the constraint Jacobian: on the QP's feasible set ``J d = -c`` the term
    ``rho d^T J^T J d = rho ||c||^2`` is a constant, so it changes **no** QP step (only the
    equality multipliers, by ``rho c``, which vanishes at a solution), and it makes ``W_c``
    positive definite wherever the reduced Hessian is (Finsler's lemma). ``rho`` starts at
    ``rho0`` and grows x10 (up to ``rho_max``) while a dense Cholesky factorization of
    ``W_c`` fails; only if it still fails, ``sigma`` (from ``sigma0``, x10) is added: a
    proximal term, needed only away from a strict local minimum. The derivatives of the
    wrapped problem stay exact; the objective is multiplied by ``objective_scale``.

    Status: kept for the record, not on the default path. Measured on the one-shot problem
    (N = 12, controlled-symmetries start): ``W + rho J^T J`` stays indefinite for every
    ``rho`` whose multiplier shift ``rho c`` is tolerable, ``sigma ~ 0.1`` is needed at
    every iteration and the SQP creeps (eta 0.063 -> 0.018 in 1500 iterations without
    converging). :func:`solve_nlp` solves the exact problem instead (scaled variables,
    :data:`GAIT_SQP_OPTIONS`).
    """

    def __init__(
        self,
        problem: Any,
        objective_scale: float = 1.0,
        rho0: float = 1e-6,
        rho_max: float = 1e8,
        sigma0: float = 1e-8,
        flat_weight: float = 1.0,
        modification: str = "cholesky",
        clip: float = 1e-6,
        shift_tolerance: float = 1e-4,
    ) -> None:
        self.shift_tolerance = shift_tolerance
        self.modification = modification
        self.clip = clip
        self.problem = problem
        self.scale = float(objective_scale)
        self.n_variables = problem.n_variables
        self.n_equalities = problem.n_equalities
        self.rho0, self.rho_max, self.sigma0 = rho0, rho_max, sigma0
        self.hessian_shifts: list[tuple[float, float]] = []
        flat = np.zeros(self.n_variables)
        flat[np.asarray(getattr(problem, "flat_columns", []), dtype=np.int64)] = flat_weight
        self._flat = sp.diags(flat, format="csc")

    def objective(self, z: Array) -> float:
        return self.scale * float(self.problem.objective(z))

    def gradient(self, z: Array) -> Array:
        return self.scale * np.asarray(self.problem.gradient(z))

    def constraints(self, z: Array) -> Array:
        return np.asarray(self.problem.constraints(z))

    def jacobian(self, z: Array) -> sp.csc_matrix:
        return self.problem.jacobian(z)

    def bounds(self) -> tuple[Array, Array]:
        return self.problem.bounds()  # type: ignore[no-any-return]

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        return self.problem.linear_inequalities()  # type: ignore[no-any-return]

    def lagrangian_hessian(self, z: Array, lam: Array) -> sp.csc_matrix:
        """``W_c`` (class docstring) for the scaled objective."""
        try:
            w = (
                self.problem.lagrangian_hessian(
                    z, np.asarray(lam) / self.scale, convex_objective=True
                )
                * self.scale
            )
        except TypeError:  # a problem without the option
            w = self.problem.lagrangian_hessian(z, np.asarray(lam) / self.scale) * self.scale
        jac = sp.csc_matrix(self.problem.jacobian(z))
        jtj = (jac.T @ jac).tocsc()
        base = w + self._flat
        cinf = float(np.max(np.abs(self.problem.constraints(z)), initial=0.0))
        rho_max = min(self.rho_max, self.shift_tolerance / max(cinf, 1e-300))
        if self.modification == "eigen-clip":
            lam_w, vec = np.linalg.eigh(base.toarray())
            floor = self.clip * max(1.0, float(np.max(np.abs(lam_w))))
            self.hessian_shifts.append((float(np.min(lam_w)), floor))
            return sp.csc_matrix((vec * np.maximum(lam_w, floor)) @ vec.T)
        wd = base.toarray()
        jd = jtj.toarray()
        eye = np.eye(wd.shape[0])
        rho, sigma = self.rho0, 0.0
        while True:
            try:
                np.linalg.cholesky(wd + rho * jd + sigma * eye)
                break
            except np.linalg.LinAlgError:
                if rho * 10.0 <= rho_max:
                    rho *= 10.0
                else:
                    sigma = self.sigma0 if sigma == 0.0 else 10.0 * sigma
                    if sigma > 1e12:
                        break
        self.hessian_shifts.append((rho, sigma))
        out = base + rho * jtj
        if sigma > 0.0:
            out = out + sigma * sp.identity(wd.shape[0], format="csc")
        return sp.csc_matrix(out)


# ============================================================================================
# Solving the one-shot problem
# ============================================================================================
#: Scale of the objective seen by the NLP solver (eta ~ 1e-2 becomes ~ 1).
OBJECTIVE_SCALE: float = 100.0


@dataclass(frozen=True)
class SolverReport:
    """Statistics of one NLP solve.

    Attributes
    ----------
    method : which solver produced the answer: "sqp" (our :func:`compass_dmoc.sqp.solve_sqp`),
        "sqp+trust-constr" (the SQP did not converge, trust-constr finished: the "auto"
        default of :func:`solve_nlp`), "trust-constr" (SciPy's trust-region SQP / interior
        point, exact derivatives), or the nested formulation's description
    status : "converged", "max_iterations", "failed" or "infeasible"
    message : the solver's message
    iterations : NLP iterations; wall_time : s
    violation : max |c| at the returned point (plus bound / inequality violation)
    stationarity : the solver's optimality measure at the returned point
    inner_solves : inner DMOC solves (nested formulation; 0 for one-shot)
    """

    method: str
    status: str
    message: str
    iterations: int
    wall_time: float
    violation: float
    stationarity: float
    inner_solves: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _total_violation(problem: Any, z: Array) -> float:
    c = np.asarray(problem.constraints(z))
    lb, ub = problem.bounds()
    viol = max(
        float(np.max(np.abs(c), initial=0.0)),
        float(np.max(lb - z, initial=0.0)),
        float(np.max(z - ub, initial=0.0)),
    )
    lin = problem.linear_inequalities()
    if lin is not None:
        cz = lin[0] @ z
        viol = max(
            viol, float(np.max(lin[1] - cz, initial=0.0)), float(np.max(cz - lin[2], initial=0.0))
        )
    return viol


#: :class:`~compass_dmoc.sqp.SQPOptions` of the one-shot periodic-gait NLP (see
#: :func:`solve_nlp`): proximal regularization started at 1 and tied to the KKT error,
#: a rejected step re-solved with a larger regularization before any backtrack, per-row
#: (Powell) l1 penalties, QP second-order corrections, a 3-step nonmonotone merit test
#: near the feasible set, least-squares initial multipliers, a relaxed linearization when
#: no QP step exists, a small ProxQP budget (a QP that is not convex for the current
#: ``delta`` is abandoned early and re-solved with a larger one), plain sparse ProxQP at
#: every size (the lifted QP of :mod:`compass_dmoc.sqp` is slower here: the ``T`` column
#: couples every node; measured at N = 24: 140 vs 7 ms per solved QP). Each was needed on
#: the fully actuated problem at N = 8..24 (measured; see the issue-4 report).
GAIT_SQP_OPTIONS = SQPOptions(
    max_iterations=500,
    tol_stationarity=1e-8,
    tol_violation=1e-10,
    dense_below=0,
    qp_lift_hessian=False,
    qp_eps_abs=1e-10,
    qp_max_iter=10,
    qp_settings=(("max_iter_in", 30),),
    qp_retries=15,
    qp_relax=(0.5, 0.1, 0.01),
    multipliers_least_squares=True,
    qp_step_check=0.5,
    delta_initial=1.0,
    delta_decrease=4.0,
    delta_raise=4.0,
    delta_kkt=1.0,
    step_regularizations=8,
    delta_reject_min=1e-8,
    delta_keep=2.0,
    soc_qp=True,
    penalty="powell",
    nonmonotone=3,
)

#: Solvers of :func:`solve_nlp`.
#: ``solve_nlp`` methods: "auto" (our SQP, then trust-constr if the SQP did not converge),
#: "sqp" (ours only), "trust-constr" (SciPy's only).
NLP_METHODS: tuple[str, ...] = ("auto", "sqp", "trust-constr")


def variable_scales(problem: Any) -> Array:
    """Typical magnitudes of the variables (n,): the torques in units of the torque limit
    (100 N m by default), everything else 1. Measured at the fully actuated optimum (N =
    8 and 24): the reduced Hessian's flattest directions are pure torque directions, with
    curvature ~1e-7 per (N m)^2 unscaled, ~1e-3 per unit scaled; without this scaling the
    regularization ``delta I`` of the SQP dominates them and the SQP creeps."""
    core = getattr(problem, "core", problem)
    scales = np.ones(int(core.n_variables))
    slices = getattr(core, "slices", None)
    if slices is not None and "u" in slices:
        lims = core._torque_limits()
        lim = float(np.min(lims)) if np.all(np.isfinite(lims)) else 100.0
        scales[slices["u"]] = max(lim, 1.0)
    cols = getattr(problem, "fcols", None)
    return scales[np.asarray(cols, dtype=np.int64)] if cols is not None else scales


class _ScaledNLP:
    """``problem`` in the variables ``y = z / s`` with the objective times ``scale``: the
    patterns of the Jacobian, Hessian and inequality rows are kept (values rescaled in
    place), so the SQP's QP is set up once."""

    def __init__(self, problem: Any, scale: float, s: Array) -> None:
        self.problem, self.scale, self.s = problem, float(scale), np.asarray(s, dtype=float)
        self.n_variables = problem.n_variables
        self.n_equalities = problem.n_equalities

    def _cols(self, mat: Any) -> sp.csc_matrix:
        out = sp.csc_matrix(mat, copy=True)
        out.data = out.data * self.s[np.repeat(np.arange(out.shape[1]), np.diff(out.indptr))]
        return out

    def objective(self, y: Array) -> float:
        return self.scale * float(self.problem.objective(self.s * y))

    def gradient(self, y: Array) -> Array:
        return self.scale * self.s * np.asarray(self.problem.gradient(self.s * y))

    def constraints(self, y: Array) -> Array:
        return np.asarray(self.problem.constraints(self.s * y))

    def jacobian(self, y: Array) -> sp.csc_matrix:
        return self._cols(self.problem.jacobian(self.s * y))

    def lagrangian_hessian(self, y: Array, lam: Array) -> sp.csc_matrix:
        w = self._cols(self.problem.lagrangian_hessian(self.s * y, np.asarray(lam) / self.scale))
        w.data = w.data * (self.scale * self.s[w.indices])
        return w

    def bounds(self) -> tuple[Array, Array]:
        lb, ub = self.problem.bounds()
        return np.asarray(lb) / self.s, np.asarray(ub) / self.s

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        lin = self.problem.linear_inequalities()
        return None if lin is None else (self._cols(lin[0]), lin[1], lin[2])


def solve_nlp(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int = 3000,
    tolerance: float | None = None,
    objective_scale: float = OBJECTIVE_SCALE,
    feasibility_tolerance: float = 1e-8,
    method: str = "auto",
    sqp_options: SQPOptions | None = None,
) -> tuple[Array, Array, SolverReport]:
    r"""Solve ``min f s.t. c = 0, l <= C z <= u, lb <= z <= ub`` with exact derivatives.

    ``method="auto"`` (default): our SQP (below); if it does not converge, trust-constr from
    its last iterate (moved off the step-time bounds), else from ``z0``; the report's
    ``method`` says which solver produced the answer ("sqp" or "sqp+trust-constr").
    Measured (fully actuated, N = 24, default bounds): the SQP alone converges at
    ``d_min = 0.35`` m, where its options were tuned, but ends ``qp_failed`` at 0.3 and 0.4 m
    (at 0.4 m on the optimum's eta to 1e-6, short of the KKT tolerance).

    ``method="sqp"``: our :func:`compass_dmoc.sqp.solve_sqp` on
    ``objective_scale * f`` in the scaled variables of :func:`variable_scales`, with
    :data:`GAIT_SQP_OPTIONS` (``sqp_options`` replaces them; ``max_iterations`` caps the
    iterations; ``tolerance``, if given, the scaled stationarity tolerance, else the
    options' 1e-8; converged means the SQP's KKT test passed and the re-checked violation
    is <= ``feasibility_tolerance``). This NLP is nearly an LP
    (the cost is an l1 norm of the interval works, the optimum puts all positive work into
    one interval) with a nearly singular reduced Hessian in the torques, indefinite
    Lagrangian Hessians away from it and bilinear work rows: the plain SQP's first QPs
    (``W ~ 0`` at ``lam = 0``) are unbounded LPs that ProxQP cannot finish, and its scalar
    l1 merit rejected good steps. ``method="trust-constr"``: SciPy's trust-region SQP /
    barrier method on the same derivatives (kept for comparison).

    Returns ``(z, lam_eq, report)``; never raises on a numerical failure.
    """
    if method not in NLP_METHODS:
        raise ValueError(f"method must be one of {NLP_METHODS}, got {method!r}")
    if method == "auto":
        return _solve_nlp_auto(
            problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
            sqp_options,
        )  # fmt: skip
    if method == "sqp":
        return _solve_nlp_sqp(
            problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
            sqp_options,
        )  # fmt: skip
    return _solve_nlp_trust_constr(
        problem, z0, max_iterations, 1e-9 if tolerance is None else tolerance, objective_scale,
        feasibility_tolerance,
    )  # fmt: skip


def _solve_nlp_auto(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float | None,
    objective_scale: float,
    feasibility_tolerance: float,
    sqp_options: SQPOptions | None,
) -> tuple[Array, Array, SolverReport]:
    z, lam, rep = _solve_nlp_sqp(
        problem, z0, max_iterations, tolerance, objective_scale, feasibility_tolerance,
        sqp_options,
    )  # fmt: skip
    if rep.status == "converged":
        return z, lam, rep
    lb, ub = problem.bounds()
    starts = []
    if np.all(np.isfinite(z)):
        # a warm start exactly on a bound of T stalls trust-constr's barrier
        zs = z.copy()
        cols = problem.positive_columns if hasattr(problem, "positive_columns") else []
        for c in np.asarray(cols, dtype=np.int64):
            width = ub[c] - lb[c]
            if np.isfinite(width) and width > 0.0:
                zs[c] = np.clip(zs[c], lb[c] + 1e-4 * width, ub[c] - 1e-4 * width)
        starts.append(zs)
    starts.append(np.asarray(z0, dtype=float))
    tol = 1e-9 if tolerance is None else tolerance
    best = (z, lam, rep)
    for start in starts:
        zt, lt, rt = _solve_nlp_trust_constr(
            problem, start, max_iterations, tol, objective_scale, feasibility_tolerance
        )
        if rt.status == "converged":
            msg = f"SQP {rep.status} ({rep.message}), {rep.iterations} iterations; {rt.message}"
            iters, wall = rep.iterations + rt.iterations, rep.wall_time + rt.wall_time
            done = replace(
                rt, method="sqp+trust-constr", message=msg, iterations=iters, wall_time=wall
            )
            return zt, lt, done
        if rt.violation < best[2].violation:
            best = (zt, lt, rt)
    return best


def _nlp_status(sqp_status: str, viol: float, feasibility_tolerance: float) -> str:
    if sqp_status == "converged" and viol <= feasibility_tolerance:
        return "converged"
    if sqp_status == "infeasible" or viol > 1e-4:
        return "infeasible"
    return "max_iterations" if sqp_status == "max_iterations" else "failed"


def _solve_nlp_sqp(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float | None,
    objective_scale: float,
    feasibility_tolerance: float,
    sqp_options: SQPOptions | None,
) -> tuple[Array, Array, SolverReport]:
    t0 = time.perf_counter()
    base = sqp_options if sqp_options is not None else GAIT_SQP_OPTIONS
    opts = replace(
        base,
        max_iterations=min(base.max_iterations, int(max_iterations)),
        tol_stationarity=base.tol_stationarity if tolerance is None else float(tolerance),
    )
    s = variable_scales(problem)
    scaled = _ScaledNLP(problem, objective_scale, s)
    lb, ub = problem.bounds()
    y0 = np.clip(np.asarray(z0, dtype=float), lb, ub) / s
    try:
        res = solve_sqp(scaled, y0, options=opts)
        z = res.x * s
        lam = res.multipliers_eq / float(objective_scale)
        viol = _total_violation(problem, z)
        report = SolverReport(
            "sqp",
            _nlp_status(res.status, viol, feasibility_tolerance),
            f"{res.status}: {res.message}",
            int(res.iterations),
            time.perf_counter() - t0,
            viol,
            float(res.stationarity),
        )
    except (ValueError, np.linalg.LinAlgError, FloatingPointError, ArithmeticError) as exc:
        z, lam = np.asarray(z0, dtype=float).copy(), np.zeros(problem.n_equalities)
        report = SolverReport(
            "sqp", "failed", f"solver error: {exc}", 0, time.perf_counter() - t0, math.inf,
            math.inf,
        )  # fmt: skip
    return z, lam, report


def _solve_nlp_trust_constr(
    problem: Any,
    z0: ArrayLike,
    max_iterations: int,
    tolerance: float,
    objective_scale: float,
    feasibility_tolerance: float,
) -> tuple[Array, Array, SolverReport]:
    """SciPy's ``trust-constr`` (Byrd-Omojokun trust-region SQP, barrier for the
    inequalities) on ``objective_scale * f`` with the exact sparse Jacobian and Hessian."""
    from scipy.optimize import Bounds, LinearConstraint, NonlinearConstraint, minimize

    t0 = time.perf_counter()
    z0a = np.asarray(z0, dtype=float)
    lb, ub = problem.bounds()
    sc = float(objective_scale)
    m = problem.n_equalities
    cons: list[Any] = [
        NonlinearConstraint(
            problem.constraints,
            0.0,
            0.0,
            jac=lambda z: problem.jacobian(z).tocsr(),
            hess=lambda z, v: problem.lagrangian_hessian(z, v, obj_factor=0.0),
        )
    ]
    lin = problem.linear_inequalities()
    if lin is not None:
        cons.append(LinearConstraint(lin[0], lin[1], lin[2]))
    zero = np.zeros(m)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                lambda z: sc * problem.objective(z),
                np.clip(z0a, lb, ub),
                jac=lambda z: sc * problem.gradient(z),
                hess=lambda z: sc * problem.lagrangian_hessian(z, zero),
                method="trust-constr",
                constraints=cons,
                bounds=Bounds(lb, ub, keep_feasible=_keep_feasible(problem)),
                options={"maxiter": max_iterations, "gtol": tolerance, "xtol": 1e-13, "verbose": 0},
            )
        z = np.asarray(res.x, dtype=float)
        lam = np.asarray(res.v[0], dtype=float) / sc
        viol = _total_violation(problem, z)
        if res.status in (1, 2) and viol <= feasibility_tolerance:
            status = "converged"
        elif viol > 1e-4:
            status = "infeasible"
        elif res.status == 0:
            status = "max_iterations"
        else:
            status = "failed"
        report = SolverReport(
            "trust-constr",
            status,
            str(res.message),
            int(res.nit),
            time.perf_counter() - t0,
            viol,
            float(res.optimality),
        )
    except (ValueError, np.linalg.LinAlgError, FloatingPointError, ArithmeticError) as exc:
        z, lam = z0a.copy(), np.zeros(m)
        report = SolverReport(
            "trust-constr",
            "failed",
            f"solver error: {exc}",
            0,
            time.perf_counter() - t0,
            math.inf,
            math.inf,
        )
    return z, lam, report


def nodal_from_averages(ubar: ArrayLike) -> Array:
    """Nodal inputs (N+1, n_u) with interval averages ``ubar`` (N, n_u) and the gauge
    ``sum_k (-1)^k u_k = 0``: ``u_{k+1} = 2 ubar_k - u_k`` from ``u_0 = 0``, then the
    alternating shift that fixes the gauge (it leaves every average unchanged)."""
    ub = np.asarray(ubar, dtype=float)
    u = np.zeros((ub.shape[0] + 1, ub.shape[1]))
    for k in range(ub.shape[0]):
        u[k + 1] = 2.0 * ub[k] - u[k]
    sign = (-1.0) ** np.arange(u.shape[0])
    return u - np.outer(sign, sign @ u) / u.shape[0]


def _keep_feasible(problem: Any) -> Array:
    """Variables whose bounds the solver must never leave (the step time: ``h > 0``)."""
    mask = np.zeros(problem.n_variables, dtype=bool)
    cols = getattr(problem, "positive_columns", None)
    if cols is not None:
        mask[np.asarray(cols, dtype=np.int64)] = True
    return mask


def crossing_node(q: ArrayLike) -> int:
    """Last node ``k < N`` with the swing leg behind the stance leg (``th_s - th_ns > 0``)."""
    qa = np.asarray(q, dtype=float)
    behind = np.flatnonzero(qa[:-1, 0] - qa[:-1, 1] > 0.0)
    return int(behind.max()) if behind.size else 0


def resample_path(gait: Gait, intervals: int) -> Array:
    """Configurations of ``gait`` at ``intervals + 1`` uniform nodes (linear), (N+1, 2)."""
    s = np.linspace(0.0, 1.0, intervals + 1)
    tg = gait.time / gait.step_time
    return np.stack([np.interp(s, tg, gait.q[:, i]) for i in range(2)], axis=1)


# ============================================================================================
# Validation
# ============================================================================================
@dataclass(frozen=True)
class ValidationTolerances:
    """When a gait counts as validated (defaults in brackets).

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
        :func:`compass_dmoc.stability.absolute_work`, over ``W`` times the replayed step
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

    The replay is :class:`compass_dmoc.tracking.FeedForward` with
    ``interpolation="piecewise-constant"``: ``u = (u_k + u_{k+1})/2`` on ``[t_k, t_{k+1})``
    as DMOC defines it (held at the last interval's value after ``T``), integrated knot to
    knot.

    ``model``: the simulation model (analytic by default; a PinocchioCompassModel works).
    """
    tol = tolerances or ValidationTolerances()
    reasons: list[str] = []
    node, touch, hmin = guard_check(gait, tol.guard)
    if node is not None:
        reasons.append(f"premature guard crossing at node {node} of {gait.intervals}")
    from .tracking import FeedForward

    system = compass_gait_system(
        None if model is not None else gait.params, model=model, actuation=gait.actuation
    )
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
        from .stability import absolute_work

        xs = iv.pre_impact
        err = float(np.max(np.abs(xs - gait.end_state)))
        t_sim = iv.duration
        length = step_length(gait.params, xs)
        end = state_to_dict(xs)
        abs_work, _ = absolute_work(system, controller, iv)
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
    e_n = float(eta_coarse) if eta_coarse is not None else math.nan
    e_2n = float(eta_fine) if eta_fine is not None else math.nan
    change = abs(e_2n - e_n) / abs(e_n) if math.isfinite(e_n) and math.isfinite(e_2n) else math.nan
    if math.isfinite(change) and change > tol.mesh:
        reasons.append(f"eta changes by {100 * change:.2f}% from N to 2N intervals")
    elif eta_fine is None or not math.isfinite(e_2n):
        reasons.append("no mesh-convergence value (the 2N solve failed or was skipped)")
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


# ============================================================================================
# Results
# ============================================================================================
@dataclass(frozen=True)
class OptimalGait:
    """An optimized periodic gait with its figures (JSON via :meth:`to_dict`).

    Attributes
    ----------
    eta : specific cost of transport (1) at N intervals
    step_length : m; step_time : s; speed : m/s (``d / T``)
    peak_torque : N m, ``{"ankle": ..., "hip": ...}`` max |interval average| (ankle 0 when
        underactuated)
    hip_torque_start : N m, hip torque on the first interval (the paper's ``u_2(0)``)
    start_state, end_state : (4,) post-impact state at t = 0 and pre-impact state at T
    impact_loss_bound : ``Delta T_impact / (W d)``, the lower bound of eta for this step
    positive_work, negative_work : J over the step
    valid : passed :func:`validate_gait`; validation : its figures
    solver : SolverReport; formulation : "one-shot" or "nested"
    settings : GaitSettings; start_label : which initial guess produced it
    gait : the step as a Gait (the library's gait file)
    """

    eta: float
    step_length: float
    step_time: float
    speed: float
    peak_torque: dict[str, float]
    hip_torque_start: float
    start_state: Array
    end_state: Array
    impact_loss_bound: float
    positive_work: float
    negative_work: float
    valid: bool
    validation: GaitValidation | None
    solver: SolverReport
    formulation: str
    settings: GaitSettings
    start_label: str
    gait: Gait = field(repr=False)

    @property
    def converged(self) -> bool:
        return self.solver.status == "converged"

    def to_dict(self) -> dict[str, Any]:
        """Named fields with units in the names where they are not obvious."""
        return {
            "eta": self.eta,
            "step_length_m": self.step_length,
            "step_time_s": self.step_time,
            "speed_mps": self.speed,
            "peak_torque_Nm": dict(self.peak_torque),
            "hip_torque_start_Nm": self.hip_torque_start,
            "start_state": state_to_dict(self.start_state),
            "end_state": state_to_dict(self.end_state),
            "impact_loss_lower_bound": self.impact_loss_bound,
            "positive_work_J": self.positive_work,
            "negative_work_J": self.negative_work,
            "valid": self.valid,
            "validation": None if self.validation is None else self.validation.to_dict(),
            "solver": self.solver.to_dict(),
            "formulation": self.formulation,
            "start": self.start_label,
            "settings": self.settings.to_dict(),
            "params": self.settings.params.to_dict(),
        }


def _optimal_gait(
    problem: PeriodicGaitProblem,
    z: Array,
    report: SolverReport,
    formulation: str,
    label: str,
    validation: GaitValidation | None,
) -> OptimalGait:
    v = problem.unpack(z)
    p = problem.params
    meta = {
        "producer": "compass_dmoc.hybrid_dmoc",
        "formulation": formulation,
        "status": report.status,
        "start": label,
        "eta": problem.objective(z),
    }
    cot = cost_of_transport(
        v["q"],
        v["u"],
        problem.actuation,
        p,
        v["vT"],
        quadrature=problem.settings.cost_quadrature,
        dq=problem.nodal_velocities(z),
        step_time=v["T"],
    )
    ubar = 0.5 * (v["u"][:-1] + v["u"][1:])
    names = input_names(problem.actuation)
    peak = {a: 0.0 for a in ACTUATOR_NAMES}
    hip0 = 0.0
    for i, nm in enumerate(names):
        key = {"tau_theta_s": "ankle", "tau_theta_ns": "hip"}.get(nm, nm)
        peak[key] = float(np.max(np.abs(ubar[:, i])))
        if key == "hip":
            hip0 = float(ubar[0, i])
    d = float(ground_distance(p, v["q"][-1]))
    valid = bool(validation.valid) if validation is not None else False
    if report.status != "converged":
        valid = False
    meta.update({"valid": valid, "step_length_m": d, "step_time_s": v["T"],
                 "cost_quadrature": problem.settings.cost_quadrature})  # fmt: skip
    if validation is not None:
        meta.update({"eta_2N": validation.eta_2N, "eta_replay": validation.eta_replay,
                     "replay_state_error": validation.replay_state_error})  # fmt: skip
    gait = problem.to_gait(z, name=f"optimal-{problem.actuation.value}", meta=meta)
    return OptimalGait(
        eta=cot.eta,
        step_length=d,
        step_time=v["T"],
        speed=d / v["T"],
        peak_torque=peak,
        hip_torque_start=hip0,
        start_state=np.concatenate([v["q"][0], v["v0"]]),
        end_state=np.concatenate([v["q"][-1], v["vT"]]),
        impact_loss_bound=cot.lower_bound,
        positive_work=cot.positive_work,
        negative_work=cot.negative_work,
        valid=valid,
        validation=validation,
        solver=report,
        formulation=formulation,
        settings=problem.settings,
        start_label=label,
        gait=gait,
    )


@lru_cache(maxsize=8)
def _cs_gait(params: CompassParameters) -> Gait:
    from .parameters import PAPER_GAMMA
    from .periodic import controlled_symmetries_limit_cycle

    return controlled_symmetries_limit_cycle(
        params.with_(slope=0.0), PAPER_GAMMA, actuation="full"
    ).to_gait(200, "controlled-symmetries")


def controlled_symmetries_guess(params: CompassParameters | None = None) -> Gait:
    """The controlled-symmetries limit cycle (full actuation, 200 intervals): the default
    initial guess (the paper's)."""
    return _cs_gait(params or CompassParameters())


def solve_one_shot(
    settings: GaitSettings,
    guess: Gait | None = None,
    label: str = "controlled-symmetries",
    max_iterations: int = 3000,
    method: str = "auto",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Build :class:`PeriodicGaitProblem` around ``guess`` (its crossing node, its values) and
    solve it with :func:`solve_nlp` (``method``: "sqp", our SQP, or "trust-constr");
    returns ``(problem, z, report)``."""
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    kc = crossing_node(resample_path(g, settings.intervals))
    problem = PeriodicGaitProblem(settings, crossing_node=kc)
    z, _, report = solve_nlp(
        problem, problem.initial_guess(g), max_iterations=max_iterations, method=method
    )
    return problem, z, report


def hip_only(gait: Gait) -> Gait:
    """The same step with its ankle torque dropped (a full-actuation gait as an
    underactuated guess). Hip-only and generalized-force gaits: a generalized gait's hip
    torque is its least-squares ``B_under^+ tau_theta = (tau_ns - tau_s)/2``."""
    if gait.actuation == "under":
        return gait
    if gait.actuation == "full":
        u = gait.u[:, 1:]
    elif gait.actuation == "generalized":
        u = (gait.u @ np.linalg.pinv(input_map(Actuation.UNDER)).T).reshape(-1, 1)
    else:
        raise ValueError(f"hip_only needs a full or generalized-force gait, got {gait.actuation!r}")
    return Gait(f"{gait.name} (hip only)", gait.time, gait.q, gait.dq, u, "under",
                gait.params, dict(gait.meta))  # fmt: skip


def on_slope(gait: Gait, slope: float) -> Gait:
    r"""The same step on ground of slope ``slope`` [rad]: both angles shifted by
    ``gait.params.slope - slope``, velocities and torques kept.

    The geometry relative to the ground is unchanged (guard ``th_s + th_ns + 2 slope = 0``,
    step length, foot height), so a periodic gait of one slope is a guess whose guard,
    reset, clearance and step-length rows hold exactly on the other; only gravity turns by
    the shift, so the DEL rows are off by ``O(m g l |shift|)``.
    """
    shift = gait.params.slope - float(slope)
    return Gait(gait.name, gait.time, gait.q + shift, gait.dq, gait.u, gait.actuation,
                gait.params.with_(slope=float(slope)), dict(gait.meta))  # fmt: skip


#: Downhill slope [rad] of the passive walker used as the hip-only seed: its step (0.389 m,
#: 0.706 s) is just above the paper's underactuated 0.37 m.
PASSIVE_SEED_SLOPE: float = 0.02


def passive_seed(
    params: CompassParameters | None = None,
    slope: float = PASSIVE_SEED_SLOPE,
    intervals: int = 200,
) -> Gait:
    """The passive walker's limit cycle down ``slope`` (:func:`compass_dmoc.periodic.
    passive_limit_cycle`), placed on the ground of ``params`` by :func:`on_slope`, as a
    hip-only gait with zero torque: a natural underactuated guess (an exact periodic orbit
    of the hip-only biped on that slope; the gravity work ``W d sin(slope)`` per step
    is what the hip must supply on the target ground)."""
    from .periodic import passive_limit_cycle

    base = params or CompassParameters()
    cyc = passive_limit_cycle(base.with_(slope=float(slope)))
    g = cyc.to_gait(intervals, f"passive (slope {slope:g} rad)")
    g = Gait(g.name, g.time, g.q, g.dq, np.zeros((g.time.size, 1)), "under", g.params,
             dict(g.meta))  # fmt: skip
    return on_slope(g, base.slope)


def inside_step_time(gait: Gait, bounds: GaitBounds, margin: float = 1e-4) -> Gait:
    """``gait`` time-scaled (``t -> f t``, ``dq -> dq / f``) so that its step time lies at
    least ``margin`` (relative) inside ``[min_step_time, max_step_time]``; unchanged if it does.

    A warm start exactly on a step-time bound stalls :func:`solve_nlp` (``T`` is kept
    feasible by trust-constr's barrier: measured on the hip-only problem, N = 40,
    ``T <= 1.6`` s: 2000 iterations without progress from ``T = 1.6``, converged from
    ``T = 1.6 (1 - 1e-4)``)."""
    lo = bounds.min_step_time * (1.0 + margin)
    hi = bounds.max_step_time * (1.0 - margin)
    t = gait.step_time
    mid = 0.5 * (bounds.min_step_time + bounds.max_step_time)
    target = min(max(t, lo), hi) if lo <= hi else mid
    if target == t:
        return gait
    f = target / t
    return Gait(gait.name, gait.time * f, gait.q, gait.dq / f, gait.u, gait.actuation,
                gait.params, dict(gait.meta))  # fmt: skip


#: Ankle-torque limits [N m] of the homotopy from full to hip-only actuation.
ANKLE_SCHEDULE: tuple[float, ...] = (30.0, 10.0, 3.0, 1.0, 0.3, 0.0)


def _continuation_report(rep: SolverReport, iters: int, wall: float, what: str) -> SolverReport:
    return replace(rep, iterations=rep.iterations + iters, wall_time=rep.wall_time + wall,
                   message=rep.message + f" (after {what})")  # fmt: skip


def underactuated_by_continuation(
    settings: GaitSettings,
    guess: Gait | None = None,
    schedule: Sequence[float] = ANKLE_SCHEDULE,
    max_iterations: int = 3000,
    method: str = "auto",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Hip-only optimum by homotopy: the full-actuation problem with the ankle torque bounded
    by each limit of ``schedule`` in turn (each solve warm-started from the last converged
    gait, its step time moved off a bound by :func:`inside_step_time`), then the hip-only
    problem from the last gait (``method``: :func:`solve_nlp`'s). The controlled-symmetries
    step needs ~7 N m s of ankle impulse (MODEL.md), so a hip-only solve started from it is
    far from feasible. (Experimental: with trust-constr the intermediate solves often end
    infeasible.)"""
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    iters, wall = 0, 0.0
    full = settings.with_(actuation="full")
    for lim in schedule:
        bnd = replace(settings.bounds, ankle_torque_limit=float(lim))
        prob, z, rep = solve_one_shot(full.with_(bounds=bnd), inside_step_time(g, bnd),
                                      max_iterations=max_iterations, method=method)  # fmt: skip
        iters += rep.iterations
        wall += rep.wall_time
        if rep.status == "converged":
            g = prob.to_gait(z)
    under = settings.with_(actuation="under")
    prob, z, rep = solve_one_shot(under, inside_step_time(hip_only(g), settings.bounds),
                                  max_iterations=max_iterations, method=method)  # fmt: skip
    what = f"the ankle homotopy {tuple(schedule)} N m"
    return prob, z, _continuation_report(rep, iters, wall, what)


#: Ground slopes [rad] above the target slope of :func:`underactuated_by_slope_continuation`.
SLOPE_SCHEDULE: tuple[float, ...] = (0.02, 0.016, 0.012, 0.008, 0.005, 0.003, 0.0015, 0.0)


def underactuated_by_slope_continuation(
    settings: GaitSettings,
    guess: Gait | None = None,
    schedule: Sequence[float] = SLOPE_SCHEDULE,
    max_iterations: int = 3000,
    method: str = "auto",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """Hip-only optimum by continuation in the ground slope, from the passive walker.

    On a downhill slope ``s`` gravity supplies ``W d sin s`` per step, and the passive limit
    cycle (:func:`passive_seed`, slope ``settings.params.slope + schedule[0]``) is an
    exactly periodic hip-only gait with zero torque. The hip-only problem is solved on
    slopes ``settings.params.slope + s`` for ``s`` in ``schedule`` (decreasing to 0), each
    warm-started from the last converged gait moved onto the new ground (:func:`on_slope`,
    :func:`inside_step_time`); the last solve is the requested problem. Returns
    ``(problem, z, report)`` of the last solve (its status says whether it converged), with
    the iterations and wall time of the whole path. ``guess`` replaces the passive seed;
    ``method`` is :func:`solve_nlp`'s. Measured (N = 20, ``d >= 0.37`` m, trust-constr): with
    ``T <= 3`` s it reaches flat ground (eta 0.051 at T = 1.9 s, not validated: the open-loop
    replay falls); with ``T <= 1`` s the solves below 0.01 rad end infeasible.
    """
    settings.check()
    base = settings.params
    steps = [float(s) for s in schedule]
    if not steps or steps[-1] != 0.0 or any(b >= a for a, b in zip(steps, steps[1:], strict=False)):
        raise GaitRequestError(
            f"slope schedule must decrease strictly to 0 rad, got {tuple(schedule)}"
        )
    g = guess if guess is not None else passive_seed(base, base.slope + steps[0])
    iters, wall = 0, 0.0
    under = settings.with_(actuation="under")
    prob, z, rep = None, None, None
    for s in steps:
        st = under.with_(params=base.with_(slope=base.slope + s))
        guess_s = inside_step_time(on_slope(hip_only(g), st.params.slope), st.bounds)
        prob, z, rep = solve_one_shot(st, guess_s, max_iterations=max_iterations, method=method)
        if s != steps[-1]:
            iters += rep.iterations
            wall += rep.wall_time
        if rep.status == "converged":
            g = prob.to_gait(z)
    assert prob is not None and z is not None and rep is not None
    what = f"the slope continuation {tuple(steps)} rad"
    return prob, z, _continuation_report(rep, iters, wall, what)


#: Bounds of the shipped hip-only optimum with the foot kept at or above the ground at every
#: node (:func:`underactuated_optimum_strict`, gait ``optimal-under-strict``): the paper's step
#: floor 0.37 m, ``T <= 1.5`` s, ``|ubar_hip| <= 50`` N m (the paper's ``u_2(0)`` is
#: 38.44 N m) and a heel strike at ``dH/dt <= -0.1`` m/s. Why these (measured, N = 40,
#: trust-constr, passive seed; /work/notes/B-under): with ``|u| <= 100`` N m every hip-only
#: optimum found is bang-bang at the limit and fails validation (eta changes 20-180 % from N
#: to 2N, replay 0.2-1.2 away); 30-50 N m makes it mesh-converged (1-2 %). With the default
#: impact-rate floor (0.01 m/s) the optimum strikes the ground grazing, at exactly
#: -0.01 m/s, so a millimetre of replay error shifts or misses the heel strike (open-loop
#: |Phi(T)| = 189 at N = 40, 1288 at N = 80, whose replay falls); 0.1 m/s makes the strike
#: transversal and lets ``T`` grow to 1.5 s (lower impact loss) with the replay 0.0085 away.
UNDER_BOUNDS: GaitBounds = GaitBounds(
    min_step_length=0.37, max_step_time=1.5, torque_limit=50.0, min_impact_rate=0.1
)

#: Bounds of the shipped hip-only optimum (:func:`underactuated_optimum`, gait
#: ``optimal-under``): the defaults with the paper's step floor 0.37 m and the swing foot
#: allowed 1 cm below the ground at a node (``scuff_depth``). Measured (endpoint-power cost,
#: our SQP with the trust-constr finish, from the controlled-symmetries seed): eta 0.0278 /
#: 0.0200 / 0.0184 / 0.0175 at N = 20 / 40 / 60 / 120, so N = 60 is the first grid within
#: the 5 % mesh tolerance; at N = 60 the replayed torques cost 0.0183 and the replay ends
#: 0.009 from the end state. (The interval-work cost put it on its impact-loss bound, 0.0142
#: at N = 40, by hiding the braking power near the heel strike: replayed 0.0194.)
UNDER_SCUFF_BOUNDS: GaitBounds = GaitBounds(min_step_length=0.37, scuff_depth=0.01)


def underactuated_optimum(
    intervals: int = 60,
    params: CompassParameters | None = None,
    bounds: GaitBounds = UNDER_SCUFF_BOUNDS,
    method: str = "auto",
    tolerances: ValidationTolerances | None = None,
) -> OptimalGait:
    """The hip-only optimal gait as shipped (``compass_dmoc/data/optimal_under.npz``).

    :func:`optimize_gait` on the hip-only problem (``intervals`` N, ``bounds``: by default
    :data:`UNDER_SCUFF_BOUNDS`) from the controlled-symmetries gait, validated. Never raises
    for a failing solve (``valid = False``).
    """
    settings = GaitSettings(actuation="under", intervals=intervals, bounds=bounds,
                            params=params or CompassParameters())  # fmt: skip
    return optimize_gait(settings, tolerances=tolerances, method=method)


def underactuated_optimum_strict(
    intervals: int = 60,
    params: CompassParameters | None = None,
    bounds: GaitBounds = UNDER_BOUNDS,
    seed_slope: float = PASSIVE_SEED_SLOPE,
    method: str = "trust-constr",
    tolerances: ValidationTolerances | None = None,
) -> OptimalGait:
    """The hip-only optimum with ``H >= 0`` at every node, as shipped
    (``compass_dmoc/data/optimal_under_strict.npz``).

    The hip-only one-shot problem (``intervals`` N, ``bounds``) solved from the passive
    walker of the slope ``seed_slope`` placed on the target ground (:func:`passive_seed`),
    then validated like :func:`optimize_gait`: the 2N problem from the same seed (else from
    the N optimum) for the mesh check, and the replay of :func:`validate_gait`. ``method``
    is :func:`solve_nlp`'s (the shipped gait was made with "trust-constr"). Never raises for
    a failing solve (``valid = False``).
    """
    settings = GaitSettings(actuation="under", intervals=intervals, bounds=bounds,
                            params=params or CompassParameters())  # fmt: skip
    settings.check()
    seed = inside_step_time(passive_seed(settings.params, settings.params.slope + seed_slope),
                            bounds)  # fmt: skip
    label = f"passive (slope {seed_slope:g} rad)"
    problem, z, report = solve_one_shot(settings, seed, label, method=method)
    validation = None
    if report.status == "converged":
        gait = problem.to_gait(z)
        eta_f = mesh_check_eta(settings, gait, seed, method)
        validation = validate_gait(gait, eta_f, problem.objective(z), tolerances)
    return _optimal_gait(problem, z, report, "one-shot", label, validation)


def mesh_check_eta(
    settings: GaitSettings, optimum: Gait, guess: Gait | None = None, method: str = "auto"
) -> float | None:
    """eta of the same gait re-optimized on 2N intervals (validation item 3), or None.

    Warm-started from the N-interval optimum (its local minimum, continued to the finer
    grid), else from ``guess``: a fresh start may land in another local minimum, whose eta
    says nothing about the discretization error of this one.
    """
    fine = settings.with_(intervals=2 * settings.intervals)
    starts = [inside_step_time(optimum, settings.bounds)]
    if guess is not None:
        starts.append(guess)
    for start in starts:
        pf, zf, rf = solve_one_shot(fine, start, "mesh check", method=method)
        if rf.status == "converged":
            return float(pf.objective(zf))
    return None


def optimize_gait(
    settings: GaitSettings,
    guess: Gait | None = None,
    label: str = "controlled-symmetries",
    formulation: str = "one-shot",
    validate: bool = True,
    tolerances: ValidationTolerances | None = None,
    method: str = "auto",
) -> OptimalGait:
    """Optimize one periodic gait from one initial guess, then validate it.

    ``formulation``: "one-shot" (default) or "nested" (:func:`solve_nested`); ``method``: the
    one-shot solver (:func:`solve_nlp`: our SQP, or "trust-constr"). A hip-only request takes
    a full-actuation guess's hip torque (least squares, see
    :meth:`PeriodicGaitProblem.initial_guess`). Validation re-solves the one-shot problem at 2N
    intervals (:func:`mesh_check_eta`) and replays the torques. Never raises for a failing
    solve: the result has ``valid = False``.
    """
    settings.check()
    if formulation not in FORMULATIONS:
        raise GaitRequestError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    if formulation == "one-shot":
        problem, z, report = solve_one_shot(settings, guess, label, method=method)
    else:
        problem, z, report = solve_nested(settings, guess)
    validation = None
    if validate and report.status == "converged":
        gait = problem.to_gait(z)
        g0 = guess if guess is not None else controlled_symmetries_guess(settings.params)
        eta_f = mesh_check_eta(settings, gait, g0, method)
        validation = validate_gait(gait, eta_f, problem.objective(z), tolerances)
    return _optimal_gait(problem, z, report, formulation, label, validation)


# ============================================================================================
# The nested (two-layer) formulation of the paper
# ============================================================================================
#: Outer-layer parameters, in order: q(0) (2), q(T) (2), dq(0) (2), dq(T) (2), T (1).
PARAMETER_NAMES: tuple[str, ...] = (
    "theta_s(0)", "theta_ns(0)", "theta_s(T)", "theta_ns(T)",
    "dtheta_s(0)", "dtheta_ns(0)", "dtheta_s(T)", "dtheta_ns(T)", "T",
)  # fmt: skip


def _parameter_columns(core: PeriodicGaitProblem) -> Array:
    c2 = np.arange(2)
    return np.concatenate(
        [core.qcol(0, c2), core.qcol(core.N, c2), core.col("v0", c2), core.col("vT", c2),
         core.col("T", np.arange(1))]
    )  # fmt: skip


class InnerGaitProblem:
    r"""The inner layer: DMOC with the cost-of-transport objective between fixed boundary
    states and ``T`` (the paper's inner layer).

    The variables and rows of :class:`PeriodicGaitProblem` restricted to the interior path
    ``q_1..q_{N-1}``, the inputs and the work slacks; rows: Legendre/DEL, gauge, work split;
    foot clearance and torque limits as before. The boundary data ``p = (q(0), q(T), dq(0),
    dq(T), T)`` (:data:`PARAMETER_NAMES`) are parameters, set by :meth:`set_parameters`.

    Envelope theorem: at an inner optimum with multipliers ``lam`` (``L = f + lam^T c``),
    ``dJ*/dp = df/dp + (dc/dp)^T lam`` (:meth:`envelope_gradient`): the bounds and linear
    inequalities do not involve ``p``.
    """

    def __init__(self, core: PeriodicGaitProblem, z: ArrayLike) -> None:
        self.core = core
        self.z = np.asarray(z, dtype=float).copy()
        self.pcols = _parameter_columns(core)
        outer_only = np.concatenate([core.col("sd", np.arange(1)), core.col("sr", np.arange(1))])
        mask = np.ones(core.n_variables, dtype=bool)
        mask[self.pcols] = False
        mask[outer_only] = False
        self.fcols = np.flatnonzero(mask)
        rs = core.row_slices
        # every row but the outer layer's (guard, reset, step length, impact rate)
        inner_rows = ("dynamics", "gauge", "work", "clearance", "legendre")
        self.rows = np.concatenate([np.arange(core.n_equalities)[rs[k]] for k in inner_rows])
        self.n_variables = int(self.fcols.size)
        self.n_equalities = int(self.rows.size)
        lin = core.linear_inequalities()
        self._lin = None
        if lin is not None:
            cmat = sp.csc_matrix(lin[0])
            if abs(cmat[:, self.pcols]).sum() > 0:  # pragma: no cover - structure guard
                raise RuntimeError("linear inequalities must not involve the boundary data")
            self._lin = (sp.csc_matrix(cmat[:, self.fcols]), lin[1], lin[2])

    def set_parameters(self, p: ArrayLike) -> None:
        self.z[self.pcols] = np.asarray(p, dtype=float)

    @property
    def parameters(self) -> Array:
        return self.z[self.pcols].copy()

    def full(self, x: ArrayLike) -> Array:
        z = self.z.copy()
        z[self.fcols] = np.asarray(x, dtype=float)
        return z

    def objective(self, x: ArrayLike) -> float:
        return self.core.objective(self.full(x))

    def gradient(self, x: ArrayLike) -> Array:
        return self.core.gradient(self.full(x))[self.fcols]

    def constraints(self, x: ArrayLike) -> Array:
        return self.core.constraints(self.full(x))[self.rows]

    def jacobian(self, x: ArrayLike) -> sp.csc_matrix:
        return sp.csc_matrix(self.core.jacobian(self.full(x)).tocsr()[self.rows][:, self.fcols])

    def lagrangian_hessian(
        self, x: ArrayLike, lam: ArrayLike, obj_factor: float = 1.0, convex_objective: bool = False
    ) -> sp.csc_matrix:
        lf = np.zeros(self.core.n_equalities)
        lf[self.rows] = np.asarray(lam, dtype=float)
        h = self.core.lagrangian_hessian(self.full(x), lf, obj_factor, convex_objective)
        return sp.csc_matrix(h.tocsr()[self.fcols][:, self.fcols])

    def bounds(self) -> tuple[Array, Array]:
        lb, ub = self.core.bounds()
        return lb[self.fcols], ub[self.fcols]

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        return self._lin

    def envelope_gradient(self, x: ArrayLike, lam: ArrayLike) -> Array:
        """``dJ*/dp`` (9,) at an inner optimum ``x`` with multipliers ``lam``."""
        z = self.full(x)
        jac = self.core.jacobian(z).tocsr()[self.rows][:, self.pcols]
        return np.asarray(self.core.gradient(z)[self.pcols] + jac.T @ np.asarray(lam))


@dataclass
class InnerSolution:
    """One inner solve: the optimum ``x``, multipliers, ``J*`` and the report."""

    x: Array
    lam: Array
    value: float
    report: SolverReport


class OuterGaitProblem:
    r"""The outer layer: boundary data ``p`` and the slacks ``(s_d, s_r)`` under the guard,
    reset, step-length and impact-rate constraints, minimizing the inner optimum ``J*(p)``.

    Protocol of :func:`compass_dmoc.sqp.solve_sqp` (11 variables, 7 rows). ``objective``
    solves the inner problem (warm-started from the inner optimum at the last accepted
    point); ``gradient`` is the envelope-theorem gradient (:class:`InnerGaitProblem`); the
    Hessian is a damped BFGS model of ``J*`` (started from central differences of the
    envelope gradient) plus the exact Hessians of the outer constraints, with its negative
    eigenvalues clipped (our SQP needs a positive definite model, see
    :class:`ConvexifiedProblem`).
    """

    def __init__(
        self,
        core: PeriodicGaitProblem,
        z0: ArrayLike,
        inner_iterations: int = 3000,
        inner_tolerance: float = 1e-10,
        hessian_init: str = "fd",
    ) -> None:
        if hessian_init not in ("fd", "identity"):
            raise ValueError(f"hessian_init must be 'fd' or 'identity', got {hessian_init!r}")
        self.hessian_init = hessian_init
        self.core = core
        z = np.asarray(z0, dtype=float)
        self.inner = InnerGaitProblem(core, z)
        c2 = np.arange(2)
        self.ecols = np.concatenate(
            [self.inner.pcols, core.col("sd", np.arange(1)), core.col("sr", np.arange(1))]
        )
        rs = core.row_slices
        self.rows = np.concatenate(
            [np.arange(core.n_equalities)[rs[k]]
             for k in ("guard", "reset_q", "reset_dq", "length", "rate")]
        )  # fmt: skip
        del c2
        self.n_variables = int(self.ecols.size)
        self.n_equalities = int(self.rows.size)
        self.inner_iterations = inner_iterations
        self.inner_tolerance = inner_tolerance
        self.inner_solves = 0
        self.inner_fallbacks = 0
        self.inner_failures = 0
        self.inner_time = 0.0
        self._cache: dict[bytes, InnerSolution] = {}
        self._anchor = z[self.inner.fcols].copy()
        self._bfgs: Array | None = None
        self._last: tuple[Array, Array] | None = None
        self._model: tuple[Array, float, Array] | None = None
        self._z = z.copy()

    #: Iteration cap of the inner SQP before the trust-constr fallback. Measured (full, N =
    #: 8, nested from the controlled-symmetries gait, outer cap 40): with 500, 130 of 137
    #: inner SQP solves converged (6-78 iterations, 21 on average), the 2 that hit the cap
    #: spent 78 s of the 121 s run (trust-constr then converged in 0.4-0.7 s) and the outer
    #: SQP converged; with 150 the run took 43 s but the outer line search failed (428 inner
    #: solves, 15 by trust-constr, whose ``J*`` is ~1e-9 less accurate).
    inner_sqp_iterations: int = 500

    # -- inner solves ----------------------------------------------------------------------
    def solve_inner(self, p: ArrayLike, start: ArrayLike | None = None) -> InnerSolution:
        """``J*(p)`` and the inner optimum (cached by ``p``): our SQP (:func:`solve_nlp`,
        ``method="sqp"``) warm-started from ``start`` (default: the inner optimum at the last
        accepted outer point). If the SQP ends neither converged nor infeasible, trust-constr
        from the same start (counted in :attr:`inner_fallbacks`); an SQP end with status
        "infeasible" (violation > 1e-4, see :func:`solve_nlp`) is final: measured on hip-only
        boundary data of the controlled-symmetries gait (N = 8), trust-constr ended
        infeasible too, after 3000 iterations (30-47 s each vs 0.1-0.9 s). Measured on
        fully actuated boundary data (N = 8): SQP 6-8 iterations / 0.02-0.06 s warm,
        trust-constr 58-81 / 0.6-1.0 s, the same ``J*`` (to 2e-9) and envelope gradient (to
        4e-9)."""
        pa = np.asarray(p, dtype=float)
        key = pa.tobytes()
        if key in self._cache:
            return self._cache[key]
        self.inner.set_parameters(pa)
        x0 = self._anchor if start is None else np.asarray(start, dtype=float)
        x, lam, rep = solve_nlp(
            self.inner,
            x0,
            max_iterations=min(self.inner_iterations, self.inner_sqp_iterations),
            tolerance=self.inner_tolerance,
            method="sqp",
        )
        self.inner_time += rep.wall_time
        if rep.status not in ("converged", "infeasible"):
            # the SQP stalled near the feasible set (line search / QP failure, iteration
            # cap): trust-constr from the same warm start
            self.inner_fallbacks += 1
            xt, lt, rt = solve_nlp(
                self.inner,
                x0,
                max_iterations=self.inner_iterations,
                tolerance=self.inner_tolerance,
                method="trust-constr",
            )
            self.inner_time += rt.wall_time
            if rt.status == "converged" or rt.violation < rep.violation:
                x, lam, rep = xt, lt, rt
        self.inner_solves += 1
        if rep.status != "converged":
            self.inner_failures += 1
        value = self.inner.objective(x) if rep.status == "converged" else math.nan
        sol = InnerSolution(x, lam, value, rep)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = sol
        return sol

    def envelope_gradient(self, p: ArrayLike) -> Array:
        """``dJ*/dp`` (9,) from the inner multipliers."""
        sol = self.solve_inner(p)
        self.inner.set_parameters(p)
        return self.inner.envelope_gradient(sol.x, sol.lam)

    # -- protocol --------------------------------------------------------------------------
    def full(self, y: ArrayLike) -> Array:
        z = self._z.copy()
        z[self.ecols] = np.asarray(y, dtype=float)
        return z

    def initial_point(self) -> Array:
        return self._z[self.ecols].copy()

    #: Steps shorter than this (inf-norm of ``p``) use the first-order model of ``J*``.
    model_radius: float = 1e-7

    def objective(self, y: ArrayLike) -> float:
        """``J*(p)``. The inner optimum is known only to the inner solver's tolerance
        (~1e-10): within :attr:`model_radius` of the last accepted point ``p_a`` the value is
        the first-order model ``J*(p_a) + g_a . (p - p_a)``, exact to ``O(|p - p_a|^2)`` below
        that noise, so that the outer line search can accept the last, tiny steps."""
        p = np.asarray(y, dtype=float)[:9]
        if self._model is not None:
            pa, va, ga = self._model
            if float(np.max(np.abs(p - pa))) <= self.model_radius:
                return float(va + ga @ (p - pa))
        return float(self.solve_inner(p).value)

    def gradient(self, y: ArrayLike) -> Array:
        ya = np.asarray(y, dtype=float)
        sol = self.solve_inner(ya[:9])
        if sol.report.status == "converged":
            self._anchor = sol.x.copy()
        g = np.zeros(self.n_variables)
        g[:9] = self.envelope_gradient(ya[:9])
        if (
            self._model is None
            or float(np.max(np.abs(ya[:9] - self._model[0]))) > self.model_radius
        ):
            self._model = (ya[:9].copy(), float(sol.value), g[:9].copy())
        self._update_bfgs(ya[:9], g[:9])
        return g

    def _update_bfgs(self, p: Array, g: Array) -> None:
        if self._bfgs is None:
            self._bfgs = self._fd_hessian(p) if self.hessian_init == "fd" else np.eye(9)
        elif self._last is not None:
            s = p - self._last[0]
            yv = g - self._last[1]
            b = self._bfgs
            bs = b @ s
            sbs = float(s @ bs)
            if sbs > 1e-16:
                sy = float(s @ yv)
                theta = 1.0 if sy >= 0.2 * sbs else 0.8 * sbs / (sbs - sy)  # Powell damping
                r = theta * yv + (1.0 - theta) * bs
                self._bfgs = b - np.outer(bs, bs) / sbs + np.outer(r, r) / float(s @ r)
        self._last = (p.copy(), g.copy())

    def _fd_hessian(self, p: Array, eps: float = 1e-5) -> Array:
        cols = []
        for i in range(9):
            e = np.zeros(9)
            e[i] = eps
            gp = self.envelope_gradient(p + e)
            gm = self.envelope_gradient(p - e)
            cols.append((gp - gm) / (2 * eps))
        h = np.array(cols)
        h = 0.5 * (h + h.T)
        if not np.all(np.isfinite(h)):
            return np.eye(9)
        return h

    def constraints(self, y: ArrayLike) -> Array:
        return self.core.constraints(self.full(y))[self.rows]

    def jacobian(self, y: ArrayLike) -> sp.csc_matrix:
        return sp.csc_matrix(self.core.jacobian(self.full(y)).tocsr()[self.rows][:, self.ecols])

    def lagrangian_hessian(self, y: ArrayLike, lam: ArrayLike) -> sp.csc_matrix:
        lf = np.zeros(self.core.n_equalities)
        lf[self.rows] = np.asarray(lam, dtype=float)
        hc = self.core.lagrangian_hessian(self.full(y), lf, obj_factor=0.0).toarray()
        w = hc[np.ix_(self.ecols, self.ecols)]
        if self._bfgs is not None:
            w[:9, :9] += self._bfgs
        ev, vec = np.linalg.eigh(0.5 * (w + w.T))
        floor = 1e-8 * max(1.0, float(np.max(np.abs(ev))))
        return sp.csc_matrix((vec * np.maximum(ev, floor)) @ vec.T)

    def bounds(self) -> tuple[Array, Array]:
        lb, ub = self.core.bounds()
        return lb[self.ecols], ub[self.ecols]

    def linear_inequalities(self) -> None:
        return None


def outer_kkt_residual(outer: OuterGaitProblem, y: ArrayLike, active_tol: float = 1e-8) -> float:
    r"""``min ||grad J* + J^T lam + z||_inf`` over the equality multipliers ``lam`` and the
    multipliers ``z`` of the active bounds (``z >= 0`` at an upper, ``z <= 0`` at a lower
    bound): the outer KKT residual at ``y``, independent of the SQP's multiplier estimates."""
    from scipy.optimize import lsq_linear

    ya = np.asarray(y, dtype=float)
    g = outer.gradient(ya)
    jac = outer.jacobian(ya).toarray()
    lb, ub = outer.bounds()
    up = np.flatnonzero(ub - ya <= active_tol)
    lo = np.flatnonzero(ya - lb <= active_tol)
    eye = np.eye(ya.size)
    a = np.hstack([jac.T, eye[:, up], eye[:, lo]])
    lo_b = np.concatenate(
        [np.full(jac.shape[0], -np.inf), np.zeros(up.size), np.full(lo.size, -np.inf)]
    )
    up_b = np.concatenate(
        [np.full(jac.shape[0], np.inf), np.full(up.size, np.inf), np.zeros(lo.size)]
    )
    fit = lsq_linear(a, -g, bounds=(lo_b, up_b), method="bvls", tol=1e-14)
    return float(np.max(np.abs(g + a @ fit.x), initial=0.0))


def solve_nested(
    settings: GaitSettings,
    guess: Gait | None = None,
    sqp_options: SQPOptions | None = None,
    hessian_init: str = "fd",
) -> tuple[PeriodicGaitProblem, Array, SolverReport]:
    """The paper's two-layer Simple Hybrid DMOC: outer SQP (:func:`solve_sqp`) over the
    boundary data with the envelope-theorem gradient, inner DMOC solves by our SQP
    (:meth:`OuterGaitProblem.solve_inner`; trust-constr only as its fallback).

    ``hessian_init``: "fd" (central differences of the envelope gradient, 18 inner solves)
    or "identity" for the BFGS model's start.

    Returns ``(core problem, z, report)`` with ``z`` the full one-shot variable vector
    (outer optimum + inner optimum), ``report.inner_solves`` the number of inner solves and
    ``report.iterations`` the outer SQP iterations.
    """
    t0 = time.perf_counter()
    g = guess if guess is not None else controlled_symmetries_guess(settings.params)
    kc = crossing_node(resample_path(g, settings.intervals))
    core = PeriodicGaitProblem(settings, crossing_node=kc)
    outer = OuterGaitProblem(core, core.initial_guess(g), hessian_init=hessian_init)
    opts = sqp_options or SQPOptions(
        max_iterations=100, tol_stationarity=1e-6, tol_violation=1e-10, qp_eps_abs=1e-10
    )
    res = solve_sqp(outer, outer.initial_point(), options=opts)
    y = res.x
    sol = outer.solve_inner(y[:9])
    z = outer.full(y)
    z[outer.inner.fcols] = sol.x
    viol = _total_violation(core, z)
    kkt = outer_kkt_residual(outer, y)
    message = f"outer: {res.message}"
    if res.status != "converged" and viol <= 1e-8 and kkt <= opts.tol_stationarity:
        # the outer line search stalls on the inner solver's noise once the steps are
        # ~1e-12; the KKT conditions, checked independently, hold there
        message += f"; outer KKT residual {kkt:.2e} verified by a multiplier fit"
        res = replace(res, status="converged")
    ok = res.status == "converged" and sol.report.status == "converged" and viol <= 1e-8
    status = "converged" if ok else ("infeasible" if res.status == "infeasible" else res.status)
    if status == "converged" and not ok:  # pragma: no cover
        status = "failed"
    method = "nested: outer solve_sqp + inner sqp"
    if outer.inner_fallbacks:
        method += f" (trust-constr fallback in {outer.inner_fallbacks}/{outer.inner_solves})"
    message += f"; inner solves not converged: {outer.inner_failures}/{outer.inner_solves}"
    report = SolverReport(
        method, status,
        f"{message}; inner: {sol.report.message}", res.iterations,
        time.perf_counter() - t0, viol, min(res.stationarity, kkt), outer.inner_solves,
    )  # fmt: skip
    return core, z, report


# ============================================================================================
# Multi-start
# ============================================================================================
def linear_guess(gait: Gait) -> Gait:
    """Straight line in configuration space between the gait's boundary configurations,
    constant velocity ``(q_N - q_0)/T`` inside, the gait's boundary velocities, zero torque
    (the paper's heuristic when no good guess is at hand)."""
    s = (gait.time / gait.step_time)[:, None]
    q = (1 - s) * gait.q[0] + s * gait.q[-1]
    dq = np.repeat(((gait.q[-1] - gait.q[0]) / gait.step_time)[None, :], gait.time.size, 0)
    dq[0], dq[-1] = gait.dq[0], gait.dq[-1]
    return Gait("linear", gait.time, q, dq, np.zeros_like(gait.u), gait.actuation, gait.params)


def initial_guesses(settings: GaitSettings, count: int, seed: int = 0) -> list[tuple[str, Gait]]:
    """``count`` seeded initial guesses: the controlled-symmetries gait, the straight line
    between its boundary states, then in turn time-scaled (T x U(0.8, 1.6)), amplitude-scaled
    (angles, rates and torques x U(0.7, 1.1)) and perturbed (smooth noise of 0.02 rad on the
    path, 0.1 rad/s on the boundary rates, 3 N m on the torques) copies. Reproducible from
    ``seed`` (NumPy's default generator)."""
    if count < 1:
        raise GaitRequestError(f"the number of starts must be >= 1, got {count}")
    cs = controlled_symmetries_guess(settings.params)
    rng = np.random.default_rng(seed)
    out: list[tuple[str, Gait]] = [("controlled-symmetries", cs)]
    if count > 1:
        out.append(("linear", linear_guess(cs)))
    i = 0
    while len(out) < count:
        kind = ("time-scaled", "amplitude-scaled", "perturbed")[i % 3]
        i += 1
        if kind == "time-scaled":
            f = float(rng.uniform(0.8, 1.6))
            g = Gait(f"{kind} x{f:.3f}", cs.time * f, cs.q, cs.dq / f, cs.u, cs.actuation,
                     cs.params)  # fmt: skip
        elif kind == "amplitude-scaled":
            a = float(rng.uniform(0.7, 1.1))
            g = Gait(f"{kind} x{a:.3f}", cs.time, cs.q * a, cs.dq * a, cs.u * a, cs.actuation,
                     cs.params)  # fmt: skip
        else:
            s = cs.time / cs.step_time
            bump = np.sin(np.pi * s)[:, None]
            q = (
                cs.q
                + 0.02
                * bump
                * rng.standard_normal(2)
                * np.sin(np.pi * rng.integers(1, 4) * s)[:, None]
            )
            dq = cs.dq.copy()
            dq[[0, -1]] += 0.1 * rng.standard_normal((2, 2))
            u = cs.u + 3.0 * rng.standard_normal(cs.u.shape[1]) * bump
            g = Gait(f"{kind} #{i}", cs.time, q, dq, u, cs.actuation, cs.params)
        out.append((g.name, g))
    return out


def _run_start(task: tuple[GaitSettings, str, Gait, str, bool]) -> OptimalGait:
    settings, label, guess, formulation, validate = task
    return optimize_gait(settings, guess, label, formulation, validate)


def same_optimum(a: OptimalGait, b: OptimalGait, tol: float = 1e-5) -> bool:
    """Two optima are one when eta, T and the end state agree to ``tol`` (relative for eta)."""
    return (
        abs(a.eta - b.eta) <= tol * max(abs(a.eta), 1e-12)
        and abs(a.step_time - b.step_time) <= 10 * tol
        and float(np.max(np.abs(a.end_state - b.end_state))) <= 10 * tol
    )


@dataclass(frozen=True)
class MultiStartResult:
    """All starts and the distinct local optima.

    Attributes
    ----------
    optima : distinct converged optima sorted by eta (validated or not; see ``valid``)
    runs : one OptimalGait per start, in start order
    seed, starts : how the guesses were drawn
    """

    optima: tuple[OptimalGait, ...]
    runs: tuple[OptimalGait, ...]
    seed: int
    starts: int

    @property
    def best_valid(self) -> OptimalGait | None:
        """The validated optimum with the lowest eta, or None."""
        return next((o for o in self.optima if o.valid), None)

    def to_dict(self) -> dict[str, Any]:
        best = self.best_valid
        return {
            "seed": self.seed,
            "starts": self.starts,
            "best_valid": None if best is None else best.to_dict(),
            "optima": [o.to_dict() for o in self.optima],
            "runs": [
                {"start": r.start_label, "status": r.solver.status, "eta": r.eta, "valid": r.valid}
                for r in self.runs
            ],
        }


def multi_start(
    settings: GaitSettings,
    starts: int = 4,
    seed: int = 0,
    executor: Executor | None = None,
    formulation: str = "one-shot",
    validate: bool = True,
    progress: Callable[[str], None] | None = None,
) -> MultiStartResult:
    """Optimize from :func:`initial_guesses` through ``executor`` (any
    ``concurrent.futures.Executor``: a process pool by default, or e.g. a Dask client's
    ``get_executor()``), and return the distinct local optima sorted by eta. Results do not
    depend on the executor or on the completion order."""
    settings.check()
    guesses = initial_guesses(settings, starts, seed)
    tasks = [(settings, label, g, formulation, validate) for label, g in guesses]
    own = executor is None
    ex: Executor = (
        executor
        if executor is not None
        else ProcessPoolExecutor(max_workers=max(1, min(len(tasks), os.cpu_count() or 1)))
    )
    try:
        futures = [ex.submit(_run_start, t) for t in tasks]
        runs = []
        for k, fut in enumerate(futures):
            r = fut.result()
            runs.append(r)
            if progress is not None:
                progress(
                    f"start {k + 1}/{len(futures)} ({r.start_label}): {r.solver.status}, "
                    f"eta = {r.eta:.6f}, {'valid' if r.valid else 'not valid'}"
                )
    finally:
        if own:
            ex.shutdown()
    ok = sorted((r for r in runs if r.converged), key=lambda r: (r.eta, r.start_label))
    distinct: list[OptimalGait] = []
    for r in ok:
        if not any(same_optimum(r, d) for d in distinct):
            distinct.append(r)
    return MultiStartResult(tuple(distinct), tuple(runs), int(seed), int(starts))


# ============================================================================================
# Sweep over the step-length floor
# ============================================================================================
@dataclass(frozen=True)
class SweepPoint:
    """Lowest validated eta at one step-length floor.

    Attributes
    ----------
    min_step_length : m, the bound; best : the validated optimum with the lowest eta, or
    None; lowest : the converged optimum with the lowest eta, validated or not;
    eta, step_length [m], step_time [s], speed [m/s], impact_loss_bound (1): of
    ``best`` (NaN without one); optima : number of distinct local optima found
    """

    min_step_length: float
    best: OptimalGait | None
    optima: int
    lowest: OptimalGait | None = None

    def to_dict(self) -> dict[str, Any]:
        b = self.best
        low = self.lowest
        nan = float("nan")
        return {
            "lowest_converged": None
            if low is None
            else {
                "eta": low.eta,
                "step_time_s": low.step_time,
                "speed_mps": low.speed,
                "impact_loss_lower_bound": low.impact_loss_bound,
                "valid": low.valid,
                "reasons": [] if low.validation is None else list(low.validation.reasons),
                "eta_replay": math.nan if low.validation is None else low.validation.eta_replay,
            },
            "min_step_length_m": self.min_step_length,
            "eta": b.eta if b else nan,
            "step_length_m": b.step_length if b else nan,
            "step_time_s": b.step_time if b else nan,
            "speed_mps": b.speed if b else nan,
            "impact_loss_lower_bound": b.impact_loss_bound if b else nan,
            "distinct_optima": self.optima,
            "valid_found": b is not None,
        }


def sweep_step_length(
    settings: GaitSettings,
    lengths: Sequence[float],
    starts: int = 2,
    seed: int = 0,
    executor: Executor | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[SweepPoint]:
    """For each step-length floor, a multi-start search; the lowest validated eta."""
    out = []
    for d in lengths:
        bnd = replace(settings.bounds, min_step_length=float(d),
                      max_step_length=max(settings.bounds.max_step_length, float(d)))  # fmt: skip
        res = multi_start(settings.with_(bounds=bnd), starts, seed, executor)
        low = res.optima[0] if res.optima else None
        out.append(SweepPoint(float(d), res.best_valid, len(res.optima), low))
        if progress is not None:
            b = res.best_valid
            why = ""
            if b is None and low is not None and low.validation is not None:
                why = f" (lowest eta {low.eta:.6f}: " + "; ".join(low.validation.reasons) + ")"
            progress(
                f"d_min = {d:.3f} m: "
                + (f"eta = {b.eta:.6f}, T = {b.step_time:.3f} s" if b else "no validated gait")
                + why
            )
    return out


def plot_eta_sweep(ax: Any, sweeps: dict[str, Sequence[SweepPoint]]) -> Any:
    """eta against the step-length floor, per actuation: the lowest converged optimum's
    discrete eta (filled marker: validated, open: not), the continuous-time eta of its
    replayed torques (dotted), and its impact-loss lower bound (dashed); T / speed annotated."""
    for label, pts in sweeps.items():
        found = [(p.min_step_length, p.lowest or p.best) for p in pts]
        d = [x for x, o in found if o is not None]
        opt = [o for _, o in found if o is not None]
        eta = [o.eta for o in opt]
        (line,) = ax.plot(d, eta, "-", label=f"{label}: discrete eta (DMOC optimum)")
        c = line.get_color()
        for x, o in zip(d, opt, strict=True):
            ax.plot([x], [o.eta], "o", color=c, mfc=c if o.valid else "none")
            ax.annotate(f"T={o.step_time:.2f}s\nv={o.speed:.2f}m/s", (x, o.eta), fontsize=6,
                        textcoords="offset points", xytext=(2, 4))  # fmt: skip
        rep = [math.nan if o.validation is None else o.validation.eta_replay for o in opt]
        ax.plot(d, rep, "s:", color=c, ms=3, label=f"{label}: eta of the replayed torques")
        lb = [o.impact_loss_bound for o in opt]
        ax.plot(d, lb, "--", color=c, label=f"{label}: impact-loss bound")
    ax.set_xlabel("step-length bound d_min [m]")
    ax.set_ylabel("specific cost of transport eta [1]")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return ax

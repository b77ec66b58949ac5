r"""The one-shot periodic-gait NLP (paper, IV-V): :class:`PeriodicGaitProblem`.

A period-one gait is one step ``[0, T]`` whose pre-impact state ``x^- = (q_N, dq(T))`` is on
the guard and whose start is its reset, ``(q_0, dq(0)) = R(x^-)``. Here it is one nonlinear
program: the discrete path, inputs, boundary velocities, ``T`` and all constraints (the
paper's two layers restrict the same variables, residuals and exact derivatives:
:mod:`compass_dmoc.design.nested`). The solve, the mesh check and the validation of a
gait are in :mod:`compass_dmoc.design.optimize`; the time-step and impact-map derivatives
the rows need, and the helpers that map a gait onto the layout (:func:`nodal_from_averages`,
:func:`crossing_node`, :func:`resample_path`), are here.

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
``eta = sum_i (e_i^+ + e_i^-) / (W d(q_N))`` (:mod:`compass_dmoc.analysis.cost_of_transport`), the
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
   (:mod:`compass_dmoc.discrete.mechanics`; ``h`` is a variable here, its derivatives are
   :func:`slot_time_step_derivatives`);
2. gauge ``sum_k (-1)^k u_k = 0`` (one row per input): the nodal inputs enter only
   through the interval averages, this removes the one null direction (see
   :mod:`compass_dmoc.ocp.dmoc`);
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
   :func:`compass_dmoc.hybrid.impact.closed_form_impact_map`, equal to Pinocchio's impulse
   balance);
7. step length ``d(q_N) - s_d = 0`` with ``d_min <= s_d <= d_max``: the swing foot strikes
   ahead, at least ``d_min`` from the stance foot;
8. impact rate ``dH/dq(q_N) dq(T) - s_r = 0`` with ``s_r <= -r_min``: the foot comes down;
9. with a scuff allowance, clearance ``H(q_k) - s_k = 0`` (instead of the half-planes of 5);
10. with the endpoint-power quadrature, interior Legendre rows ``M(q_k) dq_k + D1 L_d(q_k,
    q_{k+1}) + u_k^- = 0`` (``k = 1..N-1``; the forced DEL rows make ``dq_k`` also the
    velocity of ``p_k^-``).

Bounds that exclude degenerate optima (:class:`~compass_dmoc.ocp.settings.GaitBounds`)
---------------------------------------------------------------------------------------
Without a step-length floor the cost of transport is minimized by ever shorter, faster
steps (:doc:`/paper`; the paper's ``||u||^2`` runs collapsed to a zero step in zero time);
``d_min`` (default 0.35 m, the paper's fully actuated optimum) and ``T_min`` (0.3 s)
exclude that explicitly. ``T_max`` (1 s: slower steps are cheaper still, but their
open-loop replay diverges), ``|ubar_k,i| <= torque_limit`` (100 N m, on
the interval averages that are actually applied), ``|theta| <= 1.2 rad`` and
``|dq| <= 15 rad/s`` at the boundaries keep the search in a physical region.

Solver: our :func:`compass_dmoc.sqp.solve_sqp` with the options
:data:`~compass_dmoc.design.nlp.GAIT_SQP_OPTIONS` on scaled variables
(:func:`~compass_dmoc.design.nlp.solve_nlp`, :func:`~compass_dmoc.design.nlp.variable_scales`);
SciPy's ``trust-constr`` on the same exact derivatives stays available as
``solve_nlp(..., method="trust-constr")`` for comparison (fully actuated, N = 24, same run:
91 vs 482 iterations, 5.0 vs 22 s on a loaded machine, eta equal to 3e-8 relative).

Every returned gait is validated (:func:`~compass_dmoc.analysis.validation.validate_gait`): no
guard crossing before the last node, replay of its torques in the continuous hybrid
simulation (end state, step time, and the continuous-time eta of the replayed torques
against the discrete one), and ``eta`` at ``N`` and ``2N`` intervals.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.sparse.linalg import spsolve

from .. import discrete as dm
from ..conventions import LEG_SWAP, Actuation, input_map, input_names
from ..gait_file import Gait, robot_record
from ..hybrid import ground_distance
from ..model import AnalyticCompassModel
from ..parameters import CompassParameters
from ..sparsity import SparsityPattern
from .costs import endpoint_power_work
from .settings import GaitRequestError, GaitSettings

Array = NDArray[Any]


# ============================================================================================
# Derivatives of the discrete Lagrangian's slot derivatives with respect to the time step
# ============================================================================================
def slot_time_step_derivatives(
    model: Any, q0: ArrayLike, q1: ArrayLike, h: float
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
    model : AnalyticCompassModel or PinocchioCompassModel (``mass_matrix_derivatives``,
        ``gravity_jacobian``)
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
    r"""The one-shot periodic-gait NLP (module docstring) in :func:`solve_sqp`'s
    protocol.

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
        # the robot's model when the settings carry one (a loaded URDF), else the analytic
        # general compass of the parameters
        self.model: Any = (
            settings.model if settings.model is not None else AnalyticCompassModel(self.params)
        )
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
        # with work per actuator every (interval, end, input) has its own split
        self.per_actuator = bool(settings.work_per_actuator)
        n_w = (2 * n * (nu if self.per_actuator else 1)) if self.endpoint_power else n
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
        ``e^+ = e^- + const`` is an exactly flat direction."""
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
            e = endpoint_power_work(
                vel, ua, self.actuation, float(step_time), self.per_actuator
            ).ravel()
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
        lin = self.torque_limits()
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
            halves = endpoint_power_work(
                self._velocities(v), u, self.actuation, v["T"], self.per_actuator
            )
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
        if self.endpoint_power and self.per_actuator:
            # (h/2) (B^T dq_{k+s})_i ubar_k,i - e^+ + e^-, row (2k + s) n_u + i
            sides, ia = np.arange(2), np.arange(nu)
            slot = (2 * j[:, None, None] + sides[None, :, None]) * nu + ia[None, None, :]
            rw3 = self.row("work", slot)  # (n, 2, nu)
            nodes = j[:, None] + sides[None, :]
            btv = self._velocities(v)[nodes] @ b  # (n, 2, nu)
            tr.add(rw3, tcol, (0.5 / n) * btv * ubar[:, None, :])
            tr.add(
                rw3[..., None],
                self.vcol(nodes[:, :, None, None], c2[None, None, None, :]),
                0.5 * h * b.T[None, None, :, :] * ubar[:, None, :, None],
            )
            for src in (j, j + 1):
                tr.add(rw3, self.ucol(src[:, None, None], ia[None, None, :]), 0.25 * h * btv)
            tr.add(rw3, self.col("ep", slot), -1.0)
            tr.add(rw3, self.col("em", slot), 1.0)
        elif self.endpoint_power:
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
        if self.endpoint_power:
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
        self, z: Array, lam: Array, obj_factor: float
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
        if self.endpoint_power and self.per_actuator:
            # -- per input: mu_ksi (T/2N) (B^T dq_{k+s})_i (u_k,i + u_k+1,i)/2, trilinear
            mu3 = mw.reshape(n, 2, nu)
            ia = np.arange(nu)
            nodes = j[:, None] + np.arange(2)[None, :]
            btv = self._velocities(v)[nodes] @ b  # (n, 2, nu)
            ubar = 0.5 * (v["u"][:-1] + v["u"][1:])
            vc4 = self.vcol(nodes[:, :, None, None], c2[None, None, None, :])  # (n, 2, 1, 2)
            tr.add(tcol, vc4, (0.5 / n) * mu3[..., None] * b.T[None, None] * ubar[:, None, :, None],
                   sym=True)  # fmt: skip
            for src in (j, j + 1):
                tr.add(tcol, self.ucol(src[:, None, None], ia[None, None, :]),
                       (0.25 / n) * mu3 * btv, sym=True)  # fmt: skip
                tr.add(
                    vc4,
                    self.ucol(src[:, None, None, None], ia[None, None, :, None]),
                    0.25 * h * mu3[..., None] * b.T[None, None, :, :],
                    sym=True,
                )
        elif self.endpoint_power:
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
        if self.endpoint_power:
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
        cross = -obj_factor / (w * d * d)
        tr.add(wcols[:, None], qnc[None, :], cross * gd[None, :], sym=True)
        hqq = obj_factor * s / w * (2.0 * np.outer(gd, gd) / d**3 - np.diag(self._d2d(qn)) / d**2)
        tr.add(qnc[:, None], qnc[None, :], hqq)
        # -- the whole diagonal (the SQP adds delta I)
        diag_all = np.arange(self.n_variables)
        tr.add(diag_all, diag_all, 0.0)
        return tr.arrays()

    def _d2h_rate_diag(self, q: Array) -> Array:
        """Diagonal of ``d^3H/dq^3`` contracted with ``dq``: ``l (sin(th_s+g), -sin(th_ns+g))``."""
        g, l = self.params.slope, self.params.leg_length
        return l * np.stack([np.sin(q[..., 0] + g), -np.sin(q[..., 1] + g)], axis=-1)

    def lagrangian_hessian(
        self,
        z: ArrayLike,
        lam: ArrayLike,
        obj_factor: float = 1.0,
    ) -> sp.csc_matrix:
        """``d^2/dz^2 [obj_factor f + lam^T c]`` (full symmetric CSC, fixed pattern)."""
        la = np.asarray(lam, dtype=float)
        if la.shape != (self.n_equalities,):
            raise ValueError(f"lam must have shape ({self.n_equalities},), got {la.shape}")
        vals = self._hessian_triplets(np.asarray(z, dtype=float), la, obj_factor)[2]
        return self._hess_pattern.matrix(vals)

    def bounds(self) -> tuple[Array, Array]:
        """Variable bounds (:mod:`compass_dmoc.ocp.periodic_gait`, :class:`GaitBounds`)."""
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

    def torque_limits(self) -> Array:
        """Bound on ``|ubar_k,i|`` per input, (n_u,) N m (inf where none): ``torque_limit``,
        and ``ankle_torque_limit`` on the ankle if tighter (:class:`GaitBounds`)."""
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
        lims = self.torque_limits()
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
        (:func:`compass_dmoc.discrete.mechanics.nodal_velocities`), ``dq(T)``."""
        v = self.unpack(z)
        if self.endpoint_power:
            return self._velocities(v).copy()
        dq = dm.nodal_velocities(self.model, v["q"], v["u"], v["T"] / self.N, self.B)
        dq[0], dq[-1] = v["v0"], v["vT"]
        return dq

    def prolong_multipliers(
        self, coarse: PeriodicGaitProblem, lam: ArrayLike, z: ArrayLike
    ) -> Array:
        r"""This problem's equality multipliers at ``z`` from the multipliers ``lam`` of
        ``coarse``, the same NLP on ``N_c = N / r`` intervals (``r >= 1`` an integer): the dual
        start of a solve on this grid from the coarse optimum prolonged to it
        (:meth:`initial_guess`), :func:`~compass_dmoc.design.optimize.mesh_check_eta`.

        In ``L = f + lam^T c`` every row keeps the units of its residual, so the multiplier
        of a row that approximates a density on ``[0, T]`` keeps its value at the row's time:

        - DEL and boundary-momentum rows (``h`` times the Euler-Lagrange residual, N m s):
          the nodal costates ``lam_k ~ lambda(t_k)``, by a cubic spline through the coarse
          nodes. The Lagrangian's ``q`` rows hold ``M (lam_{k+1} - 2 lam_k + lam_{k-1}) / h``;
          a linear interpolant's second differences vanish at the new nodes and double at the
          old ones, an O(1) relative error there, a spline's are ``h^2 lambda''``.
        - work (split) rows (J, multipliers in ``[-1, 1] / (W d)``, from ``d eta / d e^{+-}``):
          interpolated between the start and end sides of the coarse interval that contains
          the row's node; interval works (``interval-work`` quadrature): that interval's.
        - gauge, guard, reset, step-length and impact-rate rows: one each, unchanged.
        - scuff rows ``H(q_k) - s_k`` (m): a contact force is an impulse at its node, so
          node ``k`` of the coarse grid gives its multiplier to node ``r k`` and the new
          nodes get none (the total impulse is kept).
        - interior Legendre rows ``M(q_k) dq_k - p_k^+`` (N m s): their multipliers are
          ``O(h)`` (``M^T nu_k = -(h/2) B sum_s mu ubar``), so they are not interpolated but
          solved from the ``dq_k`` columns of ``grad L = 0``, which hold only these rows and
          the work rows: exact at ``z`` for the work multipliers above.

        With ``r = 1`` and a coarse KKT point this returns ``lam`` (to the solver's
        tolerance). ``lam`` : (coarse.n_equalities,), ``z`` : (n_variables,); returns
        (n_equalities,).
        """
        ratio, rest = divmod(self.N, coarse.N)
        layout = ("actuation", "endpoint_power", "per_actuator", "scuff")
        if rest or ratio < 1 or any(getattr(self, a) != getattr(coarse, a) for a in layout):
            raise ValueError(
                f"the coarse problem must be this NLP on N / r intervals, r >= 1 an integer "
                f"(same {', '.join(layout)}); got N = {coarse.N} for N = {self.N}"
            )
        lc = np.asarray(lam, dtype=float)
        if lc.shape != (coarse.n_equalities,):
            raise ValueError(f"lam must have shape ({coarse.n_equalities},), got {lc.shape}")
        rc, rf = coarse.row_slices, self.row_slices
        out = np.zeros(self.n_equalities)
        nodes_c = np.arange(coarse.N + 1) / coarse.N
        nodes_f = np.arange(self.N + 1) / self.N
        costates = lc[rc["dynamics"]].reshape(coarse.N + 1, 2)
        out[rf["dynamics"]] = CubicSpline(nodes_c, costates, axis=0)(nodes_f).ravel()
        for name in ("gauge", "guard", "reset_q", "reset_dq", "length", "rate"):
            out[rf[name]] = lc[rc[name]]
        j = np.arange(self.N)
        k = j // ratio
        work = lc[rc["work"]]
        if self.endpoint_power:
            mu = work.reshape(coarse.N, 2, -1)
            sides = [(1.0 - tau) * mu[k, 0] + tau * mu[k, 1]
                     for tau in (((j + s) / ratio - k)[:, None] for s in (0, 1))]  # fmt: skip
            out[rf["work"]] = np.stack(sides, axis=1).ravel()
        else:
            out[rf["work"]] = work[k]
        if self.scuff:
            impulses = np.zeros(self.N + 1)
            impulses[ratio : self.N : ratio] = lc[rc["clearance"]]
            out[rf["clearance"]] = impulses[1:-1]
        if self.endpoint_power:
            za = np.asarray(z, dtype=float)
            jac = self.jacobian(za)
            vcols = np.arange(self.n_variables)[self.slices["vn"]]
            jv = sp.csc_matrix(jac[:, vcols])
            legendre = np.arange(self.n_equalities)[rf["legendre"]]
            others = jv.T @ out + self.gradient(za)[vcols]
            out[legendre] = spsolve(sp.csc_matrix(jv[legendre, :].T), -others)
        return out

    def to_gait(
        self, z: ArrayLike, name: str = "optimal", meta: dict[str, Any] | None = None
    ) -> Gait:
        """The step as a :class:`~compass_dmoc.gait_file.Gait` (nodal inputs gauge-fixed); its
        ``meta`` says which cost it minimizes (``cost_quadrature``, ``work_per_actuator``)."""
        v = self.unpack(z)
        t = np.linspace(0.0, v["T"], self.N + 1)
        cost = {
            "cost_quadrature": self.settings.cost_quadrature,
            "work_per_actuator": self.per_actuator,
        }
        return Gait(
            name,
            t,
            v["q"].copy(),
            self.nodal_velocities(z),
            v["u"].copy(),
            self.actuation.value,
            self.params,
            {**cost, **(meta or {})},
            robot_record(self.model),
        )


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

r"""The one-shot periodic-gait NLP (paper, IV-V): :class:`PeriodicGaitProblem`.

A period-one gait is one step ``[0, T]`` whose pre-impact state ``x^- = (q_N, dq(T))`` is on
the guard and whose start is its reset, ``(q_0, dq(0)) = R(x^-)``. Here it is one nonlinear
program: the discrete path, inputs, boundary velocities, ``T`` and all constraints (the
paper's two layers restrict the same variables, residuals and exact derivatives:
:mod:`compass_dmoc.design.nested`). The solve, the mesh check and the validation of a
gait are in :mod:`compass_dmoc.design.optimize`; the time-step and impact-map derivatives
the rows need are in :mod:`compass_dmoc.discrete.slot_terms` and
:mod:`compass_dmoc.hybrid.impact`; the helpers that map a gait onto the layout
(:func:`crossing_node`, :func:`resample_path`) are here.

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
   :func:`~compass_dmoc.discrete.slot_terms.slot_time_step_derivatives`);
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

Solver: our :func:`compass_dmoc.solvers.solve_sqp` with the options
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

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.sparse.linalg import spsolve

from .. import discrete as dm
from ..conventions import LEG_SWAP, input_names
from ..discrete import nodal_from_averages
from ..gait_file import Gait, robot_record
from ..hybrid import (
    ground_distance,
    ground_distance_gradient,
    impact_velocity_matrix_derivatives,
    swing_foot_height,
    swing_foot_height_gradient,
)
from ..sparsity import SparsityPattern
from .costs import endpoint_power_work
from .layout import GaitLayout, Triplets
from .residuals import (
    boundary_hessian,
    boundary_jacobian,
    clearance_hessian,
    clearance_jacobian,
    dynamics_hessian,
    dynamics_jacobian,
    gauge_jacobian,
    legendre_hessian,
    legendre_jacobian,
    objective_hessian,
    work_hessian,
    work_jacobian,
)
from .settings import GaitSettings

Array = NDArray[Any]


class PeriodicGaitProblem(GaitLayout):
    r"""The one-shot periodic-gait NLP (module docstring) in :func:`solve_sqp`'s
    protocol. The blocks of ``z`` and ``c`` and their index maps are :class:`GaitLayout`'s;
    the rows' derivatives are the groups of :mod:`compass_dmoc.ocp.residuals`.

    Parameters
    ----------
    settings : GaitSettings
    crossing_node : the node ``k_c`` after which the swing leg passes the stance leg (row 5)
    """

    def __init__(self, settings: GaitSettings, crossing_node: int | None = None) -> None:
        super().__init__(settings, crossing_node)
        z = self.default_point()
        jr, jc, _ = self._jacobian_triplets(z)
        self._jac_rows, self._jac_cols = jr, jc
        self._jac_pattern = SparsityPattern(jr, jc, (self.n_equalities, self.n_variables))
        hr, hc, _ = self._hessian_triplets(z, np.zeros(self.n_equalities), 1.0)
        self._hess_rows, self._hess_cols = hr, hc
        self._hess_pattern = SparsityPattern(hr, hc, (self.n_variables, self.n_variables))
        self._ineq = self._linear_rows()

    # -- variables -----------------------------------------------------------------------------
    def default_point(self) -> Array:
        """A generic point (for building patterns): a straight step of mid-range length."""
        n = self.intervals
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
        n, nu = self.intervals, self.n_u
        qa = np.asarray(q, dtype=float).reshape(n + 1, 2)
        ua = np.asarray(u, dtype=float).reshape(n + 1, nu)
        z = np.zeros(self.n_variables)
        z[self.slices["q"]] = qa.ravel()
        z[self.slices["u"]] = ua.ravel()
        z[self.slices["start_velocity"]] = np.asarray(v0, dtype=float).reshape(2)
        z[self.slices["end_velocity"]] = np.asarray(vt, dtype=float).reshape(2)
        z[self.slices["step_time"]] = float(step_time)
        if self.endpoint_power:
            h = float(step_time) / n
            mdl = self.model
            p_plus = -dm.D1_discrete_lagrangian(mdl, qa[1:-1], qa[2:], h) - dm.discrete_forces(
                ua[1:], h, self.B
            )
            vn = np.linalg.solve(mdl.mass_matrix(qa[1:-1]), p_plus[..., None])[..., 0]
            z[self.slices["interior_velocity"]] = vn.ravel()
            vel = self.velocities(self.unpack(z))
            e = endpoint_power_work(
                vel, ua, self.actuation, float(step_time), self.per_actuator
            ).ravel()
        else:
            e = np.einsum("ki,ij,kj->k", np.diff(qa, axis=0), self.B, 0.5 * (ua[:-1] + ua[1:]))
        z[self.slices["work_positive"]] = np.maximum(e, 0.0)
        z[self.slices["work_negative"]] = np.maximum(-e, 0.0)
        p = self.params
        b = self.settings.bounds
        z[self.slices["step_length"]] = np.clip(
            ground_distance(p, qa[-1]), b.min_step_length, b.max_step_length
        )
        rate = float(
            swing_foot_height_gradient(self.params, qa[-1]) @ z[self.slices["end_velocity"]]
        )
        z[self.slices["impact_rate"]] = min(rate, -b.min_impact_rate)
        if self.scuff:
            z[self.slices["clearance"]] = swing_foot_height(self.params, qa[1:-1])
        lb, ub = self.bounds()
        return np.clip(z, lb, ub)

    def initial_guess(self, gait: Gait) -> Array:
        """Resample a gait (any grid, any actuation) onto this problem's grid.

        Positions by cubic Hermite interpolation (nodal positions and velocities), boundary
        velocities and ``T`` from the gait; interval-average inputs sampled at this grid's
        interval midpoints as generalized forces ``B_g ubar_g``, mapped by the
        least-squares ``B^+`` of this actuation (hip only: the best-matching hip torque),
        nodal values rebuilt by :func:`~compass_dmoc.discrete.mechanics.nodal_from_averages`.
        """
        from scipy.interpolate import CubicHermiteSpline

        n = self.intervals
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

    # -- objective -----------------------------------------------------------------------------
    def objective(self, z: ArrayLike) -> float:
        """``eta = sum (e^+ + e^-) / (W d(q_N))`` (dimensionless)."""
        v = self.unpack(z)
        d = float(ground_distance(self.params, v["q"][-1]))
        return float((np.sum(v["work_positive"]) + np.sum(v["work_negative"])) / (self.weight * d))

    def gradient(self, z: ArrayLike) -> Array:
        v = self.unpack(z)
        qn = v["q"][-1]
        d = float(ground_distance(self.params, qn))
        s = float(np.sum(v["work_positive"]) + np.sum(v["work_negative"]))
        g = np.zeros(self.n_variables)
        g[self.slices["work_positive"]] = 1.0 / (self.weight * d)
        g[self.slices["work_negative"]] = 1.0 / (self.weight * d)
        g[self.qcol(self.intervals, np.arange(2))] = (
            -s / (self.weight * d * d) * ground_distance_gradient(self.params, qn)
        )
        return g

    # -- constraints ---------------------------------------------------------------------------
    def constraints(self, z: ArrayLike) -> Array:
        """All residuals in the row order of the module docstring; (n_equalities,)."""
        v = self.unpack(z)
        q, u, n = v["q"], v["u"], self.intervals
        h = v["step_time"] / n
        mdl = self.model
        d1 = dm.D1_discrete_lagrangian(mdl, q[:-1], q[1:], h)
        d2 = dm.D2_discrete_lagrangian(mdl, q[:-1], q[1:], h)
        f = dm.discrete_forces(u, h, self.B)
        r = np.zeros((n + 1, 2))
        r[:-1] += d1 + f
        r[1:] += d2 + f
        r[0] += mdl.mass_matrix(q[0]) @ v["start_velocity"]
        r[-1] -= mdl.mass_matrix(q[-1]) @ v["end_velocity"]
        gauge = ((-1.0) ** np.arange(n + 1)) @ u
        if self.endpoint_power:
            halves = endpoint_power_work(
                self.velocities(v), u, self.actuation, v["step_time"], self.per_actuator
            )
            work = halves.ravel() - v["work_positive"] + v["work_negative"]
            legendre = (
                np.einsum("kij,kj->ki", mdl.mass_matrix(q[1:-1]), v["interior_velocity"])
                + d1[1:]
                + f[1:]
            )
        else:
            ubar = 0.5 * (u[:-1] + u[1:])
            work = (
                np.einsum("ki,ij,kj->k", np.diff(q, axis=0), self.B, ubar)
                - v["work_positive"]
                + v["work_negative"]
            )
            legendre = np.zeros((0, 2))
        p = self.params
        qn, vt = q[-1], v["end_velocity"]
        pm, _, _ = impact_velocity_matrix_derivatives(p, qn)
        return np.concatenate(
            [
                r.ravel(),
                gauge,
                work,
                [float(qn[0] + qn[1] + 2.0 * p.slope)],
                q[0] - LEG_SWAP @ qn,
                v["start_velocity"] - pm @ vt,
                [float(ground_distance(p, qn)) - v["step_length"]],
                [float(swing_foot_height_gradient(self.params, qn) @ vt) - v["impact_rate"]],
                swing_foot_height(self.params, q[1:-1]) - v["clearance"]
                if self.scuff
                else np.zeros(0),
                legendre.ravel(),
            ]
        )

    def _jacobian_triplets(self, z: Array) -> tuple[Array, Array, Array]:
        v = self.unpack(z)
        tr = Triplets()
        slots = dynamics_jacobian(self, v, tr)
        gauge_jacobian(self, v, tr)
        work_jacobian(self, v, tr)
        legendre_jacobian(self, v, slots, tr)
        boundary_jacobian(self, v, tr)
        clearance_jacobian(self, v, tr)
        return tr.arrays()

    def jacobian(self, z: ArrayLike) -> sp.csc_matrix:
        """``dc/dz`` (n_equalities, n_variables), CSC with a fixed pattern."""
        return self._jac_pattern.matrix(self._jacobian_triplets(np.asarray(z, dtype=float))[2])

    def _hessian_triplets(
        self, z: Array, lam: Array, obj_factor: float
    ) -> tuple[Array, Array, Array]:
        v = self.unpack(z)
        tr = Triplets()
        slots = dynamics_hessian(self, v, lam, tr)
        work_hessian(self, v, lam, tr)
        legendre_hessian(self, v, lam, slots, tr)
        boundary_hessian(self, v, lam, tr)
        clearance_hessian(self, v, lam, tr)
        objective_hessian(self, v, obj_factor, tr)
        # the whole diagonal (the SQP adds delta I)
        diag_all = np.arange(self.n_variables)
        tr.add(diag_all, diag_all, 0.0)
        return tr.arrays()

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
        for name in ("start_velocity", "end_velocity"):
            lb[s[name]], ub[s[name]] = -b.max_rate, b.max_rate
        lb[s["step_time"]], ub[s["step_time"]] = b.min_step_time, b.max_step_time
        lb[s["work_positive"]] = 0.0
        lb[s["work_negative"]] = 0.0
        lb[s["step_length"]], ub[s["step_length"]] = b.min_step_length, b.max_step_length
        ub[s["impact_rate"]] = -b.min_impact_rate
        lb[s["clearance"]] = -b.scuff_depth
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
        n, nu = self.intervals, self.n_u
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
            return self.velocities(v).copy()
        dq = dm.nodal_velocities(
            self.model, v["q"], v["u"], v["step_time"] / self.intervals, self.B
        )
        dq[0], dq[-1] = v["start_velocity"], v["end_velocity"]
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
        ratio, rest = divmod(self.intervals, coarse.intervals)
        layout = ("actuation", "endpoint_power", "per_actuator", "scuff")
        if rest or ratio < 1 or any(getattr(self, a) != getattr(coarse, a) for a in layout):
            raise ValueError(
                f"the coarse problem must be this NLP on N / r intervals, r >= 1 an integer "
                f"(same {', '.join(layout)}); got N = {coarse.intervals} for N = {self.intervals}"
            )
        lc = np.asarray(lam, dtype=float)
        if lc.shape != (coarse.n_equalities,):
            raise ValueError(f"lam must have shape ({coarse.n_equalities},), got {lc.shape}")
        rc, rf = coarse.row_slices, self.row_slices
        out = np.zeros(self.n_equalities)
        nodes_c = np.arange(coarse.intervals + 1) / coarse.intervals
        nodes_f = np.arange(self.intervals + 1) / self.intervals
        costates = lc[rc["dynamics"]].reshape(coarse.intervals + 1, 2)
        out[rf["dynamics"]] = CubicSpline(nodes_c, costates, axis=0)(nodes_f).ravel()
        for name in ("gauge", "guard", "reset_q", "reset_dq", "length", "rate"):
            out[rf[name]] = lc[rc[name]]
        j = np.arange(self.intervals)
        k = j // ratio
        work = lc[rc["work"]]
        if self.endpoint_power:
            mu = work.reshape(coarse.intervals, 2, -1)
            sides = [(1.0 - tau) * mu[k, 0] + tau * mu[k, 1]
                     for tau in (((j + s) / ratio - k)[:, None] for s in (0, 1))]  # fmt: skip
            out[rf["work"]] = np.stack(sides, axis=1).ravel()
        else:
            out[rf["work"]] = work[k]
        if self.scuff:
            impulses = np.zeros(self.intervals + 1)
            impulses[ratio : self.intervals : ratio] = lc[rc["clearance"]]
            out[rf["clearance"]] = impulses[1:-1]
        if self.endpoint_power:
            za = np.asarray(z, dtype=float)
            jac = self.jacobian(za)
            vcols = np.arange(self.n_variables)[self.slices["interior_velocity"]]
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
        t = np.linspace(0.0, v["step_time"], self.intervals + 1)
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

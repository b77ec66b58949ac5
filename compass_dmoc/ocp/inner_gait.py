r"""The restrictions of the one-shot periodic-gait NLP that the paper's two-layer method
solves (:mod:`compass_dmoc.design.nested`): :class:`InnerGaitProblem` (DMOC with the cost
of transport between fixed boundary data, the inner layer) and
:class:`BoundaryFeasibilityProblem` (its phase 1: the nearest one-shot feasible point)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .periodic_gait import PeriodicGaitProblem

Array = NDArray[Any]


#: Outer-layer parameters, in order: q(0) (2), q(T) (2), dq(0) (2), dq(T) (2), T (1).
PARAMETER_NAMES: tuple[str, ...] = (
    "theta_s(0)", "theta_ns(0)", "theta_s(T)", "theta_ns(T)",
    "dtheta_s(0)", "dtheta_ns(0)", "dtheta_s(T)", "dtheta_ns(T)", "step_time",
)  # fmt: skip


def parameter_columns(core: PeriodicGaitProblem) -> Array:
    c2 = np.arange(2)
    return np.concatenate(
        [core.qcol(0, c2), core.qcol(core.intervals, c2), core.col("start_velocity", c2),
         core.col("end_velocity", c2), core.col("step_time", np.arange(1))]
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
        self.pcols = parameter_columns(core)
        outer_only = np.concatenate(
            [core.col("step_length", np.arange(1)), core.col("impact_rate", np.arange(1))]
        )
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
        self, x: ArrayLike, lam: ArrayLike, obj_factor: float = 1.0
    ) -> sp.csc_matrix:
        lf = np.zeros(self.core.n_equalities)
        lf[self.rows] = np.asarray(lam, dtype=float)
        h = self.core.lagrangian_hessian(self.full(x), lf, obj_factor)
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

    def active_rows(self, x: ArrayLike, tol: float = 1e-8) -> tuple[Array, sp.csr_matrix]:
        """The inner bounds and linear inequality rows active at ``x`` (within ``tol``):
        ``(columns of fcols at a bound, rows of C restricted to fcols at a bound)``."""
        xa = np.asarray(x, dtype=float)
        lb, ub = self.bounds()
        at_bound = np.flatnonzero((xa - lb <= tol) | (ub - xa <= tol))
        if self._lin is None:
            return at_bound, sp.csr_matrix((0, self.n_variables))
        cmat, lo, up = self._lin
        cx = cmat @ xa
        act = np.flatnonzero((cx - lo <= tol) | (up - cx <= tol))
        return at_bound, sp.csr_matrix(cmat.tocsr()[act])

    def value_hessian(self, x: ArrayLike, lam: ArrayLike, tol: float = 1e-8) -> Array:
        r"""``d^2 J*/dp^2`` (9, 9) at an inner optimum ``x`` with multipliers ``lam``: the
        derivative of :meth:`envelope_gradient` along the optimum, with the inner active set
        (bounds and inequality rows within ``tol``, :meth:`active_rows`) held.

        With ``L = f + lam^T c`` on the full variables, ``F`` the inner variables off their
        bounds and ``A = [c_x; C_act]`` (the active inequality rows do not involve ``p``),
        the inner KKT conditions differentiated in ``p`` give

        .. math::

            \begin{pmatrix} L_{FF} & A_F^T \\ A_F & 0 \end{pmatrix}
            \begin{pmatrix} dx_F/dp \\ d\mu/dp \end{pmatrix}
            = -\begin{pmatrix} L_{Fp} \\ A_p \end{pmatrix}, \qquad
            \frac{d^2 J^*}{dp^2} = L_{pp} + L_{pF} \frac{dx_F}{dp} + c_p^T \frac{d\lambda}{dp},

        exact where the active set does not change (strict complementarity); across a change
        of it ``J*`` stays C^1 and its Hessian jumps.
        """
        xa = np.asarray(x, dtype=float)
        z = self.full(xa)
        lf = np.zeros(self.core.n_equalities)
        lf[self.rows] = np.asarray(lam, dtype=float)
        w = self.core.lagrangian_hessian(z, lf).tocsr()
        jac = self.core.jacobian(z).tocsr()[self.rows]
        at_bound, c_act = self.active_rows(xa, tol)
        free = np.setdiff1d(np.arange(self.n_variables), at_bound)
        fc = self.fcols[free]
        a_f = sp.vstack([jac[:, fc], c_act[:, free]]).tocsc()
        a_p = sp.vstack([jac[:, self.pcols], sp.csr_matrix((c_act.shape[0], self.pcols.size))])
        kkt = sp.bmat([[w[fc][:, fc], a_f.T], [a_f, None]], format="csc")
        rhs = -sp.vstack([w[fc][:, self.pcols], a_p]).toarray()
        sol = np.linalg.lstsq(kkt.toarray(), rhs, rcond=None)[0]
        dx, dmu = sol[: fc.size], sol[fc.size : fc.size + jac.shape[0]]
        h = w[self.pcols][:, self.pcols].toarray() + w[self.pcols][:, fc] @ dx
        h += jac[:, self.pcols].T @ dmu
        return np.asarray(0.5 * (h + h.T))


class BoundaryFeasibilityProblem:
    r"""Phase 1 of the nested method: the point of the one-shot feasible set nearest to a
    seed ``z0`` in its path, boundary data and torques,

    .. math::

        \min_z \tfrac12 \sum_{i \in P} \left(\frac{z_i - z_{0,i}}{s_i}\right)^2
        \quad \text{s.t. every row, bound and inequality of the one-shot NLP,}

    ``P`` the columns of ``q``, ``dq(0)``, ``dq(T)``, ``T`` and ``u``, ``s_i`` = 1 (rad,
    rad/s, s) and the torque limit (N m) for the torques. Its solution is an outer point at
    which the inner problem is feasible (``J*`` is defined, with the solution's path as the
    inner start) and the outer rows hold; it is not an optimum of ``eta``. Needed where the
    seed's boundary data admit no path of the actuation (hip only from the
    controlled-symmetries gait, whose step needs ankle torque). Measured (hip only, N = 24,
    controlled-symmetries seed): our SQP converges in 8 iterations, 0.3 s; projecting the
    boundary data alone (``P`` = ``p``) needed trust-constr (323 iterations, 7 s) and gave
    a path whose inner optimum costs eta 2.6 (0.32 from this one).
    Protocol of :func:`~compass_dmoc.design.nlp.solve_nlp`.
    """

    def __init__(self, core: PeriodicGaitProblem, z0: ArrayLike) -> None:
        self.core = core
        n_q, n_u = 2 * (core.intervals + 1), core.n_u * (core.intervals + 1)
        self.cols = np.concatenate(
            [core.col("q", np.arange(n_q)), core.col("start_velocity", np.arange(2)),
             core.col("end_velocity", np.arange(2)), core.col("step_time", np.arange(1)),
             core.col("u", np.arange(n_u))]
        )  # fmt: skip
        self.scale = np.ones(self.cols.size)
        self.scale[-n_u:] = float(np.max(core.torque_limits(), initial=1.0))
        if not np.isfinite(self.scale[-1]):
            self.scale[-n_u:] = 100.0
        self.z0 = np.asarray(z0, dtype=float)[self.cols].copy()
        self.n_variables = core.n_variables
        self.n_equalities = core.n_equalities
        self.positive_columns = core.positive_columns
        self.flat_columns = core.flat_columns

    def objective(self, z: ArrayLike) -> float:
        r = (np.asarray(z, dtype=float)[self.cols] - self.z0) / self.scale
        return 0.5 * float(r @ r)

    def gradient(self, z: ArrayLike) -> Array:
        g = np.zeros(self.n_variables)
        g[self.cols] = (np.asarray(z, dtype=float)[self.cols] - self.z0) / self.scale**2
        return g

    def constraints(self, z: ArrayLike) -> Array:
        return self.core.constraints(z)

    def jacobian(self, z: ArrayLike) -> sp.csc_matrix:
        return self.core.jacobian(z)

    def lagrangian_hessian(
        self, z: ArrayLike, lam: ArrayLike, obj_factor: float = 1.0
    ) -> sp.csc_matrix:
        diag = np.zeros(self.n_variables)
        diag[self.cols] = obj_factor / self.scale**2
        h = self.core.lagrangian_hessian(z, lam, obj_factor=0.0) + sp.diags(diag)
        return sp.csc_matrix(h)

    def bounds(self) -> tuple[Array, Array]:
        return self.core.bounds()

    def linear_inequalities(self) -> tuple[sp.csc_matrix, Array, Array] | None:
        return self.core.linear_inequalities()

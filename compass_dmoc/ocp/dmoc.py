r"""The DMOC nonlinear program between two given boundary states (paper, section III).

Unknowns ``z = (q_1, ..., q_{N-1}, ubar_0, ..., ubar_{N-1})`` with ``h = T/N``:
interior configurations and the **interval-average inputs** ``ubar_k = (u_k + u_{k+1})/2``
(``q_0 = q(0)`` and ``q_N = q(T)`` are fixed by the boundary states). Equality
constraints, two rows per node:

* node 0:  ``M(q(0)) dq(0) + D1 L_d(q_0, q_1) + u_0^- = 0``   (start Legendre condition)
* node k = 1..N-1:  ``D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) + u_{k-1}^+ + u_k^- = 0``
* node N:  ``-M(q(T)) dq(T) + D2 L_d(q_{N-1}, q_N) + u_{N-1}^+ = 0``   (end condition)

with ``u_k^- = u_k^+ = (h/4) B (u_k + u_{k+1}) = (h/2) B ubar_k``
(:mod:`compass_dmoc.discrete.mechanics`).

Why averages as unknowns (the null direction): constraints and cost see the nodal
inputs only through ``ubar_k``, so ``u_k + c (-1)^k`` changes nothing and the nodal
inputs are not unique. Taking ``ubar`` as the unknowns removes that direction exactly
and changes no optimum. (A gauge row ``sum_k (-1)^k u_k = 0`` on nodal unknowns is
equivalent in exact arithmetic, but leaves the near-null, slowly modulated alternating
directions with curvature ~ ``h / N^2``; measured, ProxQP then needs ~10x longer per QP
and cannot reach 1e-11 at N = 100.) Nodal inputs, needed by the gait file and by the
residual functions, are recovered by :func:`nodal_inputs`: the minimum-norm sequence
with the given averages, which is the one with ``sum_k (-1)^k u_k = 0``.

Objectives (the paper's ``C_d``, midpoint rule over the interval averages):

* ``"effort-squared"``: ``J = sum_k h ||ubar_k||^2``  [N^2 m^2 s] (~ ``int ||u||^2 dt``);
* ``"effort"``: ``J = sum_k h sqrt(||ubar_k||^2 + eps^2)`` [N m s] (~ ``int ||u||_2 dt``),
  smoothed at ``eps`` (default :data:`EFFORT_EPSILON` = 1e-6 N m): it over-estimates the
  un-smoothed integral by at most ``T eps`` (< 1e-6 N m s here) and makes the cost
  twice differentiable; its curvature ``1/eps`` at ``ubar = 0`` is what makes the
  near bang-bang optimum hard, so :func:`solve_dmoc` reaches it by continuation in
  ``eps`` (1e-1, 1e-2, ... , ``eps``), each stage warm-started from the previous one.

Optional torque bounds ``|ubar_k,i| <= limit`` act on the interval averages (the inputs
actually applied between nodes, see :mod:`compass_dmoc.gait_file`): simple bounds.

Derivatives are exact (analytic model, third derivatives of ``M`` in the Hessian) and
assembled vectorized into sparse matrices of a sparsity pattern computed once. The slot
terms of one path (:class:`~compass_dmoc.discrete.slot_terms.SlotTerms`, closed form for
the compass Lagrangian) are computed once per distinct ``q`` and shared by the
constraints, the Jacobian and the Hessian at that iterate.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .. import discrete as dm
from ..conventions import STATE_FIELDS, Actuation, input_map
from ..model import AnalyticCompassModel
from ..parameters import CompassParameters
from ..sparsity import SparsityPattern

Array = NDArray[np.float64]

OBJECTIVES: tuple[str, str] = ("effort-squared", "effort")
#: Smoothing of ``||ubar||`` in the ``"effort"`` objective [N m].
EFFORT_EPSILON = 1e-6


def _state(x: ArrayLike, label: str) -> Array:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (4,):
        raise ValueError(f"{label} must have shape (4,) {STATE_FIELDS}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label} must be finite, got {arr.tolist()}")
    return arr


def nodal_inputs(ubar: ArrayLike) -> Array:
    r"""Nodal inputs with the given interval averages, of minimum norm.

    Every ``u`` (N+1, n_u) with ``(u_k + u_{k+1})/2 = ubar_k`` is ``s + c (-1)^k``
    (``s_0 = 0``, ``s_{k+1} = 2 ubar_k - s_k``); the norm is smallest, and
    ``sum_k (-1)^k u_k = 0``, for ``c = -sum_k (-1)^k s_k / (N+1)``.

    Parameters
    ----------
    ubar : (N, n_u) N m
    """
    w = np.asarray(ubar, dtype=float)
    if w.ndim != 2 or w.shape[0] < 1:
        raise ValueError(f"ubar must have shape (N, n_u) with N >= 1, got {w.shape}")
    n = w.shape[0]
    sign = (-1.0) ** np.arange(n + 1)
    # s_k = 2 sum_{j<k} (-1)^(k-1-j) ubar_j = 2 (-1)^(k-1) sum_{j<k} (-1)^j ubar_j
    alt = np.concatenate([np.zeros((1, w.shape[1])), np.cumsum(sign[:n, None] * w, axis=0)])
    s = -2.0 * sign[:, None] * alt
    return s - np.outer(sign, sign @ s) / (n + 1)


class DMOCProblem:
    r"""The DMOC NLP in the form :func:`compass_dmoc.solvers.solve_sqp` takes.

    Parameters
    ----------
    start_state, end_state : (4,) ``(theta_s, theta_ns, dtheta_s, dtheta_ns)`` [rad, rad/s]
        post-impact state at ``t = 0`` and pre-impact state at ``t = T``.
    step_time : T [s] > 0
    intervals : N >= 2
    actuation : "generalized" (B = I, the paper's), "full" (ankle, hip) or "under" (hip)
    objective : "effort-squared" or "effort" (see the module docstring)
    torque_limit : bound on ``|ubar_k,i|`` [N m] > 0, or None
    model : AnalyticCompassModel or PinocchioCompassModel (exact derivatives); the analytic
        compass of ``params`` if omitted
    effort_epsilon : smoothing ``eps`` of the "effort" objective [N m] > 0

    Attributes
    ----------
    n_variables : ``2 (N-1) + n_u N``; n_equalities : ``2 (N+1)``
    h : step [s]; B : (2, n_u) input map

    Notes
    -----
    Constraints, Jacobian and Hessian at one iterate share one cached
    :class:`~compass_dmoc.discrete.slot_terms.SlotTerms` (keyed on the path's bytes), so an
    instance is not safe to call from several threads at once: give each thread its own
    problem (process pools, as the multi-start uses, are unaffected).
    """

    def __init__(
        self,
        start_state: ArrayLike,
        end_state: ArrayLike,
        step_time: float,
        intervals: int,
        actuation: Actuation | str = Actuation.GENERALIZED,
        objective: str = "effort-squared",
        torque_limit: float | None = None,
        model: Any = None,
        params: CompassParameters | None = None,
        effort_epsilon: float = EFFORT_EPSILON,
    ) -> None:
        if isinstance(intervals, bool) or not isinstance(intervals, (int, np.integer)):
            raise ValueError(f"intervals must be an integer N >= 2, got {intervals!r}")
        if intervals < 2:
            raise ValueError(f"intervals must be an integer N >= 2, got {intervals}")
        if not (math.isfinite(step_time) and step_time > 0.0):
            raise ValueError(f"step_time must be a finite T > 0 s, got {step_time}")
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        if torque_limit is not None and not (torque_limit > 0.0):
            raise ValueError(f"torque_limit must be > 0 N m (or None), got {torque_limit}")
        if not effort_epsilon > 0.0:
            raise ValueError(f"effort_epsilon must be > 0 N m, got {effort_epsilon}")
        try:
            self.actuation = Actuation(actuation)
        except ValueError:
            names = [a.value for a in Actuation]
            raise ValueError(f"actuation must be one of {names}, got {actuation!r}") from None
        self.start_state = _state(start_state, "start_state")
        self.end_state = _state(end_state, "end_state")
        self.model = model if model is not None else AnalyticCompassModel(params)
        self.params = self.model.params
        self.step_time = float(step_time)
        self.intervals = n = int(intervals)
        self.objective_name = objective
        self.torque_limit = None if torque_limit is None else float(torque_limit)
        self.effort_epsilon = float(effort_epsilon)
        self.h = self.step_time / n
        self.B = input_map(self.actuation)
        self.n_u = nu = self.B.shape[1]
        self.n_q = 2 * (n - 1)
        self.n_variables = self.n_q + nu * n
        self.n_equalities = 2 * (n + 1)
        self._p_start = self.model.mass_matrix(self.start_state[:2]) @ self.start_state[2:]
        self._p_end = self.model.mass_matrix(self.end_state[:2]) @ self.end_state[2:]
        # the closed-form slot terms of the compass Lagrangian when the model has its form
        self._structure = dm.compass_structure(self.model)
        self._force_map = 0.5 * self.h * self.B.T  # ubar_k -> u_k^- = u_k^+, (n_u, 2)
        self._terms_key: bytes | None = None
        self._terms: dm.SlotTerms | None = None
        self._build_patterns()

    def with_objective(self, objective: str, effort_epsilon: float | None = None) -> DMOCProblem:
        """This problem with another objective (and ``"effort"`` smoothing ``effort_epsilon``
        N m, default this problem's): a copy that shares the model, the boundary data and the
        sparsity patterns; this problem is unchanged (the stages of an effort continuation
        are such copies)."""
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        eps = self.effort_epsilon if effort_epsilon is None else float(effort_epsilon)
        if not eps > 0.0:
            raise ValueError(f"effort_epsilon must be > 0 N m, got {effort_epsilon}")
        other = copy.copy(self)
        other.objective_name = objective
        other.effort_epsilon = eps
        return other

    # -- indexing ------------------------------------------------------------------------------
    def _q_col(self, node: NDArray[Any], comp: NDArray[Any]) -> NDArray[np.int64]:
        """Column of ``q_node[comp]``, -1 for the fixed end nodes."""
        col = 2 * (node - 1) + comp
        return np.where((node >= 1) & (node <= self.intervals - 1), col, -1)

    def _u_col(self, interval: NDArray[Any], comp: NDArray[Any]) -> NDArray[np.int64]:
        return self.n_q + self.n_u * interval + comp

    def _build_patterns(self) -> None:
        n, nu, h = self.intervals, self.n_u, self.h
        j = np.arange(n)
        # -- Jacobian: slot-derivative blocks (rows of node j (D1) and j+1 (D2), cols x_j)
        slot_node = np.stack([j, j, j + 1, j + 1], axis=1)  # (n, 4): x = (q_j, q_j+1)
        slot_comp = np.tile([0, 1, 0, 1], (n, 1))
        xcol = self._q_col(slot_node, slot_comp)  # (n, 4)
        # in the order of SlotTerms.jacobian_array: (interval j, D1/D2, component, x)
        r_var, c_var = np.broadcast_arrays(
            2 * (j[:, None, None, None] + np.arange(2)[None, :, None, None])
            + np.arange(2)[None, None, :, None],
            xcol[:, None, None, :],
        )
        r_var, c_var = r_var.ravel(), c_var.ravel()
        # -- Jacobian: forces (h/2) B ubar_j into nodes j and j+1 (constant)
        r_f, c_f = [], []
        for target in (0, 1):
            rr = (2 * (j + target))[:, None, None] + np.arange(2)[None, :, None]
            cc = self._u_col(j[:, None, None], np.arange(nu)[None, None, :])
            rr, cc = np.broadcast_arrays(rr, cc)
            r_f.append(rr.ravel())
            c_f.append(cc.ravel())
        jac_const = np.tile(np.broadcast_to(0.5 * h * self.B, (n, 2, nu)).ravel(), 2)
        # entries of the fixed q_0, q_N (column -1) are dropped by the pattern
        self._jac_pattern = SparsityPattern(
            np.concatenate([r_var] + r_f),
            np.concatenate([c_var] + c_f),
            (self.n_equalities, self.n_variables),
        )
        self._jac_base = self._jac_pattern.data(jac_const, first=r_var.size)
        # -- Hessian: (q_j, q_j+1) blocks, ubar_j blocks, and the whole diagonal
        hr = np.repeat(xcol[:, :, None], 4, 2).ravel()
        hc = np.repeat(xcol[:, None, :], 4, 1).ravel()
        ucol = self._u_col(j[:, None], np.arange(nu)[None, :])  # (n, nu)
        ur = np.repeat(ucol[:, :, None], nu, 2).ravel()
        uc = np.repeat(ucol[:, None, :], nu, 1).ravel()
        diag = np.arange(self.n_variables)
        self._hess_pattern = SparsityPattern(
            np.concatenate([hr, ur, diag]),
            np.concatenate([hc, uc, diag]),
            (self.n_variables, self.n_variables),
        )
        self._hess_u_first = hr.size
        self._hess_u_base: dict[tuple[str, float], Array] = {}

    def _slot_terms(self, z: ArrayLike) -> tuple[dm.SlotTerms, Array]:
        """The slot terms of the path in ``z`` (and ``ubar``), computed once per distinct
        ``q``: constraints, Jacobian and Hessian at one iterate share them."""
        q, ubar = self.split(z)
        key = q.tobytes()
        if self._terms is None or key != self._terms_key:
            self._terms = dm.SlotTerms(self.model, q[:-1], q[1:], self.h, self._structure)
            self._terms_key = key
        return self._terms, ubar

    # -- variables -------------------------------------------------------------------------------
    def split(self, z: ArrayLike) -> tuple[Array, Array]:
        """``z -> (q, ubar)``: q (N+1, 2) rad including the fixed ends, ubar (N, n_u) N m."""
        za = np.asarray(z, dtype=float)
        if za.shape != (self.n_variables,):
            raise ValueError(f"z must have shape ({self.n_variables},), got {za.shape}")
        q = np.empty((self.intervals + 1, 2))
        q[0] = self.start_state[:2]
        q[-1] = self.end_state[:2]
        q[1:-1] = za[: self.n_q].reshape(-1, 2)
        return q, za[self.n_q :].reshape(-1, self.n_u)

    def join(self, q: ArrayLike, ubar: ArrayLike) -> Array:
        """``(q (N+1, 2), ubar (N, n_u)) -> z``; the end rows of ``q`` are ignored."""
        qa = np.asarray(q, dtype=float)
        ua = np.asarray(ubar, dtype=float)
        n = self.intervals
        if qa.shape != (n + 1, 2) or ua.shape != (n, self.n_u):
            raise ValueError(
                f"q must have shape ({n + 1}, 2) and ubar ({n}, {self.n_u}), got {qa.shape}, "
                f"{ua.shape}"
            )
        return np.concatenate([qa[1:-1].ravel(), ua.ravel()])

    def nodal(self, z: ArrayLike) -> tuple[Array, Array]:
        """``z -> (q (N+1, 2), u (N+1, n_u))`` with the nodal inputs of :func:`nodal_inputs`."""
        q, ubar = self.split(z)
        return q, nodal_inputs(ubar)

    def initial_guess_linear(self) -> Array:
        """Straight line: ``q`` linear in time between ``q(0)`` and ``q(T)``, ``u = 0``."""
        s = np.linspace(0.0, 1.0, self.intervals + 1)[:, None]
        q = (1 - s) * self.start_state[:2] + s * self.end_state[:2]
        return self.join(q, np.zeros((self.intervals, self.n_u)))

    def initial_guess_from(
        self, time: ArrayLike, q: ArrayLike, u: ArrayLike, generalized: bool = False
    ) -> Array:
        """Resample a trajectory onto this problem's grid (linear interpolation; a
        trajectory of a slightly different duration is stretched onto ``[0, T]``).

        Parameters
        ----------
        time : (M,) s, increasing from 0
        q : (M, 2) rad
        u : (M, n_u) N m nodal inputs of this actuation, or (M, 2) generalized forces if
            ``generalized`` (mapped by the least-squares ``B^+``); the guess takes
            their interval averages on the new grid.
        """
        t = np.asarray(time, dtype=float)
        qa = np.asarray(q, dtype=float)
        ua = np.asarray(u, dtype=float)
        cols = 2 if generalized else self.n_u
        if t.ndim != 1 or t.size < 2 or qa.shape != (t.size, 2) or ua.shape != (t.size, cols):
            raise ValueError(
                f"expected time (M,), q (M, 2), u (M, {cols}) with M >= 2; got {t.shape}, "
                f"{qa.shape}, {ua.shape}"
            )
        if generalized:
            ua = ua @ np.linalg.pinv(self.B).T
        grid = np.linspace(t[0], t[-1], self.intervals + 1)
        qg = np.stack([np.interp(grid, t, qa[:, i]) for i in range(2)], axis=1)
        ug = np.stack([np.interp(grid, t, ua[:, i]) for i in range(self.n_u)], axis=1)
        return self.join(qg, 0.5 * (ug[:-1] + ug[1:]))

    # -- objective -----------------------------------------------------------------------------
    def objective(self, z: ArrayLike) -> float:
        """``J(z)`` [N^2 m^2 s] or [N m s], see the module docstring."""
        ubar = self._averages(z)
        sq = np.sum(ubar * ubar, axis=1)
        if self.objective_name == "effort-squared":
            return float(self.h * np.sum(sq))
        return float(self.h * np.sum(np.sqrt(sq + self.effort_epsilon**2)))

    def gradient(self, z: ArrayLike) -> Array:
        """``dJ/dz``, (n_variables,): ``2 h ubar_k`` or ``h ubar_k / sqrt(|ubar_k|^2 + eps^2)``."""
        ubar = self._averages(z)
        out = np.zeros(self.n_variables)
        gbar = out[self.n_q :].reshape(ubar.shape)
        if self.objective_name == "effort-squared":
            np.multiply(2.0 * self.h, ubar, out=gbar)
        else:
            s = np.sqrt(np.sum(ubar * ubar, axis=1) + self.effort_epsilon**2)
            np.multiply(self.h / s[:, None], ubar, out=gbar)
        return out

    def _averages(self, z: ArrayLike) -> Array:
        """The ``ubar`` part of ``z`` as an (N, n_u) view (the objective needs no ``q``)."""
        za = np.asarray(z, dtype=float)
        if za.shape != (self.n_variables,):
            raise ValueError(f"z must have shape ({self.n_variables},), got {za.shape}")
        return za[self.n_q :].reshape(-1, self.n_u)

    def _objective_average_hessian(self, ubar: Array) -> Array:
        """``d^2 J / dubar_k^2``, (N, n_u, n_u)."""
        n, nu = ubar.shape
        eye = np.broadcast_to(np.eye(nu), (n, nu, nu))
        if self.objective_name == "effort-squared":
            return 2.0 * self.h * eye
        s = np.sqrt(np.sum(ubar * ubar, axis=1) + self.effort_epsilon**2)[:, None, None]
        return self.h * (eye / s - ubar[:, :, None] * ubar[:, None, :] / s**3)

    # -- constraints -----------------------------------------------------------------------------
    def constraints(self, z: ArrayLike) -> Array:
        """Start condition, DEL at nodes 1..N-1, end condition: 2 rows per node in node
        order [N m s]; (n_equalities,)."""
        terms, ubar = self._slot_terms(z)
        d1, d2 = terms.values()
        f = ubar @ self._force_map
        r = np.empty((self.intervals + 1, 2))
        r[:-1] = d1 + f
        r[-1] = -self._p_end
        r[1:] += d2 + f
        r[0] += self._p_start
        return r.ravel()

    def jacobian(self, z: ArrayLike) -> sp.csc_matrix:
        """``dc/dz`` (n_equalities, n_variables), CSC with a fixed sparsity pattern."""
        terms, _ = self._slot_terms(z)
        pat = self._jac_pattern
        return pat.csc(pat.data(terms.jacobian_array(), base=self._jac_base))

    def lagrangian_hessian(self, z: ArrayLike, lam: ArrayLike) -> sp.csc_matrix:
        r"""``d^2/dz^2 [J(z) + lam^T c(z)]`` (full symmetric CSC, fixed pattern with the
        whole diagonal stored). On interval j the slot Hessians enter with the
        multipliers of the rows they belong to: ``lam_j . D1 L_d + lam_{j+1} . D2 L_d``."""
        la = np.asarray(lam, dtype=float)
        if la.shape != (self.n_equalities,):
            raise ValueError(f"lam must have shape ({self.n_equalities},), got {la.shape}")
        terms, ubar = self._slot_terms(z)
        ln = la.reshape(-1, 2)
        hq = terms.weighted_hessian(ln[:-1], ln[1:])
        pat = self._hess_pattern
        if self.objective_name == "effort-squared":  # constant: its data computed once
            key = (self.objective_name, self.h)
            base = self._hess_u_base.get(key)
            if base is None:
                hu = self._objective_average_hessian(ubar)
                base = self._hess_u_base[key] = pat.data(hu, first=self._hess_u_first)
        else:
            base = pat.data(self._objective_average_hessian(ubar), first=self._hess_u_first)
        return pat.csc(pat.data(hq, base=base))

    def bounds(self) -> tuple[Array, Array]:
        """Variable bounds: ``|ubar_k,i| <= torque_limit`` if set, ``q`` free."""
        lb = np.full(self.n_variables, -np.inf)
        ub = np.full(self.n_variables, np.inf)
        if self.torque_limit is not None:
            lb[self.n_q :] = -self.torque_limit
            ub[self.n_q :] = self.torque_limit
        return lb, ub

    # -- re-checks -------------------------------------------------------------------------------
    def residuals(self, q: ArrayLike, u: ArrayLike, model: Any = None) -> dict[str, Array]:
        """Every DMOC residual of a path with nodal inputs ``u`` (N+1, n_u), through
        ``model`` (e.g. the Pinocchio model), by :mod:`compass_dmoc.discrete.mechanics`.

        Returns ``{"start": (2,), "del": (N-1, 2), "end": (2,)}`` [N m s].
        """
        mdl = self.model if model is None else model
        start, end = dm.boundary_residuals(
            mdl, q, u, self.h, self.start_state, self.end_state, self.B
        )
        return {
            "start": start,
            "del": dm.discrete_euler_lagrange_residuals(mdl, q, u, self.h, self.B),
            "end": end,
        }


__all__ = [
    "EFFORT_EPSILON",
    "OBJECTIVES",
    "DMOCProblem",
    "nodal_inputs",
]

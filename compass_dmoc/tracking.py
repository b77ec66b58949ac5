r"""Controllers that replay or track a reference :class:`~compass_dmoc.gait_file.Gait`.

Every controller here implements the :class:`~compass_dmoc.hybrid.system.Controller`
protocol (``u = controller(t, x)`` with ``t`` the step clock, the time since the last
impact) and has an **exact** ``jacobian(t, x) = du/dx``, so the Poincare Jacobian of
:func:`compass_dmoc.hybrid.poincare.poincare_map` stays exact (no finite-difference fallback is
used by any controller of this module).

Smooth representation of the reference (:class:`GaitReference`)
---------------------------------------------------------------
A gait stores nodes ``t_k``, ``q_k``, ``dq_k`` and nodal inputs ``u_k``; DMOC applies the
interval averages ``ubar_k = (u_k + u_{k+1})/2`` as constants (:meth:`Gait.sample`). A
piecewise-constant input has a jump at every node, and the error-controlled integrator of
:mod:`compass_dmoc.hybrid.simulation` (DOP853, ``rtol = 1e-11``) then needs ~13 extra steps per
jump: 9 s for one 200-node step instead of 0.05 s. The controllers therefore replay a
smooth input with **the same impulse on every interval**: the *area-preserving spline*

.. math::

    U(t) = \text{quintic spline through } \Big(t_k,\; \sum_{j<k} h_j \bar u_j\Big), \qquad
    u_\mathrm{ff}(t) = U'(t), \qquad \int_{t_k}^{t_{k+1}} u_\mathrm{ff}\,dt = h_k \bar u_k

exactly (a C3 piecewise quartic; a cubic ``U`` for gaits of fewer than 5 intervals).
Its work differs from the DMOC interval work
``(q_{k+1} - q_k)^T B ubar_k`` at second order in ``h``. The positions and velocities of
the reference are C4 quintic splines through the nodal ``q_k`` and ``dq_k``. Outside
``[0, T]`` every reference signal continues by its second-order Taylor expansion at
the end for 10% of the step, then is held. Smoothness matters twice:
the closed-loop vector field and the Jacobian ``du/dx`` in the variational equations
must be free of kinks, or the error control stalls at every node.

Interpolation of the torques (``interpolation=``, :data:`INTERPOLATIONS`)
----------------------------------------------------------------------------
* ``"spline"`` (default): the area-preserving spline above;
* ``"piecewise-constant"``: exactly what DMOC applies and :meth:`Gait.sample` returns,
  ``u_ff(t) = ubar_k`` on ``[t_k, t_{k+1})`` (the first interval's value before 0, the
  last one's after ``T``). Time-indexed only. The controller lists the interior knots
  as ``breakpoints``, so :mod:`compass_dmoc.hybrid.simulation` integrates knot to knot
  (restarting the solver at every jump) instead of stalling its error control on them.
  This is the replay :func:`compass_dmoc.hybrid_dmoc.validate_gait` uses. On a coarse
  DMOC gait (N = 24) it is the faithful one: the spline changes the torque within each
  interval (same impulse, different timing) and its open-loop replay of the interval-work
  optimum of the fully actuated gait (N = 24, ``tests/data/optimal_full_interval_work.npz``)
  ends 1.9 rad/s away from the gait's end state, the piecewise-constant replay 0.03.

Phase variables (``GaitReference(gait, phase=...)``, :data:`PHASE_VARIABLES`)
-----------------------------------------------------------------------------
A phase-indexed signal is the time signal at ``tau(phi)``, ``tau`` the phase-to-time map
of a phase variable ``phi(q)`` that decreases strictly over the reference step:

* ``"stance"``: ``phi = theta_s``, the stance-leg angle; ``tau(theta_s)`` is the quintic
  interpolant of the nodes ``(theta_s,k, t_k)`` (checked to be monotone, else the
  monotone C1 PCHIP interpolant), continued past the ends like the time signals. Only
  for gaits whose ``theta_s`` decreases strictly node to node.
* ``"linear"``: the linear phase variable of the virtual-constraints literature
  (Westervelt, Grizzle and Koditschek 2003, ``theta = c q``),

  .. math::

      \phi = c^T q = \theta_s - \kappa\,\theta_{ns}, \qquad c = (1, -\kappa),

  ``kappa`` chosen from the reference (:func:`max_margin_phase_slope`): ``phi`` decreases
  along a configuration velocity ``w`` iff ``c . w < 0``, so the best ``c`` is the one
  opposite to the bisector of the smallest arc holding the directions of all chords
  ``q_{k+1} - q_k`` and spline tangents ``q_ref'(t)``; it exists iff that arc is less
  than 180 degrees (the reference never turns back on itself), and its angular margin
  (``90 - arc/2`` degrees) is :attr:`GaitReference.phase_margin`. ``tau(phi)`` is built
  from the nodes ``(phi_k, t_k)`` as for the stance angle. The interval-work optimum of
  the fully actuated gait (``tests/data/optimal_full_interval_work.npz``, whose
  ``theta_s`` rises for 0.05 s mid-step) gets ``kappa = 0.318``, margin 13.7 degrees.
  Two safeguards keep a coarse DMOC reference from being extrapolated: ``phi`` enters
  ``tau`` through the C2 smooth saturation ``sigma(phi)`` (the identity but within
  :data:`PHASE_CLAMP` = 1 % of the phase range of each end, where it bends by ``tanh``
  and never leaves the range), and the feed-forward torque fades out beyond the ends
  (``u_ff exp(-(d/m)^4)``, ``d`` the distance past the end, ``m`` = :data:`PHASE_FADE`
  of the range). Its torque is the area-preserving spline with *natural* ends (zero
  second and third derivatives of the impulse ``U``): the not-a-knot spline of the 24
  interval averages of that gait starts at 482 N m (the averages at 29 N m).
* ``"auto"`` (default): ``"stance"`` when ``theta_s`` decreases strictly, else
  ``"linear"``: gaits with a monotone stance angle behave exactly as before.

Controllers
-----------
* :class:`FeedForward` (``index="time"`` or ``"phase"``): ``u = u_ff(t)`` or
  ``u = u_ff(tau(phi))``: open-loop replay (THE feed-forward replay of the library:
  the spline or, time-indexed, DMOC's piecewise-constant torques).
* :class:`TimePD` (``"pd-time"``): feed-forward plus PD on the joint errors,

  .. math::

      u = u_\mathrm{ff}(t) + K_p\, S A (q_\mathrm{ref}(t) - q)
          + K_d\, S A (\dot q_\mathrm{ref}(t) - \dot q),

  ``A`` the joint map (ankle = theta_s, hip = theta_ns - theta_s), ``S`` selecting the
  actuated joints (both, or the hip alone).
* :class:`PhaseTracking` (``"phase"``): feed-forward at the phase plus feedback on the
  virtual-constraint output ``y = theta_ns - h(phi)``, ``h = q_ns,ref o tau``,

  .. math::

      u_\mathrm{hip} &= u_\mathrm{ff,hip}(\tau) - k_p\, y - k_d\, \dot y, \qquad
      \dot y = \dot\theta_{ns} - h'(\phi)\,\dot\phi, \\
      u_\mathrm{ankle} &= u_\mathrm{ff,ankle}(\tau) - k_v\,(\dot\phi - v(\phi))
      \quad\text{(full actuation only)},

  ``dphi/dt = c . dq``, ``v = c . dq_ref o tau`` (``phi = theta_s``, ``v = dq_s,ref o
  tau`` with the stance phase): the hip holds the swing leg on the reference path, the
  ankle (when there is one) regulates the phase rate. Under-actuated, only ``y`` is
  controlled. ``(phi, y)`` are coordinates for any ``kappa``: ``d(phi, y)/dq`` has
  determinant 1.

Gains are parameters (:class:`PDGains`, :class:`PhaseGains`; defaults
:data:`DEFAULT_PD_GAINS`, :data:`DEFAULT_PHASE_GAINS`, :data:`DEFAULT_LINEAR_PHASE_GAINS`
from documented grid scans);
:func:`tune_gains` picks them by a Nelder-Mead search that minimizes the spectral radius
of the closed-loop Poincare map. An optional ``torque_limit`` saturates the feedback
controllers (``|u_i| <= limit``; the Jacobian rows of saturated inputs are zero).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import PchipInterpolator, PPoly, make_interp_spline
from scipy.optimize import minimize

from .conventions import JOINT_FROM_ABSOLUTE, Actuation, input_map
from .gait_file import Gait
from .hybrid import SimpleHybridSystem, compass_gait_system
from .hybrid.limit_cycle import LimitCycle, newton_limit_cycle
from .hybrid.poincare import LimitCycleError
from .hybrid.system import Controller
from .parameters import CompassParameters

Array = NDArray[Any]

#: Controller names accepted by :func:`make_controller` (and the ``stability`` command).
CONTROLLER_NAMES: tuple[str, ...] = (
    "feedforward",
    "feedforward-phase",
    "pd-time",
    "phase",
    "lqr-time",
)
#: Interpolations of the feed-forward torques between the nodes (module docstring).
INTERPOLATIONS: tuple[str, ...] = ("spline", "piecewise-constant")
#: Phase variables of :class:`GaitReference` (module docstring): ``"stance"`` (``theta_s``),
#: ``"linear"`` (``theta_s - kappa theta_ns``), ``"auto"`` (stance if it is monotone).
PHASE_VARIABLES: tuple[str, ...] = ("auto", "stance", "linear")
#: Width of the smooth clamp of the linear phase beyond its ends, as a fraction of its range.
PHASE_CLAMP: float = 0.01
#: Width of the fade-out of the linear phase's feed-forward beyond its ends (same unit).
PHASE_FADE: float = 0.01


class GaitReferenceError(ValueError):
    """A gait that cannot serve as the reference of a controller (the message says why)."""


# --------------------------------------------------------------------------------------------
# Fast scalar evaluation of piecewise polynomials
# --------------------------------------------------------------------------------------------
class _ScalarPPoly:
    """A SciPy ``PPoly`` (vector-valued) evaluated at one abscissa with its first derivatives.

    The controllers are called at every stage of the ODE solver; SciPy's general
    ``__call__`` costs ~20 us per call, a dot product with precomputed derivative
    coefficients on the located interval a few.
    """

    def __init__(self, pp: PPoly) -> None:
        max_order = 2
        self.x = np.asarray(pp.x, dtype=float)
        self._breaks = self.x.tolist()
        self.lo, self.hi = float(self.x[0]), float(self.x[-1])
        self.margin = 0.1 * (self.hi - self.lo)
        self.k = int(pp.c.shape[0])
        c0 = np.asarray(pp.c, dtype=float)
        self.dim = int(np.prod(c0.shape[2:], dtype=int))
        # per interval i one (k, (max_order + 1) dim) matrix: the powers (d^(k-1), ..., 1)
        # times it give the value and the derivatives side by side in one product
        stacked = np.zeros((c0.shape[1], self.k, max_order + 1, self.dim))
        for r in range(max_order + 1):
            c = np.asarray(pp.derivative(r).c if r else pp.c, dtype=float)
            stacked[:, r:, r, :] = np.transpose(c.reshape(c.shape[0], c.shape[1], -1), (1, 0, 2))
        self._stacked = stacked.reshape(c0.shape[1], self.k, -1)
        self._exponents = np.arange(self.k - 1, -1, -1, dtype=float)

    def _row(self, s: float) -> Array:
        """Values, first and second derivatives side by side, ``(3 dim,)``, at ``s`` in range."""
        i = min(max(bisect.bisect_right(self._breaks, s) - 1, 0), len(self._breaks) - 2)
        d = s - self._breaks[i]
        return np.asarray((d**self._exponents) @ self._stacked[i])

    def _inside(self, s: float, order: int) -> list[Array]:
        v = self._row(s)
        n = self.dim
        return [v[r * n : (r + 1) * n] for r in range(order + 1)]

    def values(self, s: float, order: int = 0) -> list[float]:
        """:meth:`eval` as one flat list of floats, ``[values, first derivatives, ...]`` up to
        ``order`` (the same numbers: the controllers' scalar arithmetic takes floats)."""
        n = self.dim
        if self.lo <= s <= self.hi:
            return list(self._row(s)[: (order + 1) * n].tolist())
        end = self.lo if s < self.lo else self.hi
        delta = s - end
        held = abs(delta) > self.margin
        if held:
            delta = math.copysign(self.margin, delta)
        w = self._row(end).tolist()
        v, d1, d2 = w[:n], w[n : 2 * n], w[2 * n :]
        out = [a + b * delta + 0.5 * c * delta * delta for a, b, c in zip(v, d1, d2, strict=True)]
        if order >= 1:
            out += [0.0] * n if held else [b + c * delta for b, c in zip(d1, d2, strict=True)]
        if order >= 2:
            out += [0.0] * n if held else d2
        return out

    def eval(self, s: float, order: int = 0) -> tuple[Array, ...]:
        """Values and derivatives ``0..order`` (<= 2) at ``s``.

        Beyond the breakpoint range the function continues by its second-order Taylor
        expansion at the end, for up to ``margin`` (10% of the range): the signals stay C2
        across the ends of the reference, so a Poincare map whose fixed point starts or
        ends there stays differentiable. Farther out the value is held (derivatives zero).
        """
        if self.lo <= s <= self.hi:
            return tuple(self._inside(s, order))
        end = self.lo if s < self.lo else self.hi
        delta = s - end
        held = abs(delta) > self.margin
        if held:
            delta = math.copysign(self.margin, delta)
        v, d1, d2 = self._inside(end, 2)
        out = [v + d1 * delta + 0.5 * d2 * delta * delta]
        if order >= 1:
            out.append(np.zeros(self.dim) if held else d1 + d2 * delta)
        if order >= 2:
            out.append(np.zeros(self.dim) if held else d2)
        return tuple(out)


def _stacked(*polys: PPoly) -> PPoly | None:
    """One vector-valued ``PPoly`` whose components are those of ``polys`` side by side (the
    lower degrees padded with zero leading coefficients, which leave every value as it
    is), or None if their breakpoints differ: one :class:`_ScalarPPoly` lookup then serves
    all of them."""
    if any(not np.array_equal(p.x, polys[0].x) for p in polys[1:]):
        return None
    k = max(int(p.c.shape[0]) for p in polys)
    parts = []
    for p in polys:
        c = np.asarray(p.c, dtype=float).reshape(p.c.shape[0], p.c.shape[1], -1)
        parts.append(np.concatenate([np.zeros((k - c.shape[0],) + c.shape[1:]), c]))
    return PPoly(np.concatenate(parts, axis=2), polys[0].x)


def _quintic(x: Array, y: Array, natural: bool = False) -> PPoly:
    """C4 quintic interpolating spline of ``y`` (n, ...) at increasing ``x`` (n,), as PPoly.

    With fewer than 6 nodes (a coarse gait of 3-4 intervals) a C2 cubic instead.
    ``natural``: end conditions zero second and third derivatives (cubic: second) instead of
    not-a-knot.
    """
    degree = 5 if len(x) >= 6 else 3
    y2 = np.asarray(y, dtype=float).reshape(len(x), -1)
    bc: Any = None
    if natural:
        ends = [(2, 0.0), (3, 0.0)] if degree == 5 else [(2, 0.0)]
        bc = (ends, ends)
    parts = [
        PPoly.from_spline(make_interp_spline(x, y2[:, j], k=degree, bc_type=bc))
        for j in range(y2.shape[1])
    ]
    c = np.stack([p.c for p in parts], axis=-1)  # the columns share the knots
    return PPoly(c.reshape(c.shape[:2] + np.shape(y)[1:]), parts[0].x)


# --------------------------------------------------------------------------------------------
# The reference
# --------------------------------------------------------------------------------------------
def with_actuation(gait: Gait, actuation: Actuation | str, tol: float = 1e-9) -> Gait:
    """The same gait with its inputs expressed for another actuation.

    ``B_new u_new = B_old u_old`` node by node: generalized -> full uses the invertible
    ``B_full = A^T``; to ``under`` (hip only) the generalized force must have no ankle
    part (``tau_s + tau_ns = 0``, i.e. a zero ankle torque) within ``tol`` N m, else
    :class:`GaitReferenceError` (the hip alone cannot realize it).
    """
    act = Actuation(actuation)
    if act.value == gait.actuation:
        return gait
    tau = gait.generalized_forces()  # (N+1, 2)
    b_new = input_map(act)
    u_new, *_ = np.linalg.lstsq(b_new, tau.T, rcond=None)
    err = float(np.max(np.abs(b_new @ u_new - tau.T)))
    if err > tol * max(1.0, float(np.max(np.abs(tau)))):
        raise GaitReferenceError(
            f"the inputs of gait {gait.name!r} ({gait.actuation}) need generalized forces that "
            f"actuation {act.value!r} cannot produce (residual {err:.3g} N m; the hip alone "
            "cannot apply an ankle torque)"
        )
    return dataclasses.replace(
        gait,
        u=u_new.T,
        actuation=act.value,
        meta={**gait.meta, "converted_from_actuation": gait.actuation},
    )


class GaitReference:
    r"""Smooth time- and phase-indexed signals of a reference gait (module docstring).

    Parameters
    ----------
    gait : Gait
        The reference step.
    phase : "auto", "stance" or "linear" (:data:`PHASE_VARIABLES`, module docstring)
        The phase variable of the phase-indexed signals; a gait without one is still a
        time-indexed reference (checked lazily: :attr:`phase_indexable`).
    phase_slope : float, optional
        ``kappa`` of the linear phase ``theta_s - kappa theta_ns`` (implies ``"linear"``);
        default :func:`max_margin_phase_slope`.

    Attributes
    ----------
    gait : Gait
    step_time : s
    n_u : number of inputs
    phase_variable : "stance" or "linear"
    phase_slope : kappa (0 for the stance phase)
    phase_direction : (2,) ``c = (1, -kappa)``, ``phi = c . q``
    phase_margin : degrees, angular margin of the chosen linear phase (NaN otherwise)
    phase_indexable : bool; :attr:`phase_error` says why not
    """

    def __init__(self, gait: Gait, phase: str = "auto", phase_slope: float | None = None) -> None:
        if phase not in PHASE_VARIABLES:
            raise ValueError(f"phase must be one of {', '.join(PHASE_VARIABLES)}, got {phase!r}")
        self.gait = gait
        self.step_time = gait.step_time
        self.n_u = int(gait.u.shape[1])
        t = gait.time
        h = np.diff(t)
        ubar = gait.interval_inputs()
        impulse = np.vstack([np.zeros((1, self.n_u)), np.cumsum(h[:, None] * ubar, axis=0)])
        if gait.intervals < 3:
            raise GaitReferenceError(
                f"gait {gait.name!r} has {gait.intervals} intervals; a reference needs >= 3"
            )
        u_pp, q_pp, dq_pp = (
            _quintic(t, impulse).derivative(),
            _quintic(t, gait.q),
            _quintic(t, gait.dq),
        )
        self._u = _ScalarPPoly(u_pp)
        self._knots = [float(v) for v in t]
        self._ubar = np.asarray(ubar, dtype=float)
        self._q = _ScalarPPoly(q_pp)
        self._dq = _ScalarPPoly(dq_pp)
        # a controller's signals at one time in one lookup: (u, q, dq) in time, (u_phase, q,
        # dq) in phase below (None where the breakpoints differ)
        signals = _stacked(u_pp, q_pp, dq_pp)
        self._time_signals = _ScalarPPoly(signals) if signals is not None else None
        self.phase_slope = 0.0
        self.phase_margin = math.nan
        self.phase_error = ""
        self._tau: _ScalarPPoly | None = None
        stance_ok = bool(np.all(np.diff(gait.q[:, 0]) < 0.0))
        if phase_slope is not None:
            if not math.isfinite(phase_slope):
                raise ValueError(f"phase_slope must be finite, got {phase_slope}")
            phase = "linear"
        if phase == "stance" or (phase == "auto" and stance_ok):
            self.phase_variable = "stance"
            if not stance_ok:
                self.phase_error = (
                    f"gait {gait.name!r}: the stance angle theta_s does not decrease strictly "
                    "over the step, so it cannot serve as a phase variable (phase='auto' or "
                    "'linear' builds one that can)"
                )
        else:
            self.phase_variable = "linear"
            if phase_slope is None:
                phase_slope, self.phase_margin = max_margin_phase_slope(self)
                if not math.isfinite(phase_slope):
                    self.phase_error = (
                        f"gait {gait.name!r}: its configuration velocity turns through more "
                        "than 180 degrees over the step, so no linear phase variable "
                        "theta_s - kappa theta_ns decreases along it"
                    )
            self.phase_slope = float(phase_slope) if math.isfinite(phase_slope) else 0.0
        self.phase_direction = np.array([1.0, -self.phase_slope])
        self._c = (1.0, -self.phase_slope)
        phi = gait.q @ self.phase_direction
        if not self.phase_error and not np.all(np.diff(phi) < 0.0):
            self.phase_error = (
                f"gait {gait.name!r}: the phase variable theta_s - {self.phase_slope:.6g} "
                "theta_ns does not decrease strictly over the step's nodes, so it cannot "
                "serve as a phase variable"
            )
        self.phase_indexable = not self.phase_error
        if self.phase_indexable:
            # abscissa -phi increases over the step
            tau = _quintic(-phi, t)
            fine = np.linspace(-phi[0], -phi[-1], 20 * gait.intervals + 1)
            if np.any(tau.derivative()(fine) <= 0.0):
                # a quintic overshoots on this gait's nodes: the monotone C1 PCHIP instead
                # (slower to integrate: its second derivative jumps at every node)
                pchip = PchipInterpolator(-phi, t)
                tau = PPoly(pchip.c, pchip.x)
            self._tau = _ScalarPPoly(tau)
        # phase-indexed feed-forward (module docstring): the stance phase replays the
        # time signal; the linear phase the natural area-preserving spline
        self._u_phase = self._u
        u_phase_pp = u_pp
        if self.phase_variable == "linear":
            u_phase_pp = _quintic(t, impulse, natural=True).derivative()
            self._u_phase = _ScalarPPoly(u_phase_pp)
        signals = _stacked(u_phase_pp, q_pp, dq_pp)
        self._phase_signals = _ScalarPPoly(signals) if signals is not None else None
        self._phi_range = (float(phi[-1]), float(phi[0]))

    def phase(self, q: ArrayLike) -> float:
        """The phase variable ``phi = theta_s - kappa theta_ns`` [rad] at ``q`` (2,) rad."""
        qv = np.asarray(q, dtype=float)
        return float(qv[0] - self.phase_slope * qv[1])

    def tangent_angles(self, samples_per_interval: int = 20) -> Array:
        """Directions [rad] of the reference's configuration velocity: of the node-to-node
        chords ``q_{k+1} - q_k`` and of the spline tangent ``q_ref'(t)`` on a fine grid."""
        chords = np.diff(self.gait.q, axis=0)
        ts = np.linspace(0.0, self.step_time, samples_per_interval * self.gait.intervals + 1)
        tangents = np.array([self._q.eval(float(t), 1)[1] for t in ts])
        v = np.vstack([chords, tangents])
        v = v[np.linalg.norm(v, axis=1) > 0.0]
        return np.asarray(np.arctan2(v[:, 1], v[:, 0]))

    # -- time-indexed ----------------------------------------------------------------------
    def input(self, t: float) -> Array:
        """``u_ff(t)`` (n_u,) N m, the area-preserving spline (continued outside ``[0, T]``)."""
        return self._u.eval(t)[0]

    def interval_input(self, t: float) -> Array:
        """``ubar_k`` (n_u,) N m for ``t`` in ``[t_k, t_{k+1})``: DMOC's piecewise-constant
        input, as :meth:`Gait.sample` (first interval before 0, last one from ``t_{N-1}``)."""
        k = min(max(bisect.bisect_right(self._knots, t) - 1, 0), len(self._knots) - 2)
        return self._ubar[k]

    @property
    def interior_knots(self) -> Array:
        """``t_1 .. t_{N-1}`` (N-1,) s: where the piecewise-constant input jumps."""
        return np.asarray(self._knots[1:-1])

    def input_rate(self, t: float) -> Array:
        """``du_ff/dt`` (n_u,) N m/s."""
        return self._u.eval(t, 1)[1]

    def state(self, t: float) -> tuple[Array, Array]:
        """``(q_ref(t), dq_ref(t))`` (2,), (2,) rad, rad/s."""
        if self._time_signals is not None:
            v = self._time_signals.eval(t)[0]
            return v[self.n_u : self.n_u + 2], v[self.n_u + 2 :]
        return self._q.eval(t)[0], self._dq.eval(t)[0]

    def input_and_state(self, t: float) -> tuple[Array, Array, Array]:
        """``(u_ff(t), q_ref(t), dq_ref(t))``: :meth:`input` and :meth:`state` in one lookup."""
        if self._time_signals is None:
            return (self.input(t), *self.state(t))
        v = self._time_signals.eval(t)[0]
        n = self.n_u
        return v[:n], v[n : n + 2], v[n + 2 :]

    # -- phase-indexed ---------------------------------------------------------------------
    def _require_phase(self) -> _ScalarPPoly:
        if self._tau is None:
            raise GaitReferenceError(self.phase_error)
        return self._tau

    def phase_time(self, phi: float) -> tuple[float, float, float]:
        """``(tau, dtau/dphi, d2tau/dphi^2)`` [s, s/rad, s/rad^2] at the phase ``phi``
        (``= theta_s`` for the stance phase variable).

        Past the ends of the reference ``tau`` continues as described in the module
        docstring (so ``tau`` may leave ``[0, T]`` slightly).
        """
        tau_pp = self._require_phase()
        phi, s1, s2 = float(phi), 1.0, 0.0
        if self.phase_variable == "linear":
            phi, s1, s2 = self._clamped_phase(phi)
        v, d1, t2 = tau_pp.values(-phi, 2)
        # tau(phi) = P(-phi): odd derivatives change sign
        t1 = -d1
        return v, t1 * s1, t2 * s1 * s1 + t1 * s2

    def _clamped_phase(self, phi: float) -> tuple[float, float, float]:
        """``(sigma, dsigma/dphi, d2sigma/dphi2)``: smooth saturation of the linear phase.

        ``sigma(phi) = phi`` on ``[phi_N + m, phi_0 - m]``, ``m = PHASE_CLAMP`` of the phase
        range; within ``m`` of an end and beyond it ``sigma = e + m tanh((phi - e)/m)``,
        ``e = phi_0 - m`` (or ``phi_N + m``, mirrored): C2 (``tanh`` has no curvature at 0)
        and strictly inside the range, so the reference is never extrapolated (the
        not-a-knot splines of a coarse DMOC gait have steep ends) and a walker pushed
        beyond an end sees the reference's end signals.
        """
        lo, hi = self._phi_range
        m = PHASE_CLAMP * (hi - lo)
        if lo + m <= phi <= hi - m:
            return phi, 1.0, 0.0
        end = hi - m if phi > hi - m else lo + m
        th = math.tanh((phi - end) / m)
        return end + m * th, 1.0 - th * th, -2.0 * th * (1.0 - th * th) / m

    def _feedforward_fade(self, phi: float) -> tuple[float, float]:
        """``(w, dw/dphi)``: weight of the linear phase's feed-forward torque, ``1`` on the
        phase range and ``exp(-(d/m)^4)`` at a distance ``d`` beyond an end (C3),
        ``m = PHASE_FADE`` of the range: outside the reference no torque profile applies."""
        lo, hi = self._phi_range
        if lo <= phi <= hi:
            return 1.0, 0.0
        m = PHASE_FADE * (hi - lo)
        d = (phi - hi if phi > hi else phi - lo) / m
        w = math.exp(-(d**4))
        return w, -4.0 * d**3 * w / m

    def phase_signals(self, phi: float) -> dict[str, Any]:
        r"""Reference signals at the phase ``phi`` and their ``phi``-derivatives.

        Returns a dict with ``tau`` [s], ``u`` and ``du`` (n_u,) [N m, N m/rad],
        ``h``, ``dh``, ``ddh`` (the reference ``theta_ns`` and its first two derivatives
        in ``phi``), ``v``, ``dv`` (the reference phase rate ``dphi/dt = dtheta_s -
        kappa dtheta_ns`` [rad/s] and its derivative [1/s]). For the stance phase
        (``kappa = 0``) ``phi = theta_s`` and ``v`` is the reference ``dtheta_s``.
        """
        keys = ("tau", "u", "du", "h", "dh", "ddh", "v", "dv")
        return dict(zip(keys, self.phase_values(phi), strict=True))

    def phase_values(
        self, phi: float
    ) -> tuple[float, Array, Array, float, float, float, float, float]:
        """:meth:`phase_signals` as the tuple ``(tau, u, du, h, dh, ddh, v, dv)`` (the
        controllers' form: one lookup per signal group, no dict)."""
        tau, ts, tss = self.phase_time(phi)
        n = self.n_u
        if self._phase_signals is not None:
            m = self._phase_signals.dim
            f = self._phase_signals.values(tau, 2)
            u, du = f[:n], f[m : m + n]
            q1, q2 = f[m + n : m + n + 2], f[2 * m + n : 2 * m + n + 2]
            h, dq0, dq1 = f[n + 1], f[n + 2 : m], f[m + n + 2 : 2 * m]
        else:
            # float lists as above (the same numbers as the arrays)
            u, du = (v.tolist() for v in self._u_phase.eval(tau, 1))
            q0, q1, q2 = (v.tolist() for v in self._q.eval(tau, 2))
            h = q0[1]
            dq0, dq1 = (v.tolist() for v in self._dq.eval(tau, 1))
        du = [d * ts for d in du]
        if self.phase_variable == "linear":
            w, dw = self._feedforward_fade(float(phi))
            u, du = [a * w for a in u], [b * w + a * dw for a, b in zip(u, du, strict=True)]
        c0, c1 = self._c
        q1_ns, q2_ns = q1[1], q2[1]
        return (
            tau,
            np.array(u),
            np.array(du),
            h,
            q1_ns * ts,
            q2_ns * ts * ts + q1_ns * tss,
            dq0[0] * c0 + dq0[1] * c1,
            (dq1[0] * c0 + dq1[1] * c1) * ts,
        )


def max_margin_phase_slope(reference: GaitReference) -> tuple[float, float]:
    r"""The slope ``kappa`` of the linear phase variable ``phi = theta_s - kappa theta_ns``
    that decreases along the reference with the largest angular margin, and that margin.

    ``phi`` decreases along a configuration velocity ``w`` iff ``c . w < 0``, ``c = (1,
    -kappa)``. With ``alpha_j`` the directions of the reference's chords and spline tangents
    (:meth:`GaitReference.tangent_angles`), the feasible directions ``-c`` are those within
    90 degrees of every ``alpha_j``; the best is the bisector of the smallest arc holding
    all ``alpha_j`` (the complement of the widest gap between consecutive directions):

    .. math::

        -\hat c = (\cos\bar\alpha, \sin\bar\alpha), \qquad
        \text{margin} = 90^\circ - \tfrac12\,\text{arc},

    normalized to ``c_s = 1``. Returns ``(nan, margin <= 0)`` when the arc is 180 degrees
    or more (no linear phase exists) or the bisector leaves ``theta_s`` out (``|cos| <
    0.1``: ``kappa`` would exceed 10). Margin in degrees.
    """
    a = np.sort(np.mod(reference.tangent_angles(), 2.0 * math.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2.0 * math.pi]]))
    j = int(np.argmax(gaps))
    arc = 2.0 * math.pi - float(gaps[j])
    start = float(a[(j + 1) % a.size])  # the arc runs counterclockwise from here
    bisector = start + 0.5 * arc
    margin = math.degrees(0.5 * math.pi - 0.5 * arc)
    dx, dy = math.cos(bisector), math.sin(bisector)
    if margin <= 0.0 or dx > -0.1:
        # c = -(dx, dy) / (-dx) needs dx < 0: theta_s must fall along the bisector
        return math.nan, margin
    return float(-dy / dx), margin


# --------------------------------------------------------------------------------------------
# Gains
# --------------------------------------------------------------------------------------------
def _actuated_rows(actuation: str) -> Array:
    """``S A`` (n_u, 2): the joint errors of the actuated joints from absolute-angle errors."""
    act = Actuation(actuation)
    if act is Actuation.FULL:
        return JOINT_FROM_ABSOLUTE.copy()
    if act is Actuation.UNDER:
        return JOINT_FROM_ABSOLUTE[1:].copy()
    return np.eye(2)


@dataclass(frozen=True)
class PDGains:
    """Joint PD gains of :class:`TimePD`, one per actuated joint (ankle, hip) or (hip,).

    Attributes
    ----------
    kp : (n_u,) N m/rad
    kd : (n_u,) N m s/rad
    """

    kp: tuple[float, ...]
    kd: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"kp_N_m_per_rad": list(self.kp), "kd_N_m_s_per_rad": list(self.kd)}


@dataclass(frozen=True)
class PhaseGains:
    """Gains of :class:`PhaseTracking`.

    Attributes
    ----------
    kp, kd : N m/rad, N m s/rad, hip PD on the output ``y = theta_ns - h(theta_s)``
    kv : N m s/rad, ankle feedback on the phase rate (full actuation only; ignored under)
    """

    kp: float
    kd: float
    kv: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "kp_N_m_per_rad": self.kp,
            "kd_N_m_s_per_rad": self.kd,
            "kv_N_m_s_per_rad": self.kv,
        }


#: Default gains, from a grid scan of the closed-loop spectral radius rho (max |Floquet
#: multiplier|) on the controlled-symmetries gait (fully actuated) and the passive gait
#: (hip only), then rounded. The ankle gain must beat the inverted-pendulum stiffness of
#: the stance leg, (3m + 2M) g l / 2 = 171.5 N m/rad: pd-time full with kp_ankle = 100,
#: 200, 400, 800 N m/rad (kp_hip = 120) gives rho = 1.12, 0.80, 0.22, 0.053.
DEFAULT_PD_GAINS: dict[str, PDGains] = {
    "full": PDGains(kp=(800.0, 120.0), kd=(120.0, 18.0)),
    "under": PDGains(kp=(240.0,), kd=(36.0,)),
    "generalized": PDGains(kp=(800.0, 120.0), kd=(120.0, 18.0)),
}
#: Default phase-controller gains per actuation (same scan; rho = 0.041 full, 0.31 under).
DEFAULT_PHASE_GAINS: dict[str, PhaseGains] = {
    "full": PhaseGains(kp=60.0, kd=18.0, kv=10.0),
    "under": PhaseGains(kp=120.0, kd=6.0),
}
#: Default phase-controller gains with the linear phase variable (a gait whose stance angle
#: is not monotone), from a scan on the interval-work optimum of the fully actuated gait
#: (``tests/data/optimal_full_interval_work.npz``; kp, kd, kv over {60, 120, 240}, {18,
#: 36}, {10, 60, 120, 200}): kv = 10 gives rho = 0.16 but falls from +0.05 rad of theta_s;
#: (60, 18, 60) gives rho = 0.043 and recovers from +-0.05 rad; (240, 36, 200) gives rho
#: = 8e-4 at a 20-step eta of 0.090 instead of 0.076.
DEFAULT_LINEAR_PHASE_GAINS: dict[str, PhaseGains] = {
    "full": PhaseGains(kp=60.0, kd=18.0, kv=60.0),
    "under": PhaseGains(kp=120.0, kd=6.0),
}


def default_phase_gains(reference: GaitReference) -> PhaseGains:
    """:data:`DEFAULT_PHASE_GAINS` (stance phase) or :data:`DEFAULT_LINEAR_PHASE_GAINS`
    (linear phase) for the reference's actuation."""
    table = (
        DEFAULT_LINEAR_PHASE_GAINS if reference.phase_variable == "linear" else DEFAULT_PHASE_GAINS
    )
    return table[reference.gait.actuation]


# --------------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------------
#: Gait producers whose inputs are DMOC interval averages by definition.
DMOC_PRODUCERS: tuple[str, ...] = ("compass_dmoc.dmoc", "compass_dmoc.hybrid_dmoc")


def default_interpolation(gait: Gait) -> str:
    """The faithful replay of ``gait``'s torques: ``"piecewise-constant"`` for a DMOC gait
    (``meta["producer"]`` in :data:`DMOC_PRODUCERS`: its inputs ARE the interval averages),
    ``"spline"`` for a sampled continuous-time gait (a limit cycle written with
    :meth:`~compass_dmoc.hybrid.limit_cycle.LimitCycle.to_gait`, whose torque is smooth)."""
    return "piecewise-constant" if gait.meta.get("producer") in DMOC_PRODUCERS else "spline"


def _check_interpolation(interpolation: str, index: str = "time") -> str:
    if interpolation not in INTERPOLATIONS:
        raise ValueError(
            f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}"
        )
    if interpolation == "piecewise-constant" and index != "time":
        raise ValueError(
            "piecewise-constant torques are defined on DMOC's time intervals: use "
            "index='time' (a phase-indexed replay needs interpolation='spline')"
        )
    return interpolation


class FeedForward:
    r"""Open-loop replay ``u = u_ff(t)`` (``index="time"``) or ``u_ff(tau(theta_s))`` (``"phase"``).

    ``interpolation``: ``"spline"`` (the area-preserving spline) or ``"piecewise-constant"``
    (DMOC's interval averages, exactly :meth:`Gait.sample`; time-indexed only; sets
    :attr:`breakpoints` so the simulation integrates knot to knot). ``du/dx = 0`` (time)
    or ``du/dx = (du_ff/dtau dtau/dtheta_s, 0, 0, 0)`` (phase), exact.

    Attributes
    ----------
    breakpoints : (N-1,) s, the interior knots (piecewise-constant), or None (spline)
    """

    def __init__(
        self,
        reference: GaitReference | Gait,
        index: str = "time",
        interpolation: str = "spline",
    ) -> None:
        self.reference = (
            reference if isinstance(reference, GaitReference) else GaitReference(reference)
        )
        if index not in ("time", "phase"):
            raise ValueError(f"index must be 'time' or 'phase', got {index!r}")
        self.interpolation = _check_interpolation(interpolation, index)
        if index == "phase":
            self.reference._require_phase()
        self.index = index
        self.actuation = self.reference.gait.actuation
        self.name = "feedforward" if index == "time" else "feedforward-phase"
        self.gains: dict[str, Any] = {}
        self._piecewise = interpolation == "piecewise-constant"
        self.breakpoints: Array | None = self.reference.interior_knots if self._piecewise else None

    def __call__(self, t: float, x: ArrayLike) -> Array:
        if self._piecewise:
            return self.reference.interval_input(t)
        if self.index == "time":
            return self.reference.input(t)
        return self.reference.phase_values(self.reference.phase(np.asarray(x)[:2]))[1]

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        return self.value_and_jacobian(t, x)[1]

    def value_and_jacobian(self, t: float, x: ArrayLike) -> tuple[Array, Array]:
        """``(u, du/dx)`` in one reference lookup (the variational equations need both)."""
        out = np.zeros((self.reference.n_u, 4))
        if self.index == "time":
            return self(t, x), out
        ref = self.reference
        _, u, du, *_ = ref.phase_values(ref.phase(np.asarray(x)[:2]))
        out[:, :2] = np.outer(du, ref.phase_direction)
        return u, out

    def __repr__(self) -> str:
        return (
            f"FeedForward({self.reference.gait.name!r}, index={self.index!r}, "
            f"interpolation={self.interpolation!r})"
        )


class TimePD:
    r"""Feed-forward plus joint PD, time-indexed (module docstring).

    ``interpolation`` sets the feed-forward torque (``"spline"`` or DMOC's
    ``"piecewise-constant"``, then :attr:`breakpoints` are the knots); the reference
    ``q_ref``, ``dq_ref`` is the smooth spline in both cases.
    ``du/dq = -K_p S A``, ``du/d dq = -K_d S A`` (exact).
    """

    name = "pd-time"

    def __init__(
        self,
        reference: GaitReference | Gait,
        gains: PDGains | None = None,
        torque_limit: float | None = None,
        interpolation: str = "spline",
    ) -> None:
        self.reference = (
            reference if isinstance(reference, GaitReference) else GaitReference(reference)
        )
        self.interpolation = _check_interpolation(interpolation)
        self._piecewise = interpolation == "piecewise-constant"
        self.breakpoints: Array | None = self.reference.interior_knots if self._piecewise else None
        self.actuation = self.reference.gait.actuation
        gains = gains or DEFAULT_PD_GAINS[self.actuation]
        n_u = self.reference.n_u
        if len(gains.kp) != n_u or len(gains.kd) != n_u:
            raise ValueError(
                f"PD gains need {n_u} entries (one per actuated joint of {self.actuation!r}), "
                f"got kp={gains.kp}, kd={gains.kd}"
            )
        self.pd_gains = gains
        self.torque_limit = _check_limit(torque_limit)
        sa = _actuated_rows(self.actuation)
        self._kp_sa = np.diag(gains.kp) @ sa
        self._kd_sa = np.diag(gains.kd) @ sa
        self._jac = np.hstack([-self._kp_sa, -self._kd_sa])

    @property
    def gains(self) -> dict[str, Any]:
        return {**self.pd_gains.to_dict(), "torque_limit_N_m": self.torque_limit}

    def _unsaturated(self, t: float, x: Array) -> Array:
        if self._piecewise:
            q_ref, dq_ref = self.reference.state(t)
            u_ff = self.reference.interval_input(t)
        else:
            u_ff, q_ref, dq_ref = self.reference.input_and_state(t)
        return np.asarray(u_ff + self._kp_sa @ (q_ref - x[:2]) + self._kd_sa @ (dq_ref - x[2:]))

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return _saturate(self._unsaturated(t, np.asarray(x, dtype=float)), self.torque_limit)

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        jac = self._jac.copy()
        if self.torque_limit is not None:
            u = self._unsaturated(t, np.asarray(x, dtype=float))
            jac[np.abs(u) > self.torque_limit] = 0.0
        return jac

    def __repr__(self) -> str:
        return f"TimePD({self.reference.gait.name!r}, {self.pd_gains})"


class PhaseTracking:
    r"""Phase-indexed feed-forward plus virtual-constraint feedback (module docstring).

    With ``phi = c . q``, ``c = (1, -kappa)`` (:attr:`GaitReference.phase_direction`),
    ``y = th_ns - h(phi)``, ``dy = dth_ns - h'(phi) dphi``, ``dphi = c . dq`` and
    ``w = dphi - v(phi)``, the exact Jacobian over ``(th_s, th_ns, dth_s, dth_ns)`` is

    ``d u_hip = (du_ff,hip + k_p h' + k_d h'' dphi) (c, 0, 0) - k_p (0, 1, 0, 0)
    - k_d (0, 0, -h' c + (0, 1))``,
    ``d u_ankle = (du_ff,ankle + k_v v') (c, 0, 0) - k_v (0, 0, c)``

    (for ``kappa = 0``: ``(du_ff,hip + k_p h' + k_d h'' dth_s, -k_p, k_d h', -k_d)`` and
    ``(du_ff,ankle + k_v v', 0, -k_v, 0)``).
    """

    name = "phase"

    def __init__(
        self,
        reference: GaitReference | Gait,
        gains: PhaseGains | None = None,
        torque_limit: float | None = None,
    ) -> None:
        self.reference = (
            reference if isinstance(reference, GaitReference) else GaitReference(reference)
        )
        self.reference._require_phase()
        self.actuation = self.reference.gait.actuation
        if self.actuation == Actuation.GENERALIZED.value:
            raise GaitReferenceError(
                "the phase controller drives actuator torques: give the gait with actuation "
                "'full' or 'under' (see with_actuation)"
            )
        self.phase_gains = gains or default_phase_gains(self.reference)
        self.torque_limit = _check_limit(torque_limit)
        self._hip = self.reference.n_u - 1
        self._full = self.actuation == Actuation.FULL.value
        self._c = self.reference.phase_direction

    @property
    def gains(self) -> dict[str, Any]:
        d = self.phase_gains.to_dict()
        if not self._full:
            d.pop("kv_N_m_s_per_rad")
        d["torque_limit_N_m"] = self.torque_limit
        d["phase_variable"] = self.reference.phase_variable
        d["phase_slope_kappa"] = self.reference.phase_slope
        return d

    def output(self, x: ArrayLike) -> tuple[float, float]:
        """``(y, dy/dt)`` [rad, rad/s]: deviation of the swing leg from the reference path."""
        x = np.asarray(x, dtype=float)
        s = self.reference.phase_signals(float(x[:2] @ self._c))
        return float(x[1] - s["h"]), float(x[3] - s["dh"] * float(x[2:] @ self._c))

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return _saturate(self._unsaturated(np.asarray(x, dtype=float))[0], self.torque_limit)

    def _unsaturated(self, x: Array) -> tuple[Array, tuple[Any, ...], float]:
        """``(u, the reference's phase values, dphi/dt)`` before saturation (scalar
        arithmetic on the 2-vectors: the controller runs at every stage of the ODE solver)."""
        g = self.phase_gains
        th_s, th_ns, w_s, w_ns = x.tolist()
        c0, c1 = self._c.tolist()
        values = self.reference.phase_values(th_s * c0 + th_ns * c1)
        _, u_ff, _, h, dh, _, v, _ = values
        dphi = w_s * c0 + w_ns * c1
        u = np.array(u_ff, dtype=float)
        u[self._hip] -= g.kp * (th_ns - h) + g.kd * (w_ns - dh * dphi)
        if self._full:
            u[0] -= g.kv * (dphi - v)
        return u, values, dphi

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        return self.value_and_jacobian(t, x)[1]

    def value_and_jacobian(self, t: float, x: ArrayLike) -> tuple[Array, Array]:
        """``(u, du/dx)`` in one reference lookup (the variational equations need both)."""
        u, values, dphi = self._unsaturated(np.asarray(x, dtype=float))
        g = self.phase_gains
        c0, c1 = self._c.tolist()
        _, _, du, _, dh, ddh, _, dv = values
        du_l = du.tolist()
        a = g.kp * dh + g.kd * ddh * dphi
        b = g.kd * dh
        rows = [[0.0, 0.0, 0.0, 0.0] for _ in du_l]
        du_h = du_l[self._hip]
        rows[self._hip] = [
            du_h * c0 + a * c0,
            du_h * c1 + a * c1 - g.kp,
            b * c0,
            b * c1 - g.kd,
        ]
        if self._full:
            k = g.kv * dv
            rows[0] = [du_l[0] * c0 + k * c0, du_l[0] * c1 + k * c1, -g.kv * c0, -g.kv * c1]
        out = np.array(rows)
        if self.torque_limit is not None:
            out[np.abs(u) > self.torque_limit] = 0.0
        return _saturate(u, self.torque_limit), out

    def __repr__(self) -> str:
        return f"PhaseTracking({self.reference.gait.name!r}, {self.phase_gains})"


def _check_limit(limit: float | None) -> float | None:
    if limit is None:
        return None
    if not (math.isfinite(limit) and limit > 0.0):
        raise ValueError(f"torque_limit must be a positive number of N m or None, got {limit}")
    return float(limit)


def _saturate(u: Array, limit: float | None) -> Array:
    """``clip(u, -limit, limit)``: actuator saturation (the feedback rows of ``du/dx``
    vanish where it is active)."""
    return u if limit is None else np.clip(u, -limit, limit)


def make_controller(
    name: str,
    reference: GaitReference | Gait,
    gains: PDGains | PhaseGains | LQRWeights | None = None,
    torque_limit: float | None = None,
    interpolation: str | None = None,
) -> Controller:
    """A controller of :data:`CONTROLLER_NAMES` over ``reference``.

    ``feedforward`` (time-indexed replay), ``feedforward-phase`` (phase-indexed replay),
    ``pd-time`` (:class:`TimePD`, gains :class:`PDGains`), ``phase``
    (:class:`PhaseTracking`, gains :class:`PhaseGains`), ``lqr-time``
    (:class:`TimeVaryingLQR`, gains from :func:`lqr_design` with the weights
    :class:`LQRWeights`). ``torque_limit`` [N m]
    saturates the feedback controllers' actuator torques (``|u_i| <= limit``; the
    feed-forward replays apply the gait's torques as they are). ``interpolation``
    (:data:`INTERPOLATIONS`) is the feed-forward torque of the time-indexed controllers
    (``feedforward``, ``pd-time``, ``lqr-time``; default :func:`default_interpolation`:
    DMOC's piecewise-constant torques for a DMOC gait, the spline otherwise); the
    phase-indexed ones take only ``"spline"`` (their default).
    """
    ref_gait = reference.gait if isinstance(reference, GaitReference) else reference
    if name in ("feedforward-phase", "phase"):
        _check_interpolation(interpolation or "spline", "phase")
    interpolation = interpolation or default_interpolation(ref_gait)
    if name == "feedforward":
        return FeedForward(reference, "time", interpolation)
    if name == "feedforward-phase":
        return FeedForward(reference, "phase")
    if name == "pd-time":
        if gains is not None and not isinstance(gains, PDGains):
            raise TypeError("pd-time needs PDGains")
        return TimePD(reference, gains, torque_limit, interpolation)
    if name == "phase":
        if gains is not None and not isinstance(gains, PhaseGains):
            raise TypeError("phase needs PhaseGains")
        return PhaseTracking(reference, gains, torque_limit)
    if name == "lqr-time":
        if gains is not None and not isinstance(gains, LQRWeights):
            raise TypeError("lqr-time needs LQRWeights")
        ref = reference if isinstance(reference, GaitReference) else GaitReference(reference)
        design = lqr_design(ref.gait, weights=gains, interpolation=interpolation)
        return TimeVaryingLQR(ref, design, torque_limit)
    raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}")


def reference_system(gait: Gait, params: CompassParameters | None = None) -> SimpleHybridSystem:
    """The compass biped a gait was made for, with the gait's actuation: its robot's model
    (:meth:`~compass_dmoc.gait_file.Gait.model`: a recorded URDF through Pinocchio, see
    :func:`~compass_dmoc.hybrid.system.compass_gait_system` for the routes; else the analytic
    compass of ``gait.params``), or the analytic compass of ``params`` when given."""
    if params is not None:
        return compass_gait_system(params, actuation=gait.actuation)
    return compass_gait_system(model=gait.model(), actuation=gait.actuation)


# --------------------------------------------------------------------------------------------
# Gain selection
# --------------------------------------------------------------------------------------------
@dataclass
class GainSearch:
    """Result of :func:`tune_gains`.

    Attributes
    ----------
    gains : the best gains found (PDGains or PhaseGains)
    spectral_radius : max |Floquet multiplier| of the closed loop with them
    initial_spectral_radius : with the starting gains (inf if no fixed point)
    evaluations : number of closed-loop fixed-point solves
    history : list of (log-gain vector, spectral radius) evaluated
    """

    gains: Any
    spectral_radius: float
    initial_spectral_radius: float
    evaluations: int
    history: list[tuple[list[float], float]] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "gains": self.gains.to_dict(),
            "spectral_radius": self.spectral_radius,
            "initial_spectral_radius": self.initial_spectral_radius,
            "evaluations": self.evaluations,
            "method": "Nelder-Mead on log-gains minimizing max |Floquet multiplier|",
        }


def _gain_vector(gains: PDGains | PhaseGains, actuation: str) -> Array:
    if isinstance(gains, PDGains):
        return np.array([*gains.kp, *gains.kd], dtype=float)
    vals = [gains.kp, gains.kd] + ([gains.kv] if actuation == "full" else [])
    return np.array(vals, dtype=float)


def _gains_from_vector(template: PDGains | PhaseGains, v: Array) -> PDGains | PhaseGains:
    if isinstance(template, PDGains):
        n = len(template.kp)
        return PDGains(kp=tuple(float(a) for a in v[:n]), kd=tuple(float(a) for a in v[n:]))
    kv = float(v[2]) if v.size > 2 else template.kv
    return PhaseGains(kp=float(v[0]), kd=float(v[1]), kv=kv)


def closed_loop_cycle(
    system: SimpleHybridSystem,
    controller: Controller,
    guess: ArrayLike,
    *,
    tol: float = 1e-10,
    max_iterations: int = 20,
) -> LimitCycle | None:
    """The closed-loop fixed point by Newton from ``guess``, or ``None`` if there is none."""
    try:
        return newton_limit_cycle(
            system, controller, guess, tol=tol, max_iterations=max_iterations, t_max=5.0
        )
    except LimitCycleError:
        return None


def tune_gains(
    gait: Gait,
    controller_name: str,
    initial: PDGains | PhaseGains | None = None,
    *,
    system: SimpleHybridSystem | None = None,
    max_evaluations: int = 40,
    gain_range: tuple[float, float] = (1.0, 1000.0),
    progress: Callable[[str], None] | None = None,
    interpolation: str | None = None,
    phase: str = "auto",
) -> GainSearch:
    r"""Pick tracking gains by minimizing the closed-loop spectral radius (documented search).

    The search variable is ``log k`` of every gain (``pd-time``: ``kp``, ``kd`` per actuated
    joint; ``phase``: ``kp``, ``kd`` and, fully actuated, ``kv``), clipped to
    ``gain_range``. The objective is ``rho(k) = max |lambda_i|`` of the closed-loop
    Poincare map at its fixed point (Newton from the gait's start state, exact Jacobian);
    a gain set without a fixed point scores ``10``. Nelder-Mead (SciPy) from ``initial``
    (the defaults) for at most ``max_evaluations`` fixed-point solves. The spectral radius
    is not smooth where two multipliers cross; Nelder-Mead does not need it to be.
    ``phase`` (:data:`PHASE_VARIABLES`) is the phase variable of the ``phase`` controller.
    """
    if controller_name not in ("pd-time", "phase"):
        raise ValueError(f"only 'pd-time' and 'phase' have gains, got {controller_name!r}")
    reference = GaitReference(gait, phase=phase)
    system = system or reference_system(gait)
    if initial is None:
        initial = (
            DEFAULT_PD_GAINS[gait.actuation]
            if controller_name == "pd-time"
            else default_phase_gains(reference)
        )
    lo, hi = math.log(gain_range[0]), math.log(gain_range[1])
    history: list[tuple[list[float], float]] = []

    def rho_of(logk: Array) -> float:
        k = np.exp(np.clip(logk, lo, hi))
        ctrl = make_controller(
            controller_name, reference, _gains_from_vector(initial, k), None, interpolation
        )
        cycle = closed_loop_cycle(system, ctrl, gait.start_state)
        r = 10.0 if cycle is None else float(np.max(np.abs(cycle.floquet_multipliers)))
        history.append(([float(a) for a in k], r))
        if progress is not None:
            progress(f"  gains {np.round(k, 2).tolist()}: rho = {r:.4f}")
        return r

    x0 = np.log(np.maximum(_gain_vector(initial, gait.actuation), gain_range[0]))
    rho0 = rho_of(x0)
    res = minimize(
        rho_of,
        x0,
        method="Nelder-Mead",
        options={"maxfev": max(1, max_evaluations - 1), "xatol": 1e-2, "fatol": 1e-4},
    )
    best = min(history, key=lambda item: item[1])
    gains = _gains_from_vector(initial, np.array(best[0]))
    del res
    return GainSearch(
        gains=gains,
        spectral_radius=best[1],
        initial_spectral_radius=rho0,
        evaluations=len(history),
        history=history,
    )


# --------------------------------------------------------------------------------------------
# Gain selection by LQR: periodic discrete-time Riccati on the lifted step-to-step map
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LQRWeights:
    """Weights of :func:`lqr_design` (continuous-time densities, scaled by the sub-step).

    Attributes
    ----------
    q : (4,) state weights on (theta_s, theta_ns, dtheta_s, dtheta_ns) errors
        [1/(rad^2 s), 1/(rad^2 s), s/rad^2, s/rad^2]
    r : input weight [1/(N^2 m^2 s)], the same for every actuator

    The defaults (errors of 0.01 rad or 0.1 rad/s cost as much as 1 N m) were picked on the
    interval-work optimum of the fully actuated gait (``optimal-full`` before the endpoint-
    power cost): rho 0.08 at a tracking cost within 1 % of the open-loop one;
    ``r = 0.01`` gives rho 1e-3 with twice the gains.
    """

    q: tuple[float, float, float, float] = (1.0e4, 1.0e4, 1.0e2, 1.0e2)
    r: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"q_state": list(self.q), "r_input": self.r}


#: Nominal orbits :func:`lqr_design` linearizes along.
LQR_ORBITS: tuple[str, ...] = ("cycle", "gait")


@dataclass
class LQRDesign:
    """Result of :func:`lqr_design`: time-varying LQR gains along one step.

    Attributes
    ----------
    times : (M,) s, step-clock times at which the gains are given (sub-interval midpoints)
    gains : (M, n_u, 4) N m/rad, N m s/rad; ``u = u_ff + K(t) (x_ref(t) - x)``
    state_times : (K,) s and states : (K, 4) rad, rad/s: the nominal orbit ``x_ref``
    segment_ends : (S,) s, ends of the pieces of ``x_ref`` (the torque knots and the
        step end): ``x_ref`` is interpolated piece by piece
    orbit : "cycle" (the open-loop limit cycle of the feed-forward torques) or "gait"
    step_time : s, duration of the nominal step
    riccati_periods : periods of the backward Riccati recursion until it was periodic
    converged : the recursion reached ``tol``
    predicted_multipliers : (3,) complex, eigenvalues of the LQR closed loop's linearized
        step-to-step map (largest modulus first; the fourth, structurally zero, dropped)
    open_loop_multipliers : (3,) complex, the same for ``K = 0`` (the feed-forward replay)
    weights : LQRWeights
    interpolation : feed-forward torque ("spline" or "piecewise-constant")
    """

    times: Array
    gains: Array
    state_times: Array
    states: Array
    segment_ends: Array
    orbit: str
    step_time: float
    riccati_periods: int
    converged: bool
    predicted_multipliers: NDArray[np.complex128]
    open_loop_multipliers: NDArray[np.complex128]
    weights: LQRWeights
    interpolation: str

    def pd_projection(self, actuation: str) -> PDGains:
        """Constant joint PD gains closest (least squares over the step) to ``K(t)``:
        ``kp_j = mean_t K_j(t)[:2] . (SA)_j / |(SA)_j|^2``, ``kd_j`` likewise with the rates.
        A summary of the LQR gains in the units of :class:`PDGains`, not a substitute."""
        sa = _actuated_rows(actuation)
        kbar = self.gains.mean(axis=0)
        norm = np.sum(sa * sa, axis=1)
        kp = np.sum(kbar[:, :2] * sa, axis=1) / norm
        kd = np.sum(kbar[:, 2:] * sa, axis=1) / norm
        return PDGains(kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd))

    def to_dict(self) -> dict[str, Any]:
        def gains_at(frac: float) -> list[list[float]]:
            i = min(int(frac * len(self.times)), len(self.times) - 1)
            return np.asarray(self.gains[i]).tolist()

        return {
            "method": "periodic discrete-time LQR (backward Riccati recursion over the lifted "
            "step, impact jump DR (I - f n^T / n.f)) on the linearization along the orbit",
            "orbit": self.orbit,
            "weights": self.weights.to_dict(),
            "interpolation": self.interpolation,
            "sub_intervals": int(len(self.times)),
            "riccati_periods": self.riccati_periods,
            "converged": self.converged,
            "gains_start_N_m_per_rad": gains_at(0.0),
            "gains_mid_step_N_m_per_rad": gains_at(0.5),
            "gains_mean_N_m_per_rad": np.asarray(self.gains.mean(axis=0)).tolist(),
            "gain_columns": ["theta_s", "theta_ns", "dtheta_s", "dtheta_ns"],
            "predicted_moduli": [float(abs(z)) for z in self.predicted_multipliers],
            "open_loop_predicted_moduli": [float(abs(z)) for z in self.open_loop_multipliers],
        }


def _zoh(a: Array, b: Array, h: float) -> tuple[Array, Array]:
    """Zero-order-hold discretization ``(expm(A h), int_0^h expm(A s) ds B)``."""
    from scipy.linalg import expm

    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = expm(big * h)
    return e[:n, :n], e[:n, n:]


def _piecewise_quintic(times: Array, states: Array, ends: Array) -> PPoly:
    """``states`` (K, d) at ``times`` interpolated piece by piece between the ``ends`` (a
    quintic per piece through its samples, ends included), joined into one PPoly."""
    cs, xs = [], []
    lo = float(times[0])
    for hi in ends:
        sel = (times >= lo - 1e-15) & (times <= hi + 1e-15)
        pp = _quintic(times[sel], states[sel])
        cs.append(pp.c)
        xs.append(pp.x[:-1])
        lo = float(hi)
    xs.append(np.array([float(ends[-1])]))
    return PPoly(np.concatenate(cs, axis=1), np.concatenate(xs))


def lqr_design(
    gait: Gait,
    *,
    system: SimpleHybridSystem | None = None,
    weights: LQRWeights | None = None,
    interpolation: str | None = None,
    orbit: str = "cycle",
    sub_intervals: int | None = None,
    max_periods: int = 500,
    tol: float = 1e-10,
) -> LQRDesign:
    r"""Time-varying LQR gains that make a gait the attractor of a time-indexed tracker.

    Nominal orbit ``x_ref(t)``, ``t in [0, T]`` (``orbit``):

    * ``"cycle"`` (default): the limit cycle of the open-loop replay of the gait's torques
      (:class:`FeedForward`, Newton on the Poincare map, which finds it stable or not). It
      is an exact periodic solution of the continuous hybrid system, so the tracker's
      feedback vanishes on it: the closed loop walks the same cycle at the same cost of
      transport as the replay, only stabilized. A DMOC gait's nodes differ from it by the
      discretization error (0.03 rad/s on the interval-work optimum, N = 24);
    * ``"gait"``: the gait's own nodes (``T`` its step time); falls back to this when the
      replay has no limit cycle.

    Linearize along the orbit: on each of ``M`` sub-intervals ``[s_i, s_{i+1}]`` (every
    torque interval cut into ``sub_intervals`` pieces, default ``ceil(200 / N)``) the
    deviation ``e = x - x_ref`` obeys ``de/dt = A e + B v`` (``A = F_x``, ``B = F_u`` at
    the orbit and the feed-forward torque at the midpoint), discretized by zero-order
    hold, ``e_{i+1} = Phi_i e_i + Gamma_i v_i``. The heel strike maps the deviation at the
    nominal impact time to the deviation after the reset (the step clock restarts there):

    .. math::

        e^+ = J e^-, \qquad J = DR\,\Big(I - \frac{f^- n^T}{n^T f^-}\Big),

    ``n = dH/dx`` and ``f^-`` the vector field at the nominal pre-impact state: the lifted
    step-to-step map of the linearized Poincare map (with ``v = 0`` its eigenvalues are
    the open-loop Floquet multipliers, up to the sub-step discretization). The
    discrete-time LQR ``min sum_i e_i^T Q h_i e_i + v_i^T R h_i v_i`` over infinitely many
    steps has the periodic Riccati solution

    .. math::

        P_M = J^T P_0 J, \qquad K_i = (R h_i + \Gamma_i^T P_{i+1} \Gamma_i)^{-1}
        \Gamma_i^T P_{i+1} \Phi_i, \qquad
        P_i = Q h_i + \Phi_i^T P_{i+1} (\Phi_i - \Gamma_i K_i),

    iterated backward over whole steps until ``P_0`` repeats to ``tol`` (relative).
    :class:`TimeVaryingLQR` applies ``v = -K(t) e`` with ``K(t)`` a smooth spline through
    the ``K_i`` at the sub-interval midpoints. ``interpolation`` defaults to
    :func:`default_interpolation`.
    """
    reference = GaitReference(gait)
    system = system or reference_system(gait)
    weights = weights or LQRWeights()
    interpolation = _check_interpolation(interpolation or default_interpolation(gait))
    if orbit not in LQR_ORBITS:
        raise ValueError(f"orbit must be one of {', '.join(LQR_ORBITS)}, got {orbit!r}")
    if sub_intervals is None:
        sub_intervals = max(1, math.ceil(200 / gait.intervals))
    if sub_intervals < 1:
        raise ValueError(f"sub_intervals must be >= 1, got {sub_intervals}")
    piecewise = interpolation == "piecewise-constant"

    def u_ff(t: float) -> Array:
        return reference.interval_input(t) if piecewise else reference.input(t)

    cycle = None
    if orbit == "cycle":
        cycle = closed_loop_cycle(
            system, FeedForward(reference, "time", interpolation), gait.start_state
        )
        if cycle is None:
            orbit = "gait"
    # pieces of the orbit: with piecewise-constant torques the orbit's acceleration jumps
    # at the knots, so it is interpolated knot to knot; a spline torque gives a smooth orbit
    t_end = float(cycle.step_time) if cycle is not None else float(gait.step_time)
    if piecewise:
        ends = np.array([*(float(t) for t in gait.time[1:] if t < t_end - 1e-9), t_end])
        per_piece = sub_intervals
    else:
        ends = np.array([t_end])
        per_piece = sub_intervals * gait.intervals
    starts = np.concatenate([[0.0], ends[:-1]])

    def grid(n: int) -> Array:
        frac = np.arange(n) / n
        pieces = [a + frac * (b - a) for a, b in zip(starts, ends, strict=True)]
        return np.concatenate([*pieces, ends[-1:]])

    samples = grid(max(5, per_piece))  # >= 6 points per piece for a quintic
    if cycle is not None:
        states = np.asarray(cycle.interval.state(samples))
        x_minus = np.asarray(cycle.pre_impact, dtype=float)
    else:
        states = np.array([np.concatenate(reference.state(t)) for t in samples])
        x_minus = gait.end_state
    orbit_pp = _ScalarPPoly(_piecewise_quintic(samples, states, ends))
    lqr_grid = grid(per_piece)
    q_mat = np.diag(np.asarray(weights.q, dtype=float))
    phis, gammas, mids, hs = [], [], [], []
    for a, b in zip(lqr_grid[:-1], lqr_grid[1:], strict=True):
        mid, h = 0.5 * (a + b), b - a
        fx, fu = system.vector_field_jacobian(orbit_pp.eval(mid)[0], u_ff(mid))
        phi, gam = _zoh(np.asarray(fx), np.asarray(fu), h)
        phis.append(phi)
        gammas.append(gam)
        mids.append(mid)
        hs.append(h)
    f_minus = np.asarray(system.vector_field(x_minus, u_ff(t_end)), dtype=float)
    n_vec = np.asarray(system.unilateral_constraint_gradient(x_minus), dtype=float)
    jump = np.asarray(system.reset_jacobian(x_minus), dtype=float) @ (
        np.eye(4) - np.outer(f_minus, n_vec) / float(n_vec @ f_minus)
    )
    n_u = gammas[0].shape[1]
    r_mat = weights.r * np.eye(n_u)
    p0 = q_mat.copy()
    gains = np.zeros((len(phis), n_u, 4))
    converged, periods = False, 0
    while periods < max_periods:
        periods += 1
        p = jump.T @ p0 @ jump
        for i in range(len(phis) - 1, -1, -1):
            phi, gam, h = phis[i], gammas[i], hs[i]
            pg = p @ gam
            k_i = np.linalg.solve(r_mat * h + gam.T @ pg, pg.T @ phi)
            gains[i] = k_i
            p = q_mat * h + phi.T @ p @ (phi - gam @ k_i)
            p = 0.5 * (p + p.T)
        change = float(np.max(np.abs(p - p0)) / max(1.0, float(np.max(np.abs(p)))))
        p0 = p
        if change < tol:
            converged = True
            break

    def step_map(k: Array) -> NDArray[np.complex128]:
        m = np.eye(4)
        for i in range(len(phis)):
            m = (phis[i] - gammas[i] @ k[i]) @ m
        ev = np.asarray(np.linalg.eigvals(jump @ m), dtype=complex)
        return np.asarray(ev[np.argsort(-np.abs(ev))][:3], dtype=np.complex128)

    return LQRDesign(
        times=np.asarray(mids),
        gains=gains,
        state_times=samples,
        states=states,
        segment_ends=ends,
        orbit=orbit,
        step_time=t_end,
        riccati_periods=periods,
        converged=converged,
        predicted_multipliers=step_map(gains),
        open_loop_multipliers=step_map(np.zeros_like(gains)),
        weights=weights,
        interpolation=interpolation,
    )


class TimeVaryingLQR:
    r"""Feed-forward plus time-varying LQR state feedback (:func:`lqr_design`),

    .. math::

        u = u_\mathrm{ff}(t) + K(t)\,(x_\mathrm{ref}(t) - x), \qquad du/dx = -K(t),

    ``x_ref`` the design's nominal orbit (interpolated piece by piece between the torque
    knots), ``K(t)`` a C4 spline through the design's gains, both continued past the ends
    as the reference signals. ``u_ff`` interpolated as the design's ``interpolation``
    (then :attr:`breakpoints` are the knots and the orbit's piece ends). Name
    ``"lqr-time"``.
    """

    name = "lqr-time"

    def __init__(
        self,
        reference: GaitReference | Gait,
        design: LQRDesign,
        torque_limit: float | None = None,
    ) -> None:
        self.reference = (
            reference if isinstance(reference, GaitReference) else GaitReference(reference)
        )
        self.actuation = self.reference.gait.actuation
        self.design = design
        self.interpolation = design.interpolation
        self.torque_limit = _check_limit(torque_limit)
        self._piecewise = design.interpolation == "piecewise-constant"
        # the orbit's pieces join with a kink at the knots: integrate knot to knot always
        self.breakpoints: Array | None = np.unique(
            np.concatenate([design.segment_ends[:-1], self.reference.interior_knots])
            if self._piecewise
            else design.segment_ends[:-1]
        )
        self._k = _ScalarPPoly(_quintic(design.times, design.gains))
        self._x = _ScalarPPoly(
            _piecewise_quintic(design.state_times, design.states, design.segment_ends)
        )
        self._shape = design.gains.shape[1:]

    @property
    def gains(self) -> dict[str, Any]:
        return {**self.design.to_dict(), "torque_limit_N_m": self.torque_limit}

    def gain(self, t: float) -> Array:
        """``K(t)`` (n_u, 4)."""
        return self._k.eval(t)[0].reshape(self._shape)

    def orbit(self, t: float) -> Array:
        """``x_ref(t)`` (4,) rad, rad/s."""
        return self._x.eval(t)[0]

    def _unsaturated(self, t: float, x: Array, gain: Array | None = None) -> Array:
        u_ff = self.reference.interval_input(t) if self._piecewise else self.reference.input(t)
        k = self.gain(t) if gain is None else gain
        return np.asarray(u_ff + k @ (self.orbit(t) - x))

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return _saturate(self._unsaturated(t, np.asarray(x, dtype=float)), self.torque_limit)

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        return self.value_and_jacobian(t, x)[1]

    def value_and_jacobian(self, t: float, x: ArrayLike) -> tuple[Array, Array]:
        """``(u, du/dx)`` with one lookup of ``K(t)`` (the variational equations need both)."""
        k = self.gain(t)
        u = self._unsaturated(t, np.asarray(x, dtype=float), k)
        jac = -k
        if self.torque_limit is not None:
            jac[np.abs(u) > self.torque_limit] = 0.0
        return _saturate(u, self.torque_limit), np.asarray(jac)

    def __repr__(self) -> str:
        return f"TimeVaryingLQR({self.reference.gait.name!r}, {self.design.weights})"


def gains_dict(controller: Controller) -> dict[str, Any]:
    """The gains of a controller of this module as named fields (empty for feed-forward)."""
    g = getattr(controller, "gains", None)
    return dict(g) if isinstance(g, dict) else {}


__all__ = [
    "CONTROLLER_NAMES",
    "DEFAULT_PD_GAINS",
    "DEFAULT_LINEAR_PHASE_GAINS",
    "DEFAULT_PHASE_GAINS",
    "FeedForward",
    "GainSearch",
    "GaitReference",
    "PDGains",
    "PhaseGains",
    "PhaseTracking",
    "GaitReferenceError",
    "DMOC_PRODUCERS",
    "INTERPOLATIONS",
    "LQRDesign",
    "LQRWeights",
    "LQR_ORBITS",
    "PHASE_CLAMP",
    "PHASE_FADE",
    "PHASE_VARIABLES",
    "TimePD",
    "TimeVaryingLQR",
    "closed_loop_cycle",
    "default_interpolation",
    "default_phase_gains",
    "gains_dict",
    "lqr_design",
    "make_controller",
    "max_margin_phase_slope",
    "reference_system",
    "tune_gains",
    "with_actuation",
]

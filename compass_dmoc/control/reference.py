r"""The reference a controller replays or tracks: a :class:`~compass_dmoc.gait_file.Gait`
as smooth time and phase signals (:class:`GaitReference`), and the hybrid system it was
made for (:func:`reference_system`).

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
  This is the replay :func:`compass_dmoc.analysis.validation.validate_gait` uses. On a coarse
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
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import PchipInterpolator, PPoly, make_interp_spline

from ..conventions import Actuation, input_map
from ..gait_file import Gait
from ..hybrid import SimpleHybridSystem, compass_gait_system
from ..parameters import CompassParameters

Array = NDArray[Any]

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


class ScalarPPoly:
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
    is), or None if their breakpoints differ: one :class:`ScalarPPoly` lookup then serves
    all of them."""
    if any(not np.array_equal(p.x, polys[0].x) for p in polys[1:]):
        return None
    k = max(int(p.c.shape[0]) for p in polys)
    parts = []
    for p in polys:
        c = np.asarray(p.c, dtype=float).reshape(p.c.shape[0], p.c.shape[1], -1)
        parts.append(np.concatenate([np.zeros((k - c.shape[0],) + c.shape[1:]), c]))
    return PPoly(np.concatenate(parts, axis=2), polys[0].x)


def quintic_spline(x: Array, y: Array, natural: bool = False) -> PPoly:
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

    phase_variable: str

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
            quintic_spline(t, impulse).derivative(),
            quintic_spline(t, gait.q),
            quintic_spline(t, gait.dq),
        )
        self._u = ScalarPPoly(u_pp)
        self._knots = [float(v) for v in t]
        self._ubar = np.asarray(ubar, dtype=float)
        self._q = ScalarPPoly(q_pp)
        self._dq = ScalarPPoly(dq_pp)
        # a controller's signals at one time in one lookup: (u, q, dq) in time, (u_phase, q,
        # dq) in phase below (None where the breakpoints differ)
        signals = _stacked(u_pp, q_pp, dq_pp)
        self._time_signals = ScalarPPoly(signals) if signals is not None else None
        self.phase_slope = 0.0
        self.phase_margin = math.nan
        self.phase_error = ""
        self._tau: ScalarPPoly | None = None
        self._choose_phase_variable(phase, phase_slope)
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
            tau = quintic_spline(-phi, t)
            fine = np.linspace(-phi[0], -phi[-1], 20 * gait.intervals + 1)
            if np.any(tau.derivative()(fine) <= 0.0):
                # a quintic overshoots on this gait's nodes: the monotone C1 PCHIP instead
                # (slower to integrate: its second derivative jumps at every node)
                pchip = PchipInterpolator(-phi, t)
                tau = PPoly(pchip.c, pchip.x)
            self._tau = ScalarPPoly(tau)
        # phase-indexed feed-forward (module docstring): the stance phase replays the
        # time signal; the linear phase the natural area-preserving spline
        self._u_phase = self._u
        u_phase_pp = u_pp
        if self.phase_variable == "linear":
            u_phase_pp = quintic_spline(t, impulse, natural=True).derivative()
            self._u_phase = ScalarPPoly(u_phase_pp)
        signals = _stacked(u_phase_pp, q_pp, dq_pp)
        self._phase_signals = ScalarPPoly(signals) if signals is not None else None
        self._phi_range = (float(phi[-1]), float(phi[0]))

    def _choose_phase_variable(self, phase: str, phase_slope: float | None) -> None:
        """Set :attr:`phase_variable`, :attr:`phase_slope`, :attr:`phase_margin` and
        :attr:`phase_error` for the requested ``phase`` and ``phase_slope`` (module
        docstring: ``"auto"`` takes the stance angle when it decreases strictly)."""
        gait = self.gait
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
    def _require_phase(self) -> ScalarPPoly:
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


#: Gait producers whose inputs are DMOC interval averages by definition.
DMOC_PRODUCERS: tuple[str, ...] = ("compass_dmoc.dmoc", "compass_dmoc.hybrid_dmoc")


def default_interpolation(gait: Gait) -> str:
    """The faithful replay of ``gait``'s torques: ``"piecewise-constant"`` for a DMOC gait
    (``meta["producer"]`` in :data:`DMOC_PRODUCERS`: its inputs ARE the interval averages),
    ``"spline"`` for a sampled continuous-time gait (a limit cycle written with
    :meth:`~compass_dmoc.hybrid.limit_cycle.LimitCycle.to_gait`, whose torque is smooth)."""
    return "piecewise-constant" if gait.meta.get("producer") in DMOC_PRODUCERS else "spline"


def check_interpolation(interpolation: str, index: str = "time") -> str:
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


def reference_system(gait: Gait, params: CompassParameters | None = None) -> SimpleHybridSystem:
    """The compass biped a gait was made for, with the gait's actuation: its robot's model
    (:meth:`~compass_dmoc.gait_file.Gait.model`: a recorded URDF through Pinocchio, see
    :func:`~compass_dmoc.hybrid.system.compass_gait_system` for the routes; else the analytic
    compass of ``gait.params``), or the analytic compass of ``params`` when given."""
    if params is not None:
        return compass_gait_system(params, actuation=gait.actuation)
    return compass_gait_system(model=gait.model(), actuation=gait.actuation)

r"""The controllers that replay or track a reference: feed-forward, joint PD in time,
virtual-constraint tracking in phase; an optional torque limit saturates them.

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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import Actuation
from ..gait_file import Gait
from .gains import DEFAULT_PD_GAINS, PDGains, PhaseGains, actuated_rows, default_phase_gains
from .reference import GaitReference, GaitReferenceError, check_interpolation

Array = NDArray[Any]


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
        self.interpolation = check_interpolation(interpolation, index)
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
        self.interpolation = check_interpolation(interpolation)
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
        self.torque_limit = check_torque_limit(torque_limit)
        sa = actuated_rows(self.actuation)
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
        return saturate(self._unsaturated(t, np.asarray(x, dtype=float)), self.torque_limit)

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
        self.torque_limit = check_torque_limit(torque_limit)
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
        return saturate(self._unsaturated(np.asarray(x, dtype=float))[0], self.torque_limit)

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
        return saturate(u, self.torque_limit), out

    def __repr__(self) -> str:
        return f"PhaseTracking({self.reference.gait.name!r}, {self.phase_gains})"


def check_torque_limit(limit: float | None) -> float | None:
    if limit is None:
        return None
    if not (math.isfinite(limit) and limit > 0.0):
        raise ValueError(f"torque_limit must be a positive number of N m or None, got {limit}")
    return float(limit)


def saturate(u: Array, limit: float | None) -> Array:
    """``clip(u, -limit, limit)``: actuator saturation (the feedback rows of ``du/dx``
    vanish where it is active)."""
    return u if limit is None else np.clip(u, -limit, limit)

"""Initial guesses of the periodic-gait NLP: the controlled-symmetries limit cycle, the
passive walker, the straight line, and the transformations that move a gait onto
another actuation (:func:`hip_only`), slope (:func:`on_slope`) or step-time range
(:func:`inside_step_time`)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..control.symmetries import controlled_symmetries_limit_cycle
from ..conventions import Actuation, input_map
from ..gait_file import Gait
from ..hybrid.limit_cycle import passive_limit_cycle
from ..ocp.settings import GaitBounds
from ..parameters import PAPER_GAMMA, CompassParameters


@lru_cache(maxsize=8)
def _cs_gait(params: CompassParameters) -> Gait:
    return controlled_symmetries_limit_cycle(
        params.with_(slope=0.0), PAPER_GAMMA, actuation="full"
    ).to_gait(200, "controlled-symmetries")


def controlled_symmetries_guess(params: CompassParameters | None = None) -> Gait:
    """The controlled-symmetries limit cycle (full actuation, 200 intervals): the default
    initial guess (the paper's)."""
    return _cs_gait(params or CompassParameters())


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
    """The passive walker's limit cycle down ``slope`` (:func:`compass_dmoc.hybrid.limit_cycle.
    passive_limit_cycle`), placed on the ground of ``params`` by :func:`on_slope`, as a
    hip-only gait with zero torque: a natural underactuated guess (an exact periodic orbit
    of the hip-only biped on that slope; the gravity work ``W d sin(slope)`` per step
    is what the hip must supply on the target ground)."""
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


def linear_guess(gait: Gait) -> Gait:
    """Straight line in configuration space between the gait's boundary configurations,
    constant velocity ``(q_N - q_0)/T`` inside, the gait's boundary velocities, zero torque
    (the paper's heuristic when no good guess is at hand)."""
    s = (gait.time / gait.step_time)[:, None]
    q = (1 - s) * gait.q[0] + s * gait.q[-1]
    dq = np.repeat(((gait.q[-1] - gait.q[0]) / gait.step_time)[None, :], gait.time.size, 0)
    dq[0], dq[-1] = gait.dq[0], gait.dq[-1]
    return Gait("linear", gait.time, q, dq, np.zeros_like(gait.u), gait.actuation, gait.params)


def crossing_fraction(gait: Gait) -> float:
    """Fraction of the step [0, 1] at which the swing leg passes the stance leg: the last
    sign change of ``th_s - th_ns`` from > 0 to <= 0, linearly interpolated between samples
    (0 if the legs never cross)."""
    diff = gait.q[:, 0] - gait.q[:, 1]
    s = gait.time / gait.step_time
    ahead = np.flatnonzero((diff[:-1] > 0.0) & (diff[1:] <= 0.0))
    if not ahead.size:
        return 0.0
    k = int(ahead[-1])
    w = diff[k] / (diff[k] - diff[k + 1])
    return float(s[k] + w * (s[k + 1] - s[k]))


def crossing_shifted(gait: Gait, fraction: float) -> Gait:
    r"""``gait`` re-timed so that its legs cross at ``fraction`` of the step.

    With the strict foot clearance (``scuff_depth = 0``) the NLP's half-planes fix the node
    after which the swing leg is ahead (:class:`PeriodicGaitProblem`'s ``crossing_node``,
    taken from the guess), so where a guess crosses selects the problem: moving the crossing
    is a search dimension that seeds of one timing never reach. The warp of normalized time
    is piecewise linear, ``psi(0) = 0``, ``psi(fraction) = s_c`` (the gait's own crossing,
    :func:`crossing_fraction`), ``psi(1) = 1``: ``q'(t) = q(T psi(t/T))``, ``dq'(t) = psi'
    dq(T psi(t/T))``, ``u'(t) = u(T psi(t/T))``. Same step time, boundary configurations and
    path; boundary velocities scaled by ``psi'`` at each end.
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"crossing fraction must be in (0, 1), got {fraction}")
    sc = crossing_fraction(gait)
    if not 0.0 < sc < 1.0:
        raise ValueError(f"gait {gait.name!r} has no crossing of the legs to move")
    t = gait.time
    s = t / gait.step_time
    before = s <= fraction
    psi = np.where(before, s * sc / fraction, sc + (s - fraction) * (1 - sc) / (1 - fraction))
    rate = np.where(before, sc / fraction, (1 - sc) / (1 - fraction))
    tp = psi * gait.step_time

    def at(values: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tp, t, values[:, i]) for i in range(values.shape[1])], 1)

    return Gait(f"{gait.name} (legs cross at {fraction:.3f} T)", t, at(gait.q),
                at(gait.dq) * rate[:, None], at(gait.u), gait.actuation, gait.params,
                dict(gait.meta))  # fmt: skip

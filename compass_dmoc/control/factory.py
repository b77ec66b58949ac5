r"""The controllers by name (:data:`CONTROLLER_NAMES`, :func:`make_controller`)."""

from __future__ import annotations

from ..gait_file import Gait
from ..hybrid.system import Controller
from .feedback import FeedForward, PhaseTracking, TimePD
from .gains import PDGains, PhaseGains
from .lqr import LQRWeights, TimeVaryingLQR, lqr_design
from .reference import GaitReference, check_interpolation, default_interpolation

#: Controller names accepted by :func:`make_controller` (and the ``stability`` command).
CONTROLLER_NAMES: tuple[str, ...] = (
    "feedforward",
    "feedforward-phase",
    "pd-time",
    "phase",
    "lqr-time",
)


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
        check_interpolation(interpolation or "spline", "phase")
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

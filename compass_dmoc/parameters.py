"""Physical parameters of the compass biped (defaults: the paper's runs)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any


class ParameterError(ValueError):
    """A physical or numerical parameter is outside its valid range."""


@dataclass(frozen=True)
class CompassParameters:
    """Masses, lengths, gravity and ground slope.

    Attributes
    ----------
    mass_leg : kg
        Mass ``m`` of each leg.
    mass_hip : kg
        Hip point mass ``M``.
    leg_length : m
        Leg length ``l`` (foot to hip axis).
    gravity : m/s^2
        Gravitational acceleration ``g`` (the paper: 9.8).
    slope : rad
        Ground slope, positive downhill in the walking direction (+x). Angles stay
        measured from the gravity vertical; the slope enters only through the ground.
    leg_com : m or None
        Distance ``a`` of each leg's centre of mass from its foot, along the leg, in
        ``[0, l]``; ``None`` (the paper's robot) means mid-leg, ``a = l/2``, and stays
        mid-leg when ``leg_length`` changes.
    leg_inertia : kg m^2
        Rotational inertia ``I_c >= 0`` of each leg about its centre of mass, about the
        joint axis (0: the paper's point masses; ``m l^2/12``: a uniform rod).

    Goswami's general compass: with ``b = l - a`` the centre of mass lies ``b`` below the
    hip; ``a = b = l/2, I_c = 0`` is the paper's Table I.
    """

    mass_leg: float = 5.0
    mass_hip: float = 10.0
    leg_length: float = 1.0
    gravity: float = 9.8
    slope: float = 0.0
    leg_com: float | None = None
    leg_inertia: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_leg", "mass_hip", "leg_length", "gravity"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.slope) and abs(self.slope) < math.pi / 4):
            raise ParameterError(
                f"slope must be finite and within (-pi/4, pi/4) rad, got {self.slope!r}"
            )
        a = self.leg_com
        if a is not None and not (
            isinstance(a, (int, float)) and math.isfinite(a) and 0.0 <= a <= self.leg_length
        ):
            raise ParameterError(
                f"leg_com (centre of mass from the foot) must be within [0, leg_length = "
                f"{self.leg_length}] m, got {a!r}"
            )
        i_c = self.leg_inertia
        if not (isinstance(i_c, (int, float)) and math.isfinite(i_c) and i_c >= 0.0):
            raise ParameterError(f"leg_inertia must be a finite number >= 0 kg m^2, got {i_c!r}")

        if self.com_from_hip == 0.0 and i_c == 0.0:
            raise ParameterError(
                "leg_com = leg_length with leg_inertia = 0 leaves the swing leg no inertia "
                "about the hip (a singular mass matrix); move the centre of mass or add inertia"
            )

    @property
    def com_from_foot(self) -> float:
        """``a`` [m]: each leg's centre of mass from its foot (``l/2`` when unset)."""
        return 0.5 * self.leg_length if self.leg_com is None else float(self.leg_com)

    @property
    def com_from_hip(self) -> float:
        """``b = l - a`` [m]: each leg's centre of mass from the hip."""
        return self.leg_length - self.com_from_foot

    @property
    def total_mass(self) -> float:
        """``M + 2 m`` [kg]."""
        return self.mass_hip + 2.0 * self.mass_leg

    @property
    def weight(self) -> float:
        """``W = (M + 2 m) g`` [N]."""
        return self.total_mass * self.gravity

    def with_(self, **changes: Any) -> CompassParameters:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Named fields, SI units; ``leg_com`` only when set (``CompassParameters(**d)``
        rebuilds the same parameters)."""
        return {k: float(v) for k, v in asdict(self).items() if v is not None}


#: The paper's controlled-symmetries angle gamma [rad].
PAPER_GAMMA: float = math.pi / 50

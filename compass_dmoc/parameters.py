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
        Point mass ``m`` of each leg, at mid-leg.
    mass_hip : kg
        Hip point mass ``M``.
    leg_length : m
        Leg length ``l``.
    gravity : m/s^2
        Gravitational acceleration ``g`` (the paper: 9.8).
    slope : rad
        Ground slope, positive downhill in the walking direction (+x). Angles stay
        measured from the gravity vertical; the slope enters only through the ground.
    """

    mass_leg: float = 5.0
    mass_hip: float = 10.0
    leg_length: float = 1.0
    gravity: float = 9.8
    slope: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_leg", "mass_hip", "leg_length", "gravity"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.slope) and abs(self.slope) < math.pi / 4):
            raise ParameterError(
                f"slope must be finite and within (-pi/4, pi/4) rad, got {self.slope!r}"
            )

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
        """Named fields, SI units."""
        return {k: float(v) for k, v in asdict(self).items()}


#: The paper's controlled-symmetries angle gamma [rad].
PAPER_GAMMA: float = math.pi / 50

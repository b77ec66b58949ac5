r"""Controlled symmetries (Spong & Bullo), the paper's Sec. III controller, and its gait.

``u = B^{-1}(N(theta) - N(theta - gamma))`` shapes the potential so that the closed loop is
the passive walker on a ground ``gamma`` steeper (:class:`ControlledSymmetries`);
:func:`controlled_symmetries_limit_cycle` finds its limit cycle (the paper: flat ground,
``gamma = pi/50``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import Actuation, input_map
from ..hybrid.limit_cycle import LimitCycle, find_limit_cycle
from ..hybrid.system import compass_gait_system
from ..model import CompassModel
from ..parameters import PAPER_GAMMA, CompassParameters

Array = NDArray[np.float64]


class ControlledSymmetries:
    r"""Controlled symmetries (Spong & Bullo): ``u = B^{-1} d/dtheta (V - V o Psi_gamma)(theta)``.

    ``Psi_gamma(theta) = (th_s - gamma, th_ns - gamma)`` rotates the world by ``gamma``, so

    .. math::

        B u = N(\theta) - N(\theta - \gamma),

    and the closed loop ``M qdd + C qd + N(theta - gamma) = 0`` is the passive walker on a
    ground ``gamma`` steeper, in the angles ``theta - gamma`` (``M`` depends only on
    ``th_s - th_ns``). ``du/dx = B^{-1} (dN/dtheta(theta) - dN/dtheta(theta - gamma), 0)``.

    Parameters
    ----------
    model : CompassModel
        Supplies ``N = dV/dtheta`` and ``dN/dtheta`` (``gravity``, ``gravity_jacobian``).
    gamma : rad
        Rotation of the world (the paper: pi/50); positive mimics a downhill slope.
    actuation : Actuation
        ``generalized`` (``B = I``, the paper) or ``full`` (ankle and hip torques,
        ``B = A^T``). Hip-only actuation cannot realize an arbitrary generalized force
        (``B`` is 2 x 1) and is refused.
    """

    name = "controlled-symmetries"

    def __init__(
        self,
        model: CompassModel,
        gamma: float,
        actuation: Actuation | str = Actuation.GENERALIZED,
    ) -> None:
        act = Actuation(actuation)
        if act is Actuation.UNDER:
            raise ValueError(
                "controlled symmetries needs an invertible input map B (2 x 2): use actuation "
                "'generalized' or 'full'; with the hip torque alone (B = A^T[:, 1:]) the "
                "potential-shaping force N(theta) - N(theta - gamma) is not realizable"
            )
        gamma = float(gamma)
        if not np.isfinite(gamma) or abs(gamma) >= 0.5 * np.pi:
            raise ValueError(f"gamma must be finite with |gamma| < pi/2 rad, got {gamma!r}")
        self.model = model
        self.gamma = gamma
        self.actuation = act.value
        self._b_inv = np.linalg.inv(input_map(act))

    def generalized_force(self, x: ArrayLike) -> Array:
        """``tau = N(theta) - N(theta - gamma)`` (2,) [N m]."""
        q = np.asarray(x, dtype=float)[:2]
        return np.asarray(self.model.gravity(q) - self.model.gravity(q - self.gamma), dtype=float)

    def __call__(self, t: float, x: ArrayLike) -> Array:
        return self._b_inv @ self.generalized_force(x)

    def jacobian(self, t: float, x: ArrayLike) -> Array:
        """``du/dx`` (2, 4): ``B^{-1} [dN/dq(q) - dN/dq(q - gamma), 0]``."""
        q = np.asarray(x, dtype=float)[:2]
        grav_jac = self.model.gravity_jacobian
        out = np.zeros((2, 4))
        out[:, :2] = self._b_inv @ (grav_jac(q) - grav_jac(q - self.gamma))
        return out

    def equivalent_passive_slope(self, slope: float) -> float:
        """The passive walker on the ground ``gamma`` steeper: ``slope + gamma`` [rad]."""
        return float(slope + self.gamma)

    def __repr__(self) -> str:
        return f"ControlledSymmetries(gamma={self.gamma!r}, actuation={self.actuation!r})"


def controlled_symmetries_limit_cycle(
    params: CompassParameters | None = None,
    gamma: float = PAPER_GAMMA,
    *,
    actuation: str = "generalized",
    model: Any = None,
    guess: ArrayLike | None = None,
) -> LimitCycle:
    """The controlled-symmetries gait (the paper's defaults: flat ground, gamma = pi/50).

    ``u = B^{-1}(N(theta) - N(theta - gamma))`` (:class:`ControlledSymmetries`).
    """
    system = compass_gait_system(params, model=model, actuation=actuation)
    controller = ControlledSymmetries(system.model, gamma, actuation=actuation)
    return find_limit_cycle(system, controller, guess)


__all__ = ["ControlledSymmetries", "controlled_symmetries_limit_cycle"]

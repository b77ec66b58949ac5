r"""The robot: Lagrangian models of the compass biped, ``L = 1/2 dq^T M(q) dq - V(q)``.

One interface (:class:`~compass_dmoc.model.protocol.CompassModel`), two implementations,
both in the absolute angles ``q = (theta_s, theta_ns)`` of :mod:`compass_dmoc.conventions`
and for a single state (``q`` of shape ``(2,)``) or a batch (``(..., 2)``):

* :mod:`~compass_dmoc.model.pinocchio` -- a compass-walker URDF (the generated one of
  :mod:`~compass_dmoc.model.urdf`, or the user's, :func:`load_compass_urdf` and
  :mod:`~compass_dmoc.model.loading`, which identifies the general compass in it) through
  Pinocchio (``crba``, ``computeGeneralizedGravity``, ``aba``, ``impulseDynamics``).
* :mod:`~compass_dmoc.model.analytic` -- the closed form of Goswami's general compass
  (Ames & Gregg's Table I, the paper's reference [2], when ``a = b = l/2, I_c = 0``),
  vectorized over leading batch axes and with exact derivatives of every order the
  discrete mechanics needs.
"""

from .analytic import AnalyticCompassModel, CompassCoefficients
from .loading import URDFModelError
from .pinocchio import PinocchioCompassModel, load_compass_urdf
from .protocol import CompassModel, coriolis_force, forward_dynamics, total_energy

__all__ = [
    "AnalyticCompassModel",
    "CompassCoefficients",
    "CompassModel",
    "PinocchioCompassModel",
    "URDFModelError",
    "coriolis_force",
    "forward_dynamics",
    "load_compass_urdf",
    "total_energy",
]

"""compass_dmoc: Discrete Mechanics and Optimal Control for the compass gait biped.

Modules, one per concept:

* :mod:`~compass_dmoc.conventions` -- angle order, signs, field names (the single source of truth)
* :mod:`~compass_dmoc.parameters` -- physical parameters (the paper's by default)
* :mod:`~compass_dmoc.model.urdf` -- the URDF generated from the parameters
* :mod:`~compass_dmoc.model` -- the Lagrangian model, Pinocchio and analytic
  (:mod:`~compass_dmoc.model.analytic`); your URDF
  (:func:`~compass_dmoc.model.pinocchio.load_compass_urdf`, :mod:`~compass_dmoc.model.loading`)
* :mod:`~compass_dmoc.gait_file` -- the gait file every producer writes and consumer reads
"""

from .conventions import STATE_FIELDS, Actuation, input_map
from .model import AnalyticCompassModel, PinocchioCompassModel, load_compass_urdf
from .model.loading import URDFModelError
from .parameters import PAPER_GAMMA, CompassParameters, ParameterError

__version__ = "0.1.0"

__all__ = [
    "PAPER_GAMMA",
    "STATE_FIELDS",
    "Actuation",
    "AnalyticCompassModel",
    "CompassParameters",
    "ParameterError",
    "PinocchioCompassModel",
    "URDFModelError",
    "input_map",
    "load_compass_urdf",
    "__version__",
]

"""compass_dmoc: Discrete Mechanics and Optimal Control for the compass gait biped.

Modules, one per concept:

* :mod:`~compass_dmoc.conventions` -- angle order, signs, field names (the single source of truth)
* :mod:`~compass_dmoc.parameters` -- physical parameters (the paper's by default)
* :mod:`~compass_dmoc.model.urdf` -- the URDF generated from the parameters
* :mod:`~compass_dmoc.model` -- the Lagrangian model, Pinocchio and analytic
  (:mod:`~compass_dmoc.model.analytic`); your URDF
  (:func:`~compass_dmoc.model.pinocchio.load_compass_urdf`, :mod:`~compass_dmoc.model.loading`)
* :mod:`~compass_dmoc.gait_file` -- the gait file every producer writes and consumer reads

The public API below is importable from the package itself (``from compass_dmoc import
optimize_gait``). The names of the layers above the model are loaded on first use
(:pep:`562`), so that ``import compass_dmoc`` (and the ROS node, which reads gait files)
does not load the solvers and their dependencies.
"""

import importlib
from typing import Any

from .conventions import STATE_FIELDS, Actuation, input_map
from .model import AnalyticCompassModel, PinocchioCompassModel, load_compass_urdf
from .model.loading import URDFModelError
from .parameters import PAPER_GAMMA, CompassParameters, ParameterError

__version__ = "0.1.0"

#: Public name -> the module that defines it (loaded on first access).
_LAZY: dict[str, str] = {
    "Gait": "compass_dmoc.gait_file",
    "SimpleHybridSystem": "compass_dmoc.hybrid.system",
    "compass_gait_system": "compass_dmoc.hybrid.system",
    "simulate_hybrid": "compass_dmoc.hybrid.simulation",
    "passive_limit_cycle": "compass_dmoc.hybrid.limit_cycle",
    "controlled_symmetries_limit_cycle": "compass_dmoc.control.symmetries",
    "NLP": "compass_dmoc.solvers.nlp",
    "SQPOptions": "compass_dmoc.solvers.sqp.options",
    "SQPResult": "compass_dmoc.solvers.sqp.options",
    "solve_sqp": "compass_dmoc.solvers.sqp.loop",
    "DMOCProblem": "compass_dmoc.ocp.dmoc",
    "GaitBounds": "compass_dmoc.ocp.settings",
    "GaitSettings": "compass_dmoc.ocp.settings",
    "PeriodicGaitProblem": "compass_dmoc.ocp.periodic_gait",
    "solve_dmoc": "compass_dmoc.design.dmoc",
    "solve_nlp": "compass_dmoc.design.nlp",
    "optimize_gait": "compass_dmoc.design.optimize",
    "solve_one_shot": "compass_dmoc.design.optimize",
    "mesh_check_eta": "compass_dmoc.design.optimize",
    "solve_nested": "compass_dmoc.design.nested",
    "make_controller": "compass_dmoc.control.factory",
    "CONTROLLER_NAMES": "compass_dmoc.control.factory",
    "validate_gait": "compass_dmoc.analysis.validation",
    "gait_cost_of_transport": "compass_dmoc.analysis.cost_of_transport",
    "floquet_analysis": "compass_dmoc.analysis.floquet",
    "analyze": "compass_dmoc.analysis.report",
    "load_gait": "compass_dmoc.gaits.registry",
}


def __getattr__(name: str) -> Any:
    """The lazily loaded public names of :data:`_LAZY` (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'compass_dmoc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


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
    *_LAZY,
]

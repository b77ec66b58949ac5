"""Conventions: the single source of truth for angle order, signs and field names.

Every other module imports its orderings from here; files and messages never carry
bare positional vectors, they carry the field names below.

Absolute angles
---------------
For each leg, the angle of its foot-to-hip vector, counter-clockwise from the upward
gravity vertical; the biped walks toward +x. Inside the library the configuration is

    q = theta = (theta_s, theta_ns)            [rad]

(stance leg first: this is the kinematic order of the chain, the order of Pinocchio's
joints, and the order in which the paper prints its 4-vectors). The paper's Table I
writes ``theta = (theta_ns, theta_s)``; its matrices are the same with rows and columns
swapped. A state is ``x = (theta_s, theta_ns, dtheta_s, dtheta_ns)``.

Joint coordinates (the URDF / Pinocchio)
----------------------------------------
``q_joint = (stance_ankle, hip)`` with

    stance_ankle = theta_s,    hip = theta_ns - theta_s,

i.e. ``q_joint = A theta`` with the constant matrix ``A = [[1, 0], [-1, 1]]`` (the
generated URDF; a URDF you load has its own affine map, read from its joint axes and zero
pose: :class:`compass_dmoc.model.loading.JointMap`).
Velocities map the same way; generalized forces map with the transpose:
``tau_theta = A^T tau_joint`` (so the hip torque acts +tau_h on the swing leg and
-tau_h on the stance leg, the ankle torque on the stance leg only).

Actuators
---------
``u_actuator = (ankle, hip)`` [N m]. Input maps ``B`` send actuator torques to the
generalized forces of ``theta``: generalized ``B = I``, fully actuated ``B = A^T``,
underactuated (hip only) ``B = A^T[:, 1:]``.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

#: Names of the configuration entries, in the library's order.
CONFIGURATION_FIELDS: tuple[str, str] = ("theta_s", "theta_ns")
#: Names of the state entries, in the library's order.
STATE_FIELDS: tuple[str, str, str, str] = ("theta_s", "theta_ns", "dtheta_s", "dtheta_ns")
#: Names of the joints of the URDF, in Pinocchio's order.
JOINT_NAMES: tuple[str, str] = ("stance_ankle", "hip")
#: Names of the actuators.
ACTUATOR_NAMES: tuple[str, str] = ("ankle", "hip")

#: theta -> joint coordinates: q_joint = JOINT_FROM_ABSOLUTE @ theta.
JOINT_FROM_ABSOLUTE: NDArray[np.float64] = np.array([[1.0, 0.0], [-1.0, 1.0]])
#: joint coordinates -> theta: theta = ABSOLUTE_FROM_JOINT @ q_joint.
ABSOLUTE_FROM_JOINT: NDArray[np.float64] = np.array([[1.0, 0.0], [1.0, 1.0]])

#: Leg swap at impact: theta^+ = LEG_SWAP @ theta^-.
LEG_SWAP: NDArray[np.float64] = np.array([[0.0, 1.0], [1.0, 0.0]])


class Actuation(str, Enum):
    """Which inputs drive the biped."""

    GENERALIZED = "generalized"  #: u are the generalized forces of theta (B = I), the paper's DMOC
    FULL = "full"  #: ankle and hip torques
    UNDER = "under"  #: hip torque only


def input_map(actuation: Actuation | str) -> NDArray[np.float64]:
    """Input map ``B`` (2 x n_u) from inputs to generalized forces of ``theta``.

    ``tau_theta = B u``; generalized: ``I``; full: ``A^T`` with inputs (ankle, hip) [N m];
    under: ``A^T[:, 1:]`` with input (hip,) [N m].
    """
    act = Actuation(actuation)
    if act is Actuation.GENERALIZED:
        return np.eye(2)
    if act is Actuation.FULL:
        return JOINT_FROM_ABSOLUTE.T.copy()
    return JOINT_FROM_ABSOLUTE.T[:, 1:].copy()


def input_names(actuation: Actuation | str) -> tuple[str, ...]:
    """Field names of the input vector ``u`` for an actuation."""
    act = Actuation(actuation)
    if act is Actuation.GENERALIZED:
        return ("tau_theta_s", "tau_theta_ns")
    if act is Actuation.FULL:
        return ACTUATOR_NAMES
    return ACTUATOR_NAMES[1:]


def state_to_dict(x: NDArray[np.float64]) -> dict[str, float]:
    """Name the entries of a state ``x = (theta_s, theta_ns, dtheta_s, dtheta_ns)``."""
    x = np.asarray(x, dtype=float).reshape(4)
    return {name: float(v) for name, v in zip(STATE_FIELDS, x, strict=True)}


def state_from_dict(d: dict[str, float]) -> NDArray[np.float64]:
    """Inverse of :func:`state_to_dict`; raises ``KeyError`` naming a missing field."""
    missing = [k for k in STATE_FIELDS if k not in d]
    if missing:
        raise KeyError(f"state is missing fields {missing}; expected {list(STATE_FIELDS)}")
    return np.array([float(d[k]) for k in STATE_FIELDS])

r"""Read a compass-walker URDF and identify Goswami's general compass in it.

The accepted robot is a planar chain moving in the x-z plane (z up, gravity ``-z``):

    root link (the stance foot's contact point, massless)
      --revolute or continuous (ankle)--> stance leg
      --revolute or continuous (hip)--> swing leg --fixed--> swing foot frame

with both joint axes along ``+y`` or ``-y`` (each sign is read), the hip point mass as a
fixed child link of either leg or inside a leg link, any names, and lateral (``y``)
offsets. Everything is read off the Pinocchio model built from the text (joint and frame
placements and body inertias at the neutral configuration, Pinocchio having merged every
fixed child link into its parent joint's body) and projected onto the x-z plane:

* leg lengths: ankle axis to hip axis, hip axis to the foot frame;
* the affine joint -> absolute angle map ``theta = A phi + theta_0`` of
  :mod:`compass_dmoc.conventions`: a joint turning about ``s e_y`` by ``phi`` turns the
  leg counter-clockwise (x right, z up) by ``-s phi``, so ``A = [[-s_a, 0], [-s_a, -s_h]]``;
  ``theta_0`` are the legs' absolute angles at ``phi = 0``;
* each leg body ``j`` (mass ``mu_j``, centre of mass ``c_j``, inertia ``I_j`` about the
  world ``y`` axis through ``c_j``) gives moments about the hip axis ``h``, measured along
  the leg toward its foot: ``S_j = mu_j (c_j - h) . e_j`` and
  ``J_j = I_j + mu_j |c_j - h|^2``. A point mass on the hip axis adds to ``mu_j`` only, so
  identical legs have ``S_1 = S_2`` and ``J_1 = J_2`` whichever leg carries the hip, and
  then ``M = |mu_1 - mu_2|``, ``m = min(mu_1, mu_2)``, ``b = S/m``, ``a = l - b``,
  ``I_c = J - m b^2``. (Only ``2m + M``, ``m b`` and ``J`` enter the dynamics, so a hip
  mass split between the legs gives the same dynamics under this split.)

Anything else is refused with a :class:`URDFModelError` naming what is wrong.
:class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel` then verifies the identified compass
against Pinocchio at random states.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Relative tolerance of the identification (lengths, moments, axis directions).
IDENTIFICATION_TOLERANCE: float = 1e-9

#: Name given to the free-base joint of the impact model (prismatic x then z).
FREE_BASE_JOINT: str = "compass_dmoc_free_base"

_MOVING = ("revolute", "continuous", "prismatic", "floating", "planar")
_E_Y = np.array([0.0, 1.0, 0.0])


class URDFModelError(ValueError):
    """The URDF is not a compass walker the library can model (the message says why)."""


def read_urdf_text(source: str | Path) -> str:
    """URDF text from a path, or ``source`` itself when it is XML text (starts with ``<``)."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return source
    path = Path(source)
    if not path.is_file():
        raise URDFModelError(f"URDF file not found: {path}")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise URDFModelError(f"cannot read URDF file {path}: {exc}") from exc


def urdf_sha256(text: str) -> str:
    """SHA-256 of the URDF text (UTF-8), the identity of a loaded robot."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _check_xml(text: str) -> None:
    """Malformed XML, a root that is not ``<robot>``, or joints that are not two revolute."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise URDFModelError(f"malformed URDF XML: {exc}") from exc
    if root.tag != "robot":
        raise URDFModelError(f"not a URDF: the root element is <{root.tag}>, expected <robot>")
    moving = [j for j in root.iter("joint") if j.get("type") in _MOVING]
    for j in moving:
        if j.get("type") not in ("revolute", "continuous"):
            raise URDFModelError(
                f"joint {j.get('name')!r} is {j.get('type')}; a compass walker has only "
                "revolute or continuous joints"
            )
    if len(moving) != 2:
        names = [j.get("name") for j in moving]
        raise URDFModelError(
            f"a compass walker has exactly two moving joints (ankle, hip); this URDF has "
            f"{len(moving)}: {names}"
        )


@dataclass(frozen=True)
class JointMap:
    r"""Affine map between the URDF's joint angles ``phi`` and the absolute angles ``theta``.

    ``theta = A phi + theta_0`` (``A`` = :attr:`absolute_from_joint`), velocities
    ``dtheta = A dphi``, generalized forces ``tau_phi = A^T tau_theta``. A continuous joint
    has Pinocchio configuration ``(cos phi, sin phi)``.
    """

    absolute_from_joint: Array
    offset: Array
    continuous: tuple[bool, bool]
    nq: int

    @property
    def joint_from_absolute(self) -> Array:
        """``A^{-1}``: ``dphi = A^{-1} dtheta`` (``A`` is lower triangular with entries +-1)."""
        a = self.absolute_from_joint
        return np.array([[1.0 / a[0, 0], 0.0], [-a[1, 0] / (a[0, 0] * a[1, 1]), 1.0 / a[1, 1]]])

    def joint_angles(self, theta: ArrayLike) -> Array:
        """``phi = A^{-1}(theta - theta_0)`` [rad]."""
        return self.joint_from_absolute @ (np.asarray(theta, dtype=float) - self.offset)

    def configuration(self, theta: ArrayLike) -> Array:
        """Pinocchio configuration (``nq``,) of the fixed-base model at ``theta``."""
        a, o = self.absolute_from_joint, self.offset
        t = np.asarray(theta, dtype=float)
        # A^{-1} of the lower-triangular A, written out: this runs once per model evaluation
        p0 = (float(t[0]) - o[0]) / a[0, 0]
        p1 = (float(t[1]) - o[1] - a[1, 0] * p0) / a[1, 1]
        out: list[float] = []
        for angle, cont in ((p0, self.continuous[0]), (p1, self.continuous[1])):
            if cont:
                out += (math.cos(angle), math.sin(angle))
            else:
                out.append(angle)
        return np.array(out)


@dataclass(frozen=True)
class CompassIdentification:
    """What :func:`identify_compass` reads off a URDF (SI units, x-z plane)."""

    ankle_joint: str
    hip_joint: str
    foot_frame: str
    mass_leg: float
    mass_hip: float
    leg_length: float
    leg_com: float
    leg_inertia: float
    joint_map: JointMap
    #: (x, z) [m] of the ankle axis in the world: the stance foot's contact point.
    stance_foot: Array


def _in_plane(p: ArrayLike) -> Array:
    v = np.asarray(p, dtype=float)
    return np.array([v[0], v[2]])


def _angle(foot_to_hip: Array) -> float:
    """Absolute angle of a foot-to-hip vector (x, z): counter-clockwise from the upward z."""
    return math.atan2(-foot_to_hip[0], foot_to_hip[1])


def _joint_axis_sign(model: Any, data: Any, j: int) -> int:
    """``s`` with the world axis of joint ``j`` equal to ``s e_y`` at the neutral pose."""
    jac = np.asarray(pin.getJointJacobian(model, data, j, pin.ReferenceFrame.WORLD))
    w = jac[3:, model.joints[j].idx_v]
    if np.linalg.norm(np.cross(w, _E_Y)) > IDENTIFICATION_TOLERANCE:
        raise URDFModelError(
            f"joint {model.names[j]!r} turns about ({w[0]:.6g}, {w[1]:.6g}, {w[2]:.6g}) in the "
            "world; a compass walker's joints turn about the y axis (both, +y or -y)"
        )
    return 1 if w[1] > 0 else -1


def _leg_moments(model: Any, data: Any, j: int, hip: Array, along: Array) -> tuple[float, ...]:
    """``(mu, S, X, J)`` of body ``j``: mass, first moments about the hip along the leg
    (toward its foot) and across it, second moment about the hip axis (y)."""
    body = model.inertias[j]
    rot = np.asarray(data.oMi[j].rotation)
    mu = float(body.mass)
    com = _in_plane(rot @ np.asarray(body.lever) + np.asarray(data.oMi[j].translation))
    i_yy = float(_E_Y @ rot @ np.asarray(body.inertia) @ rot.T @ _E_Y)
    r = com - hip
    across = np.array([along[1], -along[0]])
    return mu, mu * float(r @ along), mu * float(r @ across), i_yy + mu * float(r @ r)


def _find_foot(
    model: Any, data: Any, hip: Array, length: float, foot_frame: str | None
) -> tuple[str, Array]:
    """Name and (x, z) of the swing foot frame (on the hip joint's body)."""
    tol = IDENTIFICATION_TOLERANCE * length
    if foot_frame is not None:
        if not model.existFrame(foot_frame):
            raise URDFModelError(f"no frame named {foot_frame!r} in the URDF (foot frame)")
        f = model.frames[model.getFrameId(foot_frame)]
        if f.parentJoint != 2:
            raise URDFModelError(
                f"foot frame {foot_frame!r} is not on the swing leg (it moves with "
                f"{model.names[f.parentJoint]!r}, the swing leg is the child of "
                f"{model.names[2]!r})"
            )
        return foot_frame, _in_plane(data.oMf[model.getFrameId(foot_frame)].translation)
    # distinct in-plane points of the swing leg's frames away from the hip axis
    points: list[tuple[str, Array]] = []
    # link (BODY) frames first, so a foot link is named rather than its fixed joint
    order = sorted(range(len(model.frames)), key=lambda k: model.frames[k].type != pin.BODY)
    for k in order:
        f = model.frames[k]
        if f.parentJoint != 2 or f.type == pin.FrameType.JOINT:
            continue
        p = _in_plane(data.oMf[k].translation)
        if np.linalg.norm(p - hip) <= tol or any(np.linalg.norm(p - q) <= tol for _, q in points):
            continue
        points.append((f.name, p))
    if not points:
        raise URDFModelError(
            "no frame on the swing leg away from the hip axis: add the swing foot as a fixed "
            "child link of the swing leg"
        )
    at_length = [(n, p) for n, p in points if abs(np.linalg.norm(p - hip) - length) <= tol]
    if len(points) == 1:
        return points[0]
    if len(at_length) == 1:
        return at_length[0]
    names = [n for n, _ in (at_length or points)]
    raise URDFModelError(
        f"cannot tell which frame is the swing foot (candidates {names}); name it with "
        "foot_frame (--foot-frame)"
    )


def _check_names(model: Any, ankle_joint: str | None, hip_joint: str | None) -> None:
    if model.njoints != 3 or model.parents[1] != 0 or model.parents[2] != 1:
        raise URDFModelError(
            f"the joints do not form the chain root -> ankle -> stance leg -> hip -> swing leg: "
            f"{list(model.names[1:])} hang from {[model.names[p] for p in model.parents[1:]]}"
        )
    for role, name, j in (("ankle", ankle_joint, 1), ("hip", hip_joint, 2)):
        if name is not None and name != model.names[j]:
            where = "the root link" if j == 1 else "the stance leg"
            raise URDFModelError(
                f"{role} joint {name!r} is not the joint on {where}; the chain's {role} "
                f"joint is {model.names[j]!r}"
            )


def _general_compass(
    stance: tuple[float, ...], swing: tuple[float, ...], length: float
) -> tuple[float, float, float, float, float]:
    """``(m, M, a, I_s, I_n)`` from the two legs' moments ``(mu, S, x, J)`` about the hip
    (module docstring): ``M = |mu_1 - mu_2|``, ``m = min(mu_1, mu_2)``, ``a = l - S/m`` and
    each leg's ``I = J - m b^2``; raises :class:`URDFModelError` unless they are the general
    compass's (a hip mass, identical legs, the centre of mass on the leg)."""
    tol = IDENTIFICATION_TOLERANCE
    mass_hip = abs(stance[0] - swing[0])
    mass_leg = min(stance[0], swing[0])
    if mass_leg <= 0.0:
        raise URDFModelError("a leg has no mass; each leg needs a mass > 0")
    if mass_hip <= tol * mass_leg:
        raise URDFModelError(
            "no hip mass: both legs weigh the same; add the hip point mass as a fixed child "
            "link of a leg, on the hip axis"
        )
    a_s, a_n = length - stance[1] / mass_leg, length - swing[1] / mass_leg
    if abs(a_s - a_n) > tol * length:
        raise URDFModelError(
            f"legs are not identical: mass {stance[0]:.9g} vs {swing[0]:.9g} kg (stance vs "
            f"swing, everything fixed to them) and, with the difference {mass_hip:.6g} kg "
            f"taken as the hip point mass, centre of mass along the leg {a_s:.9g} vs "
            f"{a_n:.9g} m from the foot"
        )
    b = stance[1] / mass_leg
    i_s, i_n = stance[3] - mass_leg * b * b, swing[3] - mass_leg * b * b
    if abs(i_s - i_n) > tol * mass_leg * length**2:
        raise URDFModelError(
            f"legs are not identical: inertia about y (about the centre of mass) {i_s:.9g} vs "
            f"{i_n:.9g} kg m^2 (stance vs swing, the hip mass counted as a point on the hip "
            "axis; a hip body with an inertia of its own or off the hip axis shows here)"
        )
    if not -tol * length <= a_s <= length * (1.0 + tol):
        raise URDFModelError(
            f"the legs' centre of mass is {a_s:.6g} m from the foot along the leg, outside the "
            f"leg [0, {length:.6g}] m"
        )
    return mass_leg, mass_hip, a_s, i_s, i_n


def identify_compass(
    text: str,
    *,
    ankle_joint: str | None = None,
    hip_joint: str | None = None,
    foot_frame: str | None = None,
) -> CompassIdentification:
    """Identify Goswami's general compass in a URDF (module docstring); raises
    :class:`URDFModelError` naming what does not fit."""
    _check_xml(text)
    try:
        model = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise URDFModelError(f"Pinocchio cannot read the URDF: {exc}") from exc
    _check_names(model, ankle_joint, hip_joint)
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    pin.framesForwardKinematics(model, data, q0)
    signs = (_joint_axis_sign(model, data, 1), _joint_axis_sign(model, data, 2))
    ankle = _in_plane(data.oMi[1].translation)
    hip = _in_plane(data.oMi[2].translation)
    length = float(np.linalg.norm(hip - ankle))
    if length <= 0.0:
        raise URDFModelError("the hip axis coincides with the ankle axis (leg length 0)")
    tol = IDENTIFICATION_TOLERANCE
    foot_name, foot = _find_foot(model, data, hip, length, foot_frame)
    swing_length = float(np.linalg.norm(hip - foot))
    if abs(swing_length - length) > tol * length:
        raise URDFModelError(
            f"legs are not identical: length ankle-to-hip {length:.9g} m vs hip-to-foot "
            f"({foot_name!r}) {swing_length:.9g} m"
        )
    root_mass = float(model.inertias[0].mass)
    if root_mass > 0.0:
        raise URDFModelError(
            f"the root link (the stance foot's contact point, fixed to the ground) carries "
            f"{root_mass:.6g} kg; put the mass on the legs and the hip"
        )
    e_s = (hip - ankle) / length  # foot-to-hip, stance leg
    e_n = (hip - foot) / length  # foot-to-hip, swing leg
    stance = _leg_moments(model, data, 1, hip, -e_s)
    swing = _leg_moments(model, data, 2, hip, -e_n)
    for leg, (mu, _, x, _) in (("stance", stance), ("swing", swing)):
        if abs(x) > tol * max(mu, 1e-300) * length:
            raise URDFModelError(
                f"the {leg} leg's centre of mass is off the leg axis by {x / mu:.6g} m in the "
                "walking plane (everything fixed to the leg included)"
            )
    mass_leg, mass_hip, a_s, i_s, i_n = _general_compass(stance, swing, length)
    absolute_from_joint = np.array([[-signs[0], 0.0], [-signs[0], -signs[1]]])
    joint_map = JointMap(
        absolute_from_joint=absolute_from_joint,
        offset=np.array([_angle(e_s), _angle(e_n)]),
        continuous=(model.joints[1].nq == 2, model.joints[2].nq == 2),
        nq=int(model.nq),
    )
    return CompassIdentification(
        ankle_joint=str(model.names[1]),
        hip_joint=str(model.names[2]),
        foot_frame=foot_name,
        mass_leg=mass_leg,
        mass_hip=mass_hip,
        leg_length=length,
        leg_com=min(max(a_s, 0.0), length),
        leg_inertia=max(0.5 * (i_s + i_n), 0.0),
        joint_map=joint_map,
        stance_foot=ankle,
    )


def build_models(text: str, gravity: float) -> tuple[Any, Any]:
    """``(fixed, free_base)`` Pinocchio models of the URDF with ``model.gravity = -g e_z``;
    the free-base model puts the root link on prismatic x then z joints."""
    fixed = pin.buildModelFromXML(text)
    base = pin.JointModelComposite(pin.JointModelPX())
    base.addJoint(pin.JointModelPZ())
    free = pin.buildModelFromXML(text, base, FREE_BASE_JOINT)
    for m in (fixed, free):
        m.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
    return fixed, free

"""URDF of the compass biped, generated from :class:`CompassParameters`.

The checked-in ``urdf/compass_gait.urdf`` is :func:`compass_urdf` at the default
parameters (a test holds the two equal), so masses and lengths are changed by
parameters, never by editing XML.

Kinematic tree (fixed base): ``stance_foot`` (at the origin) --stance_ankle--> ``stance_leg``
(mass m at ``a`` above the foot, hip mass M at its top) --hip--> ``swing_leg`` (mass m at
``b = l - a`` below the hip) --fixed--> ``swing_foot``. Each leg's inertia about its centre
of mass is ``I_c`` about x and y (a rod along the leg) and :data:`POINT_MASS_INERTIA`
about the leg (z). Both revolute joints turn about -y, so a positive
angle is counter-clockwise in the x-z plane seen with +x to the right and +z up.
With ``floating_base=True`` the stance foot rides on prismatic x and z joints (the model
used for the plastic impact, where the foot is free until the impulse acts).
"""

from __future__ import annotations

from pathlib import Path

from ..io import atomic_write_text
from ..parameters import CompassParameters

#: Rotational inertia given to each point mass [kg m^2]: valid (positive definite) for
#: Pinocchio, negligible for the dynamics (a test bounds its effect on M(q) by 1e-9).
POINT_MASS_INERTIA: float = 1e-12

#: Where the default URDF is checked in.
DEFAULT_URDF_PATH: Path = Path(__file__).resolve().parents[2] / "urdf" / "compass_gait.urdf"


def _inertial(mass: float, z: float, inertia: float = 0.0) -> str:
    i = POINT_MASS_INERTIA
    j = inertia if inertia > 0.0 else i
    return (
        f'    <inertial>\n      <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.17g}"/>\n'
        f'      <inertia ixx="{j:.17g}" ixy="0" ixz="0" iyy="{j:.17g}" iyz="0" izz="{i:.17g}"/>\n'
        "    </inertial>\n"
    )


def _joint(name: str, kind: str, parent: str, child: str, z: float = 0.0, body: str = "") -> str:
    """A ``<joint>`` of type ``kind``, its origin ``z`` [m] along the parent's z axis, then
    ``body`` (axis and limits)."""
    return (
        f'  <joint name="{name}" type="{kind}">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n{body}'
        "  </joint>\n"
    )


def _revolute(name: str, parent: str, child: str, z: float) -> str:
    limit = (
        '    <limit lower="-6.283185307179586" upper="6.283185307179586"'
        ' effort="1000" velocity="100"/>\n'
    )
    return _joint(name, "revolute", parent, child, z, '    <axis xyz="0 -1 0"/>\n' + limit)


def _prismatic(
    name: str, parent: str, child: str, axis: str, bound: float = 1000.0, effort: float = 1000.0
) -> str:
    limit = (
        f'    <limit lower="{-bound:.17g}" upper="{bound:.17g}" effort="{effort:.17g}"'
        ' velocity="100"/>\n'
    )
    return _joint(name, "prismatic", parent, child, 0.0, f'    <axis xyz="{axis}"/>\n' + limit)


def _fixed(name: str, parent: str, child: str, z: float) -> str:
    return _joint(name, "fixed", parent, child, z)


def compass_urdf(params: CompassParameters | None = None, *, floating_base: bool = False) -> str:
    """URDF text of the compass biped for ``params`` (default: the paper's)."""
    p = params or CompassParameters()
    m, mh, length = p.mass_leg, p.mass_hip, p.leg_length
    a, b, i_c = p.com_from_foot, p.com_from_hip, p.leg_inertia
    parts = ['<?xml version="1.0"?>\n<robot name="compass_gait">\n']
    if floating_base:
        parts.append('  <link name="ground"/>\n  <link name="foot_x"/>\n')
        parts.append(_prismatic("stance_foot_x", "ground", "foot_x", "1 0 0"))
        parts.append(_prismatic("stance_foot_z", "foot_x", "stance_foot", "0 0 1"))
    parts.append('  <link name="stance_foot"/>\n')
    parts.append(f'  <link name="stance_leg">\n{_inertial(m, a, i_c)}  </link>\n')
    parts.append(f'  <link name="hip_mass">\n{_inertial(mh, 0.0)}  </link>\n')
    parts.append(f'  <link name="swing_leg">\n{_inertial(m, -b, i_c)}  </link>\n')
    parts.append('  <link name="swing_foot"/>\n')
    parts.append(_revolute("stance_ankle", "stance_foot", "stance_leg", 0.0))
    parts.append(_fixed("hip_mass_joint", "stance_leg", "hip_mass", length))
    parts.append(_revolute("hip", "stance_leg", "swing_leg", length))
    parts.append(_fixed("swing_foot_joint", "swing_leg", "swing_foot", -length))
    parts.append("</robot>\n")
    return "".join(parts)


def write_default_urdf(path: Path = DEFAULT_URDF_PATH) -> Path:
    """Regenerate the checked-in default URDF (atomically)."""
    atomic_write_text(path, compass_urdf())
    return path


#: Where the walking URDF at the default parameters is checked in.
WALKING_URDF_PATH: Path = DEFAULT_URDF_PATH.parent / "compass_gait_walking.urdf"


def walking_urdf(params: CompassParameters | None = None) -> str:
    """URDF text of the walking compass biped, with left and right legs.

    The form ``robot_state_publisher`` and ``joint_trajectory_controller`` use for a
    planar walker: a ``hip`` body (the hip point mass M; it translates, it does not
    rotate) on prismatic joints ``base_x`` (along +x, the walking direction) and ``base_z``
    (up) from ``world``, and two legs ``left_leg`` / ``right_leg`` (point mass m at mid-leg,
    foot frame ``left_foot`` / ``right_foot`` at distance l below the hip) on revolute
    joints ``left_hip`` / ``right_hip`` about ``-y`` at the hip. A positive leg angle turns
    the leg counter-clockwise in the x-z plane (x right, z up), so each leg joint's angle
    equals that leg's absolute angle (:doc:`/conventions`: foot-to-hip vector from the upward
    vertical); see :mod:`compass_dmoc.gaits.walking` for the stance/swing to left/right map and
    the base pose. Simple visuals (sphere at the hip, cylinders for the legs) are included
    for RViz.
    """
    p = params or CompassParameters()
    m, mh, length = p.mass_leg, p.mass_hip, p.leg_length
    # A walk goes on for as long as the node runs: keep the base limits out of the way.
    far = 1e9

    def visual(geometry: str, z: float) -> str:
        return (
            f'    <visual>\n      <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n'
            f"      <geometry>{geometry}</geometry>\n    </visual>\n"
        )

    leg_visual = visual(f'<cylinder radius="0.02" length="{length:.17g}"/>', -length / 2)
    parts = ['<?xml version="1.0"?>\n<robot name="compass_gait_walking">\n']
    parts.append('  <link name="world"/>\n  <link name="base_x_link"/>\n')
    hip_visual = visual(f'<sphere radius="{0.05 * length:.17g}"/>', 0.0)
    parts.append(f'  <link name="hip">\n{_inertial(mh, 0.0)}{hip_visual}  </link>\n')
    parts.append(_prismatic("base_x", "world", "base_x_link", "1 0 0", far, 0.0))
    parts.append(_prismatic("base_z", "base_x_link", "hip", "0 0 1", far, 0.0))
    for leg in ("left", "right"):
        leg_inertial = _inertial(m, -length / 2)
        parts.append(f'  <link name="{leg}_leg">\n{leg_inertial}{leg_visual}  </link>\n')
        parts.append(f'  <link name="{leg}_foot"/>\n')
        parts.append(_revolute(f"{leg}_hip", "hip", f"{leg}_leg", 0.0))
        parts.append(_fixed(f"{leg}_foot_joint", f"{leg}_leg", f"{leg}_foot", -length))
    parts.append("</robot>\n")
    return "".join(parts)


def write_walking_urdf(path: Path = WALKING_URDF_PATH) -> Path:
    """Regenerate the checked-in walking URDF (atomically)."""
    atomic_write_text(path, walking_urdf())
    return path
